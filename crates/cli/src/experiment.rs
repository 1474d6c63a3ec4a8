//! `nestdex experiment …`: the paper's evaluation (Q1–Q6), the autonomy diagnostics and the
//! report on a pipeline run directory ([`nestdex_paper::experiment`]).

use std::path::PathBuf;

use clap::{Args, Subcommand};
use nestdex_hardware::bench::GraspBench;
use nestdex_paper::experiment::{self, DiagnosticsSpec, Q4Spec, SweepSpec};
use nestdex_paper::layout::Layout;
use nestdex_sim::bench::SimGraspBench;
use nestdex_sim::platform::{SimPlatform, SimTasks};
use nestdex_sim::tasks::ScenePerturbation;

use crate::{CliResult, InProcess, Output};

#[derive(Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Q1: collection success and time per success, copilot vs direct retargeting (20 attempts).
    Q1(RunArgs),
    /// Q1 in each cell of the plan's sweep over the simulated person (after its stages).
    Q1Sweep(RunArgs),
    /// Q2/Q3: outer-policy success over the rollouts (Table III's three rows).
    Q2q3(RunArgs),
    /// Q4: fixed-command replay vs closed loop without / with temporal ensembling on the bottle
    /// grasp: successes, Fisher p, closing-phase P95 jerk, Mann–Whitney p, effort.
    Q4(Q4Args),
    /// Q4's conditions under growing unseen scene perturbations (object moved 0–3 cm, scaled
    /// 0.9–1.2): where each starts to fail (after q4; merged into the report when present).
    Q4Perturbation(SweepArgs),
    /// Q5: one grasp policy on the four objects: distances between final commanded postures.
    Q5(RunArgs),
    /// Q6: skill selection and reuse, leave-one-task-out (the prototype selector beside the
    /// scripted one and the majority floor; with --vlm-url, a vision-language model too).
    Q6(Q6Args),
    /// Why autonomy succeeds or fails: outer policies on their training scenes, at several step
    /// counts, loss curves, open-loop replay (merged into the report when present).
    AutonomyDiagnostics(DiagnosticsArgs),
    /// Q4 and Q5 of a MuJoCo run beside the embedded simulator's run of the same plan, and
    /// the paper's Q4/Q5 findings checked on both (merged into the MuJoCo run's report).
    Platforms(BesideArgs),
    /// Gather the experiments into DIR/report.md and DIR/results.json.
    Report(RunArgs),
}

/// Arguments of `nestdex experiment platforms`.
#[derive(Args, Debug)]
pub struct BesideArgs {
    #[command(flatten)]
    run: RunArgs,
    /// The embedded simulator's run of the same plan (mode, seed and tasks).
    #[arg(long)]
    beside: PathBuf,
}

/// Arguments of `nestdex experiment autonomy-diagnostics`.
#[derive(Args, Debug)]
pub struct DiagnosticsArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Rollouts per measurement.
    #[arg(long, default_value_t = 10)]
    rollouts: usize,
    /// Cut each rollout after this many steps (quick checks; default: the task's step limit).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Leave out the oracle variants (copilot policies retrained with the object placements).
    #[arg(long)]
    no_oracle: bool,
}

/// Arguments of `nestdex experiment q4-perturbation`.
#[derive(Args, Debug)]
pub struct SweepArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Adjudicated trials per condition and perturbation.
    #[arg(long, default_value_t = 10)]
    trials: usize,
}

/// Arguments of `nestdex experiment q6`.
#[derive(Args, Debug)]
pub struct Q6Args {
    #[command(flatten)]
    run: RunArgs,
    /// A vision-language model server that chooses too (in real time).
    #[command(flatten)]
    vlm: crate::choices::VlmArgs,
}

/// A pipeline run directory.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The pipeline's --out directory.
    #[arg(long)]
    run: PathBuf,
    /// Hide the progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `nestdex experiment q4`.
