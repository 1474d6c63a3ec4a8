//! Resampling a timestamped trajectory to a fixed rate by linear interpolation.
//!
//! Logged trajectories arrive with jittery time stamps; the jerk filter needs a uniform grid.
//! [`resample`] puts every joint column on the grid `t0 + k / rate_hz` for every `k` with
//! `t0 + k / rate_hz <= t_end` (a grid point within 1e-9 of a sample period short of `t_end`
//! counts as reaching it, so a 10 s log at 100 Hz gives 1001 samples despite rounding).
//!
//! ```
//! use nestdex_eval::resample::resample;
//! let times = [0.0, 0.015, 0.02];
//! let joint = [0.0, 1.5, 2.0]; // q = 100 t
//! let uni = resample(&times, &[&joint[..]], 100.0)?;
//! assert_eq!(uni.len(), 3);
//! assert!((uni.joints[0][1] - 1.0).abs() < 1e-12);
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_finite, check_positive};

/// A trajectory on a uniform time grid: sample `k` of every joint is at `t0 + k / rate_hz`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UniformTrajectory {
    /// Time of the first sample, in seconds.
    pub t0: f64,
    /// Sampling rate, in hertz.
    pub rate_hz: f64,
    /// One column per joint, each of length [`UniformTrajectory::len`].
    pub joints: Vec<Vec<f64>>,
}

