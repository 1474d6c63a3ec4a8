//! Scene construction: where the hand goes to grasp each object, arm placement by inverse
//! kinematics, and a ready-made single-object grasp scene.

use nalgebra::{Matrix3, Vector3};
use nestdex_kinematics::robots;
use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::ik::{Ik, IkSolution};
use crate::objects::{ObjectKind, ObjectSpec};
use crate::rng::Rng;
use crate::world::{PairInit, Target, World, WorldConfig, palm_mount};

/// The palm's orientation for grasping `spec` resting on the table (world frame):
///
/// * upright cylinders (bottle, cup) are wrapped from the side: the palm faces +x (away from the
///   robot), the fingers point along −y and curl around the vertical axis, the thumb is up;
/// * lying objects (scallion, radish, axis along y) are taken from above: the palm faces down,
///   the fingers point along +x and curl around the horizontal axis.
pub fn grasp_rotation(spec: &ObjectSpec) -> Matrix3<f64> {
    // Columns: palm x (normal, towards the object), palm y (thumb side), palm z (fingers).
    if spec.lying {
        Matrix3::from_columns(&[-Vector3::z(), Vector3::y(), Vector3::x()])
    } else {
        Matrix3::from_columns(&[Vector3::x(), Vector3::z(), -Vector3::y()])
    }
}

/// Where the object's centre sits in the palm frame in a grasp: in front of the palm (+x),
/// 24 mm clear of the palm plane so the open thumb does not touch it, between the fingers
/// (y = 0), level with the proximal phalanges (z = 0.10 m; 0.135 m for lying objects).
pub fn grasp_offset(spec: &ObjectSpec) -> Vector3<f64> {
    let r = object_radius(spec);
    // Lying objects sit further along the fingers: at z = 0.10 the index and middle MCPs would
    // be right over a thin toy and their fingers would close onto the table beside it.
    let z = if spec.lying { 0.135 } else { 0.10 };
    Vector3::new(0.024 + r, 0.0, z)
}

/// The palm pose that grasps an object at `object` (its world pose), backed off by `standoff`
/// metres along the palm normal (0: in grasp position).
pub fn grasp_pose(spec: &ObjectSpec, object: &Pose, standoff: f64) -> Pose {
    grasp_pose_with(spec, object, standoff, GraspTechnique::Wrap)
}

/// [`grasp_pose`] for the hand placed as `technique` places it.
pub fn grasp_pose_with(
    spec: &ObjectSpec,
    object: &Pose,
    standoff: f64,
    technique: GraspTechnique,
) -> Pose {
    let rot = grasp_rotation(spec);
    let offset = technique.offset(spec) + Vector3::new(standoff, 0.0, 0.0);
    Pose::new(rot, object.pos - rot * offset)
}

/// The built-in hand's thumb (`[mcp, abd, pip, dip]`, rad) as [`GraspTechnique::ThumbPost`]
/// holds it: swung out of the palm at its rotation joint (1.5 of at most 1.60 rad), abduction
/// near its lower limit, unflexed — a post standing out of the palm beside the wrist, 2–3 cm
/// from the palm's base along the fingers.
pub const THUMB_POST: [f64; 4] = [1.5, -0.1, 0.0, 0.0];

/// How the person places the hand on an object standing upright (bottle, cup) and what the
/// thumb does; objects lying down are taken from above the same way by both.
///
/// * [`GraspTechnique::Wrap`] (the default; the embedded simulator's): the thumb retargeted
///   from the person's, the object's axis 24 mm in front of the palm level with the MCPs
///   ([`grasp_offset`]). On `nestdex-sim` the object cannot move until a grasp carries its
///   weight, so this wraps it.
/// * [`GraspTechnique::ThumbPost`] (for free rigid-body physics, the MuJoCo platform): the
///   thumb held at [`THUMB_POST`] from the start of the episode (not retargeted), the object
///   12 mm in front of the palm and 28 mm nearer the wrist (its axis at z = 0.072 m in the palm
///   frame): the closing fingers press it towards the wrist, against the thumb, and into the
///   palm. Measured on MuJoCo (`docs/simulator.md`): the retargeted thumb pushes a free bottle
///   out of the hand or tips it; this posture lifts it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspTechnique {
    /// The retargeted thumb; the object level with the MCPs.
    #[default]
    Wrap,
    /// The thumb as a post beside the wrist; the object nearer the palm and the wrist.
    ThumbPost,
}

