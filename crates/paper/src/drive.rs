//! Copilot-style runs on any [`Platform`]: what drives the hands (the manifest's inner
//! policies, a fixed-command replay, or the retargeted operator of the baseline), the skill
//! selector, the progress bar, and [`collect`] (`nestdex collect`) over
//! [`nestdex_copilot::run_copilot`].

pub use nestdex_copilot::OperatorModel;
use std::path::{Path, PathBuf};

use nestdex_act::InnerPolicy;
use nestdex_clutch::{ReplayPolicy, SkillSlot};
use nestdex_copilot::{
    Attempt, CollectDriver, CopilotConfig, OperatorHand, OperatorHands, OperatorIntent, Platform,
    RunSpec, StepLimits, StopRule, Summary,
};
use nestdex_core::{
    Blocking, BoxError, ChunkPolicy, ImageView, RgbImage, SelectionService, SkillId,
};
use nestdex_data::{Dataset, DatasetDescription, Episode, EventKind};
use nestdex_ensemble::{AnyEnsembler, EnsembleMode};
use nestdex_nn::CountProgress;
use nestdex_select::{PrototypeSelector, ScriptedSelector, SkillsManifest, Thumbnail, VlmConfig};
use serde::Serialize;
use std::sync::Arc;

use crate::{Error, Result, err, fail, usage};

/// Settings shared by copilot-style runs and rollouts.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Task name (sim: bottle-grasp, pick-place, two-stage, bimanual-lift; stub: reach).
    pub task: String,
    /// Number of episodes.
    pub episodes: usize,
    /// Seed of the scenes.
    pub seed: u64,
    /// Largest arm command change per step (rad).
    pub arm_step_limit: f64,
    /// Largest hand command change per step (rad).
    pub hand_step_limit: f64,
    /// cpu, or cuda / cuda:N (built with the `cuda` feature).
    pub device: String,
    /// Hide the progress bar.
    pub quiet: bool,
    /// A stop request (Ctrl-C): checked before each attempt and at every step.
    pub stop: Option<nestdex_core::StopFlag>,
}

impl RunOptions {
    /// `episodes` episodes of `task` from `seed` with the default guard limits (0.05 rad per
    /// step for the arm, 0.1 for the hand) on the CPU.
    pub fn new(task: &str, episodes: usize, seed: u64) -> Self {
        RunOptions {
            task: task.into(),
            episodes,
            seed,
            arm_step_limit: 0.05,
            hand_step_limit: 0.1,
            device: "cpu".into(),
            quiet: true,
            stop: None,
        }
    }

