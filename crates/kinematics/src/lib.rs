//! # nestdex-kinematics
//!
//! Kinematic trees from URDF (parsed with `urdf-rs`), forward kinematics of every link, and
//! analytic Jacobians of points and key vectors, in f64 with nalgebra. Used by the retargeting
//! optimiser and the simulator; any URDF hand works.
//!
//! * revolute, continuous, prismatic and fixed joints; floating/planar joints are rejected with
//!   an error naming the joint;
//! * mimic joints (multiplier, offset) folded into their source joint, so q holds only the
//!   independent joints, in URDF order ([`BuildOptions::fold_mimic`] turns this off);
//! * joint limits ([`KinematicTree::lower_limits`], [`KinematicTree::clamp_to_limits`]);
//! * link lookup by name with an error for unknown names;
//! * [`FkState`] is a reusable workspace: [`KinematicTree::forward`] and the Jacobians
//!   ([`KinematicTree::point_jacobian`], [`KinematicTree::point_jacobian_in`],
//!   [`KinematicTree::vector_jacobian_in`]) allocate nothing per call;
//! * [`robots`]: the project's own 20-DoF hand and 7-DoF arm, embedded.
//!
//! ```
//! use nalgebra::{Matrix3xX, Vector3};
//! use nestdex_kinematics::{FkState, KinematicTree};
//!
//! let urdf = r#"<robot name="finger">
//!   <link name="base"/><link name="l1"/><link name="tip"/>
//!   <joint name="j1" type="revolute">
//!     <origin xyz="0 0 0.1" rpy="0 0 0"/><parent link="base"/><child link="l1"/>
//!     <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
//!   </joint>
//!   <joint name="tip_fixed" type="fixed">
//!     <origin xyz="0 0 0.05" rpy="0 0 0"/><parent link="l1"/><child link="tip"/>
//!   </joint>
//! </robot>"#;
//! let tree = KinematicTree::from_urdf_str(urdf)?;
//! let tip = tree.link("tip")?;
//! let mut fk = FkState::new(&tree);
//! tree.forward(&[std::f64::consts::FRAC_PI_2], &mut fk)?;
//! // Rotating 90° about y swings the 5 cm segment from +z to +x.
//! assert!((fk.position(tip) - Vector3::new(0.05, 0.0, 0.1)).norm() < 1e-12);
//! let mut jac = Matrix3xX::zeros(tree.dof());
//! tree.point_jacobian(&fk, tip, &Vector3::zeros(), &mut jac)?;
//! assert!((jac[(2, 0)] + 0.05).abs() < 1e-12); // dz/dθ = −0.05 m/rad at 90°
//! # Ok::<(), nestdex_kinematics::Error>(())
//! ```

mod error;
mod fk;
pub mod robots;
mod tree;

pub use error::{Error, Result};
pub use fk::FkState;
pub use tree::{Actuation, BuildOptions, Dof, Inertial, Joint, JointKind, KinematicTree};
