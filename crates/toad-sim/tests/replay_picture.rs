//! The replay picture of a closed-loop run (`export::render_episode_svg`): its window, its plans,
//! its failure marker and its title, on a free-road and a parked-car episode driven by
//! PDM-Closed.

use toad_sim::closed_loop::{EpisodeEnd, EpisodeRun, PlannerDriver, run_episode};
use toad_sim::export::render_episode_svg;
use toad_sim::{Episode, Episodes, Family, MetricKind, PdmClosed, Split, Subset};

fn drive(index: usize) -> (Episode, EpisodeRun) {
    let ep = Episodes::subset(Split::Navtest, Subset::Val, 9, 15.0)
        .episode(index)
        .unwrap();
    let run = run_episode(
        &ep,
        &mut PlannerDriver(PdmClosed {
            metric: MetricKind::Pdms,
        }),
    )
    .unwrap();
    (ep, run)
}

/// The value of attribute `name` in `tag`.
fn attr<'a>(tag: &'a str, name: &str) -> &'a str {
    let key = format!(" {name}=\"");
    let from = tag
        .find(&key)
        .unwrap_or_else(|| panic!("no {name} in {tag}"))
        + key.len();
    let len = tag[from..].find('"').unwrap();
    &tag[from..from + len]
}

fn numbers(s: &str) -> Vec<f64> {
    s.split_whitespace().map(|v| v.parse().unwrap()).collect()
}

/// The elements (one per line) carrying `class`.
fn with_class<'a>(svg: &'a str, class: &str) -> Vec<&'a str> {
    let key = format!("class=\"{class}\"");
    svg.lines().filter(|l| l.contains(&key)).collect()
}

fn points(element: &str) -> Vec<(f64, f64)> {
    attr(element, "points")
        .split_whitespace()
        .map(|p| {
            let (x, y) = p.split_once(',').unwrap();
            (x.parse().unwrap(), y.parse().unwrap())
        })
        .collect()
}

/// Every property of the picture of `run` that the run itself determines.
/// The picture is written to the test scratch folder as `replay_{name}.svg`.
fn check_picture(ep: &Episode, run: &EpisodeRun, name: &str) {
    let svg = render_episode_svg(ep, run);
    let trimmed = svg.trim();
    assert!(trimmed.starts_with("<svg"), "{}", &trimmed[..80]);
    assert!(trimmed.ends_with("</svg>"));
    let root = svg.lines().next().unwrap();

    // One plan polyline per key frame, each from the ego then through the 8 poses.
    let plans = with_class(&svg, "plan");
    assert_eq!(plans.len(), run.frames.len());
    assert!(!plans.is_empty());
    assert!(plans.iter().all(|p| points(p).len() == 9));

    // The failure marker exactly when the run failed; the collided box only at a collision.
    let failed = !matches!(run.end, EpisodeEnd::Completed);
    assert_eq!(with_class(&svg, "failure").len(), usize::from(failed));
    let collided = matches!(run.end, EpisodeEnd::Collision { .. });
    assert_eq!(with_class(&svg, "collided").len(), usize::from(collided));

    // The title.
    let m = &run.metrics;
    for part in [
        format!("HD-Score {:.3}", m.hd_score()),
        format!("Rc {:.3}", m.rc),
        format!("score {:.3}", m.score()),
        ep.family.name().to_string(),
    ] {
        assert!(svg.contains(&part), "the title lacks {part}");
    }

    // The window: the executed path plus 30 m, at most 1600 px wide.
    let view = numbers(attr(root, "viewBox"));
    let (w, h) = (view[2], view[3]);
    assert_eq!(&view[..2], &[0.0, 0.0]);
    assert!(w <= 1601.0 && w > 100.0, "width {w}");
    let window = numbers(attr(root, "data-window"));
    let scale: f64 = attr(root, "data-scale").parse().unwrap();
    for e in &run.ego {
        assert!(e.x - window[0] >= 29.9 && window[2] - e.x >= 29.9);
        assert!(e.y - window[1] >= 29.9 && window[3] - e.y >= 29.9);
    }
    assert!((window[2] - window[0]) * scale <= w + 1.0);

    // The executed path: one point per 0.1 s, inside the viewBox, x to the right and y up at
    // the announced scale.
    let path = with_class(&svg, "ego-path");
    assert_eq!(path.len(), 1);
    let px = points(path[0]);
    assert_eq!(px.len(), run.ego.len());
    let offset = px[0].1 + run.ego[0].y * scale;
    for (e, (x, y)) in run.ego.iter().zip(&px) {
        assert!((0.0..=w).contains(x) && (0.0..=h).contains(y), "({x}, {y})");
        assert!(((e.x - window[0]) * scale - x).abs() < 0.2);
        assert!((y + e.y * scale - offset).abs() < 0.2);
    }

    // The ego outlined every 2 s and filled at the end.
    let last = run.ego.len() - 1;
    assert_eq!(with_class(&svg, "ego-box").len(), last.div_ceil(20));
    assert_eq!(with_class(&svg, "ego-end").len(), 1);

    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    std::fs::write(dir.join(format!("replay_{name}.svg")), &svg).unwrap();
}

#[test]
fn replay_picture_of_a_free_road_run() {
    let (ep, run) = drive(0);
    assert_eq!(ep.family, Family::FreeRoad);
    check_picture(&ep, &run, "free_road");
}

#[test]
fn replay_picture_of_a_parked_car_run() {
    let (ep, run) = drive(3);
    assert_eq!(ep.family, Family::ParkedCar);
    check_picture(&ep, &run, "parked_car");
}

/// The failure branches, on the parked-car run with its end rewritten: a collision with the
/// first agent midway, and leaving the road midway.
#[test]
fn replay_picture_marks_failures() {
    let (ep, mut run) = drive(3);
    let step = (run.ego.len() - 1) / 2;
    run.end = EpisodeEnd::Collision {
        step,
        agent: ep.agents[0].id,
    };
    check_picture(&ep, &run, "rewritten_collision");
    let svg = render_episode_svg(&ep, &run);
    assert!(svg.contains(&format!(
        "collision with agent {} at {:.1} s",
        ep.agents[0].id,
        step as f64 * 0.1
    )));
    run.end = EpisodeEnd::OffRoad { step };
    check_picture(&ep, &run, "rewritten_off_road");
    assert!(render_episode_svg(&ep, &run).contains("off road at"));
    // An id no agent has: the cross, without a collided box.
    run.end = EpisodeEnd::Collision {
        step,
        agent: u32::MAX,
    };
    let svg = render_episode_svg(&ep, &run);
    assert_eq!(with_class(&svg, "failure").len(), 1);
    assert!(with_class(&svg, "collided").is_empty());
}
