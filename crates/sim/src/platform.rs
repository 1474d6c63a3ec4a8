//! The simulator as a [`Platform`]: each episode draws a task instance from the seed (or plays
//! a given scene), the scripted operator's leader and clutch drive it for a copilot
//! collection, the simulated arm, hand and wrist camera share one world, and the task's own
//! success check ([`Judge`]) is the [`TaskJudge`], with its [`Diagnosis`] of every episode.
//!
//! ```
//! use nestdex_copilot::{OperatorHands, OperatorModel, Platform, TaskJudge, Tasks};
//! use nestdex_hardware::DeviceFactory;
//! use nestdex_sim::platform::SimPlatform;
//!
//! let mut sim = SimPlatform::named("bottle-grasp", 0)?;
//! assert_eq!(sim.description().pairs.len(), 1);
//! let devices = sim.robot_episode(0).unwrap();
//! assert_eq!(devices.len(), 1);
//! // Episode 0 plays its own scene, recorded in the episode's metadata.
//! assert_eq!(sim.scene_seed(0), nestdex_sim::tasks::scene_seed(0, 0));
//! // Nothing has happened yet: no verdict before the step limit.
//! let arms: Vec<_> = devices.iter().map(|d| &d.arm).collect();
//! let hands: Vec<_> = devices.iter().map(|d| &d.hand).collect();
//! assert_eq!(sim.judge(0, &arms, &hands), None);
//! # Ok::<(), nestdex_sim::platform::UnknownTask>(())
//! ```

use std::sync::{Arc, Mutex};

use nestdex_copilot::collect::{Diagnosis as RunDiagnosis, Measure};
use nestdex_copilot::{OperatorHands, OperatorIntent, OperatorModel, Platform, TaskJudge, Tasks};
use nestdex_data::{CameraDescription, DatasetDescription, PairDescription};
use nestdex_hardware::{DeviceFactory, OperatorPairs, PairDevices, RobotPair, RobotPairs};
use nestdex_kinematics::robots;

use crate::camera::CameraConfig;
use crate::devices::{SharedWorld, SimArm, SimCamera, SimHand};
use crate::hand_model::HumanModel;
use crate::operator::{OperatorScript, OperatorStyle};
use crate::reactive::{ReactiveClutch, ReactiveLeader, ReactiveScript, SharedScript};
use crate::scene::GraspTechnique;
use crate::scene::arm_base;
use crate::tasks::OperatorPlan;
use crate::tasks::{Diagnosis, Judge, ScenePerturbation, TaskInstance, TaskKind};
use crate::teleop::{CurrentWorld, RetargetedOperators};
use crate::world::WorldConfig;

/// A task name the simulator does not know.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown task '{name}' on platform {platform} (known: {})", known.join(", "))]
pub struct UnknownTask {
    /// The name asked for.
    pub name: String,
    /// The platform asked (`sim`, `mujoco`).
    pub platform: &'static str,
    /// The simulator's tasks.
    pub known: Vec<&'static str>,
}

/// The simulator running one task.
pub struct SimPlatform {
    task: TaskKind,
    seed: u64,
    scene_seeds: Vec<u64>,
    style: OperatorStyle,
    world: Option<SharedWorld>,
    current: CurrentWorld,
    judge: Option<Judge>,
    perturb: ScenePerturbation,
    scene_state: Option<Vec<f64>>,
    intent: Arc<SimIntent>,
}

/// The scripted operator's side of skill selection ([`OperatorIntent`]) over the current
/// episode's [`ReactiveScript`]s: what each pair's operator means to use, and the selections it
/// is shown (a wrong one makes it reselect).
#[derive(Default)]
pub struct SimIntent {
    scripts: Mutex<Vec<SharedScript>>,
}

impl SimIntent {
    fn script(&self, pair: usize) -> Option<SharedScript> {
        self.scripts.lock().ok()?.get(pair).cloned()
    }

    /// Reselections the operators of the current episode have asked for, per pair.
    pub fn reselects(&self) -> Vec<usize> {
        let scripts = match self.scripts.lock() {
            Ok(s) => s.clone(),
            Err(_) => return Vec::new(),
        };
        scripts
            .iter()
            .map(|s| s.lock().map_or(0, |s| s.reselects()))
            .collect()
    }
}

