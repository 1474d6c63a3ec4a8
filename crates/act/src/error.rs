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
    /// An existing checkpoint in a training run's output directory cannot be resumed (another
    /// kind or shape, partial, or already past the steps asked for); training refuses to
    /// overwrite it unless told to start afresh.
    #[error(
        "cannot resume the checkpoint in {dir}: {reason} (pass --fresh to start over, replacing it)"
    )]
    Resume {
        /// The output directory.
        dir: String,
        /// What does not match, naming the field or file.
        reason: String,
    },
    /// Training diverged: the loss became non-finite.
    #[error(
        "{what}: training diverged: the loss became {loss} at step {step} (lower the learning rate, or look for non-finite values in the data)"
    )]
    Diverged {
        /// What was being trained.
        what: String,
        /// The loss value.
        loss: f64,
        /// The step.
        step: usize,
    },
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
