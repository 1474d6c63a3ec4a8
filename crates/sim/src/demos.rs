//! Synthetic hand-skill demonstrations D_in (paper Section 4.1.1), made in the simulator.
//!
//! In the paper a person performs a hand skill in front of a camera rig; the landmarks are
//! retargeted onto the robot hand (vector retargeting, Eq. 3) and, "during retargeted execution,
//! we record the follower hand's joint positions q and joint effort e at each time step". Here
//! the person is a [`HumanHand`] of a seeded size paced by a seeded [`HumanTiming`], the robot
//! hand is the simulated follower hand placed around an object by a [`GraspScene`], and the
//! record is the hand's measured read-outs ([`World::read_hand`]).
//!
//! # The demonstrator
//!
//! A human stops closing a finger once they see it meet the object and squeezes by an
//! object-dependent amount. The demonstrator is the project's one model of a person's hand
//! ([`crate::hand_model`], [`SkillDemoConfig::human`]), the same the direct-retargeting operator
//! of [`crate::teleop`] uses: each finger's intended closure follows the human pace
//! `timing.closure(t)`; once the person sees that finger of the robot hand touch the object (its
//! normal force [`World::finger_force`] above [`HumanModel::contact_threshold_n`], seen one
//! reaction time later), it goes no further than the closure it had at the touch plus the
//! object's [`Squeeze`] margin; every finger's closure wanders by the model's hand noise. The
//! other fingers keep closing. The margins are gentle for the fragile paper cup (crushed above 9 N of
//! total normal force) and firm for the heavy bottle, so it stays in the hand when lifted.
//!
//! # Squeeze margins ([`Squeeze::default`])
//!
//! In closure units (0 open … 1 the skill's fully closed pose). Measured over 20 grasp demos per
//! object (seed 0, default jitter and size variation; total normal force at the end of the demo,
//! then an 8 cm lift held for 6 s):
//!
//! Measured with an immediate, noise-free demonstrator (reaction time 0, hand noise 0):
//!
//! | object | margin | why | final force | lifted |
//! |---|---:|---|---:|---:|
//! | paper cup | 0.015 | crushed above 9 N; 0.03 already crushes some cups | 3.8–6.9 N (peak ≤ 7.1) | 20/20 |
//! | water bottle | 0.10 | 450 g at μ = 0.55 needs ≥ 8 N; this gives 3× that | 25.6–31.8 N | 20/20 |
//! | radish toy | 0.06 | light (80 g), moderately stiff | 12.2–17.4 N | 20/20 |
//! | scallion toy | 0.06 | light (40 g), soft | 2.8–4.5 N | 20/20 |
//!
//! The scallion toy lies under the index and middle MCPs in the [`GraspScene`] pose, so those
//! two fingers reach the table instead of the toy, find no contact and close fully; the thumb,
//! the little finger and often the ring finger hold it.
//!
//! # One control step (100 Hz)
//!
//! 1. read the hand ([`World::read_hand`]) and record q, effort and the time;
//! 2. per-finger closure ([`HandController::step`], above) → [`HumanSkill::pose`] → [`HumanTiming::apply_tremor`] →
//!    [`HumanHand::landmarks`] (already in the retargeter's hand frame);
//! 3. retarget with [`VectorRetargeter::solve`], warm-started from (and smoothed towards) the
//!    previous solution, with α = 1.05 / size, the per-demonstrator calibration that makes
//!    vector retargeting size-invariant (the built-in config's α = 1.05 is for a size-1 hand);
//! 4. clamp into the hand's joint limits, record it as the step's command, command the
//!    simulated hand and [`World::step`].
//!
//! The demo runs from t = 0 (the open hand) until [`SkillDemoConfig::hold_s`] after the pace's
//! [`HumanTiming::end_s`]: round((end_s + hold_s) · rate) steps. Nothing non-finite reaches the
//! world: a retargeting failure or a non-finite command is an error naming the demo and step.
//!
//! ```
//! use nestdex_sim::demos::{SkillDemoConfig, skill_demo};
//! use nestdex_sim::human::HumanSkill;
//! use nestdex_sim::objects::ObjectKind;
//!
//! let mut config = SkillDemoConfig::new(HumanSkill::Grasp, vec![ObjectKind::Bottle]);
//! config.hold_s = 0.2;
//! let demo = skill_demo(&config, 0).unwrap();
//! assert_eq!(demo.object, ObjectKind::Bottle);
//! assert_eq!(demo.q.len(), demo.time.len());
//! assert!(demo.contact.iter().filter(|c| **c).count() >= 3);
//! ```

