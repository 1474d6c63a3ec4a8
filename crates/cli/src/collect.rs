//! `nestdex collect` (copilot-assisted collection) and `nestdex rollout` (autonomous runs).

use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use nestdex_act::{InnerPolicy, OuterPolicy};
use nestdex_clutch::{ReplayPolicy, SkillSlot};
use nestdex_copilot::{
    Attempt, AutonomousConfig, CollectDriver, CopilotConfig, Platform, RolloutDriver, RunSpec,
    StepLimits, StopRule, Summary,
};
use nestdex_core::{
    ActionCodec, Blocking, BoxError, ChunkPolicy, IdentityCodec, SelectionService, SkillId,
};
use nestdex_data::{Dataset, DatasetDescription, Episode};
use nestdex_ensemble::{AnyEnsembler, EnsembleMode};
use nestdex_hardware::inject::{FaultSpec, FaultyFactory};
use nestdex_hvae::Hvae;
use nestdex_select::{ScriptedSelector, SkillsManifest};
use nestdex_sim::Rng;
use nestdex_sim::human::HumanSkill;
use nestdex_sim::teleop::RetargetedOperator;
use serde_json::json;

use crate::platform::{self, PlatformKind, check_platform};
use crate::{CliError, CliResult, Output, fail, usage};

fn err<E: std::fmt::Display>(context: String) -> impl FnOnce(E) -> CliError {
    move |e| CliError::Failed(format!("{context}: {e}"))
}

/// Options shared by `collect` and `rollout`.
#[derive(Args, Debug, Clone)]
pub struct RunCommon {
    /// Platform: `sim` (the simulator) or `stub` (the kinematic stub).
    #[arg(long, default_value = "sim")]
    pub(crate) platform: String,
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
    /// Checks the shared arguments, naming the flag: at least one episode, finite positive
    /// per-step limits (an infinite one would switch the guard off).
    pub(crate) fn validate(&self) -> CliResult<()> {
        if self.episodes == 0 {
            return usage("--episodes 0: run at least one episode");
        }
        for (flag, v) in [
            ("--arm-step-limit", self.arm_step_limit),
            ("--hand-step-limit", self.hand_step_limit),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return usage(format!(
                    "{flag} {v}: must be a finite positive angle (rad per step); the guard cannot be switched off"
                ));
            }
        }
        Ok(())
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
    /// What drives the hand: `skills` (the copilot: the manifest's inner policies) or
    /// `operator` (the direct-retargeting baseline: the operator's own noisy hand, retargeted).
    #[arg(long, default_value = "skills")]
    hand: String,
    /// With `--hand operator`: the operator's finger wander (standard deviation, as a
    /// fraction of the closure range).
    #[arg(long, default_value_t = 0.1)]
    hand_noise: f64,
    /// With `--hand skills`: `temporal` (Eq. 2) or `first` (the first action of each chunk).
    #[arg(long, default_value = "temporal")]
    ensemble: String,
    /// Inject device faults, e.g. `timeout=0.01,nan=0.001,stale=0.01,disconnect@step=900`:
    /// rates per device exchange on every device, and pair 0's hand disconnecting at a step.
    /// Drawn from `--seed`.
    #[arg(long)]
    inject_faults: Option<String>,
    /// Stop collecting after an attempt that ended on a fault (default: go on to the next).
    #[arg(long)]
    stop_on_fault: bool,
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
    #[arg(long, default_value = "temporal")]
    ensemble: String,
    /// The DINOv3 checkpoint directory a policy trained with `train-outer --encoder` needs.
    #[arg(long)]
    encoder: Option<PathBuf>,
    /// The encoder's input size (as in training).
    #[arg(long, default_value_t = 256)]
    encoder_size: usize,
    /// Record the rollouts into this dataset directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Instead of a policy: replay the commands a dataset's successful episodes sent (arm and
    /// hand, open loop), episode i on rollout scene i — how much of the task a fixed
    /// trajectory solves on scenes it was not recorded on.
    #[arg(long, conflicts_with_all = ["policy", "hvae", "encoder"])]
    replay: Option<PathBuf>,
    /// Play these scene seeds (e.g. the `scene_seed` metadata of a collection's episodes)
    /// instead of drawing episodes from `--seed`; `--episodes` is then their count.
    #[arg(long, value_delimiter = ',')]
    scene_seeds: Vec<u64>,
    /// End each episode after at most this many steps (default and upper bound: the task's
    /// step limit); for quick checks, not for reported results.
    #[arg(long)]
    max_steps: Option<usize>,
}

