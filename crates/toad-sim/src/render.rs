//! SVG pictures of scenes.

use std::fmt::Write;

use toad_kin::Trajectory;

use crate::geometry::{OrientedBox, Vec2};
use crate::scene::{AgentClass, AreaKind, LaneKind, Reaction};
use crate::scene_eval::SceneEval;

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
        let fill = match a.kind {
            AreaKind::Intersection => "#b9b9c4",
            _ => "#cfcfd6",
        };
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
        let color = match a.class {
            AgentClass::Vehicle => "#d8643a",
            AgentClass::Cyclist => "#b03ad8",
            AgentClass::Pedestrian => "#d8b23a",
            AgentClass::Static => "#555555",
        };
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
