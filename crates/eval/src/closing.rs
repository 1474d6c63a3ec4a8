//! The active closing phase and its P95 jerk.
//!
//! The closing progress of a hand command `q(t)` is its projection on the open→closed direction,
//!
//! ```text
//! λ(t) = ⟨q(t) − q_open, q_closed − q_open⟩ / ‖q_closed − q_open‖²
//! ```
//!
//! with `q_open` the first command and `q_closed` the command at full closure (the first step at
//! the last execution index, T_max − 1). The active closing phase runs from the first sample with
//! `λ ≥ 0.05` to the first sample with `λ ≥ 0.95`, both included (thresholds configurable).
//!
//! Closing-phase jerk is "filter the whole trial first, then cut": the jerk series is computed
//! over the whole resampled trial — so the phase boundaries are not treated as signal edges —
//! and only then restricted to the phase's samples for the P95.
//!
//! ```
//! use nestdex_eval::closing::{ClosedPose, ClosingThresholds, closing_p95_jerk};
//! use nestdex_eval::jerk::JerkConfig;
//! // Two joints moving from 0 to (1, 2) along a smoothstep over 2 s, then holding.
//! let times: Vec<f64> = (0..=300).map(|i| i as f64 / 100.0).collect();
//! let s = |t: f64| { let x = (t / 2.0).min(1.0); x * x * (3.0 - 2.0 * x) };
//! let q0: Vec<f64> = times.iter().map(|&t| s(t)).collect();
//! let q1: Vec<f64> = times.iter().map(|&t| 2.0 * s(t)).collect();
//! let r = closing_p95_jerk(&times, &[q0, q1], ClosedPose::Step(300),
//!                          &JerkConfig::default(), &ClosingThresholds::default())?;
//! assert!(r.phase.start > 0 && r.phase.end < 200);
//! assert!(r.p95.is_finite());
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use std::ops::RangeInclusive;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_finite};
use crate::jerk::{JerkConfig, jerk_series, pooled_abs_percentile};
use crate::resample::resample;

/// Where full closure happens in a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClosureAt<'a> {
    /// An explicit step index.
    Step(usize),
    /// The first step whose execution index reaches `last` (T_max − 1).
    ExecIndex {
        /// The execution index of every step.
        series: &'a [usize],
        /// The last execution index, T_max − 1.
        last: usize,
    },
}

impl ClosureAt<'_> {
    /// The step of full closure: the explicit step, or [`closure_step`] of the series.
    pub fn resolve(&self) -> Result<usize> {
        match *self {
            ClosureAt::Step(s) => Ok(s),
            ClosureAt::ExecIndex { series, last } => closure_step(series, last),
        }
    }
}

/// The first step at which the execution index reaches `last` (T_max − 1). An index past
/// `last` also counts (the index is normally clamped there). Errors when it never does.
pub fn closure_step(exec_index: &[usize], last: usize) -> Result<usize> {
    exec_index
        .iter()
        .position(|&i| i >= last)
        .ok_or_else(|| Error::ClosureNotReached {
            last,
            max: exec_index.iter().copied().max().unwrap_or(0),
        })
}

/// The closed posture `q_closed`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClosedPose<'a> {
    /// Given explicitly, one value per joint.
    Given(&'a [f64]),
    /// The command at this step (an index into the raw, not resampled, commands).
    Step(usize),
    /// The command at full closure, located by the execution index.
    ExecIndex {
        /// The execution index of every raw step.
        series: &'a [usize],
        /// The last execution index, T_max − 1.
        last: usize,
    },
}