    /// Checks the settings, naming the flag: at least one episode, finite positive per-step
    /// limits (an infinite one would switch the guard off).
    pub fn validate(&self) -> Result<()> {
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

/// What a copilot collection (`nestdex collect`) is asked for.
#[derive(Clone, Debug)]
pub struct CollectSpec {
    /// The shared settings.
    pub common: RunOptions,
    /// Skills manifest (JSON or YAML: name, description, checkpoint of each skill).
    pub skills: PathBuf,
    /// Skills the scripted selector picks, in order (empty: the task's or the manifest's).
    pub select: Vec<String>,
    /// Output dataset directory (created, or appended to when it exists).
    pub out: PathBuf,
    /// Stop once this many attempts succeeded (`episodes` stays the cap).
    pub until: Option<usize>,
    /// What drives the hand: `skills` (the copilot) or `operator` (the direct-retargeting
    /// baseline).
    pub hand: String,
    /// With `operator`: how the simulated operator's hand behaves (finger wander, contact
    /// cue).
    pub operator: OperatorModel,
    /// With `skills`: `temporal` (Eq. 2) or `first`.
    pub ensemble: String,
    /// Stop collecting after an attempt that ended on a fault.
    pub stop_on_fault: bool,
    /// Which selector picks the skills.
    pub selector: SelectorSpec,
}

/// Episode progress with a success count (drawn on stderr when visible).
pub struct Bar(CountProgress);

impl Bar {
    /// A bar for `n` episodes headed `what`, drawn on stderr when `visible`.
    pub fn new(what: &str, n: usize, visible: bool) -> Self {
        Bar(CountProgress::new(what, n as u64, visible))
    }

    /// One more episode done, `successes` of them successful so far.
    pub fn episode(&self, successes: usize) {
        self.0.inc(format!("{successes} successful"));
    }
}

/// Opens `dir` when it holds a dataset with the same pairs and cameras, or creates it.
pub fn open_or_create(dir: &Path, description: DatasetDescription) -> Result<Dataset> {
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

/// The hand-skill slots of one pair: what runs the hand under the clutch.
pub type Slot = SkillSlot<Box<dyn ChunkPolicy>, AnyEnsembler>;

/// What drives the hands of a copilot-style episode.
pub enum HandDrive<'a> {
    /// The manifest's inner policies, their chunks merged by `mode`.
    Skills(EnsembleMode),
    /// Fixed-command replay of one trajectory (row k: the command at execution index k) under
    /// the manifest's first skill's spec, each chunk's first action executed.
    Replay(&'a [Vec<f64>]),
    /// The operator's own hand retargeted onto the robot hand (the direct-teleoperation
    /// baseline; [`Platform::operator_hands`]); the manifest's skill specs set the closure
    /// pace.
    Operator(&'a dyn OperatorHands),
}

/// The manifest's inner policies, loaded from their checkpoints (once per pair and episode:
/// each pair's executor owns its policies).
pub struct Skills<'a> {
    /// The manifest.
    pub manifest: &'a SkillsManifest,
    /// Where the policies run.
    pub device: candle_core::Device,
}

impl Skills<'_> {
    fn load(&self, i: usize) -> Result<InnerPolicy> {
        let s = &self.manifest.skills[i];
        InnerPolicy::load(&s.checkpoint, &self.device).map_err(err(format!(
            "skill '{}' checkpoint {}",
            s.name,
            s.checkpoint.display()
        )))
    }
}

/// The skill slots of pair `pair` for `drive`: the manifest's policies (or a replay, or the
/// retargeted operator) with their ensemblers; `seed` seeds the operator's hand.
pub fn slots_for(
    drive: &HandDrive<'_>,
    skills: &Skills<'_>,
    pair: usize,
    seed: u64,
) -> Result<Vec<Slot>> {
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
            HandDrive::Operator(hands) => {
                let op = hands
                    .hand(&OperatorHand {
                        skill: &s.name,
                        index: i,
                        pair,
                        seed,
                        t_max: spec.t_max,
                        horizon: h,
                    })
                    .map_err(|e| Error::Failed(format!("skill '{}' operator hand: {e}", s.name)))?;
                (
                    op,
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

/// The scripted selector of an episode: with the platform's [`OperatorIntent`], the skill the
/// operator means on the pair asking (right by construction, also when the operator repeats a
/// stage); without one, the stage order for each pair in turn (every pair selects at start-up
/// and after each full release), then the last skill again.
pub fn scripted_choices(setup: &SelectionSetup<'_>) -> Box<dyn SelectionService> {
    let (order, pairs) = (setup.order, setup.pairs);
    let mut choices: Vec<SkillId> = order
        .iter()
        .flat_map(|id| std::iter::repeat_n(*id, pairs))
        .collect();
    choices.extend(std::iter::repeat_n(
        *order.last().unwrap_or(&SkillId(0)),
        8 * pairs,
    ));
    let counted = Blocking::new(ScriptedSelector::new(choices));
    match &setup.intent {
        Some(intent) => Box::new(IntendedSkill {
            intent: intent.clone(),
            names: setup.skills.to_vec(),
            counted,
            answer: None,
        }),
        None => Box::new(counted),
    }
}

/// The scripted selector over an [`OperatorIntent`] (see [`scripted_choices`]); a pair whose
/// intent is unknown (or names no manifest skill) gets the counted order's next choice.
struct IntendedSkill {
    intent: Arc<dyn OperatorIntent>,
    names: Vec<String>,
    counted: Blocking<ScriptedSelector>,
    answer: Option<SkillId>,
}

impl SelectionService for IntendedSkill {
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> nestdex_core::Result<()> {
        self.answer = None;
        self.counted.begin(image, descriptions)
    }
    fn begin_for(
        &mut self,
        pair: usize,
        image: &ImageView<'_>,
        descriptions: &[&str],
    ) -> nestdex_core::Result<()> {
        let meant = self
            .intent
            .intended(pair)
            .and_then(|s| self.names.iter().position(|n| *n == s));
        match meant {
            Some(i) => {
                self.answer = Some(SkillId(i));
                Ok(())
            }
            None => self.begin(image, descriptions),
        }
    }
    fn poll(&mut self) -> nestdex_core::Result<Option<SkillId>> {
        match self.answer.take() {
            Some(id) => Ok(Some(id)),
            None => self.counted.poll(),
        }
    }
}

/// What a selector's episode hands the selection service maker: the stage order, the pairs,
/// the manifest's skill names and the platform's simulated operator, if it has one.
pub struct SelectionSetup<'a> {
    /// The skills' stage order.
    pub order: &'a [SkillId],
    /// Arm–hand pairs.
    pub pairs: usize,
    /// The manifest's skill names (a [`SkillId`] indexes them).
    pub skills: &'a [String],
    /// The platform's simulated operator ([`Platform::operator_intent`]).
    pub intent: Option<Arc<dyn OperatorIntent>>,
}

/// Episode metadata: the skill the operator meant at each selection, in the order of the
/// episode's reselection events, comma-separated (an empty entry where it was not known);
/// recorded when the platform has an [`OperatorIntent`].
pub const META_SELECTION_INTENTS: &str = "selection_intents";

/// Every selection service of a run, watched: the operator is shown each answer
/// ([`OperatorIntent::shown`]: a wrong one makes a simulated operator reselect) and what it
/// meant when the request began is logged for the recording.
struct Watched {
    inner: Box<dyn SelectionService>,
    intent: Arc<dyn OperatorIntent>,
    names: Vec<String>,
    asking: Option<(usize, Option<String>)>,
    log: std::rc::Rc<std::cell::RefCell<Vec<Option<String>>>>,
}

impl SelectionService for Watched {
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> nestdex_core::Result<()> {
        self.begin_for(0, image, descriptions)
    }
    fn begin_for(
        &mut self,
        pair: usize,
        image: &ImageView<'_>,
        descriptions: &[&str],
    ) -> nestdex_core::Result<()> {
        self.asking = Some((pair, self.intent.intended(pair)));
        self.inner.begin_for(pair, image, descriptions)
    }
    fn poll(&mut self) -> nestdex_core::Result<Option<SkillId>> {
        let answer = self.inner.poll()?;
        if let (Some(id), Some((pair, meant))) = (answer, &self.asking) {
            if let Some(name) = self.names.get(id.0) {
                self.intent.shown(*pair, name);
            }
            self.log.borrow_mut().push(meant.clone());
            self.asking = None;
        }
        Ok(answer)
    }
}

/// The operator's intended skill (an index into `skills`) at each selection of `ep`, from its
/// [`META_SELECTION_INTENTS`] (`None` when the recording has none; an entry is `None` where
/// the intent was unknown or names no skill of `skills`).
pub fn selection_intents(ep: &Episode, skills: &[String]) -> Option<Vec<Option<usize>>> {
    let text = ep.metadata.get(META_SELECTION_INTENTS)?;
    if text.is_empty() {
        return Some(Vec::new());
    }
    Some(
        text.split(',')
            .map(|s| skills.iter().position(|n| n == s))
            .collect(),
    )
}

/// The selections of a recorded episode: (pair, step, chosen skill index), from its
/// reselection events.
pub fn selections(ep: &Episode) -> Vec<(usize, usize, usize)> {
    ep.events
        .iter()
        .filter(|e| e.kind == EventKind::Reselect)
        .map(|e| (e.pair.unwrap_or(0), e.step, e.value.max(0.0) as usize))
        .collect()
}

/// The wrist frame each pair saw when each selection of `episodes` was made, with the skill
/// index chosen (the recording's skill list): prototype examples.
pub fn selection_frames(episodes: &[Episode]) -> Result<Vec<(usize, RgbImage)>> {
    let mut out = Vec::new();
    for ep in episodes {
        for (pair, step, skill) in selections(ep) {
            let cam = nestdex_copilot::camera_name(pair);
            let Some(frames) = ep.cameras.get(&cam) else {
                continue;
            };
            let Some(i) = frames.latest_at(step) else {
                continue;
            };
            let Some(rgb) = frames.frame(i) else { continue };
            let img = RgbImage::new(frames.width(), frames.height(), rgb.to_vec())
                .map_err(|e| Error::Failed(format!("frame: {e}")))?;
            out.push((skill, img));
        }
    }
    Ok(out)
}

/// Which selector picks the skills of a collection (`nestdex collect --selector`).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum SelectorSpec {
    /// The task's stage order for each pair in turn (always right): the paper's Q1–Q3
    /// collections.
    #[default]
    Scripted,
    /// A nearest-prototype selector over [`Thumbnail`]s of the wrist frames, its prototypes
    /// the frames at which the successful episodes of the dataset `examples` selected (their
    /// skills matched to the manifest's by name).
    Prototype {
        /// A recorded collection.
        examples: PathBuf,
    },
    /// A vision-language model over HTTP ([`nestdex_select::VlmConfig`]), asked on a thread of
    /// its own so the control loop never waits (needs the `vlm` feature).
    Vlm(VlmConfig),
}

/// The prototype examples of `dir`, their skills as the manifest numbers them.
fn prototype_examples(dir: &Path, manifest: &SkillsManifest) -> Result<Vec<(SkillId, RgbImage)>> {
    let ds = Dataset::open(dir).map_err(err(format!("prototype dataset {}", dir.display())))?;
    let eps = ds
        .load_all()
        .map_err(err(format!("prototype dataset {}", dir.display())))?;
    let ok: Vec<Episode> = eps
        .into_iter()
        .filter(|e| e.success == Some(true))
        .collect();
    let names = &ds.description().skills;
    let mut out = Vec::new();
    for (skill, img) in selection_frames(&ok)? {
        let Some(name) = names.get(skill) else {
            continue;
        };
        let id = manifest.id(name).map_err(|e| {
            Error::Usage(format!(
                "--prototypes {}: its skill '{name}' is not in the manifest ({e})",
                dir.display()
            ))
        })?;
        out.push((id, img));
    }
    if out.is_empty() {
        return fail(format!(
            "--prototypes {}: no selection frames in its successful episodes",
            dir.display()
        ));
    }
    Ok(out)
}

/// Makes each episode's selection service for `spec` (checked and loaded once, here).
pub fn selector_maker(
    spec: &SelectorSpec,
    manifest: &SkillsManifest,
) -> Result<Box<MakeSelector<'static>>> {
    Ok(match spec {
        SelectorSpec::Scripted => {
            Box::new(|setup: &SelectionSetup<'_>| Ok(scripted_choices(setup)))
        }
        SelectorSpec::Prototype { examples } => {
            let examples = prototype_examples(examples, manifest)?;
            Box::new(move |_: &SelectionSetup<'_>| {
                let mut sel = PrototypeSelector::new(Thumbnail);
                for (id, img) in &examples {
                    sel.add_example(*id, &img.view())
                        .map_err(|e| Error::Failed(format!("prototype example: {e}")))?;
                }
                Ok(Box::new(Blocking::new(sel)) as Box<dyn SelectionService>)
            })
        }
        SelectorSpec::Vlm(config) => vlm_maker(config)?,
    })
}

#[cfg(feature = "vlm")]
fn vlm_maker(config: &VlmConfig) -> Result<Box<MakeSelector<'static>>> {
    config
        .validate()
        .map_err(|e| Error::Usage(format!("--vlm-url / --vlm-model: {e}")))?;
    let config = config.clone();
    Ok(Box::new(move |_: &SelectionSetup<'_>| {
        let vlm = nestdex_select::VlmSelector::new(config.clone())
            .map_err(|e| Error::Usage(format!("vision-language selector: {e}")))?;
        let bg = nestdex_select::BackgroundSelector::new(vlm)
            .map_err(|e| Error::Failed(e.to_string()))?;
        Ok(Box::new(bg) as Box<dyn SelectionService>)
    }))
}

