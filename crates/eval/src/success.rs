//! Success rate, its Wilson score confidence interval and time per successful demonstration.
//!
//! Time per success charges every attempt (failed ones included) plus the amortised share of any
//! one-time cost — for NestDex, collecting the skill demonstrations the copilot was trained on —
//! to the successful demonstrations:
//!
//! ```text
//! time per success = (Σ attempt durations + amortised one-time time) / successes
//! ```
//!
//! ```
//! use nestdex_eval::success::{Attempt, amortise, summarize};
//! let attempts = [
//!     Attempt { success: true, duration_s: 40.0 },
//!     Attempt { success: false, duration_s: 60.0 },
//!     Attempt { success: true, duration_s: 50.0 },
//! ];
//! // 600 s of skill demos shared by 12 tasks: 50 s charged to this one.
//! let s = summarize(&attempts, amortise(600.0, 12)?)?;
//! assert_eq!(s.successes, 2);
//! assert_eq!(s.time_per_success_s, Some(100.0)); // (150 + 50) / 2
//! # Ok::<(), nestdex_eval::Error>(())
//! ```
//!
//! [`wilson_interval`] (and [`success_interval`], which bundles it with the rate) is the Wilson
//! score interval of a success proportion, as
//! `statsmodels.stats.proportion.proportion_confint(count, nobs, alpha, method='wilson')`
//! computes it (checked against statsmodels 0.15.0 in `tests/integration/statsmodels_reference.rs`):
//!
//! ```
//! use nestdex_eval::success::wilson_interval;
//! let (lower, upper) = wilson_interval(9, 10, 0.95)?; // the paper's 9/10
//! assert!((lower - 0.5958499732047614).abs() < 1e-12);
//! assert!((upper - 0.982123786904927).abs() < 1e-12);
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::stats::ndtri;

/// `successes / trials`. Errors when `trials` is zero or `successes > trials`.
pub fn success_rate(successes: u64, trials: u64) -> Result<f64> {
    if successes > trials {
        return Err(Error::SuccessesExceedTrials { successes, trials });
    }
    if trials == 0 {
        return Err(Error::Empty("trials"));
    }
    Ok(successes as f64 / trials as f64)
}

fn check_duration(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

/// One share of a one-time cost spread evenly over `uses`: `one_time_s / uses`. Errors when
/// `uses` is zero or the time is negative or not finite.
pub fn amortise(one_time_s: f64, uses: u64) -> Result<f64> {
    check_duration("one-time duration", one_time_s)?;
    if uses == 0 {
        return Err(Error::ZeroDenominator("amortisation over zero uses"));
    }
    Ok(one_time_s / uses as f64)
}

/// `(Σ attempt_durations_s + amortised_one_time_s) / successes`. Errors with
/// [`Error::NoSuccesses`] when `successes == 0`, and when a duration is negative or not finite
/// or `successes` exceeds the number of attempts.
pub fn time_per_success(
    attempt_durations_s: &[f64],
    amortised_one_time_s: f64,
    successes: u64,
) -> Result<f64> {
    for &d in attempt_durations_s {
        check_duration("attempt duration", d)?;
    }
    check_duration("amortised one-time duration", amortised_one_time_s)?;
    let trials = attempt_durations_s.len() as u64;
    if successes > trials {
        return Err(Error::SuccessesExceedTrials { successes, trials });
    }
    if successes == 0 {
        return Err(Error::NoSuccesses);
    }
    let total: f64 = attempt_durations_s.iter().sum();
    Ok((total + amortised_one_time_s) / successes as f64)
}

/// One attempt at a demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    /// Whether the attempt produced a successful demonstration.
    pub success: bool,
    /// How long the attempt took, in seconds.
    pub duration_s: f64,
}

/// Success statistics of a set of attempts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuccessSummary {
    /// Number of attempts.
    pub trials: u64,
    /// Number of successful attempts.
    pub successes: u64,
    /// `successes / trials`.
    pub rate: f64,
    /// Σ attempt durations + the amortised one-time time, in seconds.
    pub total_time_s: f64,
    /// Time per successful demonstration; `None` when there were no successes.
    pub time_per_success_s: Option<f64>,
}

/// Summarises `attempts` (at least one) with `amortised_one_time_s` charged on top.
pub fn summarize(attempts: &[Attempt], amortised_one_time_s: f64) -> Result<SuccessSummary> {
    let durations: Vec<f64> = attempts.iter().map(|a| a.duration_s).collect();
    let trials = attempts.len() as u64;
    let successes = attempts.iter().filter(|a| a.success).count() as u64;
    let rate = success_rate(successes, trials)?;
    let time_per_success_s = match time_per_success(&durations, amortised_one_time_s, successes) {
        Ok(t) => Some(t),
        Err(Error::NoSuccesses) => None,
        Err(e) => return Err(e),
    };
    Ok(SuccessSummary {
        trials,
        successes,
        rate,
        total_time_s: durations.iter().sum::<f64>() + amortised_one_time_s,
        time_per_success_s,
    })
}

