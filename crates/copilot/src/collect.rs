//! Episodes on a platform, one after another: copilot-assisted collection ([`run_copilot`])
//! and autonomous rollouts ([`run_rollouts`]), with the bookkeeping a collection needs (when
//! to stop, how each attempt went, what the set came to).
//!
//! A [`Platform`] is a [`DeviceFactory`] (fresh devices per episode) that is also the task's
//! [`TaskJudge`] (the verdict after every step, and a diagnosis of the episode once it ended),
//! plus the dataset description, the step limit and the scene seeds. The simulator
//! (`nestdex_sim::platform`), the kinematic stub ([`StubReach`]) and any robot cell implement
//! it; [`FaultyFactory`] injects faults into any of them.
//!
//! The caller supplies what differs between uses through a [`CollectDriver`] (the hands'
//! skill slots, the selector, where each recording goes) or a [`RolloutDriver`] (the outer
//! policy and the per-pair action codecs); the loops here build the guards from the measured
//! postures, run the [`Copilot`] or the [`Autonomous`] runner, judge, diagnose and label each
//! episode, and stop by a [`StopRule`] or a [`StopFlag`].

use std::collections::BTreeMap;

use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, SkillSlot};
use nestdex_core::{
    ActionCodec, BoxError, ChunkPolicy, JointMap, JointState, LeaderFollowerMap, SelectionService,
    SkillId, StopFlag,
};
use nestdex_data::{CameraDescription, DatasetDescription, Episode, META_TASK, PairDescription};
use nestdex_ensemble::{AnyEnsembler, EnsembleMode};
use nestdex_hardware::inject::{FaultyFactory, Injected};
use nestdex_hardware::reach::{REACH_MAX_STEPS, StubReach};
use nestdex_hardware::stub::LagServo;
use nestdex_hardware::{
    CommandGuard, DeviceFactory, DexterousHand, ErrorKind, FollowerArm, GuardConfig,
};
use serde::de::{MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{
    AutoSetup, Autonomous, AutonomousConfig, Copilot, CopilotConfig, DeadlineStats, EpisodeResult,
    Outcome, PairSetup, camera_name,
};

/// Episode metadata key: the seed of the scene the episode was recorded on (so a recording
/// names the scene it was made on).
pub const META_SCENE_SEED: &str = "scene_seed";

/// Episode metadata key: the scene's privileged state as its episode began
/// ([`Platform::scene_state`]; read it back with [`Episode::scene_state`]).
pub use nestdex_data::META_SCENE_STATE;

/// Episode metadata key: the diagnosed failure mode (`none` for a success), beside the
/// diagnosis's measures.
pub const META_FAILURE: &str = "failure";

/// Judges a task from the pairs' arms and hands.
pub trait TaskJudge<A, H> {
    /// Called after every step: `Some(success)` ends the episode.
    fn judge(&mut self, step: usize, arms: &[&A], hands: &[&H]) -> Option<bool>;
    /// After an episode, given whether it succeeded: what its objects went through; `None`
    /// where the judge cannot tell.
    fn diagnosis(&self, _success: bool) -> Option<Diagnosis> {
        None
    }
}

impl<A, H, T: TaskJudge<A, H> + ?Sized> TaskJudge<A, H> for &mut T {
    fn judge(&mut self, step: usize, arms: &[&A], hands: &[&H]) -> Option<bool> {
        (**self).judge(step, arms, hands)
    }
    fn diagnosis(&self, success: bool) -> Option<Diagnosis> {
        (**self).diagnosis(success)
    }
}

impl<A, H, T: TaskJudge<A, H> + ?Sized> TaskJudge<A, H> for Box<T> {
    fn judge(&mut self, step: usize, arms: &[&A], hands: &[&H]) -> Option<bool> {
        (**self).judge(step, arms, hands)
    }
    fn diagnosis(&self, success: bool) -> Option<Diagnosis> {
        (**self).diagnosis(success)
    }
}

/// How an episode ended for its objects: the failure mode's name (`None` for a success) and
/// named measures. Serialises as one map: `failure` and each measure by name.
#[derive(Clone, Debug, PartialEq)]
pub struct Diagnosis {
    /// Why the task failed, by name; `None` when it succeeded.
    pub failure: Option<String>,
    /// Named measures, in order.
    pub measures: Vec<Measure>,
}

/// One measure of a [`Diagnosis`].
#[derive(Clone, Debug, PartialEq)]
pub struct Measure {
    /// Its name (also its metadata key).
    pub name: String,
    /// Its value; `None` where it did not happen (a time of an event that never came).
    pub value: Option<f64>,
    /// Decimals it is written with in the episode's metadata.
    pub decimals: usize,
}

impl Diagnosis {
    /// The episode metadata it adds: [`META_FAILURE`] (`none` for a success) and each measure
    /// that has a value.
    pub fn metadata(&self) -> Vec<(String, String)> {
        let mut m = vec![(
            META_FAILURE.to_string(),
            self.failure.clone().unwrap_or_else(|| "none".into()),
        )];
        for x in &self.measures {
            if let Some(v) = x.value {
                m.push((x.name.clone(), format!("{v:.*}", x.decimals)));
            }
        }
        m
    }
}

impl Serialize for Diagnosis {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(1 + self.measures.len()))?;
        map.serialize_entry("failure", &self.failure)?;
        for m in &self.measures {
            map.serialize_entry(&m.name, &m.value)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Diagnosis {
    /// Reads the map [`Diagnosis`] serialises as (measures in the map's order, written with
    /// three decimals in metadata).
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> Visitor<'de> for Visit {
            type Value = Diagnosis;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a map of `failure` and named measures")
            }
            fn visit_map<M: MapAccess<'de>>(self, mut map: M) -> Result<Diagnosis, M::Error> {
                let mut out = Diagnosis {
                    failure: None,
                    measures: Vec::new(),
                };
                while let Some(key) = map.next_key::<String>()? {
                    if key == "failure" {
                        out.failure = map.next_value()?;
                    } else {
                        out.measures.push(Measure {
                            name: key,
                            value: map.next_value()?,
                            decimals: 3,
                        });
                    }
                }
                Ok(out)
            }
        }
        d.deserialize_map(Visit)
    }
}