#[cfg(not(feature = "vlm"))]
fn vlm_maker(_config: &VlmConfig) -> Result<Box<MakeSelector<'static>>> {
    usage("--selector vlm: this build has no HTTP client (build with the vlm feature)")
}

/// Makes an episode's skill selection service ([`SelectionSetup`]).
pub type MakeSelector<'a> =
    dyn FnMut(&SelectionSetup<'_>) -> Result<Box<dyn SelectionService>> + 'a;

/// One copilot-style run: its settings, what drives the hands, the stage order, when it stops
/// and the progress bar's label.
#[derive(Clone, Copy)]
pub struct CopilotRun<'a> {
    /// Seed, guard limits, device, progress, stop request.
    pub options: &'a RunOptions,
    /// The manifest's inner policies.
    pub skills: &'a Skills<'a>,
    /// What drives the hands.
    pub drive: &'a HandDrive<'a>,
    /// The skills' stage order (the first is active at the start).
    pub order: &'a [SkillId],
    /// When the run stops.
    pub stop: StopRule,
    /// The progress bar's label.
    pub label: &'a str,
    /// Pace the loop in real time (a wall clock): needed when a selector answers in real time
    /// (a vision-language model), so the simulated world waits for it as a robot would.
    pub realtime: bool,
}

/// What a copilot run of the command line hands the library's loop: the hand drive's slots,
/// the selector and where each recording goes.
struct Driver<'a, 'b> {
    skills: &'a Skills<'a>,
    drive: &'a HandDrive<'a>,
    selector: &'a mut MakeSelector<'b>,
    on_episode: &'a mut dyn FnMut(usize, Episode, &Attempt) -> Result<()>,
    bar: Bar,
    successes: usize,
    intent: Option<Arc<dyn OperatorIntent>>,
    names: Vec<String>,
    /// The current episode's intended skill per selection (with an intent).
    log: std::rc::Rc<std::cell::RefCell<Vec<Option<String>>>>,
}