impl GraspTechnique {
    /// Both, the default first.
    pub const ALL: [GraspTechnique; 2] = [GraspTechnique::Wrap, GraspTechnique::ThumbPost];

    /// The name (`wrap`, `thumb_post`).
    pub fn name(self) -> &'static str {
        match self {
            GraspTechnique::Wrap => "wrap",
            GraspTechnique::ThumbPost => "thumb_post",
        }
    }

    /// Where the object's centre sits in the palm frame in this technique's grasp.
    pub fn offset(self, spec: &ObjectSpec) -> Vector3<f64> {
        match self {
            GraspTechnique::ThumbPost if !spec.lying => {
                Vector3::new(0.012 + object_radius(spec), 0.0, 0.072)
            }
            _ => grasp_offset(spec),
        }
    }

    /// The thumb joints this technique holds for `spec`, or `None` when the thumb follows
    /// the person's (retargeted).
    pub fn thumb(self, spec: &ObjectSpec) -> Option<[f64; 4]> {
        match self {
            GraspTechnique::ThumbPost if !spec.lying => Some(THUMB_POST),
            _ => None,
        }
    }

    /// The open hand this technique starts from for `spec`: [`open_hand`] with the thumb it
    /// holds, if any.
    pub fn open_hand(self, spec: &ObjectSpec) -> Vec<f64> {
        let mut q = open_hand();
        if let Some(t) = self.thumb(spec) {
            q[..4].copy_from_slice(&t);
        }
        q
    }
}

fn object_radius(spec: &ObjectSpec) -> f64 {
    match spec.shape {
        crate::Shape::Cylinder { radius, .. } | crate::Shape::Capsule { radius, .. } => radius,
        crate::Shape::Sphere { radius } => radius,
        crate::Shape::Box { half } => half[0],
    }
}

/// Inverse kinematics of the built-in arm for the palm (flange + mount).
pub fn palm_ik() -> Ik {
    let arm = robots::arm();
    let flange = arm.link("flange").unwrap_or(arm.link_count() - 1);
    Ik::new(arm, flange, palm_mount())
}

/// A posture of the built-in arm with the hand in front of the robot, low over the table,
/// for an arm based with [`arm_base`] (a seed for inverse kinematics).
pub const ARM_SEED: [f64; 7] = [0.2, -1.6, 0.3, -1.4, 0.8, 2.0, -2.0];

/// The pose of arm `k`'s base: at the table's edge (z = 0), turned to face +x (the built-in
/// arm's joints bend its elbow towards its own −x, so it faces its work turned by π); a second
/// arm stands 0.6 m to the left (+y).
pub fn arm_base(k: usize) -> Pose {
    Pose::new(
        crate::geometry::rot_z(std::f64::consts::PI),
        Vector3::new(0.0, 0.6 * k as f64, 0.0),
    )
}