/// A platform episodes run on: devices per episode, the task's judge, and what a recording
/// of it is.
pub trait Platform: DeviceFactory + TaskJudge<Self::Arm, Self::Hand> {
    /// The task's name (recorded as the episode's `task`).
    fn task(&self) -> &str;
    /// The dataset description of this task's episodes (skills filled in by the caller).
    fn description(&self) -> DatasetDescription;
    /// Step limit of one episode.
    fn max_steps(&self) -> usize;
    /// The seed of the scene episode `episode` plays (recorded as [`META_SCENE_SEED`]).
    fn scene_seed(&self, episode: u64) -> u64;
    /// The skills the scripted selector picks, in stage order (`None`: the manifest's order).
    fn skill_order(&self) -> Option<Vec<String>> {
        None
    }
    /// Leader → follower arm map of pair `pair`: by default the identity within the arm's
    /// limits, joints named by the description.
    fn arm_map(&self, pair: usize) -> LeaderFollowerMap {
        let desc = self.description();
        let joints = desc
            .pairs
            .get(pair)
            .map(|p| p.arm_joints.clone())
            .unwrap_or_default();
        LeaderFollowerMap {
            joints,
            maps: self
                .arm_limits(pair)
                .iter()
                .map(|&(lo, hi)| JointMap::identity(lo, hi))
                .collect(),
        }
    }
    /// The operator's own hand retargeted onto the robot hand, one chunk policy per skill:
    /// what drives the hands in the direct-teleoperation baseline (`model`: how a simulated
    /// operator's hand behaves). `None` (the default): the platform has no such hand.
    fn operator_hands(&self, model: &OperatorModel) -> Option<Box<dyn OperatorHands>> {
        let _ = model;
        None
    }
    /// The current episode's scene as it was drawn, in numbers the robot's sensors do not
    /// give it (privileged: a simulator's object placements, a motion-capture measurement of
    /// a real cell): asked after the episode's devices are made. Recorded with the episode
    /// ([`META_SCENE_STATE`]) and offered to a rollout's driver
    /// ([`RolloutDriver::scene_state`]), so that an oracle policy can be trained and run on
    /// it. `None` (the default): the platform gives none.
    fn scene_state(&self) -> Option<Vec<f64>> {
        None
    }
    /// The simulated operator's side of skill selection ([`OperatorIntent`]): what it means to
    /// do and what it is shown. `None` (the default): the operator is a person (or nobody).
    fn operator_intent(&self) -> Option<std::sync::Arc<dyn OperatorIntent>> {
        None
    }
}

