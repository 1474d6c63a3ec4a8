//! Whole-hand effort after full closure, and the ratio between two groups of trials.
//!
//! Per step, the whole-hand effort is the RMS over joints, `sqrt(mean_j e_j²)`. Trials are
//! aligned at full closure (the first step at the last execution index, or an explicit step),
//! and a trial's value is the median of the RMS over a window after closure — the paper uses
//! 0.5–5.5 s. Two groups are compared by `median(A) / median(B)` of their trial values (the
//! paper's "2.30×").
//!
//! ```
//! use nestdex_eval::closing::ClosureAt;
//! use nestdex_eval::effort::{PostClosureWindow, median_ratio, trial_effort};
//! // Two joints, 10 Hz; full closure at step 2, after which effort is (3, 4): RMS = sqrt(12.5).
//! let e0 = [0.0, 1.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0];
//! let e1 = [0.0, 1.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0];
//! let window = PostClosureWindow { from_s: 0.1, to_s: 0.5, rate_hz: 10.0 };
//! let v = trial_effort(&[&e0[..], &e1[..]], ClosureAt::Step(2), &window)?;
//! assert!((v - 12.5f64.sqrt()).abs() < 1e-12);
//! assert_eq!(median_ratio(&[4.6, 2.0, 9.0], &[2.0, 1.0, 3.0])?, 2.3);
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::closing::ClosureAt;
use crate::error::{Error, Result, check_finite};
use crate::quantile::{median, median_in_place};

/// The whole-hand effort RMS of one step, `sqrt(mean_j e_j²)`. Errors when `effort` is empty
/// or not finite.
pub fn effort_rms(effort: &[f64]) -> Result<f64> {
    if effort.is_empty() {
        return Err(Error::Empty("effort vector"));
    }
    check_finite("effort", effort)?;
    let ss: f64 = effort.iter().map(|e| e * e).sum();
    Ok((ss / effort.len() as f64).sqrt())
}

/// The whole-hand effort RMS of every step of joint-major `efforts` (one column per joint,
/// equal lengths).
pub fn effort_rms_series<C: AsRef<[f64]>>(efforts: &[C]) -> Result<Vec<f64>> {
    let Some(first) = efforts.first() else {
        return Err(Error::Empty("effort joints"));
    };
    let len = first.as_ref().len();
    let mut ss = vec![0.0; len];
    for (j, c) in efforts.iter().enumerate() {
        let c = c.as_ref();
        if c.len() != len {
            return Err(Error::len_mismatch(
                format!("effort joint {j} vs joint 0"),
                len,
                c.len(),
            ));
        }
        check_finite("effort", c)?;
        for (s, e) in ss.iter_mut().zip(c) {
            *s += e * e;
        }
    }
    let nj = efforts.len() as f64;
    Ok(ss.into_iter().map(|s| (s / nj).sqrt()).collect())
}

/// A window after full closure, in seconds, on a series sampled at `rate_hz`.
///
/// Its samples are `closure + round(from_s · rate_hz) .. closure + round(to_s · rate_hz)`
/// (half-open), so 0.5–5.5 s at 100 Hz is 500 samples starting 50 after closure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PostClosureWindow {
    /// Start, in seconds after closure (≥ 0).
    pub from_s: f64,
    /// End (excluded), in seconds after closure (> `from_s`).
    pub to_s: f64,
    /// The rate of the effort series, in hertz.
    pub rate_hz: f64,
}

impl PostClosureWindow {
    /// The paper's window, 0.5–5.5 s after closure, at `rate_hz`.
    pub fn paper(rate_hz: f64) -> Self {
        PostClosureWindow {
            from_s: 0.5,
            to_s: 5.5,
            rate_hz,
        }
    }