/// Arm joints that put the palm at `palm` (world) for an arm based at `base`: damped least
/// squares from `seed`; if that does not converge (0.5 mm, 5 mrad), from a fixed set of other
/// starts, keeping among the converged solutions the one nearest the seed in joint space (so
/// consecutive waypoints stay on one branch and the arm does not swing between them). Without a
/// converged solution the best residual is returned.
pub fn arm_for(ik: &mut Ik, base: &Pose, palm: &Pose, seed: &[f64]) -> IkSolution {
    let local = base.inverse().compose(palm);
    let good = |s: &IkSolution| s.position_error < 5e-4 && s.axis_error < 5e-3;
    let score = |s: &IkSolution| s.position_error + 0.05 * s.axis_error;
    let distance =
        |s: &IkSolution| -> f64 { s.q.iter().zip(seed).map(|(a, b)| (a - b).powi(2)).sum() };
    let first = ik.solve(&local, seed, 400, 0.15);
    if good(&first) {
        return first;
    }
    let (lo, hi) = (ik.tree().lower_limits(), ik.tree().upper_limits());
    let mut rng = Rng::new(0x1C);
    let mut best = first;
    let mut nearest: Option<IkSolution> = None;
    for _ in 0..40 {
        // Starts around the seed first (small perturbations), then anywhere.
        let spread = if nearest.is_none() { 0.4 } else { 2.5 };
        let start: Vec<f64> = (0..lo.len())
            .map(|j| (seed[j] + rng.range(-spread, spread)).clamp(lo[j], hi[j]))
            .collect();
        let s = ik.solve(&local, &start, 200, 0.15);
        if good(&s) {
            if nearest.as_ref().is_none_or(|n| distance(&s) < distance(n)) {
                nearest = Some(s);
            }
        } else if score(&s) < score(&best) {
            best = s;
        }
    }
    nearest.unwrap_or(best)
}

/// A hand posture with every joint at 0, clamped into the limits (the open hand).
pub fn open_hand() -> Vec<f64> {
    robots::hand().zero_posture()
}

/// A scripted whole-hand closing command (for tests and examples; the skills themselves come
/// from demonstrations): every flexion joint (MCP, PIP, DIP) of the four fingers at `fraction`
/// of its upper limit, their abduction at 0; the thumb opposed (abduction 0.9 rad) with its
/// MCP, PIP and DIP at (0.3, 0.4, 0.4)·`fraction`/0.5 rad. Clamped into the limits.
pub fn closing_command(fraction: f64) -> Vec<f64> {
    let h = robots::hand();
    let (lo, hi) = (h.lower_limits(), h.upper_limits());
    let thumb = [0.3, 0.9, 0.4, 0.4];
    (0..h.dof())
        .map(|j| {
            let v = if j < 4 {
                if j == 1 {
                    thumb[1]
                } else {
                    thumb[j] * fraction / 0.5
                }
            } else if j % 4 == 1 {
                0.0
            } else {
                fraction * hi[j]
            };
            v.clamp(lo[j], hi[j])
        })
        .collect()
}

/// One object on the table in front of one arm, the open hand placed around it.
#[derive(Clone, Debug)]
pub struct GraspScene {
    /// The object as drawn (size and stiffness varied).
    pub spec: ObjectSpec,
    /// Its pose.
    pub pose: Pose,
    /// Arm joints of the grasp pose.
    pub arm_q: Vec<f64>,
    /// The IK residual (m) of the grasp pose.
    pub ik_error: f64,
    /// How the hand is placed and preshaped.
    pub technique: GraspTechnique,
}

impl GraspScene {
    /// Object `kind` near (0.40, 0) with its placement (±`jitter` m) and size (±`size`)
    /// drawn from `seed`, the hand placed as [`GraspTechnique::Wrap`] places it.
    pub fn new(kind: ObjectKind, seed: u64, jitter: f64, size: f64) -> Self {
        Self::with_technique(kind, seed, jitter, size, GraspTechnique::Wrap)
    }