/// A simulated operator's side of skill selection: the skill it means to use on each pair at
/// this moment (its task stage), and the selection it is shown — the paper's operator sees
/// which inner policy the selector activated and, when it is the wrong one, fully releases the
/// clutch again to reselect. A scripted selector answers [`OperatorIntent::intended`] (right by
/// construction, also after the operator repeats a stage), and an experiment judges a learned
/// selector's choices against it. Shared with the devices of the current episode, so both
/// methods take `&self`.
pub trait OperatorIntent: Send + Sync {
    /// The skill (by name) pair `pair`'s operator means to use now; `None` when it has none
    /// (no episode running, or the pair is unknown).
    fn intended(&self, pair: usize) -> Option<String>;
    /// The selector activated skill `skill` (by name) on pair `pair` just now.
    fn shown(&self, pair: usize, skill: &str);
}

/// The operator's own hand as the robot hand's command source (the direct-teleoperation
/// baseline of the paper's Q1): for each skill slot, a [`ChunkPolicy`] whose chunks are the
/// retargeted operator's hand at the execution indices the clutch asks for.
pub trait OperatorHands {
    /// The hand of one skill slot.
    fn hand(&self, slot: &OperatorHand<'_>) -> Result<Box<dyn ChunkPolicy>, BoxError>;
}

/// How a simulated person's hand behaves, for a platform that simulates one (the skill
/// demonstrator and the direct-retargeting operator share it): the settings a collection passes
/// to [`Platform::operator_hands`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OperatorModel {
    /// Finger wander: standard deviation of each finger's closure, as a fraction of the
    /// closure range, advanced every control cycle.
    pub hand_noise: f64,
    /// Whether the person sees the robot's fingers touch the object (after a reaction time).
    pub contact_cue: bool,
}

impl Default for OperatorModel {
    /// Hand noise 0.02, contact cue on.
    fn default() -> Self {
        OperatorModel {
            hand_noise: 0.02,
            contact_cue: true,
        }
    }
}

/// Which skill slot an [`OperatorHands`] hand drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OperatorHand<'a> {
    /// The skill's name (as the skills manifest names it).
    pub skill: &'a str,
    /// Its index in the manifest.
    pub index: usize,
    /// The arm–hand pair it drives.
    pub pair: usize,
    /// The episode's seed (the operator's variation between episodes).
    pub seed: u64,
    /// The skill's T_max (execution indices of a full closure).
    pub t_max: usize,
    /// Rows of each chunk.
    pub horizon: usize,
}

impl<T: OperatorHands + ?Sized> OperatorHands for &T {
    fn hand(&self, slot: &OperatorHand<'_>) -> Result<Box<dyn ChunkPolicy>, BoxError> {
        (**self).hand(slot)
    }
}

impl<T: OperatorHands + ?Sized> OperatorHands for Box<T> {
    fn hand(&self, slot: &OperatorHand<'_>) -> Result<Box<dyn ChunkPolicy>, BoxError> {
        (**self).hand(slot)
    }
}

/// The platforms of a set of named tasks (a simulator's task list, a robot cell's set-ups):
/// how an experiment that runs several tasks gets each one's [`Platform`].
pub trait Tasks {
    /// The platform of one task.
    type Platform: Platform;
    /// Why a platform could not be made (an unknown task name).
    type Error: std::error::Error + Send + Sync + 'static;
    /// The task names, in a fixed order.
    fn names(&self) -> Vec<String>;
    /// The platform of task `task`, its scenes drawn from `seed`.
    fn platform(&self, task: &str, seed: u64) -> Result<Self::Platform, Self::Error>;
    /// Tasks beyond [`Tasks::names`] that only experiments on skill selection run (for
    /// example one whose stages return to an earlier skill); [`Tasks::platform`] knows them
    /// too. Default: none.
    fn selection_tasks(&self) -> Vec<String> {
        Vec::new()
    }
}

impl<T: Tasks + ?Sized> Tasks for &T {
    type Platform = T::Platform;
    type Error = T::Error;
    fn names(&self) -> Vec<String> {
        (**self).names()
    }
    fn platform(&self, task: &str, seed: u64) -> Result<Self::Platform, Self::Error> {
        (**self).platform(task, seed)
    }
    fn selection_tasks(&self) -> Vec<String> {
        (**self).selection_tasks()
    }
}