/// The two-sided Wilson score confidence interval `(lower, upper)` of the success proportion
/// `successes / trials` at the given `confidence` level (for example 0.95), equal to
/// `statsmodels.stats.proportion.proportion_confint(successes, trials, alpha=1 - confidence,
/// method='wilson')`.
///
/// With `k = successes`, `n = trials` and `z = Φ⁻¹(1 − α/2)`, `α = 1 − confidence`, the bounds are
///
/// ```text
/// (k + z²/2 ∓ z √(k (n − k) / n + z²/4)) / (n + z²)
/// ```
///
/// computed without cancellation, each bound to a few ulp: `lower = (k / n) · k / (k + z²/2 +
/// z √(…))`, rationalised; `upper` by the formula above while `k < n / 2` (where it stays below
/// 0.99, since `confidence < 1` keeps `z` below 8.3) and as `1 − lower(n − k)` from there on. So
/// `0 ≤ lower ≤ k / n` holds exactly in floating point, `lower` is exactly 0 when `k = 0` and
/// `upper` exactly 1 when `k = n`, and `upper ≤ 1`; nothing is clamped. (`upper ≥ k / n` holds
/// up to rounding, which could matter only for intervals narrower than about 1e-16 relative to
/// `k / n`: billions of trials at a confidence level below 1e-6.) A `confidence` so small that
/// `z` rounds to 0 gives the degenerate interval at `k / n`.
///
/// Errors with [`Error::Empty`] when `trials` is zero, [`Error::SuccessesExceedTrials`] when
/// `successes > trials` and [`Error::InvalidParameter`] when `confidence` is not a finite
/// number strictly between 0 and 1.
///
/// ```
/// use nestdex_eval::wilson_interval;
/// let (lower, upper) = wilson_interval(0, 10, 0.95)?;
/// assert_eq!(lower, 0.0);
/// assert!((upper - 0.27753279986288926).abs() < 1e-12);
/// # Ok::<(), nestdex_eval::Error>(())
/// ```
pub fn wilson_interval(successes: u64, trials: u64, confidence: f64) -> Result<(f64, f64)> {
    let rate = success_rate(successes, trials)?;
    let z = two_sided_z(confidence)?;
    let failures = trials - successes;
    let (k, m, n) = (successes as f64, failures as f64, trials as f64);
    let z2 = z * z;
    // √(k (n − k) / n + z²/4), the same for both bounds and for k ↔ n − k.
    let root = (k * m / n + 0.25 * z2).sqrt();
    // x / (x + z²/2 + z √(…)) in [0, 1]: the factor that takes x / n to the Wilson lower bound
    // of x successes (rationalised, so no cancellation); 0 when x = 0.
    let shrink = |x: f64| {
        if x == 0.0 {
            0.0
        } else {
            x / (x + 0.5 * z2 + z * root)
        }
    };
    let lower = rate * shrink(k);
    let upper = if successes < failures {
        // No cancellation, and relative accuracy near 0 (1 − x would keep only absolute).
        (k + 0.5 * z2 + z * root) / (n + z2)
    } else {
        1.0 - (m / n) * shrink(m)
    };
    Ok((lower, upper))
}

/// The two-sided critical value `z = Φ⁻¹(1 − α/2) = −Φ⁻¹(α/2)` of a confidence level
/// `1 − α` in `(0, 1)`.
fn two_sided_z(confidence: f64) -> Result<f64> {
    if !(confidence.is_finite() && confidence > 0.0 && confidence < 1.0) {
        return Err(Error::InvalidParameter {
            name: "confidence",
            value: confidence,
            reason: "must be finite and strictly between 0 and 1",
        });
    }
    // 1 − confidence is exact for confidence ≥ 0.5; the halving always is.
    Ok(-ndtri(0.5 * (1.0 - confidence)))
}

/// A success rate with its two-sided Wilson score confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuccessInterval {
    /// Number of successful attempts.
    pub successes: u64,
    /// Number of attempts.
    pub trials: u64,
    /// `successes / trials`.
    pub rate: f64,
    /// The confidence level of the interval, for example 0.95.
    pub confidence: f64,
    /// Lower bound of the Wilson score interval.
    pub lower: f64,
    /// Upper bound of the Wilson score interval.
    pub upper: f64,
}

