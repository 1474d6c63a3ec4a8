//! # nestdex-sim
//!
//! The simulated leader–follower platform of NestDex: pure Rust, deterministic from a seed and
//! many times faster than real time. It implements the `nestdex-hardware` traits, so the copilot
//! and the autonomous runner drive it exactly as they would drive a robot.
//!
//! * [`hand`]: the project's 20-DoF hand as position-servoed motors driving the finger links
//!   through compliant transmissions at 2 kHz; the position read-out is the motor encoder and
//!   the effort read-out the servo torque (noisy, quantised), so effort rises when a finger is
//!   blocked;
//! * [`world`]: the arm on its base, the hand on its flange, objects on a table; finger and
//!   palm capsules against primitive objects with spring–damper normal forces and anchored
//!   Coulomb friction, torques back to the joints through the Jacobian; a quasi-static grasp
//!   model (picked up when friction can carry the weight, slipping when it cannot, falling
//!   without contact; fragile objects crushed above their force limit);
//! * [`objects`]: the paper's grasp set (scallion toy, water bottle, radish toy, paper cup);
//! * [`camera`]: a ray-cast RGB wrist camera (64 × 64 by default);
//! * [`devices`]: [`devices::SimArm`], [`devices::SimHand`] and [`devices::SimCamera`] over one
//!   shared [`world::World`];
//! * [`scene`]: grasp poses, inverse kinematics placement ([`ik`]), ready-made scenes;
//! * [`human`]: a parametric human hand for synthetic skill demonstrations;
//! * [`hand_model`]: one model of the person's hand (contact cue after a reaction time, finger
//!   wander) for both the skill demonstrator and the direct-retargeting operator;
//! * [`demos`]: the synthetic hand-skill demonstrations D_in (a contact-aware human demonstrator
//!   retargeted onto the simulated hand; its measured positions and efforts recorded);
//! * [`operator`]: the scripted operator (leader-arm waypoints by IK, clutch profiles with
//!   hesitations and reversals, human-like variability); [`reactive`]: the same operator
//!   re-grasping within an attempt when an object did not come up with the hand;
//! * [`tasks`]: the tasks (bottle grasp, pick and place, a two-skill task, a bimanual lift), their
//!   scenes and success checks;
//! * [`platform`]: [`platform::SimPlatform`] (a task as a `nestdex_copilot::Platform`, with the
//!   retargeted operator's hands of [`teleop`] for the baseline) and [`platform::SimTasks`]
//!   (every task, a `nestdex_copilot::Tasks`); [`bench`]: [`bench::SimGraspBench`] (Q5's hand
//!   before one object); [`demo_set`]: the skill demonstrations written as a dataset
//!   (`nestdex skill-demos`); with the `mujoco` feature, [`mujoco`]: the same tasks on MuJoCo
//!   physics (`nestdex-mujoco`), their state mirrored back for the judges and the operator.
//!
//! `docs/simulator.md` documents the model, its parameters and what it does not model.
//!
//! ```
//! use nestdex_sim::objects::ObjectKind;
//! use nestdex_sim::scene::{GraspScene, closing_command};
//! use nestdex_sim::world::WorldConfig;
//!
//! // The open hand around a bottle; close it with a scripted command for one second.
//! let scene = GraspScene::new(ObjectKind::Bottle, 7, 0.0, 0.0);
//! let mut world = scene.world(WorldConfig::default(), 7);
//! world.pair_mut(0).hand.command.copy_from_slice(&closing_command(0.5));
//! for _ in 0..100 {
//!     world.step();
//! }
//! // The fingers met the bottle: contact force, and servo effort well above free motion.
//! assert!(world.objects()[0].normal_force > 1.0);
//! let effort: f64 = world.pairs()[0].hand.servo_torque.iter().map(|t| t.abs()).sum();
//! assert!(effort > 0.5);
//! ```

pub mod bench;
pub mod camera;
pub mod demo_set;
pub mod demos;
pub mod devices;
pub mod geometry;
pub mod hand;
pub mod hand_model;
pub mod human;
pub mod ik;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod objects;
pub mod operator;
pub mod platform;
pub mod reactive;
pub mod rng;
pub mod scene;
pub mod tasks;
pub mod teleop;
pub mod world;

pub use geometry::{Pose, Shape};
pub use rng::Rng;
