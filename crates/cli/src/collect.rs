//! `nestdex collect` (copilot-assisted collection) and `nestdex rollout` (autonomous runs).

use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use nestdex_act::{InnerPolicy, OuterPolicy};
use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, ReplayPolicy, SkillSlot};
use nestdex_copilot::{
    AutoSetup, Autonomous, AutonomousConfig, Copilot, CopilotConfig, DeadlineStats, EpisodeResult,
    Outcome, PairSetup,
};
use nestdex_core::{ActionCodec, Blocking, ChunkPolicy, IdentityCodec, SelectionService, SkillId};
use nestdex_data::{Dataset, DatasetDescription, Episode, META_TASK};
use nestdex_ensemble::{AnyEnsembler, EnsembleMode};
use nestdex_hardware::{CommandGuard, DexterousHand, ErrorKind, FollowerArm, GuardConfig};
use nestdex_hvae::Hvae;
use nestdex_kinematics::robots;
use nestdex_select::{ScriptedSelector, SkillsManifest};
use nestdex_sim::Rng;
use nestdex_sim::human::HumanSkill;
use nestdex_sim::tasks::Diagnosis;
use nestdex_sim::teleop::RetargetedOperator;
use serde_json::json;

use crate::platform::{
    FaultSpec, Faulty, META_FAILURE, META_SCENE_SEED, Platform, PlatformKind, SimPlatform,
    StubPlatform, check_platform,
};
use crate::{CliError, CliResult, Output, fail};

