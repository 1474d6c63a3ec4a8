//! `nestdex stats …`: the paper's two-sided tests.

use clap::Subcommand;
use nestdex_eval::{fisher_exact, mann_whitney_u};
use serde_json::json;

use crate::{CliError, CliResult, Output, usage};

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

fn parse_sample(name: &str, s: &str) -> CliResult<Vec<f64>> {
    let mut out = Vec::new();
    for (i, cell) in s.split(',').map(str::trim).enumerate() {
        if cell.is_empty() {
            if s.trim().is_empty() {
                return usage(format!("sample {name} is empty"));
            }
            return usage(format!("sample {name}: value {} is empty", i + 1));
        }
        let v: f64 = cell.parse().map_err(|_| {
            CliError::Usage(format!(
                "sample {name}: value {} ('{cell}') is not a number",
                i + 1
            ))
        })?;
        if !v.is_finite() {
            return usage(format!(
                "sample {name}: value {} ({cell}) is not finite",
                i + 1
            ));
        }
        out.push(v);
    }
    Ok(out)
}

/// Runs a `stats` subcommand.
pub fn run(cmd: StatsCommand) -> CliResult<Output> {
    match cmd {
        StatsCommand::Fisher {
            a_successes,
            a_trials,
            b_successes,
            b_trials,
        } => {
            let p = fisher_exact(a_successes, a_trials, b_successes, b_trials)
                .map_err(|e| CliError::Usage(e.to_string()))?;
            Ok(Output {
                text: format!(
                    "Fisher's exact test, two-sided: A {a_successes}/{a_trials} vs B {b_successes}/{b_trials}\np = {p}"
                ),
                json: json!({ "p": p }),
            })
        }
        StatsCommand::Mannwhitney { a, b } => {
            let a = parse_sample("A", &a)?;
            let b = parse_sample("B", &b)?;
            let r = mann_whitney_u(&a, &b).map_err(|e| CliError::Usage(e.to_string()))?;
            let method = format!("{:?}", r.method).to_lowercase();
            Ok(Output {
                text: format!(
                    "Mann–Whitney U test, two-sided ({method}{}): n_A = {}, n_B = {}\nU = {}\np = {}",
                    if r.ties { ", ties corrected" } else { "" },
                    a.len(),
                    b.len(),
                    r.u1,
                    r.p
                ),
                json: json!({ "u": r.u1, "p": r.p, "method": method }),
            })
        }
    }
}