impl<A, H, F: TaskJudge<A, H>> TaskJudge<Injected<A>, Injected<H>> for FaultyFactory<F> {
    fn judge(
        &mut self,
        step: usize,
        arms: &[&Injected<A>],
        hands: &[&Injected<H>],
    ) -> Option<bool> {
        let arms: Vec<&A> = arms.iter().map(|a| a.inner()).collect();
        let hands: Vec<&H> = hands.iter().map(|h| h.inner()).collect();
        self.inner_mut().judge(step, &arms, &hands)
    }
    fn diagnosis(&self, success: bool) -> Option<Diagnosis> {
        self.inner().diagnosis(success)
    }
}

impl<P: Platform> Platform for FaultyFactory<P> {
    fn task(&self) -> &str {
        self.inner().task()
    }
    fn description(&self) -> DatasetDescription {
        self.inner().description()
    }
    fn max_steps(&self) -> usize {
        self.inner().max_steps()
    }
    fn scene_seed(&self, episode: u64) -> u64 {
        self.inner().scene_seed(episode)
    }
    fn skill_order(&self) -> Option<Vec<String>> {
        self.inner().skill_order()
    }
    fn arm_map(&self, pair: usize) -> LeaderFollowerMap {
        self.inner().arm_map(pair)
    }
    fn operator_hands(&self, model: &OperatorModel) -> Option<Box<dyn OperatorHands>> {
        self.inner().operator_hands(model)
    }
    fn scene_state(&self) -> Option<Vec<f64>> {
        self.inner().scene_state()
    }
    fn operator_intent(&self) -> Option<std::sync::Arc<dyn OperatorIntent>> {
        self.inner().operator_intent()
    }
}

impl TaskJudge<LagServo, LagServo> for StubReach {
    fn judge(&mut self, step: usize, arms: &[&LagServo], hands: &[&LagServo]) -> Option<bool> {
        self.judge_step(step, arms[0].position(), hands[0].position())
    }
}

impl Platform for StubReach {
    fn task(&self) -> &str {
        "reach"
    }
    fn description(&self) -> DatasetDescription {
        let spec = self.spec();
        DatasetDescription {
            name: "stub-reach".into(),
            control_rate_hz: 100.0,
            pairs: vec![PairDescription {
                name: "right".into(),
                hand_joints: spec.hand_joints.clone(),
                arm_joints: spec.arm_joints.clone(),
            }],
            skills: vec![],
            cameras: vec![CameraDescription {
                name: camera_name(0),
                height: self.camera_size(),
                width: self.camera_size(),
                fps: 20.0,
            }],
            meta: Default::default(),
        }
    }
    fn max_steps(&self) -> usize {
        REACH_MAX_STEPS
    }
    fn scene_seed(&self, episode: u64) -> u64 {
        StubReach::scene_seed(self, episode)
    }
}

/// When a collection stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StopRule {
    /// At most this many attempts.
    pub attempts: usize,
    /// Stop early once this many succeeded.
    pub successes: Option<usize>,
    /// Stop early once this many were adjudicated (labelled a success or a failure).
    pub adjudicated: Option<usize>,
    /// Stop after an attempt that ended on a fault.
    pub on_fault: bool,
}

impl StopRule {
    /// Exactly `attempts` attempts (fewer only on a stop request).
    pub fn attempts(attempts: usize) -> Self {
        StopRule {
            attempts,
            successes: None,
            adjudicated: None,
            on_fault: false,
        }
    }

    /// Whether `results` already satisfy the rule (before another attempt).
    pub fn reached(&self, results: &[Attempt]) -> bool {
        let labelled = results
            .iter()
            .filter(|a| matches!(a.outcome, Outcome::Labelled(_)))
            .count();
        results.len() >= self.attempts
            || self
                .successes
                .is_some_and(|n| results.iter().filter(|a| a.success()).count() >= n)
            || self.adjudicated.is_some_and(|n| labelled >= n)
    }
}

/// Per-step command limits of the guards every episode starts (from the measured postures).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepLimits {
    /// Largest arm command change per step (rad).
    pub arm: f64,
    /// Largest hand command change per step (rad).
    pub hand: f64,
}

impl Default for StepLimits {
    fn default() -> Self {
        StepLimits {
            arm: 0.05,
            hand: 0.1,
        }
    }
}

/// How one attempt went (the recording itself goes to the driver, not into memory).
#[derive(Clone, Debug)]
pub struct Attempt {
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
    /// The seed of the scene it played.
    pub scene_seed: u64,
}