/// Episode progress with a success count.
struct Bar(ProgressBar);

impl Bar {
    fn new(what: &str, n: usize, visible: bool) -> Self {
        let bar = ProgressBar::new(n as u64);
        if !visible {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        if let Ok(style) = ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed_precise})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(what.to_string());
        Bar(bar)
    }

    fn episode(&self, successes: usize) {
        self.0.set_message(format!("{successes} successful"));
        self.0.inc(1);
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}

/// Opens `dir` when it holds a dataset with the same pairs and cameras, or creates it.
fn open_or_create(dir: &Path, description: DatasetDescription) -> CliResult<Dataset> {
    if dir.join("dataset.json").exists() {
        let ds = Dataset::open(dir).map_err(err(format!("dataset {}", dir.display())))?;
        let d = ds.description();
        if d.pairs != description.pairs
            || d.cameras != description.cameras
            || d.skills != description.skills
        {
            return fail(format!(
                "dataset {} was recorded with other pairs, cameras or skills ({:?}); choose another --out",
                dir.display(),
                d.skills
            ));
        }
        Ok(ds)
    } else {
        Dataset::create(dir, description)
            .map_err(err(format!("creating dataset {}", dir.display())))
    }
}

/// Runs `nestdex collect`.
pub fn collect_cmd(a: CollectArgs) -> CliResult<Output> {
    a.common.validate()?;
    if a.until == Some(0) {
        return usage("--until 0: ask for at least one success");
    }
    let faults = a
        .inject_faults
        .as_deref()
        .map(FaultSpec::parse)
        .transpose()?;
    let (task, seed) = (a.common.task.as_str(), a.common.seed);
    match (check_platform(&a.common.platform)?, faults) {
        (PlatformKind::Stub, None) => collect_on(platform::stub(task, seed)?, a),
        (PlatformKind::Sim, None) => collect_on(platform::sim(task, seed)?, a),
        (PlatformKind::Stub, Some(f)) => {
            collect_on(FaultyFactory::new(platform::stub(task, seed)?, f, seed), a)
        }
        (PlatformKind::Sim, Some(f)) => {
            collect_on(FaultyFactory::new(platform::sim(task, seed)?, f, seed), a)
        }
    }
}

/// The hand-skill slots of one pair: what runs the hand under the clutch.
pub(crate) type Slot = SkillSlot<Box<dyn ChunkPolicy>, AnyEnsembler>;

/// What drives the hands of a copilot-style episode.
pub(crate) enum HandDrive<'a> {
    /// The manifest's inner policies, their chunks merged by `mode`.
    Skills(EnsembleMode),
    /// Fixed-command replay of one trajectory (row k: the command at execution index k) under
    /// the manifest's first skill's spec, each chunk's first action executed.
    Replay(&'a [Vec<f64>]),
    /// The operator's own hand retargeted onto the robot hand (the direct-teleoperation
    /// baseline), with finger wander `noise`; the manifest's skill specs set the closure pace.
    Operator {
        /// Finger wander (fraction of the closure range).
        noise: f64,
    },
}

/// The manifest's inner policies, loaded from their checkpoints (once per pair and episode:
/// each pair's executor owns its policies).
pub(crate) struct Skills<'a> {
    /// The manifest.
    pub manifest: &'a SkillsManifest,
    /// Where the policies run.
    pub device: candle_core::Device,
}

impl Skills<'_> {
    fn load(&self, i: usize) -> CliResult<InnerPolicy> {
        let s = &self.manifest.skills[i];
        InnerPolicy::load(&s.checkpoint, &self.device).map_err(err(format!(
            "skill '{}' checkpoint {}",
            s.name,
            s.checkpoint.display()
        )))
    }
}

