//! `nestdex stats …`: the paper's two-sided tests.

use clap::Subcommand;
use nestdex_paper::tools::{fisher, mann_whitney};

use crate::{CliResult, Output};

/// The tests.
#[derive(Subcommand, Debug)]
pub enum StatsCommand {
    /// Fisher's exact test (two-sided) on two success counts.
    Fisher {
        /// Successes in group A.
        a_successes: u64,
        /// Trials in group A.
        a_trials: u64,
        /// Successes in group B.
        b_successes: u64,
        /// Trials in group B.
        b_trials: u64,
    },
    /// Mann–Whitney U test (two-sided; exact or normal approximation as scipy chooses).
    Mannwhitney {
        /// Sample A, comma-separated.
        #[arg(long, allow_hyphen_values = true)]
        a: String,
        /// Sample B, comma-separated.
        #[arg(long, allow_hyphen_values = true)]
        b: String,
    },
}

/// Runs `nestdex stats …`.
pub fn run(cmd: StatsCommand) -> CliResult<Output> {
    Ok(match cmd {
        StatsCommand::Fisher {
            a_successes,
            a_trials,
            b_successes,
            b_trials,
        } => Output::of(&fisher((a_successes, a_trials), (b_successes, b_trials))?),
        StatsCommand::Mannwhitney { a, b } => Output::of(&mann_whitney(&a, &b)?),
    })
}