impl CollectDriver for Driver<'_, '_> {
    fn slots(
        &mut self,
        _episode: usize,
        pair: usize,
        seed: u64,
    ) -> std::result::Result<Vec<Slot>, BoxError> {
        Ok(slots_for(self.drive, self.skills, pair, seed)?)
    }
    fn selector(
        &mut self,
        order: &[SkillId],
        pairs: usize,
    ) -> std::result::Result<Box<dyn SelectionService>, BoxError> {
        let setup = SelectionSetup {
            order,
            pairs,
            skills: &self.names,
            intent: self.intent.clone(),
        };
        let inner = (self.selector)(&setup)?;
        self.log.borrow_mut().clear();
        Ok(match &self.intent {
            Some(intent) => Box::new(Watched {
                inner,
                intent: intent.clone(),
                names: self.names.clone(),
                asking: None,
                log: self.log.clone(),
            }),
            None => inner,
        })
    }
    fn episode(
        &mut self,
        e: usize,
        recording: Option<Episode>,
        attempt: &Attempt,
    ) -> std::result::Result<(), BoxError> {
        if let Some(mut ep) = recording {
            if self.intent.is_some() {
                let meant: Vec<String> = self
                    .log
                    .borrow()
                    .iter()
                    .map(|m| m.clone().unwrap_or_default())
                    .collect();
                ep.metadata
                    .insert(META_SELECTION_INTENTS.into(), meant.join(","));
            }
            (self.on_episode)(e, ep, attempt)?;
        }
        self.successes += usize::from(attempt.success());
        self.bar.episode(self.successes);
        Ok(())
    }
}