fn slots_for(drive: &HandDrive<'_>, skills: &Skills<'_>, seed: u64) -> CliResult<Vec<Slot>> {
    let mut slots = Vec::new();
    for (i, s) in skills.manifest.skills.iter().enumerate() {
        let policy = skills.load(i)?;
        let mut spec = policy.skill().clone();
        spec.description = s.description.clone();
        let (h, dof) = (spec.chunk_horizon, spec.dof());
        let named = |what: &str| err(format!("skill '{}' {what}", s.name));
        let (policy, ensembler): (Box<dyn ChunkPolicy>, AnyEnsembler) = match drive {
            HandDrive::Skills(mode) => (
                Box::new(policy),
                mode.build(h, dof).map_err(named("ensembler"))?,
            ),
            HandDrive::Replay(rows) => (
                Box::new(ReplayPolicy::new(rows, h).map_err(named("replay"))?),
                EnsembleMode::FirstAction
                    .build(h, dof)
                    .map_err(named("ensembler"))?,
            ),
            HandDrive::Operator { noise } => {
                let skill = HumanSkill::ALL
                    .into_iter()
                    .find(|k| k.name() == s.name)
                    .unwrap_or(HumanSkill::Grasp);
                let size = Rng::stream(seed, 0x512E + i as u64).range(0.9, 1.1);
                let op = RetargetedOperator::new(skill, size, *noise, seed, spec.t_max, h)
                    .map_err(named("operator hand"))?;
                (
                    Box::new(op),
                    EnsembleMode::FirstAction
                        .build(h, dof)
                        .map_err(named("ensembler"))?,
                )
            }
        };
        slots.push(SkillSlot {
            spec,
            policy,
            ensembler,
        });
    }
    Ok(slots)
}

/// The scripted selector's choices for `pairs` pairs: the stage order for each pair in turn
/// (every pair selects at start-up and after each full release), then the last skill again.
pub(crate) fn scripted_choices(order: &[SkillId], pairs: usize) -> Box<dyn SelectionService> {
    let mut choices: Vec<SkillId> = order
        .iter()
        .flat_map(|id| std::iter::repeat_n(*id, pairs))
        .collect();
    choices.extend(std::iter::repeat_n(
        *order.last().unwrap_or(&SkillId(0)),
        8 * pairs,
    ));
    Box::new(Blocking::new(ScriptedSelector::new(choices)))
}

/// Makes an episode's skill selector from the stage order and the number of pairs.
pub(crate) type MakeSelector<'a> =
    dyn FnMut(&[SkillId], usize) -> CliResult<Box<dyn SelectionService>> + 'a;

/// What a copilot run of the command line hands the library's loop: the hand drive's slots,
/// the selector and where each recording goes.
struct Driver<'a, 'b> {
    skills: &'a Skills<'a>,
    drive: &'a HandDrive<'a>,
    selector: &'a mut MakeSelector<'b>,
    on_episode: &'a mut dyn FnMut(usize, Episode, &Attempt) -> CliResult<()>,
    bar: Bar,
    successes: usize,
}

impl CollectDriver for Driver<'_, '_> {
    fn slots(&mut self, _episode: usize, _pair: usize, seed: u64) -> Result<Vec<Slot>, BoxError> {
        Ok(slots_for(self.drive, self.skills, seed)?)
    }
    fn selector(
        &mut self,
        order: &[SkillId],
        pairs: usize,
    ) -> Result<Box<dyn SelectionService>, BoxError> {
        Ok((self.selector)(order, pairs)?)
    }
    fn episode(
        &mut self,
        e: usize,
        recording: Option<Episode>,
        attempt: &Attempt,
    ) -> Result<(), BoxError> {
        if let Some(ep) = recording {
            (self.on_episode)(e, ep, attempt)?;
        }
        self.successes += usize::from(attempt.success());
        self.bar.episode(self.successes);
        Ok(())
    }
}

/// The library's run settings from the command line's.
fn run_spec(c: &RunCommon, stop: StopRule) -> RunSpec {
    RunSpec {
        seed: c.seed,
        step_limits: StepLimits {
            arm: c.arm_step_limit,
            hand: c.hand_step_limit,
        },
        stop: Some(stop),
        stop_flag: Some(crate::interrupt::stop_flag()),
        max_steps: None,
    }
}

/// Runs copilot-style episodes on `platform` until `stop`
/// ([`nestdex_copilot::run_copilot`]), handing each recording (labelled with the task) to
/// `on_episode` as soon as it ends. `selector` makes each episode's skill selector from the
/// stage order and the number of pairs.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_copilot<P: Platform>(
    platform: &mut P,
    c: &RunCommon,
    skills: &Skills<'_>,
    drive: &HandDrive<'_>,
    order: &[SkillId],
    selector: &mut MakeSelector<'_>,
    stop: StopRule,
    label: &str,
    on_episode: &mut dyn FnMut(usize, Episode, &Attempt) -> CliResult<()>,
) -> CliResult<Vec<Attempt>> {
    let mut driver = Driver {
        skills,
        drive,
        selector,
        on_episode,
        bar: Bar::new(label, stop.attempts, !c.quiet),
        successes: 0,
    };
    nestdex_copilot::run_copilot(
        platform,
        &run_spec(c, stop),
        order,
        &CopilotConfig::default(),
        &mut driver,
    )
    .map_err(run_error)
}

