//! The scripted operator: leader-arm trajectories through task waypoints (palm poses solved by
//! inverse kinematics, minimum-jerk in joint space) with human-like timing and position
//! variability, and clutch profiles with hesitations and partial reversals.

use nestdex_hardware::reach::min_jerk;
use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::ik::Ik;
use crate::rng::Rng;
use crate::scene::{GraspTechnique, arm_for};

/// How the simulated operator moves.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OperatorStyle {
    /// Each segment's duration is scaled by a factor drawn in [1 − v, 1 + v].
    pub timing_variation: f64,
    /// Standard deviation of the palm waypoint positions (m).
    pub position_noise_m: f64,
    /// Probability that a clutch ramp pauses halfway (a hesitation of 0.2–0.5 s).
    pub hesitation_probability: f64,
    /// Probability that a clutch ramp partly reverses (back by 15–30 % of its travel) before
    /// going on.
    pub reversal_probability: f64,
    /// How the operator places the hand on upright objects (and the thumb the episode starts
    /// with): [`GraspTechnique::Wrap`] unless a platform asks for another.
    #[serde(default)]
    pub grasp: GraspTechnique,
}

impl Default for OperatorStyle {
    fn default() -> Self {
        OperatorStyle {
            timing_variation: 0.15,
            position_noise_m: 0.002,
            hesitation_probability: 0.3,
            reversal_probability: 0.2,
            grasp: GraspTechnique::Wrap,
        }
    }
}

impl OperatorStyle {
    /// A perfectly repeatable operator (no variability at all).
    pub fn exact() -> Self {
        OperatorStyle {
            timing_variation: 0.0,
            position_noise_m: 0.0,
            hesitation_probability: 0.0,
            reversal_probability: 0.0,
            grasp: GraspTechnique::Wrap,
        }
    }
}

/// One segment of a task script.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// What the operator is doing ("reach", "close", …).
    pub label: &'static str,
    /// Where the palm goes (world), or `None` to stay.
    pub palm: Option<Pose>,
    /// The clutch value at the end of the segment (0: open … 1: closed).
    pub clutch: f64,
    /// Nominal duration (s).
    pub duration_s: f64,
}

impl Segment {
    /// A segment.
    pub fn new(label: &'static str, palm: Option<Pose>, clutch: f64, duration_s: f64) -> Self {
        Segment {
            label,
            palm,
            clutch,
            duration_s,
        }
    }
}

/// A whole episode's operator input for one pair, one row per control step.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorScript {
    /// Leader-arm joint positions per step.
    pub leader: Vec<Vec<f64>>,
    /// Clutch readings per step.
    pub clutch: Vec<f64>,
    /// (first step, label) of each segment.
    pub phases: Vec<(usize, &'static str)>,
    /// The largest IK residual over the waypoints (m).
    pub ik_error: f64,
}

impl OperatorScript {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.leader.len()
    }

    /// True when the script has no steps.
    pub fn is_empty(&self) -> bool {
        self.leader.is_empty()
    }

    /// The first step of the segment labelled `label`.
    pub fn phase_start(&self, label: &str) -> Option<usize> {
        self.phases
            .iter()
            .find(|(_, l)| *l == label)
            .map(|(s, _)| *s)
    }
}

/// One clutch ramp from `from` to `to` over `n` steps, with an optional hesitation and an
/// optional partial reversal.
fn clutch_ramp(
    from: f64,
    to: f64,
    n: usize,
    style: &OperatorStyle,
    rng: &mut Rng,
    out: &mut Vec<f64>,
) {
    let travel = to - from;
    let hesitate = travel.abs() > 0.3 && rng.uniform() < style.hesitation_probability;
    let reverse = travel.abs() > 0.3 && rng.uniform() < style.reversal_probability;
    let pause = if hesitate { rng.range(0.2, 0.5) } else { 0.0 };
    let back = if reverse { rng.range(0.15, 0.3) } else { 0.0 };
    // Normalised profile over [0, 1] of the segment time: ramp to the middle, pause, (reverse
    // and recover), ramp to the end.
    let n_f = n.max(1) as f64;
    let pause_steps = (pause * 100.0).round().min(n_f * 0.4);
    let moving = (n_f - pause_steps).max(1.0);
    for i in 0..n {
        let t = i as f64 + 1.0;
        let half = moving / 2.0;
        let s = if t <= half {
            0.5 * t / half
        } else if t <= half + pause_steps {
            0.5
        } else {
            let u = (t - half - pause_steps) / (moving - half).max(1.0);
            // The reversal dips back early in the second half, then recovers.
            let dip = if reverse {
                back * (std::f64::consts::PI * u.min(0.5) * 2.0).sin()
            } else {
                0.0
            };
            (0.5 + 0.5 * u - dip).clamp(0.0, 1.0)
        };
        out.push(from + travel * s.clamp(0.0, 1.0));
    }
}

