//! The error type of the data crate: every variant names the file (or the in-memory episode) and
//! the field or tensor that was wrong.

use std::path::PathBuf;

/// `Result` with the data [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of datasets, episode files, sample extraction and normalisation statistics.
///
/// `file` is the path of the file concerned; for an episode that lives only in memory it is a
/// label such as `<episode 3>`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An I/O operation failed.
    #[error("{}: {op}: {source}", file.display())]
    Io {
        /// The file or directory.
        file: PathBuf,
        /// What was being done ("reading", "renaming temp file", …).
        op: &'static str,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file (`dataset.json`, normalisation statistics) could not be parsed.
    #[error("{}: invalid JSON: {source}", file.display())]
    Json {
        /// The file.
        file: PathBuf,
        /// The parser's error (it names the field and the line).
        #[source]
        source: serde_json::Error,
    },
    /// The file is not a readable safetensors file (truncated, bad header, bad offsets).
    #[error("{}: not a valid safetensors file: {reason}", file.display())]
    Malformed {
        /// The file.
        file: PathBuf,
        /// What the safetensors parser reported.
        reason: String,
    },
    /// The schema version is missing or not the one this crate reads.
    #[error("{}: schema version: expected {expected}, found {found}", file.display())]
    Schema {
        /// The file.
        file: PathBuf,
        /// The version this crate reads ([`crate::SCHEMA_VERSION`]).
        expected: u32,
        /// What the file holds ("missing" when absent).
        found: String,
    },
    /// A required tensor is absent.
    #[error("{}: required tensor '{tensor}' is missing", file.display())]
    MissingTensor {
        /// The file.
        file: PathBuf,
        /// The tensor name.
        tensor: String,
    },
    /// A tensor has the wrong element type.
    #[error("{}: tensor '{tensor}': expected dtype {expected}, got {got}", file.display())]
    Dtype {
        /// The file.
        file: PathBuf,
        /// The tensor name.
        tensor: String,
        /// The dtype the format prescribes.
        expected: &'static str,
        /// The dtype found.
        got: String,
    },
    /// A tensor has the wrong shape.
    #[error("{}: tensor '{tensor}': expected shape {expected}, got {got}", file.display())]
    Shape {
        /// The file.
        file: PathBuf,
        /// The tensor name.
        tensor: String,
        /// The expected shape, as text (`[T, 20]` with T filled in).
        expected: String,
        /// The shape found.
        got: String,
    },
    /// A signal value is NaN or infinite.
    #[error(
        "{}: tensor '{tensor}': value at step {step}, column {column} is not finite ({value})",
        file.display()
    )]
    NonFinite {
        /// The file.
        file: PathBuf,
        /// The tensor name.
        tensor: String,
        /// Control step (row) of the value.
        step: usize,
        /// Column of the value (0 for one-dimensional signals).
        column: usize,
        /// The offending value.
        value: f64,
    },
    /// Time stamps are not strictly increasing.
    #[error(
        "{}: tensor 'time': time stamps must be strictly increasing, but t[{step}] = {next} does not exceed t[{}] = {prev}",
        file.display(),
        step - 1
    )]
    NonIncreasingTime {
        /// The file.
        file: PathBuf,
        /// Index of the first stamp that does not exceed its predecessor (≥ 1).
        step: usize,
        /// `time[step − 1]`.
        prev: f64,
        /// `time[step]`.
        next: f64,
    },
    /// A pair index or name that `dataset.json` does not describe.
    #[error("{}: unknown pair {pair} (dataset.json describes {known} pair(s))", file.display())]
    UnknownPair {
        /// The file.
        file: PathBuf,
        /// The pair as given (an index with its tensor, or a quoted name).
        pair: String,
        /// Number of pairs described.
        known: usize,
    },
    /// A camera name that `dataset.json` does not describe.
    #[error("{}: unknown camera '{name}' (dataset.json describes: {known})", file.display())]
    UnknownCamera {
        /// The file.
        file: PathBuf,
        /// The camera name given.
        name: String,
        /// The described camera names, comma-separated ("none" when there are none).
        known: String,
    },
    /// A tensor whose name the format does not define.
    #[error("{}: unknown tensor '{tensor}'", file.display())]
    UnknownTensor {
        /// The file.
        file: PathBuf,
        /// The tensor name.
        tensor: String,
    },
    /// A field holds an invalid value (a description field, an event step out of range, a bad
    /// metadata entry, …).
    #[error("{}: {field}: {reason}", file.display())]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The field or tensor (`pairs[1].hand_joints`, `events/step`, `__metadata__.success`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A caller buffer or in-memory signal has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    Length {
        /// What was measured ("observation buffer", …).
        what: String,
        /// The expected length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A value handed to the statistics is NaN or infinite.
    #[error("{what}: element {index} is not finite ({value})")]
    NonFiniteValue {
        /// What carried the value.
        what: String,
        /// Position of the offending element.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// An index past the end (a sample, an episode, a pair, a camera).
    #[error("{what} {index} is out of range (there are {len})")]
    OutOfRange {
        /// What was indexed ("sample", "episode", …).
        what: &'static str,
        /// The index given.
        index: usize,
        /// The number of items.
        len: usize,
    },
    /// A parameter is invalid (h = 0, a non-positive std floor, …).
    #[error("invalid configuration: {0}")]
    Config(String),
    /// Not enough data for what was asked (statistics over zero rows).
    #[error("insufficient data: {0}")]
    Insufficient(String),
}

