//! The simulator's tasks on MuJoCo physics (feature `mujoco`): [`MujocoPlatform`] draws each
//! episode exactly as [`SimPlatform`] does — the same scene from the same seed, the same
//! scripted operator (leader and clutch) — but the follower arm, hand and wrist camera are
//! `nestdex-mujoco`'s devices over a MuJoCo model of that scene ([`scene_spec`]). After every
//! control period MuJoCo's state is mirrored into the simulator's world ([`World::mirror`]), so
//! the task's own success check and the scripted operator's looks (did the object come up?) read
//! MuJoCo's physics; the direct-retargeting baseline's operator sees MuJoCo's contacts the same
//! way.

use nestdex_copilot::collect::Diagnosis as RunDiagnosis;
use nestdex_copilot::{OperatorIntent, Platform, TaskJudge, Tasks};
use nestdex_data::DatasetDescription;
use nestdex_hardware::bench::{GraspBench, Placement as BenchPlacement};
use nestdex_hardware::{DeviceFactory, OperatorPairs, PairDevices, RobotPair, RobotPairs};
use nestdex_kinematics::robots;
use nestdex_mujoco::devices::{
    CameraSpec, MjArm, MjCamera, MjHand, SharedMjWorld, share, share_observed,
};
use nestdex_mujoco::engine::MjWorld;
use nestdex_mujoco::scene::{
    ArmDrive, Contacts, HandDrive, JointDrive, ObjectBody, PairBody, Placement, SceneSpec, Solid,
    TargetDisc,
};

use crate::camera::CameraConfig;
use crate::demo_set::DemoEngine;
use crate::demos::{DemoError, DemoPhysics, HAND_DOF, SkillDemo, SkillDemoConfig, skill_demo_on};
use crate::devices::SharedWorld;
use crate::geometry::{Pose, Shape};
use crate::platform::{SimPlatform, UnknownTask, run_diagnosis};
use crate::reactive::{ReactiveClutch, ReactiveLeader};
use crate::scene::GraspTechnique;
use crate::tasks::TaskKind;
use crate::teleop::RetargetedOperators;
use crate::world::{Mirrored, MirroredObject, MirroredPair, World, palm_mount};

fn placement(p: &Pose) -> Placement {
    Placement {
        rot: p.rot,
        pos: p.pos,
    }
}

/// The MuJoCo scene of a simulator world as it stands: its pairs at their current joints, its
/// objects where they are (shape, mass, friction, colour), its targets, and its hand and arm
/// drive parameters; 2 kHz physics as the world's substeps give.
pub fn scene_spec(world: &World) -> SceneSpec {
    let config = world.config();
    let dof = world.hand_tree().dof();
    SceneSpec {
        pairs: world
            .pairs()
            .iter()
            .map(|p| PairBody {
                base: placement(&p.base),
                arm_q: p.arm_q.clone(),
                hand_q: p.hand.link.clone(),
            })
            .collect(),
        objects: world
            .objects()
            .iter()
            .enumerate()
            .map(|(i, o)| ObjectBody {
                name: format!("{}{i}", o.spec.kind.name()),
                solid: match o.spec.shape {
                    Shape::Sphere { radius } => Solid::Sphere { radius },
                    Shape::Cylinder {
                        radius,
                        half_height,
                    } => Solid::Cylinder {
                        radius,
                        half_height,
                    },
                    Shape::Box { half } => Solid::Box { half },
                    Shape::Capsule {
                        radius,
                        half_length,
                    } => Solid::Capsule {
                        radius,
                        half_length,
                    },
                },
                pose: placement(&o.pose),
                mass: o.spec.mass,
                friction: o.spec.friction,
                rgb: o.spec.colour,
            })
            .collect(),
        targets: world
            .targets()
            .iter()
            .map(|t| TargetDisc {
                centre: t.centre,
                radius: t.radius,
                rgb: t.colour,
            })
            .collect(),
        hand: HandDrive {
            joints: (0..dof)
                .map(|j| {
                    let s = config.hand.roles[j % 4];
                    JointDrive {
                        kp: s.kp,
                        kd: s.kd,
                        torque_limit: s.torque_limit,
                        transmission_k: s.transmission_k,
                        transmission_b: s.transmission_b,
                        motor_inertia: s.motor_inertia,
                        link_inertia: s.link_inertia,
                        link_damping: s.link_damping,
                    }
                })
                .collect(),
            command_lag_s: config.hand.command_lag_s,
            urdf_link_inertia: false,
        },
        arm: ArmDrive {
            omega: config.arm.omega,
            zeta: config.arm.zeta,
            inertia: config.arm.inertia,
        },
        palm_mount: placement(&palm_mount()),
        flange: "flange".into(),
        timestep: 1.0 / (config.rate_hz * config.substeps as f64),
        table_half: [1.0, 1.0],
        table_rgb: [180, 150, 110],
        contacts: CONTACTS,
    }
}