/// A stopped run as a command-line error: the driver's own error keeps its kind (a refused
/// argument stays one), anything else is the library's typed error.
fn run_error(e: nestdex_copilot::RunError) -> CliError {
    match e {
        nestdex_copilot::RunError::Driver(inner) => match inner.downcast::<CliError>() {
            Ok(cli) => *cli,
            Err(other) => CliError::Failed(other.to_string()),
        },
        other => CliError::Run(other),
    }
}

fn collect_on<P: Platform>(mut platform: P, a: CollectArgs) -> CliResult<Output> {
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| CliError::Usage(format!("--device: {e}")))?;
    let manifest = SkillsManifest::load(&a.skills)
        .map_err(err(format!("skills manifest {}", a.skills.display())))?;
    let names: Vec<String> = if a.select.is_empty() {
        platform
            .skill_order()
            .unwrap_or_else(|| manifest.skills.iter().map(|s| s.name.clone()).collect())
    } else {
        a.select.clone()
    };
    let chosen_by = if a.select.is_empty() {
        format!("task {} uses", platform.task())
    } else {
        "--select names".to_string()
    };
    let order: Vec<SkillId> = names
        .iter()
        .map(|s| manifest.id(s))
        .collect::<Result<_, _>>()
        .map_err(|e| {
            let msg = format!(
                "skill order ({chosen_by} {}; manifest {}): {e}",
                names.join(", "),
                a.skills.display()
            );
            // Naming a skill the manifest lacks is a refused argument; a manifest that lacks
            // the task's skill is a bad file.
            if a.select.is_empty() {
                CliError::Failed(msg)
            } else {
                CliError::Usage(msg)
            }
        })?;
    let drive = match a.hand.as_str() {
        "skills" => HandDrive::Skills(parse_ensemble(&a.ensemble)?),
        "operator" => HandDrive::Operator {
            noise: a.hand_noise,
        },
        other => {
            return usage(format!(
                "unknown --hand '{other}' (known: skills, operator)"
            ));
        }
    };
    let skills = Skills {
        manifest: &manifest,
        device,
    };
    let mut description = platform.description();
    description.skills = manifest.skills.iter().map(|s| s.name.clone()).collect();
    let mut ds = open_or_create(&a.out, description.clone())?;
    let out = a.out.display().to_string();
    let stop = StopRule {
        attempts: a.common.episodes,
        successes: a.until,
        adjudicated: None,
        on_fault: a.stop_on_fault,
    };
    let results = run_copilot(
        &mut platform,
        &a.common,
        &skills,
        &drive,
        &order,
        &mut |order, pairs| Ok(scripted_choices(order, pairs)),
        stop,
        "collect",
        &mut |e, episode, _| {
            ds.append(&episode)
                .map(|_| ())
                .map_err(err(format!("recording episode {e} into {out}")))
        },
    )?;
    let s = Summary::new(&results);
    let attempts: Vec<serde_json::Value> = results
        .iter()
        .map(|a| json!({"success": a.success(), "duration_s": a.duration_s}))
        .collect();
    Ok(Output {
        text: format!("{}\nwrote {}", s.line("collect"), a.out.display()),
        json: json!({ "task": platform.task(), "out": a.out, "hand": a.hand,
                      "summary": s, "attempts": attempts }),
    })
}

/// `--ensemble` by name.
pub(crate) fn parse_ensemble(name: &str) -> CliResult<EnsembleMode> {
    match name {
        "temporal" => Ok(EnsembleMode::Temporal {
            m: nestdex_ensemble::DEFAULT_M,
        }),
        "first" => Ok(EnsembleMode::FirstAction),
        other => usage(format!(
            "unknown --ensemble '{other}' (known: temporal, first)"
        )),
    }
}

