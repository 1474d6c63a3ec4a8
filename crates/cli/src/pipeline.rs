//! `nestdex pipeline`: every stage of NestDex on the simulator, from one command
//! ([`nestdex_paper::pipeline`]).

use std::path::PathBuf;

use clap::Args;
use nestdex_paper::pipeline::{self, PipelineSpec};
use nestdex_paper::seeds;
use nestdex_sim::platform::SimTasks;

use crate::{CliResult, InProcess, Output};

/// Arguments of `nestdex pipeline`.
#[derive(Args, Debug)]
pub struct PipelineArgs {
    /// Output: datasets, checkpoints, plots, report.md, results.json (same settings: resumed).
    #[arg(long, default_value = "nestdex-run")]
    out: PathBuf,
    /// Tiny sizes: a few minutes, for a first look and the tests.
    #[arg(long)]
    quick: bool,
    /// Every task (bottle grasp, pick and place, two-stage, bimanual lift), and Q1's sweep on each.
    #[arg(long)]
    full: bool,
    /// Only these tasks (comma-separated) at the plan's sizes, each with its --full stages.
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Seed of the demonstrations, the scenes and the training.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Delete an earlier run in --out first instead of resuming it.
    #[arg(long)]
    fresh: bool,
    /// Hide the progress bars (stage lines are still printed).
    #[arg(long)]
    quiet: bool,
    /// Run the plan for seeds --seed, --seed + 1, … in OUT/seed-S/; medians in OUT/seeds.md.
    #[arg(long, default_value_t = 1)]
    seeds: usize,
}

/// Runs `nestdex pipeline`.
pub fn run(a: PipelineArgs) -> CliResult<Output> {
    let spec = PipelineSpec {
        out: a.out,
        quick: a.quick,
        full: a.full,
        tasks: a.tasks,
        seed: a.seed,
        fresh: a.fresh,
        quiet: a.quiet,
        stop: Some(nestdex_paper::interrupt::stop_flag()),
    };
    Ok(if a.seeds == 1 {
        Output::of(&pipeline::run(&spec, &SimTasks, &mut InProcess)?)
    } else {
        Output::of(&seeds::run(&spec, a.seeds, &SimTasks, &mut InProcess)?)
    })
}