    /// [`GraspScene::new`] with the hand placed as `technique` places it (the same object
    /// from the same seed).
    pub fn with_technique(
        kind: ObjectKind,
        seed: u64,
        jitter: f64,
        size: f64,
        technique: GraspTechnique,
    ) -> Self {
        let mut rng = Rng::stream(seed, 0x0B7E);
        let spec = kind.spec().varied(&mut rng, size);
        let x = 0.40 + rng.range(-jitter, jitter);
        let y = rng.range(-jitter, jitter);
        let pose = spec.resting_pose(x, y, 0.0);
        let mut ik = palm_ik();
        let sol = arm_for(
            &mut ik,
            &arm_base(0),
            &grasp_pose_with(&spec, &pose, 0.0, technique),
            &ARM_SEED,
        );
        GraspScene {
            spec,
            pose,
            arm_q: sol.q,
            ik_error: sol.position_error,
            technique,
        }
    }

    /// The world: one pair based at [`arm_base`]`(0)` with the technique's open hand
    /// ([`GraspTechnique::open_hand`]) at the grasp pose.
    pub fn world(&self, config: WorldConfig, seed: u64) -> World {
        World::new(
            config,
            vec![PairInit {
                base: arm_base(0),
                arm_q: self.arm_q.clone(),
                hand_q: self.technique.open_hand(&self.spec),
            }],
            vec![(self.spec, self.pose)],
            Vec::<Target>::new(),
            seed,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thumb_post_moves_the_hand_only_for_upright_objects() {
        let bottle = ObjectKind::Bottle.spec();
        let radish = ObjectKind::Radish.spec();
        let at = Pose::new(Matrix3::identity(), Vector3::new(0.4, 0.0, 0.1));
        let (wrap, post) = (GraspTechnique::Wrap, GraspTechnique::ThumbPost);
        // The bottle (r = 0.033): 45 mm in front of the palm, 72 mm along it, instead of
        // 57 mm and 100 mm: the palm 12 mm nearer it and 28 mm further along −y (where the
        // fingers point), which leaves the object 28 mm nearer the wrist.
        assert!((post.offset(&bottle) - Vector3::new(0.045, 0.0, 0.072)).norm() < 1e-12);
        assert_eq!(wrap.offset(&bottle), grasp_offset(&bottle));
        let d = grasp_pose_with(&bottle, &at, 0.0, post).pos - grasp_pose(&bottle, &at, 0.0).pos;
        assert!(
            (d - Vector3::new(0.012, -0.028, 0.0)).norm() < 1e-12,
            "{d:?}"
        );
        assert_eq!(post.thumb(&bottle), Some(THUMB_POST));
        assert_eq!(&post.open_hand(&bottle)[..4], &THUMB_POST);
        assert_eq!(post.open_hand(&bottle)[4..], open_hand()[4..]);
        // Lying objects are taken from above the same way by both.
        assert_eq!(post.offset(&radish), wrap.offset(&radish));
        assert_eq!(post.thumb(&radish), None);
        assert_eq!(post.open_hand(&radish), open_hand());
        assert_eq!(wrap.open_hand(&bottle), open_hand());
        // The post is inside the hand's limits.
        let h = robots::hand();
        for (j, v) in THUMB_POST.iter().enumerate() {
            assert!(
                *v >= h.lower_limits()[j] && *v <= h.upper_limits()[j],
                "{j}"
            );
        }
    }

    #[test]
    fn a_scene_with_the_thumb_post_draws_the_same_object_and_starts_with_the_post() {
        let a = GraspScene::new(ObjectKind::Bottle, 4, 0.01, 0.05);
        let b = GraspScene::with_technique(
            ObjectKind::Bottle,
            4,
            0.01,
            0.05,
            GraspTechnique::ThumbPost,
        );
        assert_eq!(a.spec, b.spec);
        assert_eq!(a.pose, b.pose);
        assert!(b.ik_error < 1e-3);
        let w = b.world(WorldConfig::default(), 1);
        assert_eq!(&w.pairs()[0].hand.link[..4], &THUMB_POST);
        let palm = w.pairs()[0].palm();
        let local = palm.inverse().compose(&b.pose).pos;
        assert!(
            (local - GraspTechnique::ThumbPost.offset(&b.spec)).norm() < 1e-3,
            "{local:?}"
        );
    }
}