use nestdex_retarget::landmarks::key_vectors;
use nestdex_retarget::{RetargetConfig, VectorRetargeter};
use serde::{Deserialize, Serialize};

use crate::hand_model::{HandController, HumanModel};
use crate::human::{HumanHand, HumanSkill, HumanTiming};
use crate::objects::ObjectKind;
use crate::rng::Rng;
use crate::scene::{GraspScene, GraspTechnique, open_hand};
use crate::world::{World, WorldConfig};

/// Joints of the built-in hand (the columns of every recorded row).
pub const HAND_DOF: usize = 20;

/// Smallest demonstrator hand size drawn (relative to an 18.5 cm hand).
pub const MIN_HUMAN_SIZE: f64 = 0.9;
/// Largest demonstrator hand size drawn.
pub const MAX_HUMAN_SIZE: f64 = 1.1;

/// The retargeting scaling factor α of a size-1 demonstrator (the built-in config's).
const NOMINAL_ALPHA: f64 = 1.05;

/// What can go wrong making demonstrations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemoError {
    /// The configuration cannot produce demonstrations.
    #[error("skill demos: {0}")]
    Config(String),
    /// Demonstration `index` failed before its first step (scene or retargeter set-up).
    #[error("skill demo {index}: {message}")]
    Setup {
        /// The demo's index.
        index: usize,
        /// What went wrong.
        message: String,
    },
    /// Demonstration `index` failed at control step `step`.
    #[error("skill demo {index}, step {step}: {message}")]
    Step {
        /// The demo's index.
        index: usize,
        /// The control step.
        step: usize,
        /// What went wrong.
        message: String,
    },
}

/// `Result` with [`DemoError`].
pub type Result<T, E = DemoError> = std::result::Result<T, E>;

/// Per-object squeeze margin: how much further (in closure units, 0 = open … 1 = the skill's
/// fully closed pose) a finger closes after it first touches the object.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Squeeze {
    /// The soft scallion toy.
    pub scallion: f64,
    /// The heavy water bottle: firm, so that friction carries its weight when lifted.
    pub bottle: f64,
    /// The radish toy.
    pub radish: f64,
    /// The fragile paper cup: gentle, so the total normal force stays below its crush force.
    pub cup: f64,
}

impl Default for Squeeze {
    /// Scallion 0.06, bottle 0.10, radish 0.06, cup 0.015 (see the module documentation).
    fn default() -> Self {
        Squeeze {
            scallion: 0.06,
            bottle: 0.10,
            radish: 0.06,
            cup: 0.015,
        }
    }
}

impl Squeeze {
    /// The margin for `kind`.
    pub fn margin(&self, kind: ObjectKind) -> f64 {
        match kind {
            ObjectKind::Scallion => self.scallion,
            ObjectKind::Bottle => self.bottle,
            ObjectKind::Radish => self.radish,
            ObjectKind::Cup => self.cup,
        }
    }
}

/// How to make a set of demonstrations of one skill.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkillDemoConfig {
    /// The demonstrated skill.
    pub skill: HumanSkill,
    /// The objects, used in turn: demo i grasps `objects[i % objects.len()]`.
    pub objects: Vec<ObjectKind>,
    /// Number of demonstrations ([`skill_demos`]).
    pub demos: usize,
    /// Seed of everything random (human size and pace, object placement and size, read-out
    /// noise); demo i draws from its own streams of it.
    pub seed: u64,
    /// Object placement jitter (± m, in x and y).
    pub jitter_m: f64,
    /// Object size variation (± relative).
    pub size_variation: f64,
    /// How long the demonstrator holds the closed hand after the pace ends (s).
    pub hold_s: f64,
    /// Per-object squeeze margins.
    pub squeeze: Squeeze,
    /// The demonstrator's hand: contact cue, reaction time, finger wander (the contact
    /// threshold also decides [`SkillDemo::contact_s`]).
    pub human: HumanModel,
    /// The simulated world's settings (its rate is the recording rate).
    pub world: WorldConfig,
    /// How the hand is placed on upright objects and what the thumb does
    /// ([`GraspTechnique`]; with [`GraspTechnique::ThumbPost`] the thumb is held at
    /// [`crate::scene::THUMB_POST`] on upright objects instead of retargeted).
    #[serde(default)]
    pub technique: GraspTechnique,
}

