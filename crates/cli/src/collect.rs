//! `nestdex collect` (copilot-assisted collection) and `nestdex rollout` (autonomous runs):
//! arguments, the platform chosen by name, and [`nestdex_paper::drive::collect`] /
//! [`nestdex_paper::rollout::roll_out`].

use std::path::PathBuf;

use clap::Args;

use crate::choices::{
    EnsembleChoice, HandChoice, HumanArgs, PlatformChoice, SelectorChoice, VlmArgs, name,
};
use nestdex_paper::drive::{CollectSpec, RunOptions, SelectorSpec};
use nestdex_paper::platforms::{self as platform, PlatformJob, PlatformKind, check_platform};
use nestdex_paper::rollout::RolloutSpec;
#[cfg(feature = "mujoco")]
use nestdex_sim::mujoco::MujocoPlatform;
use nestdex_sim::platform::SimPlatform;

use crate::{CliResult, Output, usage};

/// Options shared by `collect` and `rollout`.
#[derive(Args, Debug, Clone)]
pub struct RunCommon {
    /// Platform: `sim` (the simulator), `mujoco` (its tasks on MuJoCo) or `stub` (kinematic).
    #[arg(long, value_enum, default_value = "sim")]
    pub(crate) platform: PlatformChoice,
    /// Task name (sim: bottle-grasp, pick-place, two-stage, bimanual-lift; stub: reach).
    #[arg(long)]
    pub(crate) task: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 1)]
    pub(crate) episodes: usize,
    /// Seed of the scenes.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Largest arm command change per step (rad).
    #[arg(long, default_value_t = 0.05)]
    pub(crate) arm_step_limit: f64,
    /// Largest hand command change per step (rad).
    #[arg(long, default_value_t = 0.1)]
    pub(crate) hand_step_limit: f64,
    /// cpu, or cuda / cuda:N (built with --features cuda).
    #[arg(long, default_value = "cpu")]
    pub(crate) device: String,
    /// Hide the progress bar.
    #[arg(long)]
    pub(crate) quiet: bool,
}

impl RunCommon {
    /// The library's run settings.
    pub(crate) fn options(&self) -> RunOptions {
        RunOptions {
            task: self.task.clone(),
            episodes: self.episodes,
            seed: self.seed,
            arm_step_limit: self.arm_step_limit,
            hand_step_limit: self.hand_step_limit,
            device: self.device.clone(),
            quiet: self.quiet,
            stop: Some(nestdex_paper::interrupt::stop_flag()),
        }
    }
}

/// Arguments of `nestdex collect`.
#[derive(Args, Debug)]
pub struct CollectArgs {
    #[command(flatten)]
    common: RunCommon,
    /// Skills manifest (JSON or YAML: name, description, checkpoint of each skill).
    #[arg(long)]
    skills: PathBuf,
    /// Skills the scripted selector picks, in order (default: the manifest's order).
    #[arg(long, value_delimiter = ',')]
    select: Vec<String>,
    /// Output dataset directory (created, or appended to when it exists).
    #[arg(long)]
    out: PathBuf,
    /// Stop once this many attempts succeeded (`--episodes` stays the cap).
    #[arg(long)]
    until: Option<usize>,
    /// What drives the hand: `skills` (the copilot) or `operator` (direct retargeting).
    #[arg(long, value_enum, default_value = "skills")]
    hand: HandChoice,
    /// With `--hand operator`: the operator's hand.
    #[command(flatten)]
    human: HumanArgs,
    /// With `--hand skills`: `temporal` (Eq. 2) or `first` (the first action of each chunk).
    #[arg(long, value_enum, default_value = "temporal")]
    ensemble: EnsembleChoice,
    /// Inject device faults, e.g. `timeout=0.01,nan=0.001,stale=0.01,disconnect@step=900` (rates
    /// per device exchange; pair 0's hand disconnecting at a step), drawn from `--seed`.
    #[arg(long)]
    inject_faults: Option<String>,
    /// Stop collecting after an attempt that ended on a fault (default: go on to the next).
    #[arg(long)]
    stop_on_fault: bool,
    /// Who picks the skill at start-up and after each full release.
    #[arg(long, value_enum, default_value = "scripted")]
    selector: SelectorChoice,
    /// With `--selector prototype`: a collection whose successes' selection frames are used.
    #[arg(long, required_if_eq("selector", "prototype"))]
    prototypes: Option<PathBuf>,
    /// With `--selector vlm`: the server.
    #[command(flatten)]
    vlm: VlmArgs,
}