/// Builds a pair's script: starting at arm joints `start` (clutch 0), each segment moves the
/// palm to its pose (solved by IK for an arm based at `base`, seeded by the previous solution;
/// the pose perturbed by the style's position noise) along a minimum-jerk joint path, and the
/// clutch to its value, over the segment's duration (scaled by the style's timing variation).
pub fn script(
    ik: &mut Ik,
    base: &Pose,
    start: &[f64],
    segments: &[Segment],
    style: &OperatorStyle,
    rng: &mut Rng,
    rate_hz: f64,
) -> OperatorScript {
    script_from(ik, base, start, 0.0, segments, style, rng, rate_hz)
}

/// [`script`] from clutch value `clutch` instead of an open clutch (a script that takes over
/// mid-episode, as a re-grasp does).
#[allow(clippy::too_many_arguments)]
pub fn script_from(
    ik: &mut Ik,
    base: &Pose,
    start: &[f64],
    clutch: f64,
    segments: &[Segment],
    style: &OperatorStyle,
    rng: &mut Rng,
    rate_hz: f64,
) -> OperatorScript {
    let mut q = start.to_vec();
    let mut c = clutch;
    let mut out = OperatorScript {
        leader: Vec::new(),
        clutch: Vec::new(),
        phases: Vec::new(),
        ik_error: 0.0,
    };
    for seg in segments {
        let scale = 1.0 + rng.range(-style.timing_variation, style.timing_variation);
        let n = ((seg.duration_s * scale * rate_hz).round() as usize).max(1);
        let target = match &seg.palm {
            Some(p) => {
                let mut noisy = *p;
                for k in 0..3 {
                    noisy.pos[k] += style.position_noise_m * rng.normal();
                }
                let sol = arm_for(ik, base, &noisy, &q);
                out.ik_error = out.ik_error.max(sol.position_error);
                sol.q
            }
            None => q.clone(),
        };
        out.phases.push((out.leader.len(), seg.label));
        for i in 1..=n {
            let s = min_jerk(i as f64 / n as f64);
            out.leader.push(
                q.iter()
                    .zip(&target)
                    .map(|(a, b)| a + s * (b - a))
                    .collect(),
            );
        }
        if (seg.clutch - c).abs() > 1e-12 {
            clutch_ramp(c, seg.clutch, n, style, rng, &mut out.clutch);
        } else {
            out.clutch.extend(std::iter::repeat_n(c, n));
        }
        q = target;
        c = seg.clutch;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{ARM_SEED, arm_base, palm_ik};

    #[test]
    fn a_script_reaches_its_waypoints_and_ramps_the_clutch() {
        let mut ik = palm_ik();
        let base = arm_base(0);
        let start = ik.pose(&ARM_SEED);
        let home = base.compose(&start);
        let mut there = home;
        there.pos.z -= 0.05;
        there.pos.x += 0.03;
        let segs = [
            Segment::new("reach", Some(there), 0.0, 1.0),
            Segment::new("close", None, 1.0, 1.5),
        ];
        let mut rng = Rng::new(1);
        let s = script(
            &mut ik,
            &base,
            &ARM_SEED,
            &segs,
            &OperatorStyle::exact(),
            &mut rng,
            100.0,
        );
        assert_eq!(s.len(), 250);
        assert_eq!(s.clutch.len(), 250);
        assert_eq!(s.phase_start("close"), Some(100));
        assert!(s.ik_error < 1e-3);
        // At the end of "reach" the palm is at the waypoint.
        let reached = base.compose(&ik.pose(&s.leader[99]));
        assert!((reached.pos - there.pos).norm() < 1e-3);
        // The clutch rises monotonically from 0 to 1 without variability.
        assert!(s.clutch[..100].iter().all(|&c| c == 0.0));
        assert!(s.clutch[100..].windows(2).all(|w| w[1] >= w[0] - 1e-12));
        assert!((s.clutch[249] - 1.0).abs() < 1e-9);
        // Joint paths are smooth: no step larger than 0.05 rad.
        for w in s.leader.windows(2) {
            for (a, b) in w[0].iter().zip(&w[1]) {
                assert!((a - b).abs() < 0.05);
            }
        }
    }

    #[test]
    fn variability_changes_timing_and_clutch_shape() {
        let mut ik = palm_ik();
        let base = arm_base(0);
        let segs = [Segment::new("close", None, 1.0, 2.0)];
        let style = OperatorStyle {
            hesitation_probability: 1.0,
            reversal_probability: 1.0,
            ..OperatorStyle::default()
        };
        let a = script(
            &mut ik,
            &base,
            &ARM_SEED,
            &segs,
            &style,
            &mut Rng::new(1),
            100.0,
        );
        let b = script(
            &mut ik,
            &base,
            &ARM_SEED,
            &segs,
            &style,
            &mut Rng::new(2),
            100.0,
        );
        assert_ne!(a.len(), b.len());
        // The reversal makes the clutch go down somewhere, and it ends closed.
        assert!(a.clutch.windows(2).any(|w| w[1] < w[0] - 1e-6));
        assert!((a.clutch.last().unwrap() - 1.0).abs() < 1e-9);
        // A hesitation holds the clutch for several steps mid-ramp.
        let flat = a
            .clutch
            .windows(2)
            .filter(|w| (w[1] - w[0]).abs() < 1e-12 && w[0] > 0.1 && w[0] < 0.9)
            .count();
        assert!(flat >= 15, "{flat}");
    }
}