impl Attempt {
    /// The attempt of `result`, recorded at `rate_hz` on scene `scene_seed`.
    pub fn new(result: &EpisodeResult, rate_hz: f64, scene_seed: u64) -> Self {
        let meta = |k: &str| -> usize {
            result
                .episode
                .metadata
                .get(k)
                .and_then(|v| v.parse().ok())
                .unwrap_or(0)
        };
        let faults_met = ErrorKind::ALL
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
            scene_seed,
        }
    }

    /// Takes `judge`'s diagnosis of the episode just run and records it in `episode`'s
    /// metadata ([`META_FAILURE`] and the measures).
    pub fn diagnose<A, H, J: TaskJudge<A, H> + ?Sized>(
        &mut self,
        judge: &J,
        episode: &mut Episode,
    ) {
        let Some(d) = judge.diagnosis(self.success()) else {
            return;
        };
        episode.metadata.extend(d.metadata());
        self.diagnosis = Some(d);
    }

    /// The failure mode's name, if the platform diagnosed one.
    pub fn failure(&self) -> Option<&str> {
        self.diagnosis.as_ref()?.failure.as_deref()
    }

    /// True when the episode was labelled successful.
    pub fn success(&self) -> bool {
        self.outcome == Outcome::Labelled(true)
    }
}

/// One fault that ended an attempt.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FaultReason {
    /// The attempt.
    pub episode: usize,
    /// The fault's message.
    pub reason: String,
}

/// What a set of attempts came to. Serialises with the field names of `nestdex collect
/// --json`'s `summary`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Attempts.
    pub episodes: usize,
    /// Successful attempts.
    pub successes: usize,
    /// Attempts that ended on a fault.
    pub faults: usize,
    /// Mean duration of the successful episodes (s).
    pub mean_success_s: Option<f64>,
    /// Total recorded time (s).
    pub total_s: f64,
    /// Worst per-attempt p99 compute time of a step (ms).
    pub p99_step_ms: f64,
    /// Missed deadlines over all attempts.
    #[serde(rename = "missed_deadlines")]
    pub missed: usize,
    /// The fault of each attempt that ended on one.
    pub fault_reasons: Vec<FaultReason>,
    /// Attempts ended by a stop request.
    pub interrupted: usize,
    /// Device faults met over all attempts.
    #[serde(rename = "device_faults_met")]
    pub faults_met: usize,
    /// Cycles held over all attempts.
    pub held_cycles: usize,
    /// Failed attempts per diagnosed failure mode.
    pub failures: BTreeMap<String, usize>,
}

impl Summary {
    /// The summary of `results`.
    pub fn new(results: &[Attempt]) -> Self {
        let ok: Vec<f64> = results
            .iter()
            .filter(|a| a.success())
            .map(|a| a.duration_s)
            .collect();
        let mut failures = BTreeMap::new();
        for f in results.iter().filter_map(Attempt::failure) {
            *failures.entry(f.to_string()).or_insert(0) += 1;
        }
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
                    Outcome::Fault(f) => Some(FaultReason {
                        episode: e,
                        reason: f.message.clone(),
                    }),
                    _ => None,
                })
                .collect(),
            interrupted: results
                .iter()
                .filter(|a| a.outcome == Outcome::Interrupted)
                .count(),
            failures,
        }
    }

    /// One line for people (more, one per fault reason), headed `what`.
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
        for r in &self.fault_reasons {
            line.push_str(&format!("\n  episode {} fault: {}", r.episode, r.reason));
        }
        line
    }
}

/// Why a run of episodes stopped before its stop rule.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The platform could not make an episode's devices.
    #[error("episode {episode} devices: {source}")]
    Devices {
        /// The attempt.
        episode: usize,
        /// The platform's error.
        source: BoxError,
    },
    /// The driver failed (loading a policy, building a selector, writing a recording); its
    /// message says what it was doing.
    #[error("{0}")]
    Driver(BoxError),
    /// An episode could not be set up (executor, guards, runner); the message names the part.
    #[error("{0}")]
    Setup(String),
    /// A device's first reading (the guards' start posture) failed.
    #[error("{what}: {message}")]
    Read {
        /// Which device.
        what: String,
        /// What went wrong.
        message: String,
    },
}

/// One hand skill under the clutch: its spec, a boxed policy and an ensembler.
pub type Slot = SkillSlot<Box<dyn ChunkPolicy>, AnyEnsembler>;