impl ClosedPose<'_> {
    /// `q_closed` for joint-major `commands` (one column per joint).
    pub fn resolve<C: AsRef<[f64]>>(&self, commands: &[C]) -> Result<Vec<f64>> {
        let step = match *self {
            ClosedPose::Given(q) => {
                if q.len() != commands.len() {
                    return Err(Error::len_mismatch(
                        "q_closed vs joints",
                        commands.len(),
                        q.len(),
                    ));
                }
                return Ok(q.to_vec());
            }
            ClosedPose::Step(s) => s,
            ClosedPose::ExecIndex { series, last } => closure_step(series, last)?,
        };
        commands
            .iter()
            .map(|c| {
                let c = c.as_ref();
                c.get(step)
                    .copied()
                    .ok_or(Error::StepOutOfRange { step, len: c.len() })
            })
            .collect()
    }
}

/// The λ thresholds that delimit the active closing phase.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClosingThresholds {
    /// The phase starts at the first sample with `λ ≥ start` (default 0.05).
    pub start: f64,
    /// The phase ends at the first sample with `λ ≥ end` (default 0.95).
    pub end: f64,
}

impl Default for ClosingThresholds {
    fn default() -> Self {
        ClosingThresholds {
            start: 0.05,
            end: 0.95,
        }
    }
}

/// The active closing phase: samples `start..=end`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClosingPhase {
    /// First sample with `λ ≥ start threshold`.
    pub start: usize,
    /// First sample with `λ ≥ end threshold` (included in the phase).
    pub end: usize,
}

impl ClosingPhase {
    /// The phase's samples, `start..=end`.
    pub fn range(&self) -> RangeInclusive<usize> {
        self.start..=self.end
    }

    /// Number of samples in the phase.
    pub fn len(&self) -> usize {
        self.end - self.start + 1
    }

    /// Always false: a phase holds at least one sample.
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// λ(t) for every sample of joint-major `commands` (one column per joint, equal lengths).
///
/// Errors when `q_open`/`q_closed` do not have one value per joint, any value is not finite, or
/// `q_closed == q_open` ([`Error::DegenerateClosing`]).
pub fn closing_progress<C: AsRef<[f64]>>(
    commands: &[C],
    q_open: &[f64],
    q_closed: &[f64],
) -> Result<Vec<f64>> {
    let nj = commands.len();
    if q_open.len() != nj {
        return Err(Error::len_mismatch("q_open vs joints", nj, q_open.len()));
    }
    if q_closed.len() != nj {
        return Err(Error::len_mismatch(
            "q_closed vs joints",
            nj,
            q_closed.len(),
        ));
    }
    check_finite("q_open", q_open)?;
    check_finite("q_closed", q_closed)?;
    let len = commands.first().map_or(0, |c| c.as_ref().len());
    for (j, c) in commands.iter().enumerate() {
        let c = c.as_ref();
        if c.len() != len {
            return Err(Error::len_mismatch(
                format!("joint {j} vs joint 0"),
                len,
                c.len(),
            ));
        }
        check_finite("commands", c)?;
    }
    let dir: Vec<f64> = q_closed.iter().zip(q_open).map(|(c, o)| c - o).collect();
    let norm2: f64 = dir.iter().map(|d| d * d).sum();
    if norm2 == 0.0 || !norm2.is_finite() {
        return Err(Error::DegenerateClosing);
    }
    let mut lambda = vec![0.0; len];
    for ((c, o), d) in commands.iter().zip(q_open).zip(&dir) {
        for (l, q) in lambda.iter_mut().zip(c.as_ref()) {
            *l += (q - o) * d;
        }
    }
    for l in &mut lambda {
        *l /= norm2;
    }
    Ok(lambda)
}

/// The active closing phase of a λ series: from the first `λ ≥ thresholds.start` to the first
/// `λ ≥ thresholds.end`. Errors when a threshold is never reached or the thresholds are not
/// finite with `start ≤ end`.
pub fn closing_phase(lambda: &[f64], thresholds: &ClosingThresholds) -> Result<ClosingPhase> {
    let ClosingThresholds { start, end } = *thresholds;
    if !start.is_finite() || !end.is_finite() || start > end {
        return Err(Error::InvalidParameter {
            name: "closing thresholds",
            value: start,
            reason: "start and end must be finite with start <= end",
        });
    }
    let max = lambda.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let first = |th: f64| {
        lambda
            .iter()
            .position(|&l| l >= th)
            .ok_or(Error::ThresholdNotReached { threshold: th, max })
    };
    Ok(ClosingPhase {
        start: first(start)?,
        end: first(end)?,
    })
}

/// The result of [`closing_p95_jerk`]. All series are on the resampled grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosingJerk {
    /// P95 of `|jerk|` over the closing-phase samples of all joints.
    pub p95: f64,
    /// The closing phase, in resampled samples.
    pub phase: ClosingPhase,
    /// The Savitzky–Golay window in samples.
    pub window: usize,
    /// λ of every resampled sample.
    pub lambda: Vec<f64>,
    /// The jerk of every joint over the whole trial.
    pub jerk: Vec<Vec<f64>>,
}

