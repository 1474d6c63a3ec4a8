//! The NestDex paper's experiments on any platform, as functions: the copilot-style runs that
//! collect demonstrations and run the Q4/Q6 trials ([`drive`]), autonomous rollouts of outer
//! policies or open-loop replays ([`rollout`]), the layout and plan of a pipeline run
//! ([`layout`]), the whole pipeline as a sequence of `nestdex` commands ([`pipeline`]), and the
//! experiments Q1–Q6, the autonomy diagnostics and the report on a run directory
//! ([`experiment`]).
//!
//! The pipeline and the diagnostics run their stages as `nestdex` command lines through a
//! [`CommandRunner`] (the `nestdex` binary provides one that dispatches its subcommands in
//! process), so every stage is printed as the command that reruns it alone. Everything else is
//! a direct call: [`drive::collect`] and [`rollout::roll_out`] run on any
//! [`nestdex_copilot::Platform`] — the simulator, the kinematic stub, or a robot cell.
//!
//! Errors are one [`Error`]: [`Error::Usage`] for a refused setting (the command line exits
//! with status 2), everything else a failure while running (status 1).
//!
//! ```
//! use nestdex_copilot::Tasks;
//! use nestdex_hardware::reach::StubReach;
//! use nestdex_paper::layout::{Layout, Plan, Variant};
//!
//! // A catalog of one task: the kinematic stub's reach.
//! struct Reach;
//! impl Tasks for Reach {
//!     type Platform = StubReach;
//!     type Error = std::convert::Infallible;
//!     fn names(&self) -> Vec<String> {
//!         vec!["reach".into()]
//!     }
//!     fn platform(&self, _task: &str, seed: u64) -> Result<StubReach, Self::Error> {
//!         Ok(nestdex_paper::platforms::stub("reach", seed).unwrap())
//!     }
//! }
//!
//! let plan = Plan::new(true, false, 7, &Reach)?;
//! assert_eq!((plan.mode.as_str(), plan.seed), ("quick", 7));
//! assert_eq!(plan.tasks, ["reach"]);
//! assert!(plan.skills.is_empty()); // the stub's reach names no skills
//! let run = Layout { root: "runs/a".into() };
//! assert!(run.outer("bottle-grasp", Variant::CopilotHvae).ends_with("outer/bottle-grasp/copilot-hvae"));
//! let e = nestdex_paper::usage::<()>("--trials must be at least 1").unwrap_err();
//! assert_eq!(e.exit_code(), 2);
//! # Ok::<(), nestdex_paper::Error>(())
//! ```

pub mod beside;
pub mod drive;
pub mod experiment;
pub mod interrupt;
pub mod layout;
pub mod pipeline;
pub mod platforms;
pub mod rollout;
pub mod seeds;
pub mod table;
pub mod tools;
pub mod train;

/// What an entry point of this crate returns: a typed result that shows itself to people
/// (`Display`, the command line's text) and serialises for scripts (`Serialize`, its `--json`
/// object). Every type that is both is one.
pub trait Report: serde::Serialize + std::fmt::Display {}

impl<T: serde::Serialize + std::fmt::Display + ?Sized> Report for T {}

/// What a command line produced, rendered: text for people and a JSON value for scripts. The
/// [`CommandRunner`] seam passes this between a runner and the pipeline (a command's result
/// seen from outside, whatever its type); the entry points themselves return typed
/// [`Report`]s.
#[derive(Clone, Debug)]
pub struct Output {
    /// Text for people.
    pub text: String,
    /// One JSON object for scripts (`--json`).
    pub json: serde_json::Value,
}

impl Output {
    /// The rendering of a typed result.
    pub fn of<R: Report + ?Sized>(r: &R) -> Output {
        Output {
            text: r.to_string(),
            // Every result type serialises to JSON (no non-string map keys); a failure would
            // be a bug in one of them, shown rather than hidden.
            json: serde_json::to_value(r).unwrap_or_else(
                |e| serde_json::json!({ "error": format!("serialising the result: {e}") }),
            ),
        }
    }
}

/// Runs `nestdex` command lines (the pipeline's stages, the diagnostics' rollouts).
pub trait CommandRunner {
    /// Runs `nestdex ARGS…` and returns what it produced.
    fn run(&mut self, args: &[String]) -> Result<Output>;
    /// A progress line for people (the stage being run, a stage done earlier).
    fn note(&mut self, line: &str);
}

/// Errors of the experiments and of the `nestdex` command line, each one line.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A setting refused (a value out of range, an unknown name, options that do not go
    /// together): the command line exits with status 2.
    #[error("{0}")]
    Usage(String),
    /// A failure while running (a missing or bad file, a device, training): status 1.
    #[error("{0}")]
    Failed(String),
    /// A figure could not be drawn or written.
    #[error(transparent)]
    Plot(#[from] nestdex_plot::PlotError),
    /// An evaluation measurement refused its input.
    #[error(transparent)]
    Eval(#[from] nestdex_eval::Error),
    /// A collection or rollout stopped.
    #[error(transparent)]
    Run(#[from] nestdex_copilot::RunError),
    /// A fault specification does not parse.
    #[error("--inject-faults: {0}")]
    FaultSpec(#[from] nestdex_hardware::inject::FaultSpecError),
    /// A LeRobot export or import failed or was refused.
    #[error("LeRobot: {0}")]
    Lerobot(#[from] nestdex_lerobot::Error),
}

impl Error {
    /// The process exit status this error ends a command with: 2 for a refused setting, 1
    /// for a failure while running.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Usage(_)
            | Error::FaultSpec(_)
            | Error::Lerobot(
                nestdex_lerobot::Error::Invalid(_) | nestdex_lerobot::Error::FfmpegNotFound,
            )
            | Error::Plot(nestdex_plot::PlotError::NoRerun { .. }) => 2,
            _ => 1,
        }
    }
}

/// `Result` of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// A failure while running ([`Error::Failed`]) from a message.
pub fn fail<T>(msg: impl Into<String>) -> Result<T> {
    Err(Error::Failed(msg.into()))
}

/// A refused setting ([`Error::Usage`]) from a message.
pub fn usage<T>(msg: impl Into<String>) -> Result<T> {
    Err(Error::Usage(msg.into()))
}

/// Wraps a displayable error as a failure with `context`.
pub(crate) fn err<E: std::fmt::Display>(context: String) -> impl FnOnce(E) -> Error {
    move |e| Error::Failed(format!("{context}: {e}"))
}