    /// The window's samples for closure at `closure` in a series of `len` samples. Errors when
    /// the parameters are invalid or the window does not fit entirely in the series.
    pub fn samples(&self, closure: usize, len: usize) -> Result<Range<usize>> {
        crate::error::check_positive("rate_hz", self.rate_hz)?;
        if !(self.from_s.is_finite() && self.from_s >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "window from_s",
                value: self.from_s,
                reason: "must be finite and >= 0",
            });
        }
        if !(self.to_s.is_finite() && self.to_s > self.from_s) {
            return Err(Error::InvalidParameter {
                name: "window to_s",
                value: self.to_s,
                reason: "must be finite and > from_s",
            });
        }
        let from = closure + (self.from_s * self.rate_hz).round() as usize;
        let to = closure + (self.to_s * self.rate_hz).round() as usize;
        if from >= to || to > len {
            return Err(Error::WindowOutOfRange { from, to, len });
        }
        Ok(from..to)
    }
}

/// The median of `rms` over `window` after full closure.
pub fn post_closure_median(
    rms: &[f64],
    closure: ClosureAt<'_>,
    window: &PostClosureWindow,
) -> Result<f64> {
    let step = closure.resolve()?;
    if step >= rms.len() {
        return Err(Error::StepOutOfRange {
            step,
            len: rms.len(),
        });
    }
    let range = window.samples(step, rms.len())?;
    median_in_place(&mut rms[range].to_vec())
}

/// One trial's effort value: the median over `window` after closure of the whole-hand effort
/// RMS of joint-major `efforts`.
pub fn trial_effort<C: AsRef<[f64]>>(
    efforts: &[C],
    closure: ClosureAt<'_>,
    window: &PostClosureWindow,
) -> Result<f64> {
    post_closure_median(&effort_rms_series(efforts)?, closure, window)
}

/// `median(a) / median(b)` of two groups' trial values. Errors when a group is empty or has a
/// NaN, or `median(b)` is zero.
pub fn median_ratio(a: &[f64], b: &[f64]) -> Result<f64> {
    let ma = median(a)?;
    let mb = median(b)?;
    if mb == 0.0 {
        return Err(Error::ZeroDenominator("median ratio"));
    }
    Ok(ma / mb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_of_known_vectors() {
        assert_eq!(effort_rms(&[3.0, 4.0]).unwrap(), 12.5f64.sqrt());
        assert_eq!(effort_rms(&[-2.0, 2.0, 2.0, -2.0]).unwrap(), 2.0);
        assert!(effort_rms(&[]).is_err());
        let s = effort_rms_series(&[vec![3.0, 0.0], vec![4.0, 0.0]]).unwrap();
        assert_eq!(s, vec![12.5f64.sqrt(), 0.0]);
        assert!(matches!(
            effort_rms_series(&[vec![1.0, 2.0], vec![1.0]]).unwrap_err(),
            Error::LengthMismatch { .. }
        ));
    }

    #[test]
    fn paper_window_at_100_hz() {
        let w = PostClosureWindow::paper(100.0);
        assert_eq!(w.samples(10, 1000).unwrap(), 60..560);
        assert_eq!(
            w.samples(500, 1000).unwrap_err(),
            Error::WindowOutOfRange {
                from: 550,
                to: 1050,
                len: 1000
            }
        );
    }

    #[test]
    fn alignment_uses_the_exec_index() {
        // RMS rises 0, 1, 2, … ; closure at step 3; window 0.1–0.4 s at 10 Hz = steps 4..7.
        let rms: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let exec = [0, 1, 2, 5, 5, 5, 5, 5, 5, 5];
        let w = PostClosureWindow {
            from_s: 0.1,
            to_s: 0.4,
            rate_hz: 10.0,
        };
        let m = post_closure_median(
            &rms,
            ClosureAt::ExecIndex {
                series: &exec,
                last: 5,
            },
            &w,
        );
        assert_eq!(m.unwrap(), 5.0);
        assert_eq!(
            post_closure_median(&rms, ClosureAt::Step(4), &w).unwrap(),
            6.0
        );
    }

    #[test]
    fn ratio_errors() {
        assert_eq!(
            median_ratio(&[1.0], &[0.0]).unwrap_err(),
            Error::ZeroDenominator("median ratio")
        );
        assert!(median_ratio(&[], &[1.0]).is_err());
        assert_eq!(median_ratio(&[1.0, 3.0], &[1.0]).unwrap(), 2.0);
    }
}
