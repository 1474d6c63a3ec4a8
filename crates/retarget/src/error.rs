//! Errors of the retargeting crate.

/// Everything that can go wrong configuring or running retargeting.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A configuration file or value is invalid.
    #[error("{source_name}: {message}")]
    Config {
        /// The file (or "<config>").
        source_name: String,
        /// What is wrong, naming the field.
        message: String,
    },
    /// A robot description problem.
    #[error(transparent)]
    Kinematics(#[from] nestdex_kinematics::Error),
    /// An input had the wrong length.
    #[error("{what}: expected {expected}, got {got}")]
    Length {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length received.
        got: usize,
    },
    /// An input was NaN or infinite.
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    /// Retargeting one frame of a sequence failed.
    #[error("frame {frame}: {source}")]
    Frame {
        /// The frame number.
        frame: u64,
        /// What went wrong.
        source: Box<Error>,
    },
}

/// `Result` with the retargeting [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<Error> for nestdex_core::Error {
    fn from(e: Error) -> Self {
        nestdex_core::Error::backend("retargeting", e)
    }
}