fn err<E: std::fmt::Display>(context: String) -> impl FnOnce(E) -> CliError {
    move |e| CliError(format!("{context}: {e}"))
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
            return fail("--episodes 0: run at least one episode");
        }
        for (flag, v) in [
            ("--arm-step-limit", self.arm_step_limit),
            ("--hand-step-limit", self.hand_step_limit),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return fail(format!(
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

fn guards(
    platform: &impl Platform,
    k: usize,
    hand_limits: &[(f64, f64)],
    arm_start: &[f64],
    hand_start: &[f64],
    c: &RunCommon,
) -> CliResult<(CommandGuard, CommandGuard)> {
    let arm = CommandGuard::new(
        GuardConfig::from_limits(&platform.arm_limits(k), c.arm_step_limit),
        arm_start,
    )
    .map_err(err("arm guard".into()))?;
    let hand = CommandGuard::new(
        GuardConfig::from_limits(hand_limits, c.hand_step_limit),
        hand_start,
    )
    .map_err(err("hand guard".into()))?;
    Ok((arm, hand))
}

/// How one attempt went (the recording itself goes to the dataset, not into memory).
#[derive(Clone, Debug)]
pub(crate) struct Attempt {
    /// How it ended.
    pub outcome: Outcome,
    /// Compute-time accounting.
    pub timing: DeadlineStats,
    /// Simulated (or wall) duration of the recording (s).
    pub duration_s: f64,
    /// Device faults the episode met (the `faults.<kind>` metadata, summed).
    pub faults_met: usize,
    /// Cycles it held after a timeout or an unusable reading.
    pub held_cycles: usize,
    /// What the episode's objects went through, where the platform can tell.
    pub diagnosis: Option<Diagnosis>,
}

impl Attempt {
    fn new(result: &EpisodeResult, rate_hz: f64) -> Self {
        let meta = |k: &str| -> usize {
            result
                .episode
                .metadata
                .get(k)
                .and_then(|v| v.parse().ok())
                .unwrap_or(0)
        };
        let faults_met = nestdex_hardware::ErrorKind::ALL
            .iter()
            .map(|k| meta(&format!("faults.{}", k.name())))
            .sum();
        Attempt {
            outcome: result.outcome.clone(),
            timing: result.timing.clone(),
            duration_s: result.episode.len() as f64 / rate_hz,
            faults_met,
            held_cycles: meta("faults.held_cycles"),
            diagnosis: None,
        }
    }

    /// Takes the platform's diagnosis of the episode just run and records it in `episode`'s
    /// metadata (`failure`, `first_hold_s`, `max_lift_m`, `peak_force_n`).
    fn diagnose<P: Platform + ?Sized>(&mut self, platform: &P, episode: &mut Episode) {
        let Some(d) = platform.diagnosis(self.success()) else {
            return;
        };
        let m = &mut episode.metadata;
        m.insert(
            META_FAILURE.into(),
            d.failure.map_or("none", |f| f.name()).into(),
        );
        if let Some(t) = d.first_hold_s {
            m.insert("first_hold_s".into(), format!("{t:.2}"));
        }
        m.insert("max_lift_m".into(), format!("{:.4}", d.max_lift_m));
        m.insert("peak_force_n".into(), format!("{:.2}", d.peak_force_n));
        self.diagnosis = Some(d);
    }

    /// The failure mode's name, if the platform diagnosed one.
    pub fn failure(&self) -> Option<&'static str> {
        self.diagnosis.as_ref()?.failure.map(|f| f.name())
    }

    /// True when the episode was labelled successful.
    pub fn success(&self) -> bool {
        self.outcome == Outcome::Labelled(true)
    }
}

/// What a set of episodes came to.
pub(crate) struct Summary {
    /// Device faults met, and cycles held, over all attempts.
    faults_met: usize,
    held_cycles: usize,
    episodes: usize,
    successes: usize,
    faults: usize,
    /// Mean duration of the successful episodes (s).
    mean_success_s: Option<f64>,
    total_s: f64,
    p99_step_ms: f64,
    missed: usize,
    /// (episode, reason) of each fault.
    fault_reasons: Vec<(usize, String)>,
    /// Episodes ended by a stop request.
    interrupted: usize,
    /// Failed episodes per diagnosed failure mode.
    failures: std::collections::BTreeMap<&'static str, usize>,
}

impl Summary {
    pub fn new(results: &[Attempt]) -> Self {
        let ok: Vec<f64> = results
            .iter()
            .filter(|a| a.success())
            .map(|a| a.duration_s)
            .collect();
        Summary {
            faults_met: results.iter().map(|a| a.faults_met).sum(),
            held_cycles: results.iter().map(|a| a.held_cycles).sum(),
            episodes: results.len(),
            successes: ok.len(),
            faults: results
                .iter()
                .filter(|a| matches!(a.outcome, Outcome::Fault(_)))
                .count(),
            mean_success_s: (!ok.is_empty()).then(|| ok.iter().sum::<f64>() / ok.len() as f64),
            total_s: results.iter().map(|a| a.duration_s).sum(),
            p99_step_ms: results
                .iter()
                .map(|a| a.timing.p99_s * 1e3)
                .fold(0.0, f64::max),
            missed: results.iter().map(|a| a.timing.missed).sum(),
            fault_reasons: results
                .iter()
                .enumerate()
                .filter_map(|(e, a)| match &a.outcome {
                    Outcome::Fault(f) => Some((e, f.message.clone())),
                    _ => None,
                })
                .collect(),
            interrupted: results
                .iter()
                .filter(|a| a.outcome == Outcome::Interrupted)
                .count(),
            failures: results.iter().filter_map(Attempt::failure).fold(
                std::collections::BTreeMap::new(),
                |mut m, f| {
                    *m.entry(f).or_insert(0) += 1;
                    m
                },
            ),
        }
    }

    pub fn line(&self, what: &str) -> String {
        let mean = self
            .mean_success_s
            .map_or("n/a".to_string(), |m| format!("{m:.2} s"));
        let mut line = format!(
            "{what}: {}/{} successful, {} faults, mean successful episode {mean}, {:.1} s simulated, worst step p99 {:.2} ms, {} missed deadlines",
            self.successes, self.episodes, self.faults, self.total_s, self.p99_step_ms, self.missed
        );
        if self.faults_met > 0 {
            line.push_str(&format!(
                "; {} device faults met, {} cycles held",
                self.faults_met, self.held_cycles
            ));
        }
        if self.interrupted > 0 {
            line.push_str(", interrupted");
        }
        if !self.failures.is_empty() {
            let f: Vec<String> = self
                .failures
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect();
            line.push_str(&format!("; failures: {}", f.join(", ")));
        }
        for (e, reason) in &self.fault_reasons {
            line.push_str(&format!("\n  episode {e} fault: {reason}"));
        }
        line
    }

    pub fn json(&self) -> serde_json::Value {
        json!({ "episodes": self.episodes, "successes": self.successes, "faults": self.faults,
                "mean_success_s": self.mean_success_s, "total_s": self.total_s,
                "p99_step_ms": self.p99_step_ms, "missed_deadlines": self.missed,
                "fault_reasons": self.fault_reasons.iter().map(|(e, r)| json!({"episode": e, "reason": r})).collect::<Vec<_>>(),
                "interrupted": self.interrupted, "device_faults_met": self.faults_met,
                "held_cycles": self.held_cycles, "failures": self.failures })
    }
}

/// Runs `nestdex collect`.
pub fn collect_cmd(a: CollectArgs) -> CliResult<Output> {
    a.common.validate()?;
    if a.until == Some(0) {
        return fail("--until 0: ask for at least one success");
    }
    let faults = a
        .inject_faults
        .as_deref()
        .map(FaultSpec::parse)
        .transpose()?;
    let seed = a.common.seed;
    match (check_platform(&a.common.platform)?, faults) {
        (PlatformKind::Stub, None) => collect_on(StubPlatform::new(&a.common.task, seed)?, a),
        (PlatformKind::Sim, None) => collect_on(SimPlatform::new(&a.common.task, seed)?, a),
        (PlatformKind::Stub, Some(f)) => collect_on(
            Faulty::new(StubPlatform::new(&a.common.task, seed)?, f, seed),
            a,
        ),
        (PlatformKind::Sim, Some(f)) => collect_on(
            Faulty::new(SimPlatform::new(&a.common.task, seed)?, f, seed),
            a,
        ),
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

/// When a collection stops.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StopRule {
    /// At most this many attempts.
    pub attempts: usize,
    /// Stop early once this many succeeded.
    pub successes: Option<usize>,
    /// Stop early once this many were adjudicated (labelled a success or a failure).
    pub adjudicated: Option<usize>,
    /// Stop after an attempt that ended on a fault.
    pub on_fault: bool,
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

/// Runs copilot-style episodes on `platform` until `stop`, handing each recording (labelled
/// with the task) to `on_episode` as soon as it ends. `selector` makes each episode's skill
/// selector from the stage order and the number of pairs.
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
    let rate = platform.description().control_rate_hz;
    let bar = Bar::new(label, stop.attempts, !c.quiet);
    let mut results: Vec<Attempt> = Vec::new();
    for e in 0..stop.attempts {
        if crate::interrupt::requested() {
            break;
        }
        let labelled = results
            .iter()
            .filter(|a| matches!(a.outcome, Outcome::Labelled(_)))
            .count();
        if stop
            .successes
            .is_some_and(|n| results.iter().filter(|a| a.success()).count() >= n)
            || stop.adjudicated.is_some_and(|n| labelled >= n)
        {
            break;
        }
        let mut devices = platform.operator_episode(e as u64)?;
        let mut setups = Vec::new();
        for (k, d) in devices.iter_mut().enumerate() {
            let seed = c
                .seed
                .wrapping_mul(7919)
                .wrapping_add(e as u64 * 31 + k as u64);
            let slots = slots_for(drive, skills, seed)?;
            let executor = ClutchExecutor::new(
                ExecutorConfig::new(ClutchMap::new(0.0, 1.0).map_err(err("clutch map".into()))?),
                slots,
                order[0],
            )
            .map_err(err(format!("pair {k} executor")))?;
            if executor.dof() != d.hand.dof() {
                return fail(format!(
                    "the skills command {} hand joints, the platform's hand has {}",
                    executor.dof(),
                    d.hand.dof()
                ));
            }
            let (arm_q, hand_q) = measured(&mut d.arm, &mut d.hand, k)?;
            let hand_limits = d.hand.limits().to_vec();
            let (arm_guard, hand_guard) = guards(platform, k, &hand_limits, &arm_q, &hand_q, c)?;
            setups.push(PairSetup {
                executor,
                arm_map: if d.arm.dof() == 7 {
                    robots::arm_map()
                } else {
                    robots::identity_map(&robots::arm())
                },
                arm_guard,
                hand_guard,
            });
        }
        let pairs = devices.len();
        let mut pilot = Copilot::new(
            devices,
            setups,
            selector(order, pairs)?,
            CopilotConfig::default(),
        )
        .map_err(err("copilot".into()))?;
        pilot.set_stop(crate::interrupt::stop_flag());
        let max = platform.max_steps();
        let result = pilot.run_episode(max, |step, p| {
            let arms: Vec<_> = p.devices().iter().map(|d| &d.arm).collect();
            let hands: Vec<_> = p.devices().iter().map(|d| &d.hand).collect();
            platform.judge(step, &arms, &hands)
        });
        let mut attempt = Attempt::new(&result, rate);
        let mut episode = result.episode;
        attempt.diagnose(&*platform, &mut episode);
        episode
            .metadata
            .insert(META_TASK.into(), platform.task().to_string());
        episode.metadata.insert(
            META_SCENE_SEED.into(),
            platform.scene_seed(e as u64).to_string(),
        );
        if attempt.outcome == Outcome::Interrupted && episode.is_empty() {
            // Stopped before its first step: nothing was recorded.
            break;
        }
        // A fault before the first step leaves nothing to record; its reason is in the summary.
        if !episode.is_empty() {
            on_episode(e, episode, &attempt)?;
        }
        let faulted = matches!(attempt.outcome, Outcome::Fault(_));
        results.push(attempt);
        bar.episode(results.iter().filter(|a| a.success()).count());
        if faulted && stop.on_fault {
            break;
        }
    }
    Ok(results)
}

fn collect_on<P: Platform>(mut platform: P, a: CollectArgs) -> CliResult<Output> {
    let device = nestdex_nn::parse_device(&a.common.device).map_err(err("device".into()))?;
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
        .map_err(err(format!(
            "skill order ({chosen_by} {}; manifest {})",
            names.join(", "),
            a.skills.display()
        )))?;
    let drive = match a.hand.as_str() {
        "skills" => HandDrive::Skills(parse_ensemble(&a.ensemble)?),
        "operator" => HandDrive::Operator {
            noise: a.hand_noise,
        },
        other => {
            return fail(format!(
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
                      "summary": s.json(), "attempts": attempts }),
    })
}

/// `--ensemble` by name.
pub(crate) fn parse_ensemble(name: &str) -> CliResult<EnsembleMode> {
    match name {
        "temporal" => Ok(EnsembleMode::Temporal {
            m: nestdex_ensemble::DEFAULT_M,
        }),
        "first" => Ok(EnsembleMode::FirstAction),
        other => fail(format!(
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
    match check_platform(&a.common.platform)? {
        PlatformKind::Stub => rollout_on(StubPlatform::new(&a.common.task, a.common.seed)?, a),
        PlatformKind::Sim => {
            let p = SimPlatform::new(&a.common.task, a.common.seed)?
                .with_scene_seeds(a.scene_seeds.clone());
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

fn rollout_on<P: Platform>(mut platform: P, a: RolloutArgs) -> CliResult<Output> {
    let device = nestdex_nn::parse_device(&a.common.device).map_err(err("device".into()))?;
    let mode = parse_ensemble(&a.ensemble)?;
    let description = platform.description();
    let mut ds = match &a.out {
        Some(dir) => Some(open_or_create(dir, description.clone())?),
        None => None,
    };
    let bar = Bar::new("rollout", a.common.episodes, !a.common.quiet);
    let mut results = Vec::new();
    // Loaded once (with its encoder, if any) and handed from episode to episode: the runner
    // resets the policy and the ensembler at the start of each.
    let mut slot = match (&a.policy, &a.replay) {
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
    for e in 0..a.common.episodes {
        if crate::interrupt::requested() {
            break;
        }
        let mut devices = platform.robot_episode(e as u64)?;
        let (policy, latent): (RolloutPolicy, Option<usize>) = match slot.take() {
            Some(p) => {
                let ck = p.checkpoint();
                if devices.len() != ck.model.pairs {
                    return fail(format!(
                        "the policy drives {} pair(s), task '{}' has {}",
                        ck.model.pairs,
                        platform.task(),
                        devices.len()
                    ));
                }
                let l = ck.hand_latent_dim;
                (RolloutPolicy::Outer(Box::new(p)), l)
            }
            None if !replays.is_empty() => {
                let rows = &replays[e];
                let want: usize = devices.iter().map(|d| d.arm.dof() + d.hand.dof()).sum();
                if rows[0].len() != want {
                    return fail(format!(
                        "--replay: episodes hold {}-D commands, the task's pairs take {want}",
                        rows[0].len()
                    ));
                }
                let p = ReplayPolicy::new(rows, 1).map_err(err(format!("replay {e}")))?;
                (RolloutPolicy::Replay(p), None)
            }
            None => {
                return fail("internal: the outer policy was not handed back after an episode");
            }
        };
        if latent.is_some() != a.hvae.is_some() {
            return fail(match latent {
                Some(l) => format!(
                    "the policy predicts {l}-D hand latents: give the H-VAE it was trained with (--hvae DIR)"
                ),
                None => "the policy predicts hand commands, not latents: drop --hvae".into(),
            });
        }
        let mut setups = Vec::new();
        for (k, d) in devices.iter_mut().enumerate() {
            let codec: Box<dyn ActionCodec> = match &a.hvae {
                Some(dir) => Box::new(
                    Hvae::load(dir, &device).map_err(err(format!("H-VAE {}", dir.display())))?,
                ),
                None => Box::new(IdentityCodec::new(d.hand.dof())),
            };
            let (arm_q, hand_q) = measured(&mut d.arm, &mut d.hand, k)?;
            let hand_limits = d.hand.limits().to_vec();
            let (arm_guard, hand_guard) =
                guards(&platform, k, &hand_limits, &arm_q, &hand_q, &a.common)?;
            setups.push(AutoSetup {
                codec,
                arm_guard,
                hand_guard,
            });
        }
        let mode = if a.replay.is_some() {
            EnsembleMode::FirstAction
        } else {
            mode
        };
        let ensembler = mode
            .build(policy.horizon(), policy.action_dim())
            .map_err(err("ensembler".into()))?;
        let mut auto = Autonomous::new(
            devices,
            setups,
            policy,
            ensembler,
            AutonomousConfig::default(),
        )
        .map_err(err("autonomous runner".into()))?;
        auto.set_stop(crate::interrupt::stop_flag());
        let max = a
            .max_steps
            .map_or(platform.max_steps(), |m| m.min(platform.max_steps()));
        let result = auto.run_episode(max, |step, r| {
            let arms: Vec<_> = r.devices().iter().map(|d| &d.arm).collect();
            let hands: Vec<_> = r.devices().iter().map(|d| &d.hand).collect();
            platform.judge(step, &arms, &hands)
        });
        if let RolloutPolicy::Outer(p) = auto.into_policy() {
            slot = Some(*p);
        }
        let mut attempt = Attempt::new(&result, description.control_rate_hz);
        let mut episode = result.episode;
        attempt.diagnose(&platform, &mut episode);
        if attempt.outcome == Outcome::Interrupted && episode.is_empty() {
            break;
        }
        // A fault before the first step leaves nothing to record; its reason is in the summary.
        if let Some(ds) = ds.as_mut().filter(|_| !episode.is_empty()) {
            episode
                .metadata
                .insert(META_TASK.into(), platform.task().to_string());
            episode.metadata.insert(
                META_SCENE_SEED.into(),
                platform.scene_seed(e as u64).to_string(),
            );
            ds.append(&episode)
                .map_err(err("recording a rollout".into()))?;
        }
        results.push(attempt);
        bar.episode(results.iter().filter(|a| a.success()).count());
    }
    drop(bar);
    let s = Summary::new(&results);
    let mut text = s.line("rollout");
    if let Some(dir) = &a.out {
        text.push_str(&format!("\nwrote {}", dir.display()));
    }
    Ok(Output {
        text,
        json: json!({ "task": platform.task(), "policy": a.policy, "hvae": a.hvae, "ensemble": a.ensemble,
                      "summary": s.json(),
                      "attempts": results.iter().enumerate().map(|(e, a)| json!({"scene_seed": platform.scene_seed(e as u64), "success": a.success(), "duration_s": a.duration_s, "diagnosis": a.diagnosis})).collect::<Vec<_>>() }),
    })
}

/// The measured arm and hand postures a pair starts from (the guards' first safe commands).
fn measured(
    arm: &mut impl FollowerArm,
    hand: &mut impl DexterousHand,
    k: usize,
) -> CliResult<(Vec<f64>, Vec<f64>)> {
    let mut a = nestdex_core::JointState::zeros(arm.dof());
    let mut h = nestdex_core::JointState::zeros(hand.dof());
    read_retrying(&format!("pair {k} arm"), &mut a, |s| arm.read_state(s))?;
    read_retrying(&format!("pair {k} hand"), &mut h, |s| hand.read_state(s))?;
    Ok((a.q, h.q))
}

/// One joint-state read that, as the loop's fault policy does, retries a timeout or a
/// non-finite reading (up to 5 more times); any other error fails, naming `what`.
fn read_retrying<E: nestdex_hardware::Error>(
    what: &str,
    state: &mut nestdex_core::JointState,
    mut read: impl FnMut(&mut nestdex_core::JointState) -> Result<(), E>,
) -> CliResult<()> {
    let mut last = String::from("no finite reading");
    for _ in 0..6 {
        match read(state) {
            Ok(()) if state.q.iter().chain(&state.effort).all(|v| v.is_finite()) => {
                return Ok(());
            }
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::Timeout => last = e.to_string(),
            Err(e) => return fail(format!("{what}: {e}")),
        }
    }
    fail(format!("{what}: {last} (6 reads)"))
}