/// The friction model of the simulator's scenes on MuJoCo: elliptic cones with impratio 10
/// (MuJoCo's defaults are pyramidal cones and 1), the one contact setting changed from MuJoCo's
/// defaults. Measured (`tests/integration/mujoco.rs`, `docs/simulator.md`): a MuJoCo grasp
/// demonstration replayed through the clutch on the bottle task holds the bottle 5.1 s at
/// least 5 cm up in 3 of 3 episodes with these; with MuJoCo's defaults the same grasp lets it
/// creep 5 mm through the fingers after 0.7–0.9 s up, failing all 3 on slip.
pub const CONTACTS: Contacts = Contacts {
    elliptic: true,
    impratio: 10.0,
};

/// A MuJoCo model of `world`'s scene as it stands ([`scene_spec`]) with the friction model
/// `contacts`, the built-in arm and hand, the world's substeps per control period.
fn model_of(world: &World, contacts: Contacts) -> Result<MjWorld, nestdex_mujoco::Error> {
    let mut spec = scene_spec(world);
    spec.contacts = contacts;
    let (arm, hand) = (robots::arm(), robots::hand());
    let capsules = robots::hand_capsules(&hand);
    MjWorld::new(&spec, &arm, &hand, &capsules, world.config().substeps)
}

/// The wrist camera of `config` as a MuJoCo camera.
pub fn camera_spec(config: &CameraConfig) -> CameraSpec {
    CameraSpec {
        width: config.width,
        height: config.height,
        fov_deg: config.fov_deg,
        pose_in_palm: placement(&config.pose_in_palm()),
    }
}

/// MuJoCo's state after a control period, as [`World::mirror`] takes it (`links`: the hand
/// tree's link count).
pub fn mirrored(mj: &MjWorld, links: usize) -> Mirrored {
    Mirrored {
        pairs: (0..mj.pair_count())
            .map(|k| {
                let (arm, n) = (mj.arm_dof(k), mj.hand_dof(k));
                let mut p = MirroredPair {
                    arm_q: vec![0.0; arm],
                    hand_motor: vec![0.0; n],
                    hand_link: vec![0.0; n],
                    hand_torque: vec![0.0; n],
                };
                mj.arm_positions(k, &mut p.arm_q);
                mj.hand_motor_positions(k, &mut p.hand_motor);
                mj.hand_link_positions(k, &mut p.hand_link);
                mj.hand_efforts(k, &mut p.hand_torque);
                p
            })
            .collect(),
        objects: (0..mj.object_count())
            .map(|i| {
                let p = mj.object_pose(i);
                MirroredObject {
                    pose: Pose::new(p.rot, p.pos),
                    hand: (0..mj.pair_count())
                        .map(|k| mj.hand_object_contacts(k, i))
                        .collect(),
                    hand_links: (0..mj.pair_count())
                        .map(|k| {
                            let mut f = vec![0.0; links];
                            mj.hand_link_forces(k, i, &mut f);
                            f
                        })
                        .collect(),
                    table_force: mj.table_force(i),
                }
            })
            .collect(),
    }
}

/// A simulator task on MuJoCo physics.
pub struct MujocoPlatform {
    sim: SimPlatform,
    camera: CameraConfig,
    contacts: Contacts,
}