impl OperatorIntent for SimIntent {
    fn intended(&self, pair: usize) -> Option<String> {
        let script = self.script(pair)?;
        let s = script.lock().ok()?;
        s.intended().map(str::to_string)
    }
    fn shown(&self, pair: usize, skill: &str) {
        if let Some(script) = self.script(pair)
            && let Ok(mut s) = script.lock()
        {
            s.shown(skill);
        }
    }
}

/// Values per object of [`SimPlatform`]'s scene state: its position x, y, z (m) and its size
/// against the object's nominal size.
pub const SCENE_STATE_PER_OBJECT: usize = 4;

impl SimPlatform {
    /// The simulator running `task`, episodes drawn from `seed`.
    pub fn new(task: TaskKind, seed: u64) -> Self {
        SimPlatform {
            task,
            seed,
            scene_seeds: Vec::new(),
            style: OperatorStyle::default(),
            world: None,
            current: CurrentWorld::default(),
            judge: None,
            perturb: ScenePerturbation::default(),
            scene_state: None,
            intent: Arc::default(),
        }
    }

    /// The scripted operator's intent over the current episode (what
    /// [`Platform::operator_intent`] hands out).
    pub fn intent(&self) -> &SimIntent {
        &self.intent
    }

    /// The simulator running the task named `task` (see [`TaskKind::named`]).
    pub fn named(task: &str, seed: u64) -> Result<Self, UnknownTask> {
        match TaskKind::named(task) {
            Some(t) => Ok(SimPlatform::new(t, seed)),
            None => Err(UnknownTask {
                name: task.to_string(),
                platform: "sim",
                known: TaskKind::ALL
                    .iter()
                    .chain(&TaskKind::SELECTION)
                    .map(|t| t.name())
                    .collect(),
            }),
        }
    }

    /// Plays `seeds` (episode e: scene `seeds[e]`) instead of drawing scenes from the seed;
    /// empty: draw from the seed.
    pub fn with_scene_seeds(mut self, seeds: Vec<u64>) -> Self {
        self.scene_seeds = seeds;
        self
    }

    /// The operator places the hand on upright objects, and the episodes start with the thumb,
    /// as `technique` does ([`GraspTechnique`]; the default is [`GraspTechnique::Wrap`]).
    pub fn with_grasp(mut self, technique: GraspTechnique) -> Self {
        self.style.grasp = technique;
        self
    }

    /// How the operator places the hand on upright objects.
    pub fn grasp(&self) -> GraspTechnique {
        self.style.grasp
    }

    /// The world of the episode drawn last (what the retargeted operators look at).
    #[cfg(feature = "mujoco")]
    pub(crate) fn current_world(&self) -> CurrentWorld {
        self.current.clone()
    }

    /// Perturbs every scene by `p` (objects moved and scaled after the operator planned for
    /// them; see [`ScenePerturbation`]).
    pub fn with_perturbation(mut self, p: ScenePerturbation) -> Self {
        self.perturb = p;
        self
    }

    /// The task.
    pub fn kind(&self) -> TaskKind {
        self.task
    }

    /// The simulator's own diagnosis of the episode that ran last.
    pub fn sim_diagnosis(&self, success: bool) -> Option<Diagnosis> {
        let (world, judge) = (self.world.as_ref()?, self.judge.as_ref()?);
        let w = world.lock().ok()?;
        Some(judge.diagnose(&w, success))
    }

    fn draw(&mut self, episode: u64) -> (SharedWorld, Vec<OperatorScript>, Vec<OperatorPlan>) {
        let instance = TaskInstance::perturbed(
            self.task,
            self.scene_seed(episode),
            &self.style,
            WorldConfig::default(),
            &self.perturb,
        );
        self.judge = Some(Judge::new(&instance));
        self.scene_state = Some(
            instance
                .world
                .objects()
                .iter()
                .flat_map(|o| {
                    let nominal = o.spec.kind.spec().shape.length();
                    let p = o.pose.pos;
                    [p.x, p.y, p.z, o.spec.shape.length() / nominal]
                })
                .collect(),
        );
        let world = Arc::new(Mutex::new(instance.world));
        self.world = Some(world.clone());
        if let Ok(mut current) = self.current.lock() {
            *current = Some(world.clone());
        }
        (world, instance.scripts, instance.plans)
    }

