//! The error type of the evaluation crate: every variant names what was wrong.

/// `Result` with the evaluation [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of the evaluation measurements. Each variant names the problem and the offending
/// values.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Fewer samples than the measurement needs.
    #[error("{what}: needs at least {needed} samples, got {got}")]
    TooFewSamples {
        /// What was measured.
        what: &'static str,
        /// The minimum number of samples.
        needed: usize,
        /// The number of samples given.
        got: usize,
    },
    /// A value was NaN (or infinite where only finite values make sense).
    #[error("{what}: element {index} is not finite ({value})")]
    NonFinite {
        /// What carried the value.
        what: &'static str,
        /// Position of the first offending element.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Time stamps were not strictly increasing.
    #[error(
        "time stamps must be strictly increasing: t[{index}] = {next} does not exceed the previous {prev}"
    )]
    NonIncreasingTime {
        /// Index of the first time stamp that does not exceed its predecessor.
        index: usize,
        /// The predecessor, `t[index - 1]`.
        prev: f64,
        /// The offending time stamp, `t[index]`.
        next: f64,
    },
    /// Two sequences that must have the same length do not.
    #[error("{what}: expected length {expected}, got {got}")]
    LengthMismatch {
        /// What was measured (for example "joint 3 vs time stamps").
        what: String,
        /// The expected length.
        expected: usize,
        /// The length that arrived.
        got: usize,
    },
    /// A Savitzky–Golay window length that is even or zero.
    #[error("Savitzky-Golay window length must be a positive odd number, got {0}")]
    WindowNotOdd(usize),
    /// A Savitzky–Golay polynomial order that is not below the window length.
    #[error("Savitzky-Golay polyorder {order} must be less than the window length {window}")]
    OrderTooHigh {
        /// The polynomial order asked for.
        order: usize,
        /// The window length.
        window: usize,
    },
    /// A derivative order outside `0..=3`.
    #[error("Savitzky-Golay derivative order {0} is not supported (supported: 0, 1, 2, 3)")]
    UnsupportedDerivative(usize),
    /// A Savitzky–Golay window longer than the signal (mode 'interp' needs `window <= len`).
    #[error("Savitzky-Golay window of {window} samples is longer than the signal ({len} samples)")]
    WindowTooLong {
        /// The window length.
        window: usize,
        /// The signal length.
        len: usize,
    },
    /// A numeric parameter outside its valid range.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
    /// A sample or group with no elements.
    #[error("{0} is empty")]
    Empty(&'static str),
    /// The closed posture equals the open posture, so the closing direction is undefined.
    #[error("q_closed equals q_open: the closing direction has zero length")]
    DegenerateClosing,
    /// The closing progress λ never reaches a threshold.
    #[error("closing progress never reaches {threshold} (its maximum is {max})")]
    ThresholdNotReached {
        /// The threshold that was not reached.
        threshold: f64,
        /// The largest λ in the trial.
        max: f64,
    },
    /// A step index outside the trial.
    #[error("step {step} is outside the trial ({len} steps)")]
    StepOutOfRange {
        /// The step asked for.
        step: usize,
        /// The number of steps in the trial.
        len: usize,
    },
    /// The execution index never reaches the last index (the hand never fully closes).
    #[error("execution index never reaches {last} (its maximum is {max})")]
    ClosureNotReached {
        /// The index looked for (T_max − 1).
        last: usize,
        /// The largest index in the series.
        max: usize,
    },
    /// A time window that does not lie inside the trial.
    #[error("window [{from}, {to}) samples does not fit in the trial ({len} samples)")]
    WindowOutOfRange {
        /// First sample of the window.
        from: usize,
        /// One past the last sample of the window.
        to: usize,
        /// The number of samples available.
        len: usize,
    },
    /// More successes than trials.
    #[error("{successes} successes out of {trials} trials")]
    SuccessesExceedTrials {
        /// The number of successes.
        successes: u64,
        /// The number of trials.
        trials: u64,
    },
    /// A per-success quantity asked for when there were no successes.
    #[error("no successful demonstrations: time per success is undefined")]
    NoSuccesses,
    /// A ratio whose denominator is zero.
    #[error("{0}: denominator is zero")]
    ZeroDenominator(&'static str),
}

impl Error {
    /// An [`Error::LengthMismatch`].
    pub fn len_mismatch(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Error::LengthMismatch {
            what: what.into(),
            expected,
            got,
        }
    }
}

/// Checks that no element of `values` is NaN or infinite.
pub(crate) fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::NonFinite {
            what,
            index,
            value: values[index],
        }),
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

impl From<Error> for nestdex_core::Error {
    fn from(e: Error) -> Self {
        use nestdex_core::Error as C;
        match e {
            Error::NonFinite { what, index, value } => C::NonFinite {
                what: what.to_string(),
                index,
                value,
            },
            Error::LengthMismatch {
                what,
                expected,
                got,
            } => C::len_mismatch(what, expected, got),
            Error::WindowNotOdd(_)
            | Error::OrderTooHigh { .. }
            | Error::UnsupportedDerivative(_)
            | Error::InvalidParameter { .. }
            | Error::NonIncreasingTime { .. }
            | Error::DegenerateClosing
            | Error::SuccessesExceedTrials { .. }
            | Error::StepOutOfRange { .. } => C::Config(e.to_string()),
            other => C::Insufficient(other.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_problem() {
        let e = Error::NonIncreasingTime {
            index: 3,
            prev: 0.5,
            next: 0.5,
        };
        assert_eq!(
            e.to_string(),
            "time stamps must be strictly increasing: t[3] = 0.5 does not exceed the previous 0.5"
        );
        let e = check_finite("effort", &[0.0, f64::NAN]).unwrap_err();
        assert_eq!(e.to_string(), "effort: element 1 is not finite (NaN)");
        let core: nestdex_core::Error = Error::WindowTooLong { window: 21, len: 5 }.into();
        assert_eq!(
            core.to_string(),
            "insufficient data: Savitzky-Golay window of 21 samples is longer than the signal (5 samples)"
        );
        let core: nestdex_core::Error = Error::len_mismatch("joint 2", 10, 9).into();
        assert_eq!(core.to_string(), "joint 2: expected 10, got 9");
        assert!(check_positive("rate_hz", 0.0).is_err());
        assert!(check_positive("rate_hz", 100.0).is_ok());
    }
}