impl MujocoPlatform {
    /// `sim`'s task, scenes and operator on MuJoCo, the operator grasping upright objects
    /// with [`GraspTechnique::ThumbPost`] (the technique that lifts them on MuJoCo; see
    /// [`crate::scene::GraspTechnique`]).
    pub fn new(sim: SimPlatform) -> Self {
        Self::with_grasp(sim, GraspTechnique::ThumbPost)
    }

    /// [`MujocoPlatform::new`] with the operator grasping upright objects as `technique` does
    /// (e.g. [`GraspTechnique::Wrap`] to measure the embedded simulator's grasp on MuJoCo).
    pub fn with_grasp(sim: SimPlatform, technique: GraspTechnique) -> Self {
        MujocoPlatform {
            sim: sim.with_grasp(technique),
            camera: CameraConfig::default(),
            contacts: CONTACTS,
        }
    }

    /// Plays the scenes with the friction model `contacts` instead of [`CONTACTS`] (e.g.
    /// [`Contacts::default`], MuJoCo's own defaults, to measure what they change).
    pub fn with_contacts(self, contacts: Contacts) -> Self {
        MujocoPlatform { contacts, ..self }
    }

    /// Task `task` with scenes drawn from `seed`.
    pub fn named(task: &str, seed: u64) -> Result<Self, UnknownTask> {
        let sim = SimPlatform::named(task, seed).map_err(|e| UnknownTask {
            platform: "mujoco",
            ..e
        })?;
        Ok(Self::new(sim))
    }

    /// Plays these scenes instead of drawing them from the seed (as
    /// [`SimPlatform::with_scene_seeds`]).
    pub fn with_scene_seeds(self, seeds: Vec<u64>) -> Self {
        MujocoPlatform {
            sim: self.sim.with_scene_seeds(seeds),
            ..self
        }
    }

    /// The simulator platform whose episodes this one plays.
    pub fn sim(&self) -> &SimPlatform {
        &self.sim
    }

    /// The task.
    pub fn kind(&self) -> TaskKind {
        self.sim.kind()
    }

    /// A MuJoCo model of `world`'s scene whose state is mirrored into `world` after every
    /// control period.
    fn physics(&self, world: &SharedWorld) -> Result<SharedMjWorld, nestdex_mujoco::Error> {
        let mj = {
            let w = world.lock().map_err(|_| {
                nestdex_mujoco::Error::Scene("the simulator's world is poisoned".into())
            })?;
            model_of(&w, self.contacts)?
        };
        let hand = robots::hand();
        let mirror = world.clone();
        let links = hand.link_count();
        Ok(share_observed(
            mj,
            Box::new(move |mj: &MjWorld| {
                if let Ok(mut w) = mirror.lock() {
                    w.mirror(&mirrored(mj, links));
                }
            }),
        ))
    }

    fn robot(&self, mj: &SharedMjWorld, k: usize) -> RobotPair<MjArm, MjHand, MjCamera> {
        RobotPair {
            arm: MjArm::new(mj.clone(), k, robots::arm().limits()),
            hand: MjHand::new(mj.clone(), k, robots::hand().limits()),
            camera: MjCamera::new(mj.clone(), k, camera_spec(&self.camera)),
        }
    }
}

impl DeviceFactory for MujocoPlatform {
    type Leader = ReactiveLeader;
    type Clutch = ReactiveClutch;
    type Arm = MjArm;
    type Hand = MjHand;
    type Camera = MjCamera;
    type Error = nestdex_mujoco::Error;

    fn operator_episode(&mut self, episode: u64) -> Result<OperatorPairs<Self>, Self::Error> {
        let (world, scripts) = self.sim.operator_scripts(episode);
        let mj = self.physics(&world)?;
        let dof = robots::arm().dof();
        Ok(scripts
            .into_iter()
            .enumerate()
            .map(|(k, script)| {
                let r = self.robot(&mj, k);
                PairDevices {
                    leader: ReactiveLeader::new(script.clone(), k, dof),
                    clutch: ReactiveClutch::new(script, k),
                    arm: r.arm,
                    hand: r.hand,
                    camera: r.camera,
                }
            })
            .collect())
    }

