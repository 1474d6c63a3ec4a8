//! One retargeted frame as a picture: each term's human target vector beside the robot's, drawn
//! from the robot's origin link in two planes of the hand's root frame (the picture a user checks a new
//! retargeting config with: where the two disagree, the segments part).

use crate::figure::{Figure, Panel, PanelKind, Series};

/// One frame's vectors, all in the hand's root frame (m): for term i the robot vector runs from
/// `origins[i]` to `tasks[i]`, and the human target (α·v_i^h, or the landmark position for
/// position retargeting) is drawn from the same origin.
#[derive(Clone, Debug, Default)]
pub struct KeyVectorFrame {
    /// The frame number (for the title).
    pub frame: u64,
    /// The robot's origin link of each term.
    pub origins: Vec<[f64; 3]>,
    /// The robot's task link of each term.
    pub tasks: Vec<[f64; 3]>,
    /// The human target vector of each term.
    pub targets: Vec<[f64; 3]>,
}

/// The two views: (x axis, y axis, panel title) as coordinate indices of the hand frame.
const VIEWS: [(usize, usize, &str); 2] = [
    (
        0,
        2,
        "side view (x: out of the palm, z: towards the fingertips)",
    ),
    (
        1,
        2,
        "front view (y: towards the thumb, z: towards the fingertips)",
    ),
];
const AXES: [&str; 3] = ["x (m)", "y (m)", "z (m)"];

/// Segments `from[i] → from[i] + d(i)` as one series broken between segments (a non-finite
/// point breaks a line).
fn segments(
    name: &str,
    n: usize,
    a: usize,
    b: usize,
    ends: impl Fn(usize) -> ([f64; 3], [f64; 3]),
) -> Series {
    let mut points = Vec::with_capacity(3 * n);
    for i in 0..n {
        let (p, q) = ends(i);
        points.push((p[a], p[b]));
        points.push((q[a], q[b]));
        points.push((f64::NAN, f64::NAN));
    }
    Series {
        name: name.into(),
        points,
    }
}

/// The figure of one frame: the x–z and y–z planes of the hand's root frame, each with the human targets and the
/// robot vectors as two series of segments from the robot's origin links. `title` heads it
/// (the config's name, say).
pub fn key_vector_figure(frame: &KeyVectorFrame, title: &str) -> Figure {
    let n = frame
        .origins
        .len()
        .min(frame.tasks.len())
        .min(frame.targets.len());
    let panels = VIEWS
        .iter()
        .map(|&(a, b, name)| Panel {
            title: name.into(),
            x_label: AXES[a].into(),
            y_label: AXES[b].into(),
            kind: PanelKind::Lines(vec![
                segments("human target", n, a, b, |i| {
                    let o = frame.origins[i];
                    let t = frame.targets[i];
                    (o, [o[0] + t[0], o[1] + t[1], o[2] + t[2]])
                }),
                segments("robot", n, a, b, |i| (frame.origins[i], frame.tasks[i])),
            ]),
            vlines: Vec::new(),
        })
        .collect();
    Figure {
        width: 720,
        height: 900,
        title: format!("{title}: frame {}, {n} key vectors", frame.frame),
        panels,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_start_at_the_robot_origin_and_views_pick_their_axes() {
        let frame = KeyVectorFrame {
            frame: 7,
            origins: vec![[0.0, 0.0, 0.0], [0.01, 0.02, 0.03]],
            tasks: vec![[0.1, 0.2, 0.3], [0.05, 0.06, 0.07]],
            targets: vec![[0.1, 0.2, 0.25], [0.0, 0.0, 0.1]],
        };
        let fig = key_vector_figure(&frame, "cfg");
        assert!(fig.title.contains("frame 7") && fig.title.contains("2 key vectors"));
        assert_eq!(fig.panels.len(), 2);
        let PanelKind::Lines(side) = &fig.panels[0].kind else {
            panic!("lines")
        };
        // Side view: (x, z). Human segment 2 runs from the robot's origin 2 to origin + target.
        assert_eq!(side[0].name, "human target");
        assert_eq!(side[0].points[3], (0.01, 0.03));
        assert_eq!(side[0].points[4], (0.01, 0.03 + 0.1));
        assert!(side[0].points[5].0.is_nan());
        assert_eq!(side[1].points[1], (0.1, 0.3));
        let PanelKind::Lines(front) = &fig.panels[1].kind else {
            panic!("lines")
        };
        // Front view: (y, z).
        assert_eq!(front[1].points[4], (0.06, 0.07));
        assert!(crate::encode_png(&fig).is_ok());
    }
}
