//! SVG pictures of scenes.

use std::fmt::Write;

use toad_kin::Trajectory;

use crate::geometry::{OrientedBox, Vec2};
use crate::scene::{AgentClass, AreaKind, LaneKind, Reaction};
use crate::scene_eval::SceneEval;

/// The colour an agent of `class` is drawn in.
fn class_color(class: AgentClass) -> &'static str {
    match class {
        AgentClass::Vehicle => "#d8643a",
        AgentClass::Cyclist => "#b03ad8",
        AgentClass::Pedestrian => "#d8b23a",
        AgentClass::Static => "#555555",
    }
}

/// The fill of a drivable area of `kind` (intersections darker).
fn area_fill(kind: AreaKind) -> &'static str {
    match kind {
        AreaKind::Intersection => "#b9b9c4",
        _ => "#cfcfd6",
    }
}

/// Draws `scene` as an SVG (x forward to the right, y up): drivable areas and their outline
/// (dark grey: what the observation's boundary tokens hold), lanes (route lanes tinted), agents at t = 0 with their 4 s futures dotted (IDM-reactive agents outlined in
/// magenta, their futures re-simulated against the expert), the ego box, the route, the expert
/// (green) and the extra `trajectories` (blue).
pub fn render_svg(scene: &SceneEval, trajectories: &[Trajectory]) -> String {
    // Urban scenes fit 120 m × 90 m; a highway expert covers up to 140 m in 4 s, so the window
    // (and the picture) grows ahead to hold it.
    let reach = scene
        .expert
        .poses()
        .iter()
        .chain(trajectories.iter().flat_map(|t| t.poses()))
        .map(|p| p.x)
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max);
    let xmax = (reach + 15.0).clamp(95.0, 200.0);
    let (xmin, ymin, ymax) = (-25.0, -45.0, 45.0);
    let scale = 6.0;
    let (w, h) = ((xmax - xmin) * scale, (ymax - ymin) * scale);
    let tx = |p: Vec2| ((p.x - xmin) * scale, (ymax - p.y) * scale);
    let poly = |pts: &[Vec2]| {
        pts.iter()
            .map(|p| {
                let (x, y) = tx(*p);
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}">"##
    );
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#f4f1e8"/>"##);
    for a in &scene.map.areas {
        let fill = area_fill(a.kind);
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="{fill}" stroke="none"/>"##,
            poly(a.polygon.vertices())
        );
    }
    // The outline of the drivable area, as the observation's boundary tokens see it.
    for run in scene.drivable_boundary() {
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="#4a4a57" stroke-width="1.5"/>"##,
            poly(run)
        );
    }
    for l in &scene.map.lanes {
        let fill = if l.on_route { "#dfe8f7" } else { "none" };
        let dash = if l.kind == LaneKind::Connector {
            r#" stroke-dasharray="4 4""#
        } else {
            ""
        };
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="{fill}" fill-opacity="0.6" stroke="#ffffff" stroke-width="1"{dash}/>"##,
            poly(l.polygon.vertices())
        );
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="#9a9aa8" stroke-width="0.8" stroke-dasharray="6 6"/>"##,
            poly(l.centerline.points())
        );
    }
    let _ = writeln!(
        s,
        r##"<polyline points="{}" fill="none" stroke="#3a6fd8" stroke-width="1.2" stroke-opacity="0.5"/>"##,
        poly(scene.route.points())
    );
    // Reactive agents are drawn as they respond to the expert.
    let futures = scene.agent_futures(scene.expert.poses()).ok();
    for (i, a) in scene.agents.iter().enumerate() {
        let reactive = a.reaction != Reaction::Replay;
        let future = futures.as_ref().map_or(&a.states, |f| &f[i]);
        let box_at = |t: usize| {
            let st = future[t.min(future.len() - 1)];
            OrientedBox::new(Vec2::new(st.x, st.y), st.heading, a.length, a.width)
        };
        let color = class_color(a.class);
        for t in (10..future.len()).step_by(10) {
            let _ = writeln!(
                s,
                r##"<polygon points="{}" fill="none" stroke="{color}" stroke-opacity="0.45" stroke-dasharray="2 2"/>"##,
                poly(&box_at(t).corners())
            );
        }
        let outline = if reactive {
            r##"stroke="#e4007c" stroke-width="2.5""##
        } else {
            r##"stroke="#222""##
        };
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="{color}" {outline}/>"##,
            poly(&box_at(0).corners())
        );
    }
    let veh = scene.vehicle;
    let ego = OrientedBox::new(
        Vec2::new(veh.rear_axle_to_center(), 0.0),
        0.0,
        veh.length(),
        veh.width,
    );
    let _ = writeln!(
        s,
        r##"<polygon points="{}" fill="#2a9d5c" stroke="#111"/>"##,
        poly(&ego.corners())
    );
    let traj_line = |t: &Trajectory| {
        let mut pts = vec![Vec2::new(0.0, 0.0)];
        pts.extend(t.poses().iter().map(|p| Vec2::new(p.x, p.y)));
        poly(&pts)
    };
    for t in trajectories {
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="#2255cc" stroke-width="2"/>"##,
            traj_line(t)
        );
    }
    let _ = writeln!(
        s,
        r##"<polyline points="{}" fill="none" stroke="#138a36" stroke-width="3"/>"##,
        traj_line(&scene.expert)
    );
    let _ = writeln!(
        s,
        r##"<text x="8" y="20" font-family="sans-serif" font-size="16">{} · {:?} · seed {:#x} · ego {:.1} m/s</text>"##,
        scene.family.name(),
        scene.id.split,
        scene.id.seed,
        scene.ego.speed
    );
    s.push_str("</svg>\n");
    s
}

