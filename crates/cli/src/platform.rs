//! The platforms `nestdex collect` and `nestdex rollout` run on: one episode's devices (with
//! a scripted operator for collection) and the task's success check.

use nestdex_copilot::{PairDevices, RobotPair};
use nestdex_data::{CameraDescription, DatasetDescription, PairDescription};
use nestdex_hardware::inject::{Injected, InjectionPlan};
use nestdex_hardware::stub::{LagServo, ScriptedClutch, ScriptedLeader, StubCamera};
use nestdex_hardware::{Camera, Clutch, DexterousHand, FollowerArm, LeaderArm};
use nestdex_kinematics::robots;
use nestdex_sim::camera::CameraConfig;
use nestdex_sim::devices::{SharedWorld, SimArm, SimCamera, SimHand};
use nestdex_sim::operator::OperatorStyle;
use nestdex_sim::tasks::{Judge, TaskInstance, TaskKind};
use nestdex_sim::world::WorldConfig;
use std::sync::{Arc, Mutex};

use crate::{CliResult, fail};

/// The devices of every pair of an operated (copilot) episode.
pub type OperatorPairs<P> = Vec<
    PairDevices<
        <P as Platform>::Leader,
        <P as Platform>::Clutch,
        <P as Platform>::Arm,
        <P as Platform>::Hand,
        <P as Platform>::Camera,
    >,
>;

/// The devices of every pair of an autonomous episode.
pub type RobotPairs<P> =
    Vec<RobotPair<<P as Platform>::Arm, <P as Platform>::Hand, <P as Platform>::Camera>>;

/// One platform: devices for a fresh episode and the task's judge.
pub trait Platform {
    /// Leader arm.
    type Leader: LeaderArm;
    /// Clutch.
    type Clutch: Clutch;
    /// Follower arm.
    type Arm: FollowerArm;
    /// Hand.
    type Hand: DexterousHand;
    /// Wrist camera.
    type Camera: Camera;

    /// The task's name.
    fn task(&self) -> &str;
    /// The dataset description of this task's episodes (skills filled in by the caller).
    fn description(&self) -> DatasetDescription;
    /// Step limit of one episode.
    fn max_steps(&self) -> usize;
    /// Arm joint limits of pair `k`.
    fn arm_limits(&self, k: usize) -> Vec<(f64, f64)>;
    /// Draws episode `episode`'s scene and returns its devices with a scripted operator.
    fn operator_episode(&mut self, episode: u64) -> CliResult<OperatorPairs<Self>>;
    /// Draws episode `episode`'s scene and returns its devices for autonomous control.
    fn robot_episode(&mut self, episode: u64) -> CliResult<RobotPairs<Self>>;
    /// Called after every step with the pairs' arms and hands: `Some(success)` ends the episode.
    fn judge(&mut self, step: usize, arms: &[&Self::Arm], hands: &[&Self::Hand]) -> Option<bool>;
    /// The skills the scripted selector picks, in stage order (`None`: the manifest's order).
    fn skill_order(&self) -> Option<Vec<String>> {
        None
    }
    /// The seed of the scene episode `episode` draws (recorded as [`META_SCENE_SEED`] metadata,
    /// so a recording names the scene it was made on).
    fn scene_seed(&self, episode: u64) -> u64;
    /// After an episode: what its objects went through (the simulator's
    /// [`Diagnosis`](nestdex_sim::tasks::Diagnosis)), given whether it succeeded; `None` where
    /// the platform cannot tell.
    fn diagnosis(&self, _success: bool) -> Option<nestdex_sim::tasks::Diagnosis> {
        None
    }
}

/// Any platform with faults injected into every device of every episode
/// ([`nestdex_hardware::inject::Injected`]): `nestdex collect --inject-faults`.
pub struct Faulty<P> {
    inner: P,
    plan: FaultSpec,
    seed: u64,
}

/// What `--inject-faults` asks for: rates on every device, and the hand of pair 0 disconnecting
/// at a step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultSpec {
    /// Rates per device exchange (timeouts, non-finite readings, stale frames).
    pub rates: InjectionPlan,
    /// Pair 0's hand disconnects at this control step of every episode (its read of that
    /// step).
    pub disconnect_step: Option<u64>,
}