/// Arguments of `nestdex rollout`.
#[derive(Args, Debug)]
pub struct RolloutArgs {
    #[command(flatten)]
    common: RunCommon,
    /// Outer policy checkpoint directory.
    #[arg(long, required_unless_present = "replay")]
    policy: Option<PathBuf>,
    /// H-VAE directory, when the policy predicts hand latents.
    #[arg(long)]
    hvae: Option<PathBuf>,
    /// `temporal` (Eq. 2) or `first` (the first action of the latest chunk).
    #[arg(long, value_enum, default_value = "temporal")]
    ensemble: EnsembleChoice,
    /// The DINOv3 checkpoint directory a policy trained with `train-outer --encoder` needs.
    #[arg(long)]
    encoder: Option<PathBuf>,
    /// The encoder's input size (as in training).
    #[arg(long, default_value_t = 256)]
    encoder_size: usize,
    /// Record the rollouts into this dataset directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Instead of a policy: replay the arm and hand commands of a dataset's successful
    /// episodes open loop, episode i on rollout scene i (what a fixed trajectory solves).
    #[arg(long, conflicts_with_all = ["policy", "hvae", "encoder"])]
    replay: Option<PathBuf>,
    /// Play these scene seeds (e.g. the `scene_seed` metadata of a collection's episodes)
    /// instead of drawing episodes from `--seed`; `--episodes` is then their count.
    #[arg(long, value_delimiter = ',')]
    scene_seeds: Vec<u64>,
    /// End each episode after at most this many steps (≤ the task's limit; quick checks only).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Inject device faults as `collect --inject-faults` does (the arm, hand and camera).
    #[arg(long)]
    inject_faults: Option<String>,
}

/// Runs `nestdex collect`.
pub fn collect_cmd(a: CollectArgs) -> CliResult<Output> {
    a.common.options().validate()?;
    if a.until == Some(0) {
        return usage("--until 0: ask for at least one success");
    }
    let faults = a.inject_faults.as_deref();
    Ok(Output::of(&on_platform(&a.common, faults, &[], a.spec())?))
}

#[cfg(not(feature = "mujoco"))]
pub(crate) const NO_MUJOCO: &str = "--platform mujoco: this nestdex was built without MuJoCo (cargo build --features mujoco; docs/simulator.md)";

/// Runs `job` on the platform `common` names (its scenes `scene_seeds` when given), behind
/// the fault injector when `inject` asks for faults.
fn on_platform<J: PlatformJob>(
    common: &RunCommon,
    inject: Option<&str>,
    scene_seeds: &[u64],
    job: J,
) -> CliResult<J::Out> {
    let (task, seed) = (common.task.as_str(), common.seed);
    let sim = || -> CliResult<_> {
        Ok(SimPlatform::named(task, seed)?.with_scene_seeds(scene_seeds.to_vec()))
    };
    Ok(match check_platform(&name(&common.platform))? {
        PlatformKind::Stub => job.run_with_faults(platform::stub(task, seed)?, inject, seed),
        PlatformKind::Sim => job.run_with_faults(sim()?, inject, seed),
        #[cfg(feature = "mujoco")]
        PlatformKind::Mujoco => {
            let mj = MujocoPlatform::named(task, seed)?.with_scene_seeds(scene_seeds.to_vec());
            job.run_with_faults(mj, inject, seed)
        }
        #[cfg(not(feature = "mujoco"))]
        PlatformKind::Mujoco => return usage(NO_MUJOCO),
    }?)
}

/// Runs `nestdex rollout`.
pub fn rollout_cmd(mut a: RolloutArgs) -> CliResult<Output> {
    if !a.scene_seeds.is_empty() {
        a.common.episodes = a.scene_seeds.len();
    }
    a.common.options().validate()?;
    let faults = a.inject_faults.as_deref();
    Ok(Output::of(&on_platform(
        &a.common,
        faults,
        &a.scene_seeds,
        a.spec(),
    )?))
}

impl CollectArgs {
    /// The library's collection spec.
    fn spec(&self) -> CollectSpec {
        CollectSpec {
            common: self.common.options(),
            skills: self.skills.clone(),
            select: self.select.clone(),
            out: self.out.clone(),
            until: self.until,
            hand: name(&self.hand),
            operator: self.human.model(),
            ensemble: name(&self.ensemble),
            stop_on_fault: self.stop_on_fault,
            selector: match self.selector {
                SelectorChoice::Scripted => SelectorSpec::Scripted,
                SelectorChoice::Prototype => SelectorSpec::Prototype {
                    examples: self.prototypes.clone().unwrap_or_default(),
                },
                SelectorChoice::Vlm => SelectorSpec::Vlm(self.vlm.config()),
            },
        }
    }
}

impl RolloutArgs {
    /// The library's rollout spec.
    fn spec(&self) -> RolloutSpec {
        RolloutSpec {
            common: self.common.options(),
            policy: self.policy.clone(),
            hvae: self.hvae.clone(),
            ensemble: name(&self.ensemble),
            encoder: self.encoder.clone(),
            encoder_size: self.encoder_size,
            out: self.out.clone(),
            replay: self.replay.clone(),
            max_steps: self.max_steps,
        }
    }
}