impl SkillDemoConfig {
    /// `skill` on `objects` with the defaults: 10 demos, seed 0, 1 cm jitter, ±5 % object size,
    /// 1 s hold, [`Squeeze::default`], [`HumanModel::default`], [`WorldConfig::default`].
    pub fn new(skill: HumanSkill, objects: Vec<ObjectKind>) -> Self {
        SkillDemoConfig {
            skill,
            objects,
            demos: 10,
            seed: 0,
            jitter_m: 0.01,
            size_variation: 0.05,
            hold_s: 1.0,
            squeeze: Squeeze::default(),
            human: HumanModel::default(),
            world: WorldConfig::default(),
            technique: GraspTechnique::Wrap,
        }
    }

    /// The paper's grasp set-up: the power grasp on all four objects of the grasp set, 10 demos.
    pub fn grasp() -> Self {
        SkillDemoConfig::new(HumanSkill::Grasp, ObjectKind::ALL.to_vec())
    }

    /// Checks the settings (finite, non-negative, at least one object, a positive rate).
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, v: f64| {
            DemoError::Config(format!("{what} must be finite and ≥ 0, got {v}"))
        };
        if self.objects.is_empty() {
            return Err(DemoError::Config("no objects".into()));
        }
        for (what, v) in [
            ("jitter_m", self.jitter_m),
            ("size_variation", self.size_variation),
            ("hold_s", self.hold_s),
            ("squeeze.scallion", self.squeeze.scallion),
            ("squeeze.bottle", self.squeeze.bottle),
            ("squeeze.radish", self.squeeze.radish),
            ("squeeze.cup", self.squeeze.cup),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(what, v));
            }
        }
        self.human
            .validate()
            .map_err(|e| DemoError::Config(e.to_string()))?;
        if self.size_variation >= 0.5 {
            return Err(DemoError::Config(format!(
                "size_variation must be below 0.5, got {}",
                self.size_variation
            )));
        }
        let rate = self.world.rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(DemoError::Config(format!(
                "world.rate_hz must be finite and > 0, got {rate}"
            )));
        }
        Ok(())
    }

    /// The object of demo `index`.
    pub fn object(&self, index: usize) -> Option<ObjectKind> {
        (!self.objects.is_empty()).then(|| self.objects[index % self.objects.len()])
    }
}

/// One recorded demonstration: what the paper's D_in holds (time, q, effort) and how it went.
#[derive(Clone, Debug, PartialEq)]
pub struct SkillDemo {
    /// The demo's index in its set.
    pub index: usize,
    /// The skill.
    pub skill: HumanSkill,
    /// The object grasped.
    pub object: ObjectKind,
    /// The demonstrator's hand size.
    pub human_size: f64,
    /// The demonstrator's pace (tremor included).
    pub timing: HumanTiming,
    /// Duration (s): the pace's end plus the hold.
    pub duration_s: f64,
    /// Time of each step (s), k / rate for k = 0 … T − 1.
    pub time: Vec<f64>,
    /// Measured hand joint positions at each step (before that step's command).
    pub q: Vec<[f64; HAND_DOF]>,
    /// Measured hand joint efforts (servo torques) at each step.
    pub effort: Vec<[f64; HAND_DOF]>,
    /// The retargeted command sent at each step (clamped into the hand's limits).
    pub commands: Vec<[f64; HAND_DOF]>,
    /// The demonstrator's per-finger closure at each step (thumb … little).
    pub closure: Vec<[f64; 5]>,
    /// Time each finger (thumb … little) first touched the object, if it did.
    pub contact_s: [Option<f64>; 5],
    /// Whether each finger touched the object at some point.
    pub contact: [bool; 5],
    /// Normal force on each finger at the end (N).
    pub final_finger_force: [f64; 5],
    /// Total normal force of the hand on the object at the end (N).
    pub final_normal_force: f64,
    /// Largest total normal force during the demo (N).
    pub peak_force: f64,
    /// Whether the object was crushed.
    pub crushed: bool,
    /// The retargeting residual (the solver's mean key-vector error, m), averaged over the steps.
    pub mean_retarget_error: f64,
}

impl SkillDemo {
    /// Number of recorded steps T.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// True when nothing was recorded (never for a demo made by [`skill_demo`]).
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// Whole-hand effort Σ|e_j| at step `t`.
    pub fn total_effort(&self, t: usize) -> f64 {
        self.effort[t].iter().map(|e| e.abs()).sum()
    }
}