    fn robot_episode(&mut self, episode: u64) -> Result<RobotPairs<Self>, Self::Error> {
        let (world, pairs) = self.sim.robot_world(episode);
        let mj = self.physics(&world)?;
        Ok((0..pairs).map(|k| self.robot(&mj, k)).collect())
    }

    fn arm_limits(&self, pair: usize) -> Vec<(f64, f64)> {
        self.sim.arm_limits(pair)
    }
}

impl TaskJudge<MjArm, MjHand> for MujocoPlatform {
    /// The simulator's success check on the mirrored state.
    fn judge(&mut self, step: usize, _arms: &[&MjArm], _hands: &[&MjHand]) -> Option<bool> {
        self.sim.judge_step(step)
    }

    fn diagnosis(&self, success: bool) -> Option<RunDiagnosis> {
        self.sim.sim_diagnosis(success).map(|d| run_diagnosis(&d))
    }
}

impl Platform for MujocoPlatform {
    fn task(&self) -> &str {
        self.sim.task()
    }

    fn description(&self) -> DatasetDescription {
        let mut d = self.sim.description();
        d.name = format!("mujoco-{}", self.sim.task());
        d
    }

    fn max_steps(&self) -> usize {
        self.sim.max_steps()
    }

    fn scene_seed(&self, episode: u64) -> u64 {
        self.sim.scene_seed(episode)
    }

    fn skill_order(&self) -> Option<Vec<String>> {
        self.sim.skill_order()
    }

    fn scene_state(&self) -> Option<Vec<f64>> {
        self.sim.scene_state()
    }

    fn operator_intent(&self) -> Option<std::sync::Arc<dyn OperatorIntent>> {
        self.sim.operator_intent()
    }

    /// The direct-retargeting baseline's operator ([`RetargetedOperators`]) seeing MuJoCo's
    /// contacts through the mirrored world, grasping as the MuJoCo demonstrator does: the
    /// thumb post on upright objects and the MuJoCo squeeze ([`DemoEngine::Mujoco`]), so the
    /// baseline and the copilot's demonstrations use the same technique.
    fn operator_hands(
        &self,
        model: &nestdex_copilot::OperatorModel,
    ) -> Option<Box<dyn nestdex_copilot::OperatorHands>> {
        Some(Box::new(RetargetedOperators {
            model: crate::platform::human_model(model),
            world: self.sim.current_world(),
            technique: self.sim.grasp(),
            squeeze: DemoEngine::Mujoco.squeeze(),
        }))
    }
}

/// Every simulator task on MuJoCo ([`Tasks`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct MujocoTasks;

impl Tasks for MujocoTasks {
    type Platform = MujocoPlatform;
    type Error = UnknownTask;
    fn names(&self) -> Vec<String> {
        crate::platform::SimTasks.names()
    }
    fn platform(&self, task: &str, seed: u64) -> Result<MujocoPlatform, UnknownTask> {
        MujocoPlatform::named(task, seed)
    }
    fn selection_tasks(&self) -> Vec<String> {
        crate::platform::SimTasks.selection_tasks()
    }
}

/// A skill demonstration's physics on MuJoCo ([`DemoPhysics`]): the demonstration's scene (the
/// hand at the grasp pose, the object free on the table) as a MuJoCo model, its state mirrored
/// into the demonstration's world after every control period, so the demonstrator reads the
/// hand and sees each finger's contact force from MuJoCo.
pub struct MujocoDemo {
    mj: MjWorld,
    world: World,
    links: usize,
}

impl MujocoDemo {
    /// `world`'s scene on MuJoCo.
    pub fn new(world: World) -> Result<Self, nestdex_mujoco::Error> {
        Ok(MujocoDemo {
            mj: model_of(&world, CONTACTS)?,
            world,
            links: robots::hand().link_count(),
        })
    }

    /// The MuJoCo model and its state.
    pub fn mujoco(&self) -> &MjWorld {
        &self.mj
    }