impl UniformTrajectory {
    /// Number of samples per joint (0 when there are no joints).
    pub fn len(&self) -> usize {
        self.joints.first().map_or(0, Vec::len)
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of joints (columns).
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// The sample period `1 / rate_hz`, in seconds.
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The time of sample `k`, `t0 + k / rate_hz`.
    pub fn time(&self, k: usize) -> f64 {
        self.t0 + k as f64 / self.rate_hz
    }
}

/// Checks that `times` has at least two samples, is finite and is strictly increasing.
pub fn check_times(times: &[f64]) -> Result<()> {
    if times.len() < 2 {
        return Err(Error::TooFewSamples {
            what: "time stamps",
            needed: 2,
            got: times.len(),
        });
    }
    check_finite("time stamps", times)?;
    for (index, w) in times.windows(2).enumerate() {
        if w[1] <= w[0] {
            return Err(Error::NonIncreasingTime {
                index: index + 1,
                prev: w[0],
                next: w[1],
            });
        }
    }
    Ok(())
}

/// The number of grid points `t0 + k / rate_hz` (k = 0, 1, …) that lie in `[t0, t_end]`,
/// counting a point within 1e-9 sample periods past `t_end` as inside.
pub fn grid_len(t0: f64, t_end: f64, rate_hz: f64) -> usize {
    let span = ((t_end - t0) * rate_hz).max(0.0);
    (span + 1e-9).floor() as usize + 1
}

/// The most samples per joint [`resample`] produces (10⁸).
pub const MAX_RESAMPLED: usize = 100_000_000;

/// Resamples a timestamped trajectory to `rate_hz` by linear interpolation.
///
/// `times` must be finite, strictly increasing and at least two long; every column of `joints`
/// (one per joint) must have `times.len()` finite samples. The output starts at `t0 = times[0]`
/// and covers `[t0, t_end]` with [`grid_len`] samples; every output value lies between the two
/// input samples it interpolates (so within the input's range), and the first output sample
/// equals the first input sample exactly.
pub fn resample<C: AsRef<[f64]>>(
    times: &[f64],
    joints: &[C],
    rate_hz: f64,
) -> Result<UniformTrajectory> {
    check_times(times)?;
    check_positive("rate_hz", rate_hz)?;
    for (j, col) in joints.iter().enumerate() {
        let col = col.as_ref();
        if col.len() != times.len() {
            return Err(Error::len_mismatch(
                format!("joint {j} vs time stamps"),
                times.len(),
                col.len(),
            ));
        }
        check_finite("joint samples", col)?;
    }
    let t0 = times[0];
    let t_end = times[times.len() - 1];
    // Bounded before anything is allocated: a stamp jumping to 1e9 s, or a rate of 1e9 Hz,
    // would otherwise ask for billions of samples per joint.
    let span = (t_end - t0) * rate_hz;
    if span.is_nan() || span >= MAX_RESAMPLED as f64 {
        return Err(Error::InvalidParameter {
            name: "rate_hz × duration",
            value: span,
            reason: "resampling would exceed 10^8 samples per joint (check the time stamps and the rate)",
        });
    }
    let n = grid_len(t0, t_end, rate_hz);

    // Segment index and fraction of each output sample, shared by all joints.
    let mut segments = Vec::with_capacity(n);
    let mut i = 0usize;
    for k in 0..n {
        let t = (t0 + k as f64 / rate_hz).min(t_end);
        while i + 2 < times.len() && times[i + 1] <= t {
            i += 1;
        }
        let f = ((t - times[i]) / (times[i + 1] - times[i])).clamp(0.0, 1.0);
        segments.push((i, f));
    }

    let joints = joints
        .iter()
        .map(|col| {
            let col = col.as_ref();
            segments
                .iter()
                .map(|&(i, f)| lerp_bounded(col[i], col[i + 1], f))
                .collect()
        })
        .collect();
    Ok(UniformTrajectory {
        t0,
        rate_hz,
        joints,
    })
}

/// `a + f (b − a)` for `f` in `[0, 1]`, kept between `a` and `b` despite rounding.
fn lerp_bounded(a: f64, b: f64, f: f64) -> f64 {
    if f == 0.0 {
        return a;
    }
    if f == 1.0 {
        return b;
    }
    let v = a + f * (b - a);
    v.clamp(a.min(b), a.max(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_functions_are_reproduced() {
        let times = [0.0, 0.013, 0.021, 0.034, 0.05, 0.061, 0.07];
        let q: Vec<f64> = times.iter().map(|t| 3.0 * t - 0.25).collect();
        let uni = resample(&times, &[q], 100.0).unwrap();
        assert_eq!(uni.len(), 8);
        for k in 0..uni.len() {
            let t = uni.time(k);
            assert!(
                (uni.joints[0][k] - (3.0 * t - 0.25)).abs() < 1e-14,
                "k = {k}"
            );
        }
    }

    #[test]
    fn grid_covers_the_end_despite_rounding() {
        assert_eq!(grid_len(0.0, 10.0, 100.0), 1001);
        assert_eq!(grid_len(0.1, 0.3, 10.0), 3); // (0.3 - 0.1) * 10 = 1.9999999999999998
        assert_eq!(grid_len(0.0, 0.0149, 100.0), 2);
    }

    #[test]
    fn bad_inputs_name_the_problem() {
        let e = resample(&[0.0, 0.1, 0.1], &[[1.0, 2.0, 3.0]], 10.0).unwrap_err();
        assert!(
            matches!(e, Error::NonIncreasingTime { index: 2, .. }),
            "{e}"
        );
        let e = resample(&[0.0, f64::NAN], &[[1.0, 2.0]], 10.0).unwrap_err();
        assert!(matches!(e, Error::NonFinite { index: 1, .. }), "{e}");
        let e = resample(&[0.0, 1.0], &[vec![1.0]], 10.0).unwrap_err();
        assert!(matches!(e, Error::LengthMismatch { .. }), "{e}");
        let e = resample(&[0.0], &[[1.0]], 10.0).unwrap_err();
        assert!(matches!(e, Error::TooFewSamples { got: 1, .. }), "{e}");
        let e = resample(&[0.0, 1.0], &[[1.0, f64::NAN]], 10.0).unwrap_err();
        assert!(matches!(e, Error::NonFinite { .. }), "{e}");
        let e = resample(&[0.0, 1.0], &[[1.0, 2.0]], 0.0).unwrap_err();
        assert!(matches!(e, Error::InvalidParameter { .. }), "{e}");
    }
}