impl FaultSpec {
    /// Parses `timeout=0.01,nan=0.001,stale=0.01,disconnect@step=900` (any subset).
    pub fn parse(spec: &str) -> CliResult<Self> {
        let mut f = FaultSpec::default();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let Some((key, value)) = item.split_once('=') else {
                return fail(format!(
                    "--inject-faults '{item}': expected KEY=VALUE (timeout, nan, stale, disconnect@step)"
                ));
            };
            let bad =
                |what: &str| fail::<FaultSpec>(format!("--inject-faults {key}={value}: {what}"));
            match key.trim() {
                "timeout" | "nan" | "stale" => {
                    let Ok(p) = value.trim().parse::<f64>() else {
                        return bad("not a number");
                    };
                    if !(0.0..=1.0).contains(&p) {
                        return bad("a rate must be in [0, 1]");
                    }
                    match key.trim() {
                        "timeout" => f.rates.timeout = p,
                        "nan" => f.rates.nan = p,
                        _ => f.rates.stale = p,
                    }
                }
                "disconnect@step" => {
                    let Ok(n) = value.trim().parse::<u64>() else {
                        return bad("not a step number");
                    };
                    f.disconnect_step = Some(n);
                }
                other => {
                    let known = ["timeout", "nan", "stale", "disconnect@step"];
                    let hint = nestdex_core::nearest(other, &known)
                        .map(|k| format!(" (did you mean '{k}'?)"))
                        .unwrap_or_default();
                    return fail(format!(
                        "--inject-faults: unknown fault '{other}'{hint}; known: {}",
                        known.join(", ")
                    ));
                }
            }
        }
        Ok(f)
    }
}

impl<P> Faulty<P> {
    /// `inner` with `spec`'s faults; each episode's devices draw them from `seed`.
    pub fn new(inner: P, spec: FaultSpec, seed: u64) -> Self {
        Faulty {
            inner,
            plan: spec,
            seed,
        }
    }

    fn plan_for(&self, device: u64, hand_of_pair0: bool) -> (InjectionPlan, u64) {
        let mut p = self.plan.rates.clone();
        if hand_of_pair0 {
            // `collect` reads the hand once before the episode (the guards start from it), then
            // reads and commands it once per step: exchange 2N + 1 is the read of step N.
            p.disconnect_at = self.plan.disconnect_step.map(|s| 2 * s + 1);
        }
        (p, device)
    }

    fn wrap<D>(&self, d: D, episode: u64, k: usize, device: u64, hand0: bool) -> Injected<D> {
        let (plan, n) = self.plan_for(device, hand0);
        let seed = self
            .seed
            .wrapping_mul(0x9E37_79B9)
            .wrapping_add(episode * 1000 + k as u64 * 10 + n);
        Injected::new(d, plan, seed)
    }
}

impl<P: Platform> Platform for Faulty<P> {
    type Leader = Injected<P::Leader>;
    type Clutch = Injected<P::Clutch>;
    type Arm = Injected<P::Arm>;
    type Hand = Injected<P::Hand>;
    type Camera = Injected<P::Camera>;

    fn task(&self) -> &str {
        self.inner.task()
    }
    fn description(&self) -> DatasetDescription {
        self.inner.description()
    }
    fn max_steps(&self) -> usize {
        self.inner.max_steps()
    }
    fn arm_limits(&self, k: usize) -> Vec<(f64, f64)> {
        self.inner.arm_limits(k)
    }
    fn operator_episode(&mut self, episode: u64) -> CliResult<OperatorPairs<Self>> {
        let pairs = self.inner.operator_episode(episode)?;
        Ok(pairs
            .into_iter()
            .enumerate()
            .map(|(k, d)| PairDevices {
                leader: self.wrap(d.leader, episode, k, 0, false),
                clutch: self.wrap(d.clutch, episode, k, 1, false),
                arm: self.wrap(d.arm, episode, k, 2, false),
                hand: self.wrap(d.hand, episode, k, 3, k == 0),
                camera: self.wrap(d.camera, episode, k, 4, false),
            })
            .collect())
    }
    fn robot_episode(&mut self, episode: u64) -> CliResult<RobotPairs<Self>> {
        let pairs = self.inner.robot_episode(episode)?;
        Ok(pairs
            .into_iter()
            .enumerate()
            .map(|(k, d)| RobotPair {
                arm: self.wrap(d.arm, episode, k, 2, false),
                hand: self.wrap(d.hand, episode, k, 3, k == 0),
                camera: self.wrap(d.camera, episode, k, 4, false),
            })
            .collect())
    }
    fn judge(&mut self, step: usize, arms: &[&Self::Arm], hands: &[&Self::Hand]) -> Option<bool> {
        let arms: Vec<&P::Arm> = arms.iter().map(|a| a.inner()).collect();
        let hands: Vec<&P::Hand> = hands.iter().map(|h| h.inner()).collect();
        self.inner.judge(step, &arms, &hands)
    }
    fn skill_order(&self) -> Option<Vec<String>> {
        self.inner.skill_order()
    }
    fn scene_seed(&self, episode: u64) -> u64 {
        self.inner.scene_seed(episode)
    }
    fn diagnosis(&self, success: bool) -> Option<nestdex_sim::tasks::Diagnosis> {
        self.inner.diagnosis(success)
    }
}