    /// The MuJoCo model and its state, to go on after the demonstration (lift the arm).
    pub fn mujoco_mut(&mut self) -> &mut MjWorld {
        &mut self.mj
    }

    /// The simulator's world as last mirrored.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// One control period with the arm commanded to `arm_q` and the hand to `hand_q`, then
    /// the mirror.
    pub fn step_with(
        &mut self,
        arm_q: &[f64],
        hand_q: &[f64],
    ) -> Result<(), nestdex_mujoco::Error> {
        self.mj.command_arm(0, arm_q)?;
        self.mj.command_hand(0, hand_q)?;
        self.mj.step()?;
        self.world.mirror(&mirrored(&self.mj, self.links));
        Ok(())
    }
}

impl DemoPhysics for MujocoDemo {
    type Error = nestdex_mujoco::Error;
    fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }
    fn advance(&mut self, command: &[f64; HAND_DOF]) -> Result<(), Self::Error> {
        self.mj.command_hand(0, command)?;
        self.mj.step()?;
        self.world.mirror(&mirrored(&self.mj, self.links));
        Ok(())
    }
}

/// Demo `index` of `config` recorded on MuJoCo physics ([`MujocoDemo`]), and the physics as
/// the demo left it.
pub fn mujoco_skill_demo(
    config: &SkillDemoConfig,
    index: usize,
) -> Result<(SkillDemo, MujocoDemo), DemoError> {
    skill_demo_on(config, index, MujocoDemo::new)
}

/// All `config.demos` demonstrations recorded on MuJoCo, in index order.
pub fn mujoco_skill_demos(config: &SkillDemoConfig) -> Result<Vec<SkillDemo>, DemoError> {
    config.validate()?;
    (0..config.demos)
        .map(|i| mujoco_skill_demo(config, i).map(|(d, _)| d))
        .collect()
}

/// Why [`MujocoGraspBench`] could not place an object.
#[derive(Debug, thiserror::Error)]
pub enum MujocoBenchError {
    /// An object the simulator does not have.
    #[error(transparent)]
    Unknown(#[from] crate::bench::UnknownObject),
    /// The scene did not build on MuJoCo.
    #[error(transparent)]
    Mujoco(#[from] nestdex_mujoco::Error),
}

/// Q5's grasp bench on MuJoCo ([`GraspBench`]): the grasp scene of
/// [`crate::bench::SimGraspBench`] (the hand on its arm at one object's grasp pose, the
/// object resting on the table) placed as the MuJoCo platform's operator places it
/// ([`GraspTechnique::ThumbPost`]), on MuJoCo physics ([`CONTACTS`]); the normal force is
/// MuJoCo's hand–object contact force.
#[derive(Clone, Copy, Debug, Default)]
pub struct MujocoGraspBench;

impl GraspBench for MujocoGraspBench {
    type Hand = MjHand;
    type Error = MujocoBenchError;

    fn objects(&self) -> Vec<String> {
        crate::bench::SimGraspBench.objects()
    }

    fn demonstration_placement(&self, seed: u64) -> BenchPlacement {
        crate::bench::SimGraspBench.demonstration_placement(seed)
    }

    fn place(&mut self, object: &str, at: &BenchPlacement) -> Result<MjHand, MujocoBenchError> {
        let kind = crate::objects::ObjectKind::named(object).ok_or_else(|| {
            crate::bench::UnknownObject {
                name: object.to_string(),
                known: self.objects().join(", "),
            }
        })?;
        let scene = crate::scene::GraspScene::with_technique(
            kind,
            at.seed,
            at.jitter_m,
            at.size_variation,
            GraspTechnique::ThumbPost,
        );
        let world = scene.world(crate::world::WorldConfig::default(), at.seed);
        let mj = model_of(&world, CONTACTS)?;
        Ok(MjHand::new(share(mj), 0, robots::hand().limits()))
    }

    fn normal_force(&self, hand: &MjHand) -> f64 {
        hand.world()
            .lock()
            .map_or(f64::NAN, |s| s.world.hand_object_contacts(hand.pair(), 0).1)
    }
}
