//! Errors of the kinematics crate.

/// Everything that can go wrong loading a robot description or evaluating its kinematics.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The URDF could not be read or parsed.
    #[error("{source_name}: cannot parse URDF: {message}")]
    Parse {
        /// File name or "<string>".
        source_name: String,
        /// The parser's message.
        message: String,
    },
    /// The description is structurally invalid (cycle, missing link, bad axis, …).
    #[error("{source_name}: {message}")]
    Invalid {
        /// File name or robot name.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// A link name is not in the tree.
    #[error("unknown link '{0}'")]
    UnknownLink(String),
    /// A joint name is not in the tree.
    #[error("unknown joint '{0}'")]
    UnknownJoint(String),
    /// A joint vector had the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length received.
        got: usize,
    },
    /// A joint value was NaN or infinite.
    #[error("joint '{joint}' value is not finite ({value})")]
    NonFinite {
        /// The joint.
        joint: String,
        /// The value.
        value: f64,
    },
}

/// `Result` with the kinematics [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<Error> for nestdex_core::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::UnknownLink(name) => nestdex_core::Error::Unknown { kind: "link", name },
            Error::UnknownJoint(name) => nestdex_core::Error::Unknown {
                kind: "joint",
                name,
            },
            other => nestdex_core::Error::backend("kinematics", other),
        }
    }
}