/// What a copilot collection needs from its caller.
pub trait CollectDriver {
    /// The hand-skill slots of pair `pair` in attempt `episode` (what runs the hand under the
    /// clutch), with `seed` for anything random in them.
    fn slots(&mut self, episode: usize, pair: usize, seed: u64) -> Result<Vec<Slot>, BoxError>;
    /// The skill selector of one episode of `pairs` pairs with stage order `order`.
    fn selector(
        &mut self,
        order: &[SkillId],
        pairs: usize,
    ) -> Result<Box<dyn SelectionService>, BoxError>;
    /// Attempt `episode` ended: its recording (labelled with the task and the scene seed;
    /// `None` when a fault came before its first step) and how it went.
    fn episode(
        &mut self,
        episode: usize,
        recording: Option<Episode>,
        attempt: &Attempt,
    ) -> Result<(), BoxError>;
}

/// Settings of a run of episodes.
#[derive(Clone, Debug, Default)]
pub struct RunSpec {
    /// Seed of anything random per attempt and pair (the slots' seeds derive from it).
    pub seed: u64,
    /// The guards' per-step limits.
    pub step_limits: StepLimits,
    /// When to stop.
    pub stop: Option<StopRule>,
    /// A stop request (Ctrl-C): checked before each attempt and at every step.
    pub stop_flag: Option<StopFlag>,
    /// At most this many steps per episode (below the platform's limit).
    pub max_steps: Option<usize>,
}

impl RunSpec {
    fn stop_requested(&self) -> bool {
        self.stop_flag.as_ref().is_some_and(StopFlag::is_requested)
    }
    fn max_steps(&self, platform_max: usize) -> usize {
        self.max_steps.map_or(platform_max, |m| m.min(platform_max))
    }
}

/// Copilot-style episodes on `platform` until `spec.stop` (default: one attempt), each
/// recording (labelled with the task and its scene seed) handed to the driver as it ends.
/// `order` is the stage order of the skills (its first skill is active at the start).
pub fn run_copilot<P: Platform>(
    platform: &mut P,
    spec: &RunSpec,
    order: &[SkillId],
    config: &CopilotConfig,
    driver: &mut dyn CollectDriver,
) -> Result<Vec<Attempt>, RunError> {
    let stop = spec.stop.unwrap_or(StopRule::attempts(1));
    let rate = platform.description().control_rate_hz;
    let first = *order
        .first()
        .ok_or_else(|| RunError::Setup("copilot: an empty skill order".into()))?;
    let mut results: Vec<Attempt> = Vec::new();
    for e in 0..stop.attempts {
        if spec.stop_requested() || stop.reached(&results) {
            break;
        }
        let mut devices = platform
            .operator_episode(e as u64)
            .map_err(devices_error(e))?;
        let mut setups = Vec::new();
        for (k, d) in devices.iter_mut().enumerate() {
            let seed = spec
                .seed
                .wrapping_mul(7919)
                .wrapping_add(e as u64 * 31 + k as u64);
            let slots = driver.slots(e, k, seed).map_err(RunError::Driver)?;
            let map = ClutchMap::new(0.0, 1.0).map_err(setup("clutch map"))?;
            let executor = ClutchExecutor::new(ExecutorConfig::new(map), slots, first)
                .map_err(setup(&format!("pair {k} executor")))?;
            if executor.dof() != d.hand.dof() {
                return Err(RunError::Setup(format!(
                    "the skills command {} hand joints, the platform's hand has {}",
                    executor.dof(),
                    d.hand.dof()
                )));
            }
            let (arm_guard, hand_guard) =
                start_guards(&*platform, k, &mut d.arm, &mut d.hand, spec.step_limits)?;
            setups.push(PairSetup {
                executor,
                arm_map: platform.arm_map(k),
                arm_guard,
                hand_guard,
            });
        }
        let pairs = devices.len();
        let selector = driver.selector(order, pairs).map_err(RunError::Driver)?;
        let mut pilot =
            Copilot::new(devices, setups, selector, config.clone()).map_err(setup("copilot"))?;
        if let Some(flag) = &spec.stop_flag {
            pilot.set_stop(flag.clone());
        }
        let max = spec.max_steps(platform.max_steps());
        let result = pilot.run_episode(max, |step, p| {
            let arms: Vec<_> = p.devices().iter().map(|d| &d.arm).collect();
            let hands: Vec<_> = p.devices().iter().map(|d| &d.hand).collect();
            platform.judge(step, &arms, &hands)
        });
        if !finish(
            &*platform,
            e,
            result,
            rate,
            &mut |e, rec, a| driver.episode(e, rec, a),
            &mut results,
        )? {
            break;
        }
        let faulted = matches!(results.last().map(|a| &a.outcome), Some(Outcome::Fault(_)));
        if faulted && stop.on_fault {
            break;
        }
    }
    Ok(results)
}

