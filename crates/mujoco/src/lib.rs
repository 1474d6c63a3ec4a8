//! # nestdex-mujoco
//!
//! NestDex's simulated platform on MuJoCo physics, beside the embedded `nestdex-sim`: the
//! project's arm and 20-DoF hand (the same kinematic trees, the same contact capsules, the
//! same servo, transmission and arm gains), the paper's objects on a table, and the hardware
//! traits over a running model.
//!
//! * [`scene`]: a [`scene::SceneSpec`] (pairs, objects, targets, drives) written as MJCF by
//!   [`scene::write_mjcf`]; pure Rust, no MuJoCo needed;
//! * [`byo`]: a user's own MJCF hand with a mapping file (joints in command order, servo,
//!   camera body, capsules standing in for missing meshes), edited by [`byo::prepare`]; [`xml`]
//!   is the small element tree it edits;
//! * `engine` (feature `engine`): [`engine::MjWorld`], the compiled scene stepped one control
//!   period (20 substeps of 0.5 ms at 100 Hz) at a time;
//! * `devices` (feature `engine`): [`devices::MjArm`], [`devices::MjHand`] and
//!   [`devices::MjCamera`] (a ray-cast wrist camera through `mj_multiRay`, no GL context) over
//!   one shared world, and [`devices::MjByoHand`], a user's own hand as the copilot's hand.
//!
//! The `engine` feature links MuJoCo 3.17.0 through `mujoco-rs` 7.0.0. MuJoCo's shared library
//! comes from PyPI's `mujoco==3.17.0` wheel; point `MUJOCO_DYNAMIC_LINK_DIR` at a directory
//! holding `libmujoco.so` (see `docs/simulator.md`, or `crates/mujoco/setup-mujoco.sh`, which
//! makes one). Without the feature the crate only writes scenes.
//!
//! ```
//! use nestdex_kinematics::robots;
//! use nestdex_mujoco::scene::{
//!     ArmDrive, Contacts, HandDrive, JointDrive, ObjectBody, PairBody, Placement, SceneSpec, Solid,
//!     write_mjcf,
//! };
//!
//! let (arm, hand) = (robots::arm(), robots::hand());
//! let drive = JointDrive {
//!     kp: 12.0, kd: 0.04, torque_limit: 0.6, transmission_k: 3.0, transmission_b: 0.015,
//!     motor_inertia: 5e-5, link_inertia: 5e-5, link_damping: 2e-4,
//! };
//! let spec = SceneSpec {
//!     pairs: vec![PairBody {
//!         base: Placement::identity(),
//!         arm_q: vec![0.0; arm.dof()],
//!         hand_q: vec![0.0; hand.dof()],
//!     }],
//!     objects: vec![ObjectBody {
//!         name: "bottle".into(),
//!         solid: Solid::Cylinder { radius: 0.033, half_height: 0.1 },
//!         pose: Placement::at(0.5, 0.0, 0.1),
//!         mass: 0.45,
//!         friction: 0.55,
//!         rgb: [70, 130, 220],
//!     }],
//!     targets: vec![],
//!     hand: HandDrive {
//!         joints: vec![drive; hand.dof()],
//!         command_lag_s: 0.015,
//!         urdf_link_inertia: false,
//!     },
//!     arm: ArmDrive { omega: 30.0, zeta: 1.0, inertia: 0.3 },
//!     palm_mount: Placement::at(0.0, 0.0, 0.012),
//!     flange: "flange".into(),
//!     timestep: 5e-4,
//!     table_half: [1.0, 1.0],
//!     table_rgb: [180, 150, 110],
//!     contacts: Contacts::default(),
//! };
//! let capsules = robots::hand_capsules(&hand);
//! let mjcf = write_mjcf(&spec, &arm, &hand, &capsules).unwrap();
//! // One motor actuator per hand joint and one per arm joint; one capsule geom per capsule.
//! assert_eq!(mjcf.matches("<position ").count(), hand.dof() + arm.dof());
//! assert_eq!(mjcf.matches(r#"type="capsule" fromto"#).count(), capsules.len());
//! assert_eq!(mjcf.matches("<fixed ").count(), hand.dof());
//! ```

pub mod byo;
pub mod error;
pub mod scene;
pub mod xml;

#[cfg(feature = "engine")]
pub mod devices;
#[cfg(feature = "engine")]
pub mod engine;

pub use error::{Error, Result};