/// Closing-phase P95 jerk of a timestamped command trajectory (joint-major `commands`).
///
/// Resamples the whole trial to `jerk.rate_hz`, computes the jerk series over the whole trial,
/// computes λ on the resampled commands (`q_open` = the first command, `q_closed` from `closed`,
/// resolved on the raw commands), finds the closing phase and returns the P95 of `|jerk|` over
/// only its samples, pooled across joints.
pub fn closing_p95_jerk<C: AsRef<[f64]>>(
    times: &[f64],
    commands: &[C],
    closed: ClosedPose<'_>,
    jerk: &JerkConfig,
    thresholds: &ClosingThresholds,
) -> Result<ClosingJerk> {
    let filter = jerk.filter()?;
    let traj = resample(times, commands, jerk.rate_hz)?;
    let q_closed = closed.resolve(commands)?;
    let q_open: Vec<f64> = traj.joints.iter().map(|c| c[0]).collect();
    let lambda = closing_progress(&traj.joints, &q_open, &q_closed)?;
    let phase = closing_phase(&lambda, thresholds)?;
    let series = jerk_series(&traj, &filter)?;
    let cut: Vec<&[f64]> = series.iter().map(|s| &s[phase.range()]).collect();
    let p95 = pooled_abs_percentile(&cut, 95.0)?;
    Ok(ClosingJerk {
        p95,
        phase,
        window: filter.window(),
        lambda,
        jerk: series,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_closing() {
        // q(t) = q_open + (k / 10) (q_closed - q_open) for k = 0..=10.
        let open = [0.5, -1.0, 2.0];
        let closed = [1.5, 1.0, 2.0];
        let cols: Vec<Vec<f64>> = (0..3)
            .map(|j| {
                (0..=10)
                    .map(|k| open[j] + k as f64 / 10.0 * (closed[j] - open[j]))
                    .collect()
            })
            .collect();
        let lambda = closing_progress(&cols, &open, &closed).unwrap();
        for (k, l) in lambda.iter().enumerate() {
            assert!((l - k as f64 / 10.0).abs() < 1e-12);
        }
        let phase = closing_phase(&lambda, &ClosingThresholds::default()).unwrap();
        assert_eq!(phase, ClosingPhase { start: 1, end: 10 });
        assert_eq!(phase.len(), 10);
        let phase = closing_phase(
            &lambda,
            &ClosingThresholds {
                start: 0.25,
                end: 0.5,
            },
        )
        .unwrap();
        assert_eq!(phase, ClosingPhase { start: 3, end: 5 });
    }

    #[test]
    fn orthogonal_motion_does_not_count() {
        let cols = vec![vec![0.0, 0.5, 1.0], vec![0.0, 7.0, 0.0]];
        let lambda = closing_progress(&cols, &[0.0, 0.0], &[1.0, 0.0]).unwrap();
        assert_eq!(lambda, vec![0.0, 0.5, 1.0]);
    }

    #[test]
    fn degenerate_and_unreached() {
        let cols = vec![vec![0.0, 1.0]];
        assert_eq!(
            closing_progress(&cols, &[1.0], &[1.0]).unwrap_err(),
            Error::DegenerateClosing
        );
        let e = closing_phase(&[0.0, 0.5], &ClosingThresholds::default()).unwrap_err();
        assert_eq!(
            e,
            Error::ThresholdNotReached {
                threshold: 0.95,
                max: 0.5
            }
        );
        assert!(
            closing_phase(
                &[1.0],
                &ClosingThresholds {
                    start: 0.9,
                    end: 0.1
                }
            )
            .is_err()
        );
    }

    #[test]
    fn closure_is_located_by_exec_index() {
        let exec = [0, 1, 2, 3, 4, 4, 4];
        assert_eq!(closure_step(&exec, 4).unwrap(), 4);
        assert_eq!(
            closure_step(&exec, 5).unwrap_err(),
            Error::ClosureNotReached { last: 5, max: 4 }
        );
        let cols = vec![vec![0.0, 1.0, 2.0, 3.0, 4.0, 4.0, 4.0]];
        let pose = ClosedPose::ExecIndex {
            series: &exec,
            last: 4,
        };
        assert_eq!(pose.resolve(&cols).unwrap(), vec![4.0]);
        assert_eq!(
            ClosureAt::ExecIndex {
                series: &exec,
                last: 3
            }
            .resolve()
            .unwrap(),
            3
        );
        assert!(matches!(
            ClosedPose::Step(9).resolve(&cols).unwrap_err(),
            Error::StepOutOfRange { step: 9, len: 7 }
        ));
    }

    #[test]
    fn cubic_ramp_phase() {
        let times: Vec<f64> = (0..=100).map(|i| i as f64 / 100.0).collect();
        let q: Vec<f64> = times.iter().map(|t| 0.2 * t * t * t).collect();
        let r = closing_p95_jerk(
            &times,
            &[&q],
            ClosedPose::Step(100),
            &JerkConfig::default(),
            &ClosingThresholds::default(),
        )
        .unwrap();
        assert_eq!(r.jerk[0].len(), 101);
        assert_eq!(r.lambda.len(), 101);
        // λ = t³: first ≥ 0.05 at t = 0.37, first ≥ 0.95 at t = 0.99.
        assert_eq!(r.phase, ClosingPhase { start: 37, end: 99 });
        assert!((r.p95 - 1.2).abs() < 1e-9); // jerk of 0.2 t³ is 1.2
    }

    #[test]
    fn whole_trial_is_filtered_before_cutting() {
        // q = λ = t⁴ on [0, 1]: jerk 24 t grows towards the end of the phase (t ≈ 0.99), so
        // treating the phase end as a signal edge would change the P95.
        let times: Vec<f64> = (0..=100).map(|i| i as f64 / 100.0).collect();
        let q: Vec<f64> = times.iter().map(|t| t.powi(4)).collect();
        let cfg = JerkConfig::default();
        let r = closing_p95_jerk(
            &times,
            &[&q],
            ClosedPose::Step(100),
            &cfg,
            &Default::default(),
        )
        .unwrap();
        let whole = crate::savgol::savgol_filter(&q, 21, 3, 3, 0.01).unwrap();
        let cut = &whole[r.phase.range()];
        let want =
            crate::quantile::percentile(&cut.iter().map(|v| v.abs()).collect::<Vec<_>>(), 95.0)
                .unwrap();
        assert_eq!(r.p95, want);
        // Filtering only the phase would treat its boundaries as signal edges: a different number.
        let alone = crate::savgol::savgol_filter(&q[r.phase.range()], 21, 3, 3, 0.01).unwrap();
        let other = pooled_abs_percentile(&[alone], 95.0).unwrap();
        assert!((other - want).abs() > 1e-6 * want.abs());
    }
}