// Replay pictures of closed-loop runs.

use crate::closed_loop::{EpisodeEnd, EpisodeRun};
use crate::generate::{EPISODE_T0, Episode};
use crate::geometry::Aabb;
use crate::scene::SCENE_DT;

/// Metres of map shown around the executed path's bounding box in [`render_episode_svg`].
const REPLAY_MARGIN: f64 = 30.0;
/// The longer side of a replay picture's map at most (px).
const REPLAY_MAX_PX: f64 = 1600.0;
/// Pixels per metre of a replay picture at most (a short run is not blown up further).
const REPLAY_MAX_SCALE: f64 = 6.0;
/// The narrowest replay picture (px), so that the title fits.
const REPLAY_MIN_WIDTH_PX: f64 = 960.0;
/// Height of the title band above a replay picture's map (px).
const REPLAY_TITLE_PX: f64 = 30.0;
/// Steps (0.1 s) between two outlined ego boxes: every 2 s.
const REPLAY_BOX_STEPS: usize = 20;

/// The part of the episode frame a replay picture shows and its pixel mapping (y up).
struct Window {
    bounds: Aabb,
    scale: f64,
}

impl Window {
    fn fit(points: impl Iterator<Item = Vec2>) -> Window {
        let pts: Vec<Vec2> = points.filter(|p| p.is_finite()).collect();
        let mut b = if pts.is_empty() {
            Aabb::of(&[Vec2::new(0.0, 0.0)])
        } else {
            Aabb::of(&pts)
        };
        b.min = b.min - Vec2::new(REPLAY_MARGIN, REPLAY_MARGIN);
        b.max = b.max + Vec2::new(REPLAY_MARGIN, REPLAY_MARGIN);
        let side = (b.max.x - b.min.x).max(b.max.y - b.min.y);
        let scale = (REPLAY_MAX_PX / side).min(REPLAY_MAX_SCALE);
        // A short run's window widens (about its middle) to leave room for the title.
        let widen = (REPLAY_MIN_WIDTH_PX / scale - (b.max.x - b.min.x)).max(0.0);
        b.min.x -= 0.5 * widen;
        b.max.x += 0.5 * widen;
        Window { bounds: b, scale }
    }
    fn size(&self) -> (f64, f64) {
        let b = &self.bounds;
        (
            (b.max.x - b.min.x) * self.scale,
            (b.max.y - b.min.y) * self.scale + REPLAY_TITLE_PX,
        )
    }
    fn tx(&self, p: Vec2) -> (f64, f64) {
        (
            (p.x - self.bounds.min.x) * self.scale,
            (self.bounds.max.y - p.y) * self.scale + REPLAY_TITLE_PX,
        )
    }
    /// Whether any of `pts` could show (their bounding box meets the window).
    fn shows(&self, pts: &[Vec2]) -> bool {
        !pts.is_empty() && Aabb::of(pts).overlaps(&self.bounds)
    }
    fn poly(&self, pts: &[Vec2]) -> String {
        pts.iter()
            .map(|p| {
                let (x, y) = self.tx(*p);
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// Blue (`t` = 0) to orange (`t` = 1).
fn early_late_color(t: f64) -> String {
    let t = t.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    format!(
        "#{:02x}{:02x}{:02x}",
        mix(34.0, 230.0),
        mix(85.0, 126.0),
        mix(204.0, 34.0)
    )
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Draws a closed-loop `run` of `episode` as an SVG (x to the right, y up), the window fitted
/// to the executed path plus 30 m (at most 1600 px a side and 6 px/m, at least 960 px wide): drivable areas, lane
/// centrelines, the route (dashed), every key frame's plan (class `plan`, blue early to orange
/// late), the executed ego path (class `ego-path`, thick black, one point per 0.1 s), the ego box
/// every 2 s (outlined) and at the end (filled), each vehicle's and cyclist's actual path (thin
/// grey) and every agent's box at the end step; where the run failed a red cross (class
/// `failure`) at the ego's box centre then, and at a collision the collided agent's box in red.
/// The title holds the family, the driver, the end, HD-Score, Rc and the mean frame score (`{:.3}`
/// each). The `<svg>` element carries the window in metres (`data-window`: x min, y min, x max,
/// y max) and the scale (`data-scale`, px per metre).
pub fn render_episode_svg(episode: &Episode, run: &EpisodeRun) -> String {
    let win = Window::fit(run.ego.iter().map(|e| Vec2::new(e.x, e.y)));
    let (w, h) = win.size();
    let b = win.bounds;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" data-window="{:.2} {:.2} {:.2} {:.2}" data-scale="{:.4}">"##,
        b.min.x, b.min.y, b.max.x, b.max.y, win.scale
    );
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#f4f1e8"/>"##);
    for a in &episode.map.areas {
        if !win.shows(a.polygon.vertices()) {
            continue;
        }
        let fill = area_fill(a.kind);
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="{fill}" stroke="none"/>"##,
            win.poly(a.polygon.vertices())
        );
    }
    for l in &episode.map.lanes {
        if win.shows(l.centerline.points()) {
            let _ = writeln!(
                s,
                r##"<polyline points="{}" fill="none" stroke="#9a9aa8" stroke-width="0.8"/>"##,
                win.poly(l.centerline.points())
            );
        }
    }
    let _ = writeln!(
        s,
        r##"<polyline points="{}" fill="none" stroke="#3a6fd8" stroke-width="1.5" stroke-opacity="0.6" stroke-dasharray="8 6"/>"##,
        win.poly(episode.route.points())
    );
    // The agents as they happened while the ego drove, and their boxes at the end step.
    let end_step = run.ego.len().saturating_sub(1);
    let agent_box = |i: usize, step: usize| {
        let states = run.agents.get(i)?;
        let st = states.get((EPISODE_T0 + step).min(states.len().checked_sub(1)?))?;
        let a = &episode.agents[i];
        Some(OrientedBox::new(
            Vec2::new(st.x, st.y),
            st.heading,
            a.length,
            a.width,
        ))
    };
    for (i, a) in episode.agents.iter().enumerate() {
        let Some(states) = run.agents.get(i) else {
            continue;
        };
        if matches!(a.class, AgentClass::Vehicle | AgentClass::Cyclist) {
            let upto = (EPISODE_T0 + end_step + 1).min(states.len());
            let path: Vec<Vec2> = states[..upto]
                .iter()
                .map(|st| Vec2::new(st.x, st.y))
                .collect();
            if win.shows(&path) {
                let _ = writeln!(
                    s,
                    r##"<polyline class="agent-path" points="{}" fill="none" stroke="#8a8a8a" stroke-width="1"/>"##,
                    win.poly(&path)
                );
            }
        }
        if let Some(bx) = agent_box(i, end_step) {
            let _ = writeln!(
                s,
                r##"<polygon points="{}" fill="{}" fill-opacity="0.8" stroke="#222"/>"##,
                win.poly(&bx.corners()),
                class_color(a.class)
            );
        }
    }
    let path: Vec<Vec2> = run.ego.iter().map(|e| Vec2::new(e.x, e.y)).collect();
    let _ = writeln!(
        s,
        r##"<polyline class="ego-path" points="{}" fill="none" stroke="#111" stroke-width="3" stroke-linejoin="round"/>"##,
        win.poly(&path)
    );
    // Every key frame's plan, from the ego's pose then, over the executed path.
    let n = run.frames.len();
    for (k, f) in run.frames.iter().enumerate() {
        let mut pts = vec![Vec2::new(f.ego.x, f.ego.y)];
        pts.extend(f.plan.iter().map(|p| Vec2::new(p.x, p.y)));
        let t = if n > 1 {
            k as f64 / (n - 1) as f64
        } else {
            0.0
        };
        let _ = writeln!(
            s,
            r##"<polyline class="plan" points="{}" fill="none" stroke="{}" stroke-width="1.2" stroke-opacity="0.85"/>"##,
            win.poly(&pts),
            early_late_color(t)
        );
    }
    let veh = episode.vehicle;
    let ego_box = |step: usize| {
        run.ego.get(step).map(|e| {
            let c = Vec2::new(e.x, e.y) + Vec2::from_angle(e.heading) * veh.rear_axle_to_center();
            OrientedBox::new(c, e.heading, veh.length(), veh.width)
        })
    };
    for step in (0..end_step).step_by(REPLAY_BOX_STEPS) {
        if let Some(bx) = ego_box(step) {
            let _ = writeln!(
                s,
                r##"<polygon class="ego-box" points="{}" fill="none" stroke="#2a9d5c" stroke-width="1.5"/>"##,
                win.poly(&bx.corners())
            );
        }
    }
    if let Some(bx) = ego_box(end_step) {
        let _ = writeln!(
            s,
            r##"<polygon class="ego-end" points="{}" fill="#2a9d5c" stroke="#111"/>"##,
            win.poly(&bx.corners())
        );
    }
    // Where the run failed.
    let failed_at = match run.end {
        EpisodeEnd::Completed => None,
        EpisodeEnd::Collision { step, agent } => {
            let i = episode.agents.iter().position(|a| a.id == agent);
            if let Some(bx) = i.and_then(|i| agent_box(i, step)) {
                let _ = writeln!(
                    s,
                    r##"<polygon class="collided" points="{}" fill="#e02020" fill-opacity="0.7" stroke="#a00000" stroke-width="2"/>"##,
                    win.poly(&bx.corners())
                );
            }
            Some(step)
        }
        EpisodeEnd::OffRoad { step } => Some(step),
    };
    if let Some(bx) = failed_at.and_then(|step| ego_box(step.min(end_step))) {
        let (x, y) = win.tx(bx.center);
        let r = 8.0;
        let _ = writeln!(
            s,
            r##"<path class="failure" d="M{:.1},{:.1} L{:.1},{:.1} M{:.1},{:.1} L{:.1},{:.1}" stroke="#e02020" stroke-width="3.5" fill="none"/>"##,
            x - r,
            y - r,
            x + r,
            y + r,
            x - r,
            y + r,
            x + r,
            y - r
        );
    }
    let end = match run.end {
        EpisodeEnd::Completed => format!("completed ({:.1} s)", end_step as f64 * SCENE_DT),
        EpisodeEnd::Collision { step, agent } => {
            format!(
                "collision with agent {agent} at {:.1} s",
                step as f64 * SCENE_DT
            )
        }
        EpisodeEnd::OffRoad { step } => format!("off road at {:.1} s", step as f64 * SCENE_DT),
    };
    let m = &run.metrics;
    let _ = writeln!(
        s,
        r##"<text x="8" y="21" font-family="sans-serif" font-size="16">{} · {} · {end} · HD-Score {:.3} · Rc {:.3} · score {:.3}</text>"##,
        episode.family.name(),
        xml_escape(&run.driver),
        m.hd_score(),
        m.rc,
        m.score()
    );
    s.push_str("</svg>\n");
    s
}