#[derive(Args, Debug)]
pub struct Q4Args {
    #[command(flatten)]
    run: RunArgs,
    /// Adjudicated trials per condition (paper: 10).
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Do not run trials: analyse the datasets already in DIR/experiments/q4/{temporal,first,
    /// replay} (yours, recorded in the nestdex-data format, or an earlier run's).
    #[arg(long)]
    analyse_only: bool,
    /// The grasp skill's T_max (default: the grasp policy's, from DIR/skills.json).
    #[arg(long)]
    t_max: Option<usize>,
}

/// Runs `nestdex experiment …` on the platform the run directory's plan names.
pub fn run(cmd: ExperimentCommand) -> CliResult<Output> {
    use ExperimentCommand as E;
    let dir = match &cmd {
        E::Q1(a) | E::Q1Sweep(a) | E::Q2q3(a) | E::Q5(a) | E::Report(a) => &a.run,
        E::Q4(a) => &a.run.run,
        E::Q4Perturbation(a) => &a.run.run,
        E::Q6(a) => &a.run.run,
        E::AutonomyDiagnostics(a) => &a.run.run,
        // Reads two finished runs' results: no platform needed.
        E::Platforms(a) => return platforms(a),
    };
    match (Layout { root: dir.clone() }).platform()?.as_str() {
        #[cfg(feature = "mujoco")]
        "mujoco" => {
            use nestdex_sim::mujoco::{MujocoGraspBench, MujocoTasks};
            run_on(cmd, &MujocoTasks, &mut MujocoGraspBench)
        }
        #[cfg(not(feature = "mujoco"))]
        "mujoco" => crate::usage(crate::collect::NO_MUJOCO),
        _ => run_on(cmd, &SimTasks, &mut SimGraspBench),
    }
}

fn run_on<T: nestdex_copilot::Tasks, B: GraspBench>(
    cmd: ExperimentCommand,
    tasks: &T,
    bench: &mut B,
) -> CliResult<Output> {
    let stop = || Some(nestdex_paper::interrupt::stop_flag());
    Ok(match cmd {
        ExperimentCommand::Q1(a) => {
            let layout = Layout { root: a.run };
            Output::of(&experiment::q1(&layout, &layout.read_plan()?, tasks)?)
        }
        ExperimentCommand::Q1Sweep(a) => {
            let layout = Layout { root: a.run };
            Output::of(&experiment::q1_sweep(&layout, &layout.read_plan()?, tasks)?)
        }
        ExperimentCommand::Q2q3(a) => {
            let layout = Layout { root: a.run };
            Output::of(&experiment::q2q3(&layout, &layout.read_plan()?)?)
        }
        ExperimentCommand::Q4(a) => Output::of(&experiment::q4(
            &Layout { root: a.run.run },
            &Q4Spec {
                trials: a.trials,
                analyse_only: a.analyse_only,
                t_max: a.t_max,
                quiet: a.run.quiet,
                stop: stop(),
            },
            tasks,
        )?),
        ExperimentCommand::Q4Perturbation(a) => Output::of(&experiment::q4_perturbations(
            &Layout { root: a.run.run },
            &SweepSpec {
                trials: a.trials,
                quiet: a.run.quiet,
                stop: stop(),
            },
            &mut |p, seed| {
                let perturbation = ScenePerturbation {
                    offset_m: p.offset_m,
                    scale: p.scale,
                };
                Ok(SimPlatform::named("bottle-grasp", seed)
                    .map_err(|e| nestdex_paper::Error::Usage(e.to_string()))?
                    .with_perturbation(perturbation))
            },
        )?),
        ExperimentCommand::Q5(a) => Output::of(&experiment::q5(&Layout { root: a.run }, bench)?),
        ExperimentCommand::Q6(a) => Output::of(&experiment::q6(
            &Layout { root: a.run.run },
            a.run.quiet,
            stop(),
            tasks,
            a.vlm.vlm_url.is_some().then(|| a.vlm.config()).as_ref(),
        )?),
        ExperimentCommand::AutonomyDiagnostics(a) => Output::of(&experiment::autonomy_diagnostics(
            &Layout { root: a.run.run },
            &DiagnosticsSpec {
                rollouts: a.rollouts,
                max_steps: a.max_steps,
                oracle: !a.no_oracle,
            },
            &mut InProcess,
            tasks,
        )?),
        ExperimentCommand::Report(a) => {
            Output::of(&experiment::report(&Layout { root: a.run }, tasks)?)
        }
        ExperimentCommand::Platforms(a) => return platforms(&a),
    })
}

/// `nestdex experiment platforms`.
fn platforms(a: &BesideArgs) -> CliResult<Output> {
    Ok(Output::of(&nestdex_paper::beside::platforms(
        &Layout {
            root: a.run.run.clone(),
        },
        &Layout {
            root: a.beside.clone(),
        },
    )?))
}