impl Error {
    /// An [`Error::Io`].
    pub(crate) fn io(file: impl Into<PathBuf>, op: &'static str, source: std::io::Error) -> Self {
        Error::Io {
            file: file.into(),
            op,
            source,
        }
    }

    /// An [`Error::Invalid`].
    pub(crate) fn invalid(
        file: impl Into<PathBuf>,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            file: file.into(),
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// An [`Error::Length`].
    pub(crate) fn length(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Error::Length {
            what: what.into(),
            expected,
            got,
        }
    }
}

/// Checks a caller buffer's length.
pub(crate) fn check_buffer<T>(what: &str, buf: &[T], expected: usize) -> Result<()> {
    if buf.len() == expected {
        Ok(())
    } else {
        Err(Error::length(what, expected, buf.len()))
    }
}

impl From<Error> for nestdex_core::Error {
    fn from(e: Error) -> Self {
        use nestdex_core::Error as C;
        match e {
            Error::Length {
                what,
                expected,
                got,
            } => C::len_mismatch(what, expected, got),
            Error::NonFiniteValue { what, index, value } => C::NonFinite { what, index, value },
            Error::NonFinite {
                ref file,
                ref tensor,
                step,
                column,
                value,
            } => C::NonFinite {
                what: format!("{}: tensor '{tensor}' at step {step}", file.display()),
                index: column,
                value,
            },
            Error::Shape {
                file,
                tensor,
                expected,
                got,
            } => C::Shape {
                what: format!("{}: tensor '{tensor}'", file.display()),
                expected,
                got,
            },
            Error::UnknownCamera { name, .. } => C::Unknown {
                kind: "camera",
                name,
            },
            Error::UnknownPair { pair, .. } => C::Unknown {
                kind: "pair",
                name: pair,
            },
            Error::Config(msg) => C::Config(msg),
            Error::Schema { .. } => C::Config(e.to_string()),
            Error::Insufficient(msg) => C::Insufficient(msg),
            Error::OutOfRange { .. } => C::Insufficient(e.to_string()),
            other => C::backend("dataset", other),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_file_and_the_field() {
        let e = Error::Shape {
            file: "d/episode_000001.safetensors".into(),
            tensor: "pair0/hand_q".into(),
            expected: "[7, 20]".into(),
            got: "[7, 19]".into(),
        };
        assert_eq!(
            e.to_string(),
            "d/episode_000001.safetensors: tensor 'pair0/hand_q': expected shape [7, 20], got [7, 19]"
        );
        let e = Error::NonIncreasingTime {
            file: "e.safetensors".into(),
            step: 3,
            prev: 0.5,
            next: 0.5,
        };
        assert_eq!(
            e.to_string(),
            "e.safetensors: tensor 'time': time stamps must be strictly increasing, but t[3] = 0.5 does not exceed t[2] = 0.5"
        );
        let core: nestdex_core::Error = Error::length("observation buffer", 80, 40).into();
        assert_eq!(core.to_string(), "observation buffer: expected 80, got 40");
        let core: nestdex_core::Error = Error::MissingTensor {
            file: "x.safetensors".into(),
            tensor: "time".into(),
        }
        .into();
        assert_eq!(
            core.to_string(),
            "dataset: x.safetensors: required tensor 'time' is missing"
        );
        assert!(check_buffer("b", &[0u8; 3], 3).is_ok());
        assert!(check_buffer("b", &[0u8; 3], 4).is_err());
    }
}
