//! The paper's grasp set as simulated objects, with per-trial variation.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::geometry::{Pose, Shape, rot_x};
use crate::rng::Rng;

/// An object of the paper's grasp set (Fig. 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// The green scallion toy: a long thin soft capsule lying on the table.
    Scallion,
    /// The water bottle: a heavy rigid upright cylinder.
    Bottle,
    /// The radish toy (the "rounded object"): a short fat capsule lying on the table.
    Radish,
    /// The paper cup: a light, compliant, fragile upright cylinder.
    Cup,
}

impl ObjectKind {
    /// Every kind, in the paper's order.
    pub const ALL: [ObjectKind; 4] = [
        ObjectKind::Scallion,
        ObjectKind::Bottle,
        ObjectKind::Radish,
        ObjectKind::Cup,
    ];

    /// The short name (`bottle`).
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Scallion => "scallion",
            ObjectKind::Bottle => "bottle",
            ObjectKind::Radish => "radish",
            ObjectKind::Cup => "cup",
        }
    }

    /// The kind called `name`.
    pub fn named(name: &str) -> Option<ObjectKind> {
        ObjectKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The nominal specification.
    pub fn spec(self) -> ObjectSpec {
        match self {
            ObjectKind::Scallion => ObjectSpec {
                kind: self,
                shape: Shape::Capsule {
                    radius: 0.012,
                    half_length: 0.09,
                },
                lying: true,
                mass: 0.04,
                stiffness: 700.0,
                damping: 3.0,
                friction: 0.9,
                crush_force: None,
                colour: [70, 160, 60],
            },
            ObjectKind::Bottle => ObjectSpec {
                kind: self,
                shape: Shape::Cylinder {
                    radius: 0.033,
                    half_height: 0.1,
                },
                lying: false,
                mass: 0.45,
                stiffness: 4000.0,
                damping: 6.0,
                friction: 0.55,
                crush_force: None,
                colour: [70, 130, 220],
            },
            ObjectKind::Radish => ObjectSpec {
                kind: self,
                shape: Shape::Capsule {
                    radius: 0.028,
                    half_length: 0.035,
                },
                lying: true,
                mass: 0.08,
                stiffness: 1000.0,
                damping: 4.0,
                friction: 0.8,
                crush_force: None,
                colour: [200, 60, 90],
            },
            ObjectKind::Cup => ObjectSpec {
                kind: self,
                shape: Shape::Cylinder {
                    radius: 0.04,
                    half_height: 0.05,
                },
                lying: false,
                mass: 0.03,
                stiffness: 600.0,
                damping: 2.0,
                friction: 0.6,
                crush_force: Some(9.0),
                colour: [235, 235, 225],
            },
        }
    }
}

/// The physical description of one object.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectSpec {
    /// Which object.
    pub kind: ObjectKind,
    /// Shape in the object frame (cylinders and capsules along the object's z).
    pub shape: Shape,
    /// Lies on the table with its axis horizontal (along the world y axis) instead of standing.
    pub lying: bool,
    /// Mass (kg).
    pub mass: f64,
    /// Contact stiffness (N/m of penetration).
    pub stiffness: f64,
    /// Contact damping (N·s/m).
    pub damping: f64,
    /// Coulomb friction coefficient against the fingers.
    pub friction: f64,
    /// Total normal force (N) above which a fragile object is crushed; `None`: rigid.
    pub crush_force: Option<f64>,
    /// Colour in the camera image.
    pub colour: [u8; 3],
}

impl ObjectSpec {
    /// The object's pose when resting on the table (z = 0) with its centre above `(x, y)`,
    /// turned by `yaw` about the vertical.
    pub fn resting_pose(&self, x: f64, y: f64, yaw: f64) -> Pose {
        let up = crate::geometry::rot_z(yaw);
        if self.lying {
            let r = match self.shape {
                Shape::Capsule { radius, .. } | Shape::Cylinder { radius, .. } => radius,
                Shape::Sphere { radius } => radius,
                Shape::Box { half } => half[1],
            };
            Pose::new(
                up * rot_x(std::f64::consts::FRAC_PI_2),
                Vector3::new(x, y, r),
            )
        } else {
            Pose::new(up, Vector3::new(x, y, self.shape.half_height()))
        }
    }

    /// Height of the object's lowest point above its centre when resting.
    pub fn rest_height(&self) -> f64 {
        self.resting_pose(0.0, 0.0, 0.0).pos.z
    }

    /// The object scaled by `s` (its mass by s³), nothing else changed.
    pub fn scaled(&self, s: f64) -> ObjectSpec {
        ObjectSpec {
            shape: self.shape.scaled(s),
            mass: self.mass * s.powi(3),
            ..*self
        }
    }

    /// The spec with a size drawn within ±`size` (relative) and a stiffness within ±20 %.
    pub fn varied(&self, rng: &mut Rng, size: f64) -> ObjectSpec {
        let s = 1.0 + rng.range(-size, size);
        ObjectSpec {
            shape: self.shape.scaled(s),
            mass: self.mass * s.powi(3),
            stiffness: self.stiffness * rng.range(0.8, 1.2),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resting_objects_touch_the_table() {
        for kind in ObjectKind::ALL {
            let spec = kind.spec();
            let pose = spec.resting_pose(0.5, 0.1, 0.3);
            // The lowest point of the shape is at z = 0: the signed distance of a point just
            // below the centre at the table is 0.
            let below = pose.inverse_apply(&Vector3::new(0.5, 0.1, 0.0));
            assert!(spec.shape.sdf(&below).abs() < 1e-9, "{}", kind.name());
            assert_eq!(ObjectKind::named(kind.name()), Some(kind));
        }
    }

    #[test]
    fn variation_is_bounded_and_seeded() {
        let spec = ObjectKind::Bottle.spec();
        let mut a = Rng::new(5);
        let mut b = Rng::new(5);
        let va = spec.varied(&mut a, 0.05);
        assert_eq!(va, spec.varied(&mut b, 0.05));
        let Shape::Cylinder { radius, .. } = va.shape else {
            panic!()
        };
        assert!((radius / 0.033 - 1.0).abs() <= 0.05);
    }
}