/// The library's run settings from the command line's.
pub fn run_spec(c: &RunOptions, stop: StopRule) -> RunSpec {
    RunSpec {
        seed: c.seed,
        step_limits: StepLimits {
            arm: c.arm_step_limit,
            hand: c.hand_step_limit,
        },
        stop: Some(stop),
        stop_flag: c.stop.clone(),
        max_steps: None,
    }
}

/// Runs copilot-style episodes on `platform` until `stop`
/// ([`nestdex_copilot::run_copilot`]), handing each recording (labelled with the task) to
/// `on_episode` as soon as it ends. `selector` makes each episode's skill selector
/// ([`SelectionSetup`]). On a platform with a simulated operator ([`Platform::operator_intent`])
/// the operator is shown every selection, and each recording notes what it meant at each
/// ([`META_SELECTION_INTENTS`]).
pub fn run_copilot<P: Platform>(
    platform: &mut P,
    run: &CopilotRun<'_>,
    selector: &mut MakeSelector<'_>,
    on_episode: &mut dyn FnMut(usize, Episode, &Attempt) -> Result<()>,
) -> Result<Vec<Attempt>> {
    let CopilotRun {
        options: c,
        skills,
        drive,
        order,
        stop,
        label,
        realtime,
    } = *run;
    let mut driver = Driver {
        skills,
        drive,
        selector,
        on_episode,
        bar: Bar::new(label, stop.attempts, !c.quiet),
        successes: 0,
        intent: platform.operator_intent(),
        names: skills
            .manifest
            .skills
            .iter()
            .map(|s| s.name.clone())
            .collect(),
        log: Default::default(),
    };
    nestdex_copilot::run_copilot(
        platform,
        &run_spec(c, stop),
        order,
        &CopilotConfig {
            realtime,
            ..CopilotConfig::default()
        },
        &mut driver,
    )
    .map_err(run_error)
}

