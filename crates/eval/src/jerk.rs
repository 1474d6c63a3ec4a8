//! Joint jerk and its pooled 95th percentile.
//!
//! Jerk is the third time derivative of each joint trajectory, estimated by a Savitzky–Golay
//! filter (`deriv = 3`, polynomial order 3 by default, `delta = 1 / rate`) on the trajectory
//! resampled to a uniform rate. The paper's smoothness number is the P95 of `|jerk|` pooled over
//! all joints and samples (`np.percentile(np.abs(jerk), 95)`).
//!
//! ```
//! use nestdex_eval::jerk::{JerkConfig, p95_jerk};
//! // Two joints following cubics sampled at jittery times: jerk is 6 and 12 everywhere.
//! let times: Vec<f64> = (0..300).map(|i| i as f64 * 0.01 + if i % 2 == 1 { 0.002 } else { 0.0 }).collect();
//! let a: Vec<f64> = times.iter().map(|t| t * t * t).collect();
//! let b: Vec<f64> = times.iter().map(|t| 2.0 * t * t * t).collect();
//! let report = p95_jerk(&times, &[a, b], &JerkConfig::default())?;
//! assert_eq!(report.window, 21);
//! // The pooled P95 is the larger joint's 12, up to the small error that linearly resampling
//! // jittery stamps adds.
//! assert!((report.p95 - 12.0).abs() < 0.1);
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_positive};
use crate::quantile::percentile_in_place;
use crate::resample::{UniformTrajectory, resample};
use crate::savgol::{SavGol, window_samples};

/// How jerk is measured: the uniform rate, the Savitzky–Golay window in seconds, and the
/// polynomial order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JerkConfig {
    /// Resampling rate in hertz (default 100).
    pub rate_hz: f64,
    /// Savitzky–Golay window in seconds, converted with [`window_samples`] (default 0.21 s,
    /// i.e. 21 samples at 100 Hz).
    pub window_s: f64,
    /// Polynomial order (default 3, the lowest that has a third derivative).
    pub order: usize,
}

impl Default for JerkConfig {
    fn default() -> Self {
        JerkConfig {
            rate_hz: 100.0,
            window_s: 0.21,
            order: 3,
        }
    }
}

impl JerkConfig {
    /// The window in samples at [`JerkConfig::rate_hz`].
    pub fn window(&self) -> Result<usize> {
        window_samples(self.window_s, self.rate_hz)
    }

    /// The third-derivative filter for this configuration.
    pub fn filter(&self) -> Result<SavGol> {
        check_positive("rate_hz", self.rate_hz)?;
        if self.order < 3 {
            return Err(Error::InvalidParameter {
                name: "order",
                value: self.order as f64,
                reason: "must be at least 3: a lower polynomial has no third derivative (its jerk is 0)",
            });
        }
        SavGol::new(self.window()?, self.order, 3, 1.0 / self.rate_hz)
    }
}

/// The result of [`p95_jerk`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JerkReport {
    /// P95 of `|jerk|` pooled over all joints and samples (rad/s³ for joint angles in rad).
    pub p95: f64,
    /// The Savitzky–Golay window in samples.
    pub window: usize,
    /// The rate the trajectory was resampled to, in hertz.
    pub rate_hz: f64,
    /// The jerk series, one per joint, on the resampled grid.
    pub jerk: Vec<Vec<f64>>,
}

/// The jerk of every joint of a uniform trajectory with `filter` (a third-derivative
/// [`SavGol`] whose `delta` is the trajectory's sample period).
pub fn jerk_series(traj: &UniformTrajectory, filter: &SavGol) -> Result<Vec<Vec<f64>>> {
    traj.joints.iter().map(|q| filter.apply_vec(q)).collect()
}

/// The `q`-th percentile (numpy's linear rule) of `|v|` pooled over every value of every
/// series. Errors when there are no values or one is NaN.
pub fn pooled_abs_percentile<C: AsRef<[f64]>>(series: &[C], q: f64) -> Result<f64> {
    let total = series.iter().map(|s| s.as_ref().len()).sum();
    let mut pooled = Vec::with_capacity(total);
    for s in series {
        pooled.extend(s.as_ref().iter().map(|v| v.abs()));
    }
    if pooled.is_empty() {
        return Err(Error::Empty("pooled jerk sample"));
    }
    percentile_in_place(&mut pooled, q)
}

/// P95 of `|jerk|` of a timestamped trajectory: resample to `cfg.rate_hz`, filter every joint
/// with the third-derivative Savitzky–Golay filter, pool `|jerk|` and take numpy's 95th
/// percentile.
///
/// `times` may be non-uniform (strictly increasing, finite); `joints` holds one column per
/// joint. Errors when the resampled trial is shorter than the window.
pub fn p95_jerk<C: AsRef<[f64]>>(
    times: &[f64],
    joints: &[C],
    cfg: &JerkConfig,
) -> Result<JerkReport> {
    let filter = cfg.filter()?;
    let traj = resample(times, joints, cfg.rate_hz)?;
    let jerk = jerk_series(&traj, &filter)?;
    let p95 = pooled_abs_percentile(&jerk, 95.0)?;
    Ok(JerkReport {
        p95,
        window: filter.window(),
        rate_hz: cfg.rate_hz,
        jerk,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_has_jerk_six_everywhere() {
        let times: Vec<f64> = (0..=200).map(|i| i as f64 / 100.0).collect();
        let q: Vec<f64> = times.iter().map(|t| t * t * t).collect();
        let r = p95_jerk(&times, &[&q], &JerkConfig::default()).unwrap();
        assert_eq!(r.jerk[0].len(), 201);
        for v in &r.jerk[0] {
            assert!((v - 6.0).abs() < 1e-7, "{v}");
        }
        assert!((r.p95 - 6.0).abs() < 1e-7);
    }

    #[test]
    fn pooling_spans_joints() {
        let a = [1.0, -2.0];
        let b = [3.0, -4.0];
        // |values| = 1, 2, 3, 4; P95 index 2.85 -> 3 + 0.85.
        let p = pooled_abs_percentile(&[&a[..], &b[..]], 95.0).unwrap();
        assert!((p - 3.85).abs() < 1e-12);
        let none: [&[f64]; 0] = [];
        assert!(pooled_abs_percentile(&none, 95.0).is_err());
    }

    #[test]
    fn short_trial_is_an_error() {
        let times: Vec<f64> = (0..10).map(|i| i as f64 / 100.0).collect();
        let q = vec![0.0; 10];
        let e = p95_jerk(&times, &[q], &JerkConfig::default()).unwrap_err();
        assert_eq!(
            e,
            Error::WindowTooLong {
                window: 21,
                len: 10
            }
        );
    }
}
