//! # nestdex-retarget
//!
//! Human hand → robot hand, as NestDex collects its hand-skill demonstrations (Section 4.1.1):
//!
//! * [`landmarks`]: MediaPipe's 21 hand landmarks by name, the hand frame built from the wrist
//!   and knuckles (right hand: x out of the palm, z wrist → fingertips, y little finger → thumb;
//!   left mirrored) and human key vectors;
//! * [`camera`] and [`triangulate`]: calibrated pinhole cameras (JSON/YAML camera sets) and
//!   multi-view triangulation (DLT with conditioning, optional reprojection refinement,
//!   per-view confidences, outlier-view rejection; a landmark seen by fewer than two usable views
//!   is missing, never invented);
//! * [`config`]: dex-retargeting's YAML configs (vector, position, DexPilot) read as they are,
//!   unknown keys refused with the nearest known one, and how each loss maps onto Eq. 3
//!   (β = M·δ·normal_delta for vector retargeting);
//! * [`vector`]: the stateless Eq. 3 solver — Σ_i Huber_δ(‖α·v_i^h − v_i^r(q)‖) + β‖q − q_{t−1}‖²
//!   within joint limits, by bounded Levenberg–Marquardt on analytic Jacobians from
//!   `nestdex-kinematics`; the same solver serves position retargeting (Huber on each
//!   coordinate of link positions) and DexPilot (fingertip-pair and wrist vectors with its
//!   pinch switching kept between frames), each reproducing dex-retargeting 0.5.0's loss;
//! * [`sequence`]: one [`SequenceRetargeter`] per hand (warm start, low-pass filter, statistics),
//!   so each hand runs in its own thread.
//!
//! Bring your own hand: a URDF and a dex-retargeting config are all it takes (mimic
//! joints are folded into their source joint). Landmarks must be in the hand frame described
//! in [`landmarks::hand_frame`]; [`landmarks::to_hand_frame`] puts camera-frame landmarks there.
//!
//! ```
//! use nalgebra::Vector3;
//! use nestdex_kinematics::robots;
//! use nestdex_retarget::{RetargetConfig, VectorRetargeter};
//!
//! // The project's 20-DoF hand with its built-in 15-vector config.
//! let config = RetargetConfig::builtin_hand();
//! let solver: VectorRetargeter = config.build(robots::hand())?.with_beta(0.0);
//! let mut ws = solver.workspace();
//!
//! // Human key vectors that the robot reaches exactly at some posture q*.
//! let q_star: Vec<f64> = solver.tree().dofs().iter().map(|d| 0.3 * d.lower + 0.7 * d.upper).collect();
//! let mut robot = vec![Vector3::zeros(); solver.vector_count()];
//! solver.robot_vectors(&q_star, &mut ws, &mut robot)?;
//! let human: Vec<Vector3<f64>> = robot.iter().map(|v| v / config.scaling_factor).collect();
//!
//! // Solve from a perturbed start: the key vectors are matched to well under a millimetre.
//! let start: Vec<f64> = q_star.iter().map(|q| q - 0.1).collect();
//! let mut q = vec![0.0; solver.tree().dof()];
//! let report = solver.solve(&human, &start, &start, &mut ws, &mut q)?;
//! assert!(report.mean_error < 1e-4, "{}", report.mean_error);
//! # Ok::<(), nestdex_retarget::Error>(())
//! ```

pub mod camera;
pub mod config;
pub mod error;
pub mod landmark_csv;
pub mod landmarks;
pub mod sequence;
pub mod triangulate;
pub mod vector;

pub use camera::{Camera, CameraSet, Intrinsics};
pub use config::{RetargetConfig, RetargetKind};
pub use error::{Error, Result};
pub use landmarks::{Handedness, LANDMARK_COUNT, Landmark, Landmarks};
pub use sequence::{RetargetedSequence, SequenceRetargeter, SequenceStats};
pub use triangulate::{
    Detection, TriangulatedLandmark, Triangulation, Triangulator, TriangulatorConfig,
};
pub use vector::{SolveReport, SolverSettings, VectorRetargeter, Workspace};
