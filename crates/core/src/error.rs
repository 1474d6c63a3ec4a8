//! The common error vocabulary.

use std::error::Error as StdError;

/// A boxed error from a backend (a tensor library, a driver, a server) carried through the
/// core traits without the core crate knowing its type.
pub type BoxError = Box<dyn StdError + Send + Sync + 'static>;

/// Errors shared by every NestDex crate. Each variant names what was wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A slice, vector or tensor had the wrong length or shape.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// What was measured (for example "hand command").
        what: String,
        /// The expected length or shape, as text.
        expected: String,
        /// The length or shape that arrived.
        got: String,
    },
    /// A value was NaN or infinite.
    #[error("{what}: element {index} is not finite ({value})")]
    NonFinite {
        /// What carried the value.
        what: String,
        /// Position of the first offending element.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A configuration value is invalid.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A name (skill, joint, link, column) is not known.
    #[error("unknown {kind} '{name}'")]
    Unknown {
        /// The kind of name ("skill", "joint", …).
        kind: &'static str,
        /// The name given.
        name: String,
    },
    /// An operation was asked for in a state that does not allow it.
    #[error("{0}")]
    State(String),
    /// Not enough data to do what was asked (an empty sample, a window longer than the signal).
    #[error("insufficient data: {0}")]
    Insufficient(String),
    /// An error from a backend, with what was being done.
    #[error("{context}: {source}")]
    Backend {
        /// What was being done.
        context: String,
        /// The backend's error.
        #[source]
        source: BoxError,
    },
}

/// `Result` with the core [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A [`Error::Shape`] for a length mismatch.
    pub fn len_mismatch(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Error::Shape {
            what: what.into(),
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }

    /// Wraps a backend error with what was being done.
    pub fn backend(context: impl Into<String>, source: impl Into<BoxError>) -> Self {
        Error::Backend {
            context: context.into(),
            source: source.into(),
        }
    }
}

/// Checks that `values` has length `expected`.
pub fn check_len(what: &str, values: &[f64], expected: usize) -> Result<()> {
    if values.len() == expected {
        Ok(())
    } else {
        Err(Error::len_mismatch(what, expected, values.len()))
    }
}

/// The number of `width`-value rows in `values` (an error naming `what` when it is not whole).
pub fn rows_of(what: &str, values: &[f64], width: usize) -> Result<usize> {
    if width == 0 || !values.len().is_multiple_of(width) {
        return Err(Error::len_mismatch(
            what,
            values.len().next_multiple_of(width.max(1)),
            values.len(),
        ));
    }
    Ok(values.len() / width)
}

/// True when every element of `values` is finite (branch-free, vectorisable fast path).
pub fn all_finite(values: &[f64]) -> bool {
    // x · 0 is 0 for finite x and NaN for NaN or ±∞; eight independent lanes let the compiler
    // vectorise the sum.
    let mut acc = [0.0f64; 8];
    let mut chunks = values.chunks_exact(8);
    for c in &mut chunks {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += v * 0.0;
        }
    }
    let tail: f64 = chunks.remainder().iter().map(|v| v * 0.0).sum();
    acc.iter().sum::<f64>() + tail == 0.0
}

/// Checks that every element of `values` is finite.
pub fn check_finite(what: &str, values: &[f64]) -> Result<()> {
    if all_finite(values) {
        return Ok(());
    }
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::NonFinite {
            what: what.to_string(),
            index,
            value: values[index],
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_problem() {
        let e = check_len("hand command", &[0.0; 3], 20).unwrap_err();
        assert_eq!(e.to_string(), "hand command: expected 20, got 3");
        let e = check_finite("effort", &[0.0, f64::NAN]).unwrap_err();
        assert_eq!(e.to_string(), "effort: element 1 is not finite (NaN)");
        assert!(check_finite("q", &[1.0, -2.0]).is_ok());
        let mut long = vec![1e300; 37];
        assert!(all_finite(&long));
        long[35] = f64::NEG_INFINITY;
        assert!(!all_finite(&long));
        let e = check_finite("chunk", &long).unwrap_err().to_string();
        assert_eq!(e, "chunk: element 35 is not finite (-inf)");
        long[35] = f64::MAX;
        assert!(all_finite(&long) && all_finite(&[]));
        let e = Error::backend("loading weights", "file truncated");
        assert_eq!(e.to_string(), "loading weights: file truncated");
    }
}