/// A stopped run as this crate's error: the driver's own error keeps its kind (a refused
/// argument stays one), anything else is the library's typed error.
pub fn run_error(e: nestdex_copilot::RunError) -> Error {
    match e {
        nestdex_copilot::RunError::Driver(inner) => match inner.downcast::<Error>() {
            Ok(cli) => *cli,
            Err(other) => Error::Failed(other.to_string()),
        },
        other => Error::Run(other),
    }
}

/// Runs a copilot collection (`nestdex collect`) on `platform`: the manifest's skills in the
/// task's (or `select`'s) order drive the hands, the scripted selector picks them, and every
/// attempt is appended to the dataset `out` as it ends.
pub fn collect<P: Platform>(mut platform: P, a: CollectSpec) -> Result<Collected> {
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| Error::Usage(format!("--device: {e}")))?;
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
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| {
            let msg = format!(
                "skill order ({chosen_by} {}; manifest {}): {e}",
                names.join(", "),
                a.skills.display()
            );
            // Naming a skill the manifest lacks is a refused argument; a manifest that lacks
            // the task's skill is a bad file.
            if a.select.is_empty() {
                Error::Failed(msg)
            } else {
                Error::Usage(msg)
            }
        })?;
    let operator = match a.hand.as_str() {
        "operator" => Some(platform.operator_hands(&a.operator).ok_or_else(|| {
            Error::Usage(format!(
                "--hand operator: task {} has no operator hand on this platform",
                platform.task()
            ))
        })?),
        _ => None,
    };
    let drive = match (a.hand.as_str(), &operator) {
        ("skills", _) => HandDrive::Skills(parse_ensemble(&a.ensemble)?),
        ("operator", Some(hands)) => HandDrive::Operator(hands.as_ref()),
        (other, _) => {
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
    // The selector's settings are checked (and its examples loaded) before anything is written.
    let mut make_selector = selector_maker(&a.selector, &manifest)?;
    let mut ds = open_or_create(&a.out, description.clone())?;
    let out = a.out.display().to_string();
    let stop = StopRule {
        attempts: a.common.episodes,
        successes: a.until,
        adjudicated: None,
        on_fault: a.stop_on_fault,
    };
    let run = CopilotRun {
        options: &a.common,
        skills: &skills,
        drive: &drive,
        order: &order,
        stop,
        label: "collect",
        realtime: matches!(a.selector, SelectorSpec::Vlm(_)),
    };
    let results = run_copilot(
        &mut platform,
        &run,
        &mut *make_selector,
        &mut |e, episode, _| {
            ds.append(&episode)
                .map(|_| ())
                .map_err(err(format!("recording episode {e} into {out}")))
        },
    )?;
    Ok(Collected {
        task: platform.task().to_string(),
        out: a.out.clone(),
        hand: a.hand.clone(),
        summary: Summary::new(&results),
        attempts: results
            .iter()
            .map(|a| AttemptOutcome {
                success: a.success(),
                duration_s: a.duration_s,
            })
            .collect(),
    })
}

/// One attempt of a collection: whether it succeeded and how long it ran.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AttemptOutcome {
    /// Whether the platform judged it successful.
    pub success: bool,
    /// Its recorded duration (s).
    pub duration_s: f64,
}

/// A copilot collection ([`collect`]).
#[derive(Clone, Debug, Serialize)]
pub struct Collected {
    /// The platform's task.
    pub task: String,
    /// The dataset the attempts were appended to.
    pub out: PathBuf,
    /// What drove the hands (`skills` or `operator`).
    pub hand: String,
    /// Successes, failures and faults over the attempts.
    pub summary: Summary,
    /// Each attempt, in order.
    pub attempts: Vec<AttemptOutcome>,
}