/// Episode metadata key: the seed of the simulated scene the episode was recorded on.
pub const META_SCENE_SEED: &str = "scene_seed";

/// Episode metadata key: the diagnosed failure mode (`none` for a success; see
/// [`nestdex_sim::tasks::FailureMode`]), beside `first_hold_s`, `max_lift_m` and `peak_force_n`.
pub const META_FAILURE: &str = "failure";

/// The platforms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlatformKind {
    /// The kinematic stub.
    Stub,
    /// The simulator.
    Sim,
}

/// Platforms by name.
pub fn check_platform(name: &str) -> CliResult<PlatformKind> {
    match name {
        "stub" => Ok(PlatformKind::Stub),
        "sim" => Ok(PlatformKind::Sim),
        other => fail(format!("unknown platform '{other}' (known: sim, stub)")),
    }
}

/// The simulator (`nestdex-sim`): a task drawn per episode from the seed, the scripted
/// operator's leader and clutch, the simulated arm, hand and wrist camera; the task's own
/// success check.
pub struct SimPlatform {
    task: TaskKind,
    seed: u64,
    scene_seeds: Vec<u64>,
    style: OperatorStyle,
    world: Option<SharedWorld>,
    judge: Option<Judge>,
}

impl SimPlatform {
    /// The simulator running `task` (see `nestdex_sim::tasks`), episodes drawn from `seed`.
    pub fn new(task: &str, seed: u64) -> CliResult<Self> {
        let Some(task) = TaskKind::named(task) else {
            let known: Vec<&str> = TaskKind::ALL.iter().map(|t| t.name()).collect();
            return fail(format!(
                "unknown task '{task}' on platform sim (known: {})",
                known.join(", ")
            ));
        };
        Ok(SimPlatform {
            task,
            seed,
            scene_seeds: Vec::new(),
            style: OperatorStyle::default(),
            world: None,
            judge: None,
        })
    }

    /// Plays `seeds` (episode e: scene `seeds[e]`) instead of drawing scenes from the seed;
    /// empty: draw from the seed.
    pub fn with_scene_seeds(mut self, seeds: Vec<u64>) -> Self {
        self.scene_seeds = seeds;
        self
    }

    fn draw(&mut self, episode: u64) -> (SharedWorld, Vec<nestdex_sim::operator::OperatorScript>) {
        let instance = TaskInstance::new(
            self.task,
            self.scene_seed(episode),
            &self.style,
            WorldConfig::default(),
        );
        self.judge = Some(Judge::new(&instance));
        let world = Arc::new(Mutex::new(instance.world));
        self.world = Some(world.clone());
        (world, instance.scripts)
    }
}

impl Platform for SimPlatform {
    type Leader = ScriptedLeader;
    type Clutch = ScriptedClutch;
    type Arm = SimArm;
    type Hand = SimHand;
    type Camera = SimCamera;

