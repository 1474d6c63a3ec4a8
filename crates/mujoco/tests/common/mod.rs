//! The embedded simulator's scenes as MuJoCo scenes, for comparing the two engines.
#![allow(dead_code)]

use nestdex_mujoco::scene::{
    ArmDrive, HandDrive, JointDrive, ObjectBody, PairBody, Placement, SceneSpec, Solid, TargetDisc,
};
use nestdex_sim::Shape;
use nestdex_sim::hand::HandParams;
use nestdex_sim::world::{World, WorldConfig, palm_mount};

pub fn placement(p: &nestdex_sim::Pose) -> Placement {
    Placement {
        rot: p.rot,
        pos: p.pos,
    }
}

pub fn hand_drive(params: &HandParams, dof: usize) -> HandDrive {
    HandDrive {
        joints: (0..dof)
            .map(|j| {
                let s = params.roles[j % 4];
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
        command_lag_s: params.command_lag_s,
        urdf_link_inertia: false,
    }
}

/// The scene of an embedded-simulator world as it stands (pairs at their current joints,
/// objects where they are), with the world's drive parameters.
pub fn spec_of(world: &World) -> SceneSpec {
    let config: &WorldConfig = world.config();
    let dof = world.pairs()[0].hand.dof();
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
        hand: hand_drive(&config.hand, dof),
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
    }
}