    /// Draws operated episode `episode`: its world and each pair's scripted operator (shared by
    /// the pair's leader and clutch), the operator's intent pointed at them.
    pub(crate) fn operator_scripts(&mut self, episode: u64) -> (SharedWorld, Vec<SharedScript>) {
        let (world, scripts, plans) = self.draw(episode);
        let seed = self.scene_seed(episode);
        let (style, max_steps) = (self.style, self.task.max_steps());
        let shared: Vec<SharedScript> = scripts
            .into_iter()
            .zip(&plans)
            .enumerate()
            .map(|(k, (s, plan))| {
                Arc::new(Mutex::new(ReactiveScript::new(
                    world.clone(),
                    k,
                    arm_base(k),
                    s,
                    plan,
                    style,
                    seed.wrapping_add(k as u64),
                    WorldConfig::default().rate_hz,
                    max_steps,
                )))
            })
            .collect();
        if let Ok(mut current) = self.intent.scripts.lock() {
            current.clone_from(&shared);
        }
        (world, shared)
    }

    /// Draws autonomous episode `episode`: its world and its number of pairs.
    pub(crate) fn robot_world(&mut self, episode: u64) -> (SharedWorld, usize) {
        let (world, scripts, _) = self.draw(episode);
        if let Ok(mut current) = self.intent.scripts.lock() {
            current.clear();
        }
        (world, scripts.len())
    }

    /// The task's verdict after step `step` of the episode drawn last (a failure at the step
    /// limit).
    pub(crate) fn judge_step(&mut self, step: usize) -> Option<bool> {
        let (Some(world), Some(judge)) = (&self.world, &mut self.judge) else {
            return Some(false);
        };
        let verdict = match world.lock() {
            Ok(w) => judge.judge(&w),
            Err(_) => Some(false),
        };
        verdict.or_else(|| (step + 1 >= self.task.max_steps()).then_some(false))
    }
}

impl DeviceFactory for SimPlatform {
    type Leader = ReactiveLeader;
    type Clutch = ReactiveClutch;
    type Arm = SimArm;
    type Hand = SimHand;
    type Camera = SimCamera;
    type Error = std::convert::Infallible;

    fn operator_episode(&mut self, episode: u64) -> Result<OperatorPairs<Self>, Self::Error> {
        let (world, shared) = self.operator_scripts(episode);
        let dof = robots::arm().dof();
        Ok(shared
            .into_iter()
            .enumerate()
            .map(|(k, script)| PairDevices {
                leader: ReactiveLeader::new(script.clone(), k, dof),
                clutch: ReactiveClutch::new(script, k),
                arm: SimArm::new(world.clone(), k),
                hand: SimHand::new(world.clone(), k),
                camera: SimCamera::new(world.clone(), k, CameraConfig::default()),
            })
            .collect())
    }

    fn robot_episode(&mut self, episode: u64) -> Result<RobotPairs<Self>, Self::Error> {
        let (world, pairs) = self.robot_world(episode);
        Ok((0..pairs)
            .map(|k| RobotPair {
                arm: SimArm::new(world.clone(), k),
                hand: SimHand::new(world.clone(), k),
                camera: SimCamera::new(world.clone(), k, CameraConfig::default()),
            })
            .collect())
    }

    fn arm_limits(&self, _pair: usize) -> Vec<(f64, f64)> {
        robots::arm().limits()
    }
}

impl TaskJudge<SimArm, SimHand> for SimPlatform {
    fn judge(&mut self, step: usize, _arms: &[&SimArm], _hands: &[&SimHand]) -> Option<bool> {
        self.judge_step(step)
    }

    fn diagnosis(&self, success: bool) -> Option<RunDiagnosis> {
        self.sim_diagnosis(success).map(|d| run_diagnosis(&d))
    }
}

/// The simulator's diagnosis as the copilot's: the failure mode's name and the measures
/// `first_hold_s` (2 decimals), `max_lift_m` (4) and `peak_force_n` (2).
pub fn run_diagnosis(d: &Diagnosis) -> RunDiagnosis {
    let measure = |name: &str, value: Option<f64>, decimals| Measure {
        name: name.into(),
        value,
        decimals,
    };
    RunDiagnosis {
        failure: d.failure.map(|f| f.name().to_string()),
        measures: vec![
            measure("first_hold_s", d.first_hold_s, 2),
            measure("max_lift_m", Some(d.max_lift_m), 4),
            measure("peak_force_n", Some(d.peak_force_n), 2),
            measure("up_5cm_s", Some(d.up_5cm_s), 2),
        ],
    }
}

impl Platform for SimPlatform {
    fn task(&self) -> &str {
        self.task.name()
    }