    fn task(&self) -> &str {
        self.task.name()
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

    fn arm_limits(&self, _k: usize) -> Vec<(f64, f64)> {
        robots::arm().limits()
    }

    fn operator_episode(&mut self, episode: u64) -> CliResult<OperatorPairs<Self>> {
        let (world, scripts) = self.draw(episode);
        Ok(scripts
            .into_iter()
            .enumerate()
            .map(|(k, s)| PairDevices {
                leader: ScriptedLeader::new(s.leader),
                clutch: ScriptedClutch::new(s.clutch),
                arm: SimArm::new(world.clone(), k),
                hand: SimHand::new(world.clone(), k),
                camera: SimCamera::new(world.clone(), k, CameraConfig::default()),
            })
            .collect())
    }

    fn robot_episode(&mut self, episode: u64) -> CliResult<RobotPairs<Self>> {
        let (world, scripts) = self.draw(episode);
        Ok((0..scripts.len())
            .map(|k| RobotPair {
                arm: SimArm::new(world.clone(), k),
                hand: SimHand::new(world.clone(), k),
                camera: SimCamera::new(world.clone(), k, CameraConfig::default()),
            })
            .collect())
    }

    fn judge(&mut self, step: usize, _arms: &[&SimArm], _hands: &[&SimHand]) -> Option<bool> {
        let (Some(world), Some(judge)) = (&self.world, &mut self.judge) else {
            return Some(false);
        };
        let verdict = match world.lock() {
            Ok(w) => judge.judge(&w),
            Err(_) => Some(false),
        };
        verdict.or_else(|| (step + 1 >= self.task.max_steps()).then_some(false))
    }

    fn skill_order(&self) -> Option<Vec<String>> {
        Some(self.task.skills().iter().map(|s| s.to_string()).collect())
    }

    fn scene_seed(&self, episode: u64) -> u64 {
        match self.scene_seeds.get(episode as usize) {
            Some(&s) => s,
            None => nestdex_sim::tasks::scene_seed(self.seed, episode),
        }
    }

    fn diagnosis(&self, success: bool) -> Option<nestdex_sim::tasks::Diagnosis> {
        let (world, judge) = (self.world.as_ref()?, self.judge.as_ref()?);
        let w = world.lock().ok()?;
        Some(judge.diagnose(&w, success))
    }
}

/// The kinematic stub: first-order-lag servos for the arm and hand, a scripted leader and
/// clutch, and a camera that shows the arm's goal as a bar. One task, `reach`: the leader
/// carries the arm to a goal drawn per episode while the clutch closes the hand; success is
/// the arm within 0.03 rad of the goal on every joint with the hand moved at least 0.1 rad
/// (mean) from its start and settled (no joint moving more than 1 mrad per step) for 0.2 s.
pub struct StubPlatform {
    seed: u64,
    goal: Vec<f64>,
    hand_start: Vec<f64>,
    arm_start: Vec<f64>,
    settled: usize,
    last_hand: Vec<f64>,
    camera_size: usize,
}

/// The stub's wrist camera size (pixels, square).
pub const STUB_CAMERA: usize = 64;
const STUB_SETTLE_STEPS: usize = 20;

impl StubPlatform {
    /// The stub platform for `task` (only `reach`), episodes drawn from `seed`.
    pub fn new(task: &str, seed: u64) -> CliResult<Self> {
        if task != "reach" {
            return fail(format!(
                "unknown task '{task}' on platform stub (known: reach)"
            ));
        }
        let hand_start = robots::hand().zero_posture();
        let arm_start = robots::arm().zero_posture();
        Ok(StubPlatform {
            seed,
            goal: vec![0.0; 7],
            hand_start,
            arm_start,
            settled: 0,
            last_hand: Vec::new(),
            camera_size: STUB_CAMERA,
        })
    }

    fn draw(&mut self, episode: u64) {
        let mut rng = nestdex_nn::SplitMix64::new(self.scene_seed(episode));
        // A scalar goal parameter u ∈ [0, 1] shapes every joint (so one image bar shows it).
        let u = rng.uniform();
        let limits = robots::arm().limits();
        self.goal = (0..7)
            .map(|j| {
                let (lo, hi) = limits[j];
                let g = self.arm_start[j] + (0.2 + 0.4 * u) * if j % 2 == 0 { 1.0 } else { -0.5 };
                g.clamp(lo + 0.05, hi - 0.05)
            })
            .collect();
        self.settled = 0;
        self.last_hand.clear();
    }

    fn camera(&self) -> StubCamera {
        let mut cam = StubCamera::new(self.camera_size, self.camera_size);
        // The bar marks the goal: u = (goal₀ − 0.2) / 0.4.
        cam.bar = (self.goal[0] - self.arm_start[0] - 0.2) / 0.4;
        cam
    }