/// The generator of demo `index`: seeded with the `index`-th output of a SplitMix64 sequence
/// started at `seed` (so demos are independent of each other and of how many are made).
fn demo_rng(seed: u64, index: usize) -> Rng {
    /// SplitMix64's state increment: the k-th output of `Rng::new(s)` depends on s + (k+1)·γ.
    const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;
    const SALT: u64 = 0x5EED_DE30_0000_0001;
    let mut master = Rng::new((seed ^ SALT).wrapping_add(GAMMA.wrapping_mul(index as u64)));
    Rng::new(master.next_u64())
}

/// Demo `index` of `config` (the same index and config give the same demo, bit for bit).
pub fn skill_demo(config: &SkillDemoConfig, index: usize) -> Result<SkillDemo> {
    skill_demo_with_world(config, index).map(|(demo, _)| demo)
}

/// All `config.demos` demonstrations, in index order.
pub fn skill_demos(config: &SkillDemoConfig) -> Result<Vec<SkillDemo>> {
    config.validate()?;
    (0..config.demos).map(|i| skill_demo(config, i)).collect()
}

/// Like [`skill_demo`], and also the world as the demo left it (the hand still closed on the
/// object, commanded with the last command), e.g. to lift the object afterwards.
pub fn skill_demo_with_world(config: &SkillDemoConfig, index: usize) -> Result<(SkillDemo, World)> {
    skill_demo_on(config, index, |world| {
        Ok::<_, std::convert::Infallible>(world)
    })
}

/// The physics a demonstration is recorded on: the embedded [`World`], or another engine that
/// mirrors its state into one after every control period ([`World::mirror`]), so the
/// demonstrator reads the hand and sees finger contacts the same way on both.
pub trait DemoPhysics {
    /// What can go wrong stepping it.
    type Error: std::fmt::Display;
    /// The world the demonstrator reads (hand read-outs, finger forces, the object).
    fn world_mut(&mut self) -> &mut World;
    /// Commands pair 0's hand with `command` and advances one control period.
    fn advance(&mut self, command: &[f64; HAND_DOF]) -> Result<(), Self::Error>;
}

impl DemoPhysics for World {
    type Error = std::convert::Infallible;
    fn world_mut(&mut self) -> &mut World {
        self
    }
    fn advance(&mut self, command: &[f64; HAND_DOF]) -> Result<(), Self::Error> {
        self.pair_mut(0).hand.command.copy_from_slice(command);
        self.step();
        Ok(())
    }
}

