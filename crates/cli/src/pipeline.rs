//! `nestdex pipeline`: every stage of NestDex on the simulator, from one command
//! ([`nestdex_paper::pipeline`]).

use std::path::PathBuf;

use clap::Args;
use nestdex_paper::pipeline::{self, PipelineSpec};
use nestdex_paper::seeds;
use nestdex_sim::platform::SimTasks;

use crate::choices::{PlatformChoice, name};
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
    /// Platform: `sim` or `mujoco` (a build with --features mujoco).
    #[arg(long, value_enum, default_value = "sim")]
    platform: PlatformChoice,
    /// With --platform mujoco: the embedded simulator's run of the same settings (its --out),
    /// whose Q4 and Q5 the report sets beside MuJoCo's (with --seeds: its seed-S directories).
    #[arg(long)]
    beside: Option<PathBuf>,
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
        platform: name(&a.platform),
        beside: a.beside,
    };
    match a.platform {
        #[cfg(feature = "mujoco")]
        PlatformChoice::Mujoco => on(&spec, a.seeds, &nestdex_sim::mujoco::MujocoTasks),
        #[cfg(not(feature = "mujoco"))]
        PlatformChoice::Mujoco => crate::usage(crate::collect::NO_MUJOCO),
        _ => on(&spec, a.seeds, &SimTasks),
    }
}

fn on<T: nestdex_copilot::Tasks>(spec: &PipelineSpec, n: usize, tasks: &T) -> CliResult<Output> {
    Ok(if n == 1 {
        Output::of(&pipeline::run(spec, tasks, &mut InProcess)?)
    } else {
        Output::of(&seeds::run(spec, n, tasks, &mut InProcess)?)
    })
}