    fn servos(&self) -> (LagServo, LagServo) {
        let arm = robots::arm();
        let hand = robots::hand();
        (
            LagServo::new("arm", self.arm_start.clone(), arm.limits(), 0.5),
            LagServo::new("hand", self.hand_start.clone(), hand.limits(), 0.8),
        )
    }
}

/// Minimum-jerk interpolation s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1].
fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

impl Platform for StubPlatform {
    type Leader = ScriptedLeader;
    type Clutch = ScriptedClutch;
    type Arm = LagServo;
    type Hand = LagServo;
    type Camera = StubCamera;

    fn task(&self) -> &str {
        "reach"
    }

    fn description(&self) -> DatasetDescription {
        let arm = robots::arm();
        let hand = robots::hand();
        DatasetDescription {
            name: "stub-reach".into(),
            control_rate_hz: 100.0,
            pairs: vec![PairDescription {
                name: "right".into(),
                hand_joints: hand.dof_names().map(str::to_string).collect(),
                arm_joints: arm.dof_names().map(str::to_string).collect(),
            }],
            skills: vec![],
            cameras: vec![CameraDescription {
                name: nestdex_copilot::camera_name(0),
                height: self.camera_size,
                width: self.camera_size,
                fps: 20.0,
            }],
            meta: Default::default(),
        }
    }

    fn max_steps(&self) -> usize {
        500
    }

    fn arm_limits(&self, _k: usize) -> Vec<(f64, f64)> {
        robots::arm().limits()
    }

    fn operator_episode(
        &mut self,
        episode: u64,
    ) -> CliResult<Vec<PairDevices<ScriptedLeader, ScriptedClutch, LagServo, LagServo, StubCamera>>>
    {
        self.draw(episode);
        // The leader reaches the goal in 2 s; the clutch waits 0.3 s, closes over 1.5 s, holds.
        let leader: Vec<Vec<f64>> = (0..self.max_steps())
            .map(|t| {
                let s = min_jerk(t as f64 / 200.0);
                self.goal
                    .iter()
                    .zip(&self.arm_start)
                    .map(|(g, a)| a + (g - a) * s)
                    .collect()
            })
            .collect();
        let clutch: Vec<f64> = (0..self.max_steps())
            .map(|t| ((t as f64 - 30.0) / 150.0).clamp(0.0, 1.0))
            .collect();
        let (arm, hand) = self.servos();
        Ok(vec![PairDevices {
            leader: ScriptedLeader::new(leader),
            clutch: ScriptedClutch::new(clutch),
            arm,
            hand,
            camera: self.camera(),
        }])
    }

    fn robot_episode(
        &mut self,
        episode: u64,
    ) -> CliResult<Vec<RobotPair<LagServo, LagServo, StubCamera>>> {
        self.draw(episode);
        let (arm, hand) = self.servos();
        Ok(vec![RobotPair {
            arm,
            hand,
            camera: self.camera(),
        }])
    }

    fn scene_seed(&self, episode: u64) -> u64 {
        self.seed ^ episode.wrapping_mul(0x9E37_79B9)
    }

    fn judge(&mut self, step: usize, arms: &[&LagServo], hands: &[&LagServo]) -> Option<bool> {
        let (arm_q, hand_q) = (arms[0].position(), hands[0].position().to_vec());
        let at_goal = arm_q
            .iter()
            .zip(&self.goal)
            .all(|(q, g)| (q - g).abs() < 0.03);
        let moved = hand_q
            .iter()
            .zip(&self.hand_start)
            .map(|(q, s)| (q - s).abs())
            .sum::<f64>()
            / hand_q.len() as f64
            >= 0.1;
        let still = !self.last_hand.is_empty()
            && hand_q
                .iter()
                .zip(&self.last_hand)
                .all(|(a, b)| (a - b).abs() < 1e-3);
        self.last_hand = hand_q;
        if at_goal && moved && still {
            self.settled += 1;
        } else {
            self.settled = 0;
        }
        if self.settled >= STUB_SETTLE_STEPS {
            return Some(true);
        }
        (step + 1 >= self.max_steps()).then_some(false)
    }
}