/// Demo `index` of `config` recorded on the physics `physics` builds from the demo's world
/// (the scene at its initial state); returns the demo and the physics as the demo left it.
pub fn skill_demo_on<P: DemoPhysics, E: std::fmt::Display>(
    config: &SkillDemoConfig,
    index: usize,
    physics: impl FnOnce(World) -> std::result::Result<P, E>,
) -> Result<(SkillDemo, P)> {
    config.validate()?;
    let Some(object) = config.object(index) else {
        return Err(DemoError::Config("no objects".into()));
    };
    let setup = |message: String| DemoError::Setup { index, message };
    let mut rng = demo_rng(config.seed, index);
    let human_size = rng.range(MIN_HUMAN_SIZE, MAX_HUMAN_SIZE);
    let timing_seed = rng.next_u64();
    let scene_seed = rng.next_u64();
    let world_seed = rng.next_u64();
    let human = HumanHand::new(human_size)
        .ok_or_else(|| setup(format!("hand size {human_size} out of range")))?;
    let timing = HumanTiming::sample(timing_seed);
    let scene = GraspScene::with_technique(
        object,
        scene_seed,
        config.jitter_m,
        config.size_variation,
        config.technique,
    );
    let thumb = config.technique.thumb(&scene.spec);
    let mut physics = physics(scene.world(config.world.clone(), world_seed))
        .map_err(|e| setup(format!("physics: {e}")))?;
    let world = physics.world_mut();

    let mut rcfg = RetargetConfig::builtin_hand();
    rcfg.scaling_factor = NOMINAL_ALPHA / human_size;
    let solver: VectorRetargeter = rcfg
        .build(nestdex_kinematics::robots::hand())
        .map_err(|e| setup(format!("retargeter: {e}")))?;
    let names: Vec<&str> = solver.tree().dof_names().collect();
    let sim_names: Vec<&str> = world.hand_tree().dof_names().collect();
    if names != sim_names || names.len() != HAND_DOF {
        return Err(setup(format!(
            "retargeter joints {names:?} do not match the simulated hand's {sim_names:?}"
        )));
    }
    let lower = world.hand_tree().lower_limits();
    let upper = world.hand_tree().upper_limits();
    let mut ws = solver.workspace();
    let mut key = vec![nalgebra::Vector3::zeros(); solver.vector_count()];
    let mut last = open_hand();
    let mut solution = last.clone();

    let rate = config.world.rate_hz;
    let duration_s = timing.end_s() + config.hold_s;
    let steps = ((duration_s * rate).round() as usize).max(1);
    let margin = config.squeeze.margin(object);

    let mut demo = SkillDemo {
        index,
        skill: config.skill,
        object,
        human_size,
        timing,
        duration_s,
        time: Vec::with_capacity(steps),
        q: Vec::with_capacity(steps),
        effort: Vec::with_capacity(steps),
        commands: Vec::with_capacity(steps),
        closure: Vec::with_capacity(steps),
        contact_s: [None; 5],
        contact: [false; 5],
        final_finger_force: [0.0; 5],
        final_normal_force: 0.0,
        peak_force: 0.0,
        crushed: false,
        mean_retarget_error: 0.0,
    };
    let mut hand = HandController::new(&config.human, margin, rate, world_seed)
        .map_err(|e| setup(e.to_string()))?;
    let (mut q, mut e) = ([0.0; HAND_DOF], [0.0; HAND_DOF]);
    for step in 0..steps {
        let fail = |message: String| DemoError::Step {
            index,
            step,
            message,
        };
        let t = step as f64 / rate;
        physics.world_mut().read_hand(0, &mut q, &mut e);
        demo.time.push(t);
        demo.q.push(q);
        demo.effort.push(e);

        let mut touching = [false; 5];
        for (f, touch) in touching.iter_mut().enumerate() {
            *touch = physics.world_mut().finger_force(0, f) > config.human.contact_threshold_n;
            if *touch && demo.contact_s[f].is_none() {
                demo.contact_s[f] = Some(t);
                demo.contact[f] = true;
            }
        }
        let closure = hand.step(timing.closure(t), touching);
        demo.closure.push(closure);

        let pose = timing.apply_tremor(&config.skill.pose(closure), t);
        let landmarks = human.landmarks(&pose);
        if !landmarks.iter().all(|p| p.iter().all(|v| v.is_finite())) {
            return Err(fail("the human hand's landmarks are not finite".into()));
        }
        key_vectors(&landmarks, solver.human_pairs(), &mut key);
        let report = solver
            .solve(&key, &last, &last, &mut ws, &mut solution)
            .map_err(|e| fail(format!("retargeting: {e}")))?;
        demo.mean_retarget_error += report.mean_error / steps as f64;
        let mut command = [0.0; HAND_DOF];
        for (j, c) in command.iter_mut().enumerate() {
            *c = solution[j].clamp(lower[j], upper[j]);
        }
        if let Some(t) = thumb {
            command[..4].copy_from_slice(&t);
        }
        if let Some(j) = command.iter().position(|c| !c.is_finite()) {
            return Err(fail(format!(
                "retargeted command of joint {j} is not finite"
            )));
        }
        last.copy_from_slice(&solution);
        demo.commands.push(command);
        physics
            .advance(&command)
            .map_err(|e| fail(format!("physics: {e}")))?;
    }
    let world = physics.world_mut();
    for (f, force) in demo.final_finger_force.iter_mut().enumerate() {
        *force = world.finger_force(0, f);
    }
    let obj = &world.objects()[0];
    demo.final_normal_force = obj.normal_force;
    demo.peak_force = obj.peak_force;
    demo.crushed = obj.crushed;
    // The demonstration starts when the skill starts: the steps before the human's first
    // motion (their reaction delay) are dropped, so every demo begins at motion onset. A
    // proprioceptive policy cannot tell "wait" from "go" in a motionless history; the copilot's
    // operator decides when to start, through the clutch.
    let onset =
        ((demo.timing.delay_s * rate).floor() as usize).min(demo.time.len().saturating_sub(1));
    if onset > 0 {
        let t0 = onset as f64 / rate;
        demo.time.truncate(demo.time.len() - onset);
        demo.q.drain(..onset);
        demo.effort.drain(..onset);
        demo.commands.drain(..onset);
        demo.closure.drain(..onset);
        for c in demo.contact_s.iter_mut().flatten() {
            *c -= t0;
        }
        demo.duration_s -= t0;
    }
    Ok((demo, physics))
}