/// The success rate `successes / trials` and its [`wilson_interval`] at `confidence`, with the
/// same errors.
///
/// ```
/// use nestdex_eval::success_interval;
/// let s = success_interval(3, 10, 0.95)?;
/// assert_eq!(s.rate, 0.3);
/// assert!(s.lower < s.rate && s.rate < s.upper);
/// # Ok::<(), nestdex_eval::Error>(())
/// ```
pub fn success_interval(successes: u64, trials: u64, confidence: f64) -> Result<SuccessInterval> {
    let (lower, upper) = wilson_interval(successes, trials, confidence)?;
    Ok(SuccessInterval {
        successes,
        trials,
        rate: success_rate(successes, trials)?,
        confidence,
        lower,
        upper,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_times() {
        assert_eq!(success_rate(9, 10).unwrap(), 0.9);
        assert_eq!(
            success_rate(11, 10).unwrap_err(),
            Error::SuccessesExceedTrials {
                successes: 11,
                trials: 10
            }
        );
        assert_eq!(success_rate(0, 0).unwrap_err(), Error::Empty("trials"));
        assert_eq!(time_per_success(&[10.0, 20.0], 6.0, 2).unwrap(), 18.0);
        assert_eq!(
            time_per_success(&[10.0, 20.0], 0.0, 0).unwrap_err(),
            Error::NoSuccesses
        );
        assert!(time_per_success(&[-1.0], 0.0, 1).is_err());
        assert!(time_per_success(&[1.0], 0.0, 2).is_err());
        assert!(amortise(10.0, 0).is_err());
    }

    #[test]
    fn summary_without_successes() {
        let a = [Attempt {
            success: false,
            duration_s: 5.0,
        }];
        let s = summarize(&a, 1.0).unwrap();
        assert_eq!(s.rate, 0.0);
        assert_eq!(s.total_time_s, 6.0);
        assert_eq!(s.time_per_success_s, None);
        assert!(summarize(&[], 0.0).is_err());
    }

    #[test]
    fn wilson_errors_name_the_problem() {
        assert_eq!(
            wilson_interval(0, 0, 0.95).unwrap_err(),
            Error::Empty("trials")
        );
        assert_eq!(
            wilson_interval(11, 10, 0.95).unwrap_err(),
            Error::SuccessesExceedTrials {
                successes: 11,
                trials: 10
            }
        );
        for c in [
            0.0,
            1.0,
            -0.5,
            1.5,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            let e = wilson_interval(3, 10, c).unwrap_err();
            assert!(
                matches!(
                    e,
                    Error::InvalidParameter {
                        name: "confidence",
                        ..
                    }
                ),
                "confidence {c}: {e:?}"
            );
        }
        assert_eq!(
            wilson_interval(3, 10, 1.0).unwrap_err().to_string(),
            "invalid confidence = 1: must be finite and strictly between 0 and 1"
        );
        assert_eq!(
            success_interval(1, 0, 0.9).unwrap_err(),
            Error::SuccessesExceedTrials {
                successes: 1,
                trials: 0
            }
        );
    }

    #[test]
    fn wilson_edges_and_known_values() {
        // statsmodels 0.15.0, proportion_confint(k, n, alpha=0.05, method='wilson').
        let (lo, hi) = wilson_interval(9, 10, 0.95).unwrap();
        assert!((lo - 0.5958499732047614).abs() < 1e-15, "{lo}");
        assert!((hi - 0.982123786904927).abs() < 1e-15, "{hi}");
        let (lo, hi) = wilson_interval(10, 10, 0.95).unwrap();
        assert_eq!(hi, 1.0);
        assert!((lo - 0.7224672001371106).abs() < 1e-15, "{lo}");
        let (lo, hi) = wilson_interval(0, 1, 0.99).unwrap();
        assert_eq!(lo, 0.0);
        assert!(hi < 1.0);
        // Extreme levels: the largest confidence below 1 (z ≈ 8.29) stays inside [0, 1]; one so
        // small that z rounds to 0 gives the degenerate interval at k / n.
        let (lo, hi) = wilson_interval(0, 1, 1.0 - f64::EPSILON / 2.0).unwrap();
        assert!(lo == 0.0 && hi > 0.98 && hi < 0.99, "[{lo}, {hi}]");
        assert_eq!(wilson_interval(3, 10, 1e-300).unwrap(), (0.3, 0.3));
        assert_eq!(wilson_interval(5, 10, 1e-300).unwrap(), (0.5, 0.5));
        // Symmetry: the interval of k/n mirrors that of (n − k)/n.
        let (lo, hi) = wilson_interval(3, 10, 0.9).unwrap();
        let (lo2, hi2) = wilson_interval(7, 10, 0.9).unwrap();
        assert!((lo - (1.0 - hi2)).abs() < 1e-15 && (hi - (1.0 - lo2)).abs() < 1e-15);
        let s = success_interval(3, 10, 0.9).unwrap();
        assert_eq!(
            s,
            SuccessInterval {
                successes: 3,
                trials: 10,
                rate: 0.3,
                confidence: 0.9,
                lower: lo,
                upper: hi
            }
        );
    }
}