impl std::fmt::Display for Collected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}\nwrote {}",
            self.summary.line("collect"),
            self.out.display()
        )
    }
}

/// `--ensemble` by name.
pub fn parse_ensemble(name: &str) -> Result<EnsembleMode> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// An operator that means `meant[pair]` and notes what it is shown.
    struct Person {
        meant: Vec<Option<String>>,
        shown: Mutex<Vec<(usize, String)>>,
    }

    impl OperatorIntent for Person {
        fn intended(&self, pair: usize) -> Option<String> {
            self.meant.get(pair).cloned().flatten()
        }
        fn shown(&self, pair: usize, skill: &str) {
            self.shown.lock().unwrap().push((pair, skill.to_string()));
        }
    }

    fn ask(sel: &mut dyn SelectionService, pair: usize) -> SkillId {
        let px = vec![0u8; 3 * 4];
        let img = ImageView::new(2, 2, &px).unwrap();
        sel.begin_for(pair, &img, &["grasp", "pinch"]).unwrap();
        sel.poll().unwrap().unwrap()
    }

    #[test]
    fn the_scripted_selector_answers_what_the_operator_means_and_counts_without_it() {
        let names = ["grasp".to_string(), "pinch".to_string()];
        let person = Arc::new(Person {
            meant: vec![Some("pinch".into()), None],
            shown: Mutex::new(Vec::new()),
        });
        let order = [SkillId(0), SkillId(1)];
        let setup = |intent: Option<Arc<dyn OperatorIntent>>| SelectionSetup {
            order: &order,
            pairs: 1,
            skills: &names,
            intent,
        };
        let mut with = scripted_choices(&setup(Some(person.clone())));
        // Pair 0 means pinch (against the order's grasp first), every time it asks; pair 1's
        // intent is unknown: the counted order, which the answers above did not use up.
        assert_eq!(ask(&mut *with, 0), SkillId(1));
        assert_eq!(ask(&mut *with, 0), SkillId(1));
        assert_eq!(ask(&mut *with, 1), SkillId(0));
        assert_eq!(ask(&mut *with, 1), SkillId(1));
        let mut without = scripted_choices(&setup(None));
        let counted: Vec<SkillId> = (0..3).map(|_| ask(&mut *without, 0)).collect();
        assert_eq!(counted, [SkillId(0), SkillId(1), SkillId(1)]);
    }

    #[test]
    fn a_watched_selector_shows_each_answer_and_logs_what_was_meant() {
        let names = vec!["grasp".to_string(), "pinch".to_string()];
        let person = Arc::new(Person {
            meant: vec![Some("grasp".into()), Some("pinch".into())],
            shown: Mutex::new(Vec::new()),
        });
        let log = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
        let mut watched = Watched {
            // Always answers skill 0.
            inner: Box::new(Blocking::new(ScriptedSelector::new(vec![SkillId(0); 3]))),
            intent: person.clone(),
            names,
            asking: None,
            log: log.clone(),
        };
        assert_eq!(ask(&mut watched, 0), SkillId(0));
        assert_eq!(ask(&mut watched, 1), SkillId(0));
        assert_eq!(
            *person.shown.lock().unwrap(),
            [(0, "grasp".to_string()), (1, "grasp".to_string())]
        );
        assert_eq!(
            *log.borrow(),
            [Some("grasp".to_string()), Some("pinch".to_string())]
        );
        // Recorded as the episode's metadata and read back against the manifest's names.
        let tiny = || {
            let sig = nestdex_data::Signal::from_fn(2, 1, |_, _| 0.0);
            Episode::skill_demo(vec![0.0, 0.01], sig.clone(), sig)
        };
        let mut ep = tiny();
        ep.metadata
            .insert(META_SELECTION_INTENTS.into(), "grasp,pinch,,lift".into());
        let skills = ["grasp".to_string(), "pinch".to_string()];
        assert_eq!(
            selection_intents(&ep, &skills),
            Some(vec![Some(0), Some(1), None, None])
        );
        assert_eq!(selection_intents(&tiny(), &skills), None);
    }
}