    /// Each object of the episode's scene as drawn (after any [`ScenePerturbation`]):
    /// [`SCENE_STATE_PER_OBJECT`] values, its position and its size scale.
    fn scene_state(&self) -> Option<Vec<f64>> {
        self.scene_state.clone()
    }

    /// The scripted operator's intent over the current episode ([`SimIntent`]).
    fn operator_intent(&self) -> Option<Arc<dyn OperatorIntent>> {
        Some(self.intent.clone())
    }

    fn description(&self) -> DatasetDescription {
        let arm = robots::arm();
        let hand = robots::hand();
        let cam = CameraConfig::default();
        DatasetDescription {
            name: format!("sim-{}", self.task.name()),
            control_rate_hz: 100.0,
            pairs: (0..self.task.pairs())
                .map(|k| PairDescription {
                    name: if k == 0 {
                        "right".into()
                    } else {
                        format!("right{k}")
                    },
                    hand_joints: hand.dof_names().map(str::to_string).collect(),
                    arm_joints: arm.dof_names().map(str::to_string).collect(),
                })
                .collect(),
            skills: vec![],
            cameras: (0..self.task.pairs())
                .map(|k| CameraDescription {
                    name: nestdex_copilot::camera_name(k),
                    height: cam.height,
                    width: cam.width,
                    fps: cam.fps,
                })
                .collect(),
            meta: Default::default(),
        }
    }

    fn max_steps(&self) -> usize {
        self.task.max_steps()
    }

    fn skill_order(&self) -> Option<Vec<String>> {
        Some(self.task.skills().iter().map(|s| s.to_string()).collect())
    }

    fn scene_seed(&self, episode: u64) -> u64 {
        match self.scene_seeds.get(episode as usize) {
            Some(&s) => s,
            None => crate::tasks::scene_seed(self.seed, episode),
        }
    }

    /// The retargeted operator of [`crate::teleop`] with the simulator's [`HumanModel`] (its
    /// reaction time and contact threshold at their defaults, `model`'s noise and cue), seeing
    /// the contacts of the episode the platform draws next.
    fn operator_hands(&self, model: &OperatorModel) -> Option<Box<dyn OperatorHands>> {
        Some(Box::new(RetargetedOperators {
            model: human_model(model),
            world: self.current.clone(),
            technique: GraspTechnique::Wrap,
            squeeze: crate::demos::Squeeze::default(),
        }))
    }
}

/// The simulator's [`HumanModel`] for a collection's [`OperatorModel`]: its hand noise and
/// contact cue, the reaction time and contact threshold at their defaults.
pub fn human_model(model: &OperatorModel) -> HumanModel {
    HumanModel {
        hand_noise: model.hand_noise,
        contact_cue: model.contact_cue,
        ..HumanModel::default()
    }
}

/// The simulator's tasks ([`TaskKind::ALL`], and [`TaskKind::SELECTION`] as the selection
/// tasks) as [`Tasks`]: each name's [`SimPlatform`].
///
/// ```
/// use nestdex_copilot::{Platform, Tasks};
/// use nestdex_sim::platform::SimTasks;
///
/// assert_eq!(SimTasks.names(), ["bottle-grasp", "pick-place", "two-stage", "bimanual-lift"]);
/// assert_eq!(SimTasks.selection_tasks(), ["three-stage"]);
/// let reuse = SimTasks.platform("three-stage", 3).unwrap();
/// assert_eq!(reuse.skill_order().unwrap(), ["grasp", "pinch", "grasp"]);
/// let p = SimTasks.platform("two-stage", 3).unwrap();
/// assert_eq!(p.skill_order().unwrap(), ["grasp", "pinch"]);
/// assert!(SimTasks.platform("juggle", 3).is_err());
/// ```
#[derive(Clone, Copy, Debug, Default)]
pub struct SimTasks;

impl Tasks for SimTasks {
    type Platform = SimPlatform;
    type Error = UnknownTask;
    fn names(&self) -> Vec<String> {
        TaskKind::ALL.iter().map(|t| t.name().to_string()).collect()
    }
    fn platform(&self, task: &str, seed: u64) -> Result<SimPlatform, UnknownTask> {
        SimPlatform::named(task, seed)
    }
    fn selection_tasks(&self) -> Vec<String> {
        TaskKind::SELECTION
            .iter()
            .map(|t| t.name().to_string())
            .collect()
    }
}
