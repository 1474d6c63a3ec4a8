//! Errors of the action-chunk transformers.

/// What can go wrong configuring, training, saving, loading or running a policy.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An invalid configuration value.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A checkpoint or model-plumbing problem.
    #[error(transparent)]
    Nn(#[from] nestdex_nn::Error),
    /// A dataset problem.
    #[error(transparent)]
    Data(#[from] nestdex_data::Error),
    /// A tensor-backend error.
    #[error("tensor backend: {0}")]
    Candle(#[from] candle_core::Error),
    /// Not enough data to train.
    #[error("insufficient data: {0}")]
    Insufficient(String),
    /// An observation does not fit the policy.
    #[error("observation: {0}")]
    Observation(String),
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<Error> for nestdex_core::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::Observation(m) => nestdex_core::Error::Shape {
                what: "policy observation".into(),
                expected: String::new(),
                got: m,
            },
            other => nestdex_core::Error::backend("action-chunk policy", other),
        }
    }
}
