//! Success rate and time per successful demonstration.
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

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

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
}