/// What autonomous rollouts need from their caller.
pub trait RolloutDriver {
    /// The policy that runs the robot.
    type Policy: ChunkPolicy;
    /// The policy of rollout `episode` on pairs of (arm dof, hand dof) `pairs` (loaded once
    /// and handed back after each rollout through [`RolloutDriver::give_back`]), and how its
    /// chunks are merged.
    fn policy(
        &mut self,
        episode: usize,
        pairs: &[(usize, usize)],
    ) -> Result<(Self::Policy, EnsembleMode), BoxError>;
    /// The action codec of pair `pair` (hand actions → hand commands of `hand_dof` joints).
    fn codec(&mut self, pair: usize, hand_dof: usize) -> Result<Box<dyn ActionCodec>, BoxError>;
    /// The privileged scene state of rollout `episode` ([`Platform::scene_state`]), given
    /// before [`RolloutDriver::policy`] where the platform has one; by default ignored.
    fn scene_state(&mut self, episode: usize, state: &[f64]) -> Result<(), BoxError> {
        let _ = (episode, state);
        Ok(())
    }
    /// The policy after a rollout, for the next one.
    fn give_back(&mut self, policy: Self::Policy);
    /// Rollout `episode` ended: its recording (labelled with the task and the scene seed;
    /// `None` when a fault came before its first step) and how it went.
    fn episode(
        &mut self,
        episode: usize,
        recording: Option<Episode>,
        attempt: &Attempt,
    ) -> Result<(), BoxError>;
}

/// Autonomous episodes on `platform` (`spec.stop`'s attempts; default one), each recording
/// handed to the driver as it ends.
pub fn run_rollouts<P: Platform, D: RolloutDriver>(
    platform: &mut P,
    spec: &RunSpec,
    config: &AutonomousConfig,
    driver: &mut D,
) -> Result<Vec<Attempt>, RunError> {
    let stop = spec.stop.unwrap_or(StopRule::attempts(1));
    let rate = platform.description().control_rate_hz;
    let mut results: Vec<Attempt> = Vec::new();
    for e in 0..stop.attempts {
        if spec.stop_requested() || stop.reached(&results) {
            break;
        }
        let mut devices = platform.robot_episode(e as u64).map_err(devices_error(e))?;
        let dofs: Vec<(usize, usize)> = devices
            .iter()
            .map(|d| (d.arm.dof(), d.hand.dof()))
            .collect();
        if let Some(state) = platform.scene_state() {
            driver.scene_state(e, &state).map_err(RunError::Driver)?;
        }
        let (policy, mode) = driver.policy(e, &dofs).map_err(RunError::Driver)?;
        let mut setups = Vec::new();
        for (k, d) in devices.iter_mut().enumerate() {
            let codec = driver.codec(k, d.hand.dof()).map_err(RunError::Driver)?;
            let (arm_guard, hand_guard) =
                start_guards(&*platform, k, &mut d.arm, &mut d.hand, spec.step_limits)?;
            setups.push(AutoSetup {
                codec,
                arm_guard,
                hand_guard,
            });
        }
        let ensembler = mode
            .build(policy.horizon(), policy.action_dim())
            .map_err(setup("ensembler"))?;
        let mut auto = Autonomous::new(devices, setups, policy, ensembler, config.clone())
            .map_err(setup("autonomous runner"))?;
        if let Some(flag) = &spec.stop_flag {
            auto.set_stop(flag.clone());
        }
        let max = spec.max_steps(platform.max_steps());
        let result = auto.run_episode(max, |step, r| {
            let arms: Vec<_> = r.devices().iter().map(|d| &d.arm).collect();
            let hands: Vec<_> = r.devices().iter().map(|d| &d.hand).collect();
            platform.judge(step, &arms, &hands)
        });
        driver.give_back(auto.into_policy());
        if !finish(
            &*platform,
            e,
            result,
            rate,
            &mut |e, rec, a| driver.episode(e, rec, a),
            &mut results,
        )? {
            break;
        }
    }
    Ok(results)
}

/// Where [`finish`] hands each recording.
type OnEpisode<'a> = dyn FnMut(usize, Option<Episode>, &Attempt) -> Result<(), BoxError> + 'a;