/// Runs `nestdex rollout`.
pub fn rollout_cmd(mut a: RolloutArgs) -> CliResult<Output> {
    if !a.scene_seeds.is_empty() {
        a.common.episodes = a.scene_seeds.len();
    }
    a.common.validate()?;
    let (task, seed) = (a.common.task.as_str(), a.common.seed);
    match check_platform(&a.common.platform)? {
        PlatformKind::Stub => rollout_on(platform::stub(task, seed)?, a),
        PlatformKind::Sim => {
            let p = platform::sim(task, seed)?.with_scene_seeds(a.scene_seeds.clone());
            rollout_on(p, a)
        }
    }
}

/// What a rollout runs: an outer policy, or an open-loop replay of recorded commands.
enum RolloutPolicy {
    Outer(Box<OuterPolicy>),
    Replay(ReplayPolicy),
}

impl ChunkPolicy for RolloutPolicy {
    fn horizon(&self) -> usize {
        match self {
            RolloutPolicy::Outer(p) => p.horizon(),
            RolloutPolicy::Replay(p) => p.horizon(),
        }
    }
    fn action_dim(&self) -> usize {
        match self {
            RolloutPolicy::Outer(p) => p.action_dim(),
            RolloutPolicy::Replay(p) => p.action_dim(),
        }
    }
    fn predict(
        &mut self,
        obs: &nestdex_core::Observation<'_>,
        out: &mut nestdex_core::ActionChunk,
    ) -> nestdex_core::Result<()> {
        match self {
            RolloutPolicy::Outer(p) => p.predict(obs, out),
            RolloutPolicy::Replay(p) => p.predict(obs, out),
        }
    }
    fn reset(&mut self) {
        match self {
            RolloutPolicy::Outer(p) => p.reset(),
            RolloutPolicy::Replay(p) => p.reset(),
        }
    }
}

/// The sent commands of `ep` as replay rows (per pair: arm, hand), the first row doubled so
/// that the chunk made at step k starts with the command recorded at step k.
fn command_rows(ep: &Episode, i: usize) -> CliResult<Vec<Vec<f64>>> {
    let mut rows = Vec::with_capacity(ep.len() + 1);
    for t in 0..ep.len() {
        let mut row = Vec::new();
        for (k, p) in ep.pairs.iter().enumerate() {
            let (Some(arm), Some(hand)) = (&p.arm_command, &p.hand_command) else {
                return fail(format!(
                    "replay episode {i}: pair {k} has no arm or hand commands"
                ));
            };
            row.extend_from_slice(arm.row(t));
            row.extend_from_slice(hand.row(t));
        }
        if t == 0 {
            rows.push(row.clone());
        }
        rows.push(row);
    }
    Ok(rows)
}

/// What `nestdex rollout` hands the library's loop: the policy (loaded once and handed back
/// after each rollout) or the replays, the codecs, and the dataset the rollouts go to.
struct Roller<'a> {
    a: &'a RolloutArgs,
    task: String,
    device: candle_core::Device,
    mode: EnsembleMode,
    slot: Option<OuterPolicy>,
    replays: Vec<Vec<Vec<f64>>>,
    ds: Option<Dataset>,
    bar: Bar,
    successes: usize,
}

impl RolloutDriver for Roller<'_> {
    type Policy = RolloutPolicy;

    fn policy(
        &mut self,
        e: usize,
        pairs: &[(usize, usize)],
    ) -> Result<(RolloutPolicy, EnsembleMode), BoxError> {
        let (policy, latent, mode) = match self.slot.take() {
            Some(p) => {
                let ck = p.checkpoint();
                if pairs.len() != ck.model.pairs {
                    return Err(Box::new(CliError::Failed(format!(
                        "the policy drives {} pair(s), task '{}' has {}",
                        ck.model.pairs,
                        self.task,
                        pairs.len()
                    ))));
                }
                let l = ck.hand_latent_dim;
                (RolloutPolicy::Outer(Box::new(p)), l, self.mode)
            }
            None if !self.replays.is_empty() => {
                let rows = &self.replays[e];
                let want: usize = pairs.iter().map(|(a, h)| a + h).sum();
                if rows[0].len() != want {
                    return Err(Box::new(CliError::Failed(format!(
                        "--replay: episodes hold {}-D commands, the task's pairs take {want}",
                        rows[0].len()
                    ))));
                }
                let p = ReplayPolicy::new(rows, 1).map_err(err(format!("replay {e}")))?;
                (RolloutPolicy::Replay(p), None, EnsembleMode::FirstAction)
            }
            None => {
                return Err(Box::new(CliError::Failed(
                    "internal: the outer policy was not handed back after an episode".into(),
                )));
            }
        };
        if latent.is_some() != self.a.hvae.is_some() {
            return Err(Box::new(CliError::Usage(match latent {
                Some(l) => format!(
                    "the policy predicts {l}-D hand latents: give the H-VAE it was trained with (--hvae DIR)"
                ),
                None => "the policy predicts hand commands, not latents: drop --hvae".into(),
            })));
        }
        Ok((policy, mode))
    }

    fn codec(&mut self, _pair: usize, hand_dof: usize) -> Result<Box<dyn ActionCodec>, BoxError> {
        Ok(match &self.a.hvae {
            Some(dir) => Box::new(
                Hvae::load(dir, &self.device).map_err(err(format!("H-VAE {}", dir.display())))?,
            ),
            None => Box::new(IdentityCodec::new(hand_dof)),
        })
    }

    fn give_back(&mut self, policy: RolloutPolicy) {
        if let RolloutPolicy::Outer(p) = policy {
            self.slot = Some(*p);
        }
    }

    fn episode(
        &mut self,
        _e: usize,
        recording: Option<Episode>,
        attempt: &Attempt,
    ) -> Result<(), BoxError> {
        if let (Some(ds), Some(ep)) = (self.ds.as_mut(), recording) {
            ds.append(&ep).map_err(err("recording a rollout".into()))?;
        }
        self.successes += usize::from(attempt.success());
        self.bar.episode(self.successes);
        Ok(())
    }
}