/// Diagnoses and labels attempt `e`'s recording, hands it on and keeps the attempt; false when
/// the run stops here (a stop request before the first step: nothing recorded, no attempt).
fn finish<P: Platform>(
    platform: &P,
    e: usize,
    result: EpisodeResult,
    rate: f64,
    on_episode: &mut OnEpisode<'_>,
    results: &mut Vec<Attempt>,
) -> Result<bool, RunError> {
    let scene = platform.scene_seed(e as u64);
    let mut attempt = Attempt::new(&result, rate, scene);
    let mut episode = result.episode;
    attempt.diagnose::<P::Arm, P::Hand, P>(platform, &mut episode);
    if attempt.outcome == Outcome::Interrupted && episode.is_empty() {
        return Ok(false);
    }
    episode
        .metadata
        .insert(META_TASK.into(), platform.task().to_string());
    episode
        .metadata
        .insert(META_SCENE_SEED.into(), scene.to_string());
    if let Some(state) = platform.scene_state() {
        episode
            .set_scene_state(&state)
            .map_err(|e| RunError::Setup(format!("the platform's scene state: {e}")))?;
    }
    // A fault before the first step leaves nothing to record; its reason is in the summary.
    let recording = (!episode.is_empty()).then_some(episode);
    on_episode(e, recording, &attempt).map_err(RunError::Driver)?;
    results.push(attempt);
    Ok(true)
}

/// A platform's failure to make episode `episode`'s devices.
fn devices_error<E: std::error::Error + Send + Sync + 'static>(
    episode: usize,
) -> impl FnOnce(E) -> RunError {
    move |err| RunError::Devices {
        episode,
        source: Box::new(err),
    }
}

fn setup<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> RunError + '_ {
    move |e| RunError::Setup(format!("{what}: {e}"))
}

/// The guards of pair `k`, starting from the measured postures of its arm and hand.
fn start_guards<P: Platform + ?Sized>(
    platform: &P,
    k: usize,
    arm: &mut P::Arm,
    hand: &mut P::Hand,
    limits: StepLimits,
) -> Result<(CommandGuard, CommandGuard), RunError> {
    let mut a = JointState::zeros(arm.dof());
    let mut h = JointState::zeros(hand.dof());
    read_retrying(&format!("pair {k} arm"), &mut a, |s| arm.read_state(s))?;
    read_retrying(&format!("pair {k} hand"), &mut h, |s| hand.read_state(s))?;
    let arm_guard = CommandGuard::new(
        GuardConfig::from_limits(&platform.arm_limits(k), limits.arm),
        &a.q,
    )
    .map_err(setup("arm guard"))?;
    let hand_guard = CommandGuard::new(GuardConfig::from_limits(hand.limits(), limits.hand), &h.q)
        .map_err(setup("hand guard"))?;
    Ok((arm_guard, hand_guard))
}

/// One joint-state read that, as the loop's fault policy does, retries a timeout or a
/// non-finite reading (up to 5 more times); any other error fails, naming `what`.
fn read_retrying<E: nestdex_hardware::Error>(
    what: &str,
    state: &mut JointState,
    mut read: impl FnMut(&mut JointState) -> Result<(), E>,
) -> Result<(), RunError> {
    let mut last = String::from("no finite reading");
    let fail = |message: String| RunError::Read {
        what: what.to_string(),
        message,
    };
    for _ in 0..6 {
        match read(state) {
            Ok(()) if state.q.iter().chain(&state.effort).all(|v| v.is_finite()) => {
                return Ok(());
            }
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::Timeout => last = e.to_string(),
            Err(e) => return Err(fail(e.to_string())),
        }
    }
    Err(fail(format!("{last} (6 reads)")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagnosis_reads_back_what_it_writes() {
        let d = Diagnosis {
            failure: Some("slipped".into()),
            measures: vec![
                Measure {
                    name: "max_lift_m".into(),
                    value: Some(0.0425),
                    decimals: 3,
                },
                Measure {
                    name: "first_hold_s".into(),
                    value: None,
                    decimals: 3,
                },
            ],
        };
        let text = serde_json::to_string(&d).unwrap();
        assert_eq!(
            text,
            r#"{"failure":"slipped","max_lift_m":0.0425,"first_hold_s":null}"#
        );
        let back: Diagnosis = serde_json::from_str(&text).unwrap();
        assert_eq!(back, d);
        let ok: Diagnosis = serde_json::from_str(r#"{"failure":null}"#).unwrap();
        assert_eq!((ok.failure, ok.measures.len()), (None, 0));
        assert!(serde_json::from_str::<Diagnosis>(r#"{"failure":3}"#).is_err());
    }
}