fn rollout_on<P: Platform>(mut platform: P, a: RolloutArgs) -> CliResult<Output> {
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| CliError::Usage(format!("--device: {e}")))?;
    let mode = parse_ensemble(&a.ensemble)?;
    let description = platform.description();
    let ds = match &a.out {
        Some(dir) => Some(open_or_create(dir, description.clone())?),
        None => None,
    };
    // Loaded once (with its encoder, if any) and handed from episode to episode: the runner
    // resets the policy and the ensembler at the start of each.
    let slot = match (&a.policy, &a.replay) {
        (Some(policy), None) => Some(
            match &a.encoder {
                None => OuterPolicy::load(policy, &device),
                Some(dir) => OuterPolicy::load_with_encoder(
                    policy,
                    &device,
                    Box::new(crate::learn::load_encoder(dir, a.encoder_size)?),
                ),
            }
            .map_err(err(format!("outer policy {}", policy.display())))?,
        ),
        _ => None,
    };
    let replays: Vec<Vec<Vec<f64>>> = match &a.replay {
        Some(dir) => {
            let ds = Dataset::open(dir).map_err(err(format!("dataset {}", dir.display())))?;
            let eps = ds
                .load_all()
                .map_err(err(format!("dataset {}", dir.display())))?;
            let ok: Vec<&Episode> = eps.iter().filter(|e| e.success != Some(false)).collect();
            if ok.len() < a.common.episodes {
                return fail(format!(
                    "--replay {}: {} successful episodes for {} rollouts",
                    dir.display(),
                    ok.len(),
                    a.common.episodes
                ));
            }
            ok.iter()
                .enumerate()
                .map(|(i, e)| command_rows(e, i))
                .collect::<CliResult<_>>()?
        }
        None => Vec::new(),
    };
    let mut roller = Roller {
        a: &a,
        task: platform.task().to_string(),
        device,
        mode,
        slot,
        replays,
        ds,
        bar: Bar::new("rollout", a.common.episodes, !a.common.quiet),
        successes: 0,
    };
    let spec = RunSpec {
        max_steps: a.max_steps,
        ..run_spec(&a.common, StopRule::attempts(a.common.episodes))
    };
    let results = nestdex_copilot::run_rollouts(
        &mut platform,
        &spec,
        &AutonomousConfig::default(),
        &mut roller,
    )
    .map_err(run_error)?;
    drop(roller);
    let s = Summary::new(&results);
    let mut text = s.line("rollout");
    if let Some(dir) = &a.out {
        text.push_str(&format!("\nwrote {}", dir.display()));
    }
    Ok(Output {
        text,
        json: json!({ "task": platform.task(), "policy": a.policy, "hvae": a.hvae, "ensemble": a.ensemble,
                      "summary": s,
                      "attempts": results.iter().map(|a| json!({"scene_seed": a.scene_seed, "success": a.success(), "duration_s": a.duration_s, "diagnosis": a.diagnosis})).collect::<Vec<_>>() }),
    })
}
