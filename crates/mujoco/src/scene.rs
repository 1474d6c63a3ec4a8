//! Scenes as MJCF: arm–hand pairs from kinematic trees, the hand's contact capsules, objects and
//! a table, written by [`write_mjcf`] from a [`SceneSpec`]. Needs no MuJoCo library.
//!
//! The hand is modelled as `nestdex-sim` models it: per joint a position-servoed **motor**
//! (its own hinge, armature I_m, no mass or geometry) drives the finger link through a
//! **transmission** (a fixed tendon of length θ − q with stiffness k_t and damping b_t); the
//! position actuator sits on the motor (gain k_p, velocity gain k_d, force limit τ_max, command
//! filter τ_lag); the link joint has armature I_l and damping b_l. The arm's joints are position
//! servos (k_p = I ω², k_v = 2 ζ ω I, armature I). Hand and arm bodies are gravity-compensated,
//! as `nestdex-sim`'s servos are (the objects are not).

use std::fmt::Write as _;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use nestdex_kinematics::robots::HandCapsule;
use nestdex_kinematics::{Actuation, JointKind, KinematicTree};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A rigid placement: `rot` maps body vectors into the parent (world) frame, `pos` is the origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Rotation (body → parent).
    pub rot: Matrix3<f64>,
    /// Origin in the parent frame (m).
    pub pos: Vector3<f64>,
}

impl Placement {
    /// The identity.
    pub fn identity() -> Self {
        Placement {
            rot: Matrix3::identity(),
            pos: Vector3::zeros(),
        }
    }

    /// A pure translation.
    pub fn at(x: f64, y: f64, z: f64) -> Self {
        Placement {
            rot: Matrix3::identity(),
            pos: Vector3::new(x, y, z),
        }
    }
}

/// An object's solid shape, in its own frame (cylinders and capsules along z).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Solid {
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half the height (m).
        half_height: f64,
    },
    /// A box.
    Box {
        /// Half extents (m).
        half: [f64; 3],
    },
    /// A capsule along z: the points within `radius` of z ∈ [−half_length, half_length].
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Half the core segment's length (m).
        half_length: f64,
    },
}

impl Solid {
    fn mjcf(&self) -> (&'static str, String) {
        match *self {
            Solid::Sphere { radius } => ("sphere", fmt_list(&[radius])),
            Solid::Cylinder {
                radius,
                half_height,
            } => ("cylinder", fmt_list(&[radius, half_height])),
            Solid::Box { half } => ("box", fmt_list(&half)),
            Solid::Capsule {
                radius,
                half_length,
            } => ("capsule", fmt_list(&[radius, half_length])),
        }
    }

    fn sizes(&self) -> Vec<f64> {
        match *self {
            Solid::Sphere { radius } => vec![radius],
            Solid::Cylinder {
                radius,
                half_height,
            } => vec![radius, half_height],
            Solid::Box { half } => half.to_vec(),
            Solid::Capsule {
                radius,
                half_length,
            } => vec![radius, half_length],
        }
    }
}

/// A free object on the table.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectBody {
    /// Name (unique in the scene; the MJCF body is `object_<name>`).
    pub name: String,
    /// Shape.
    pub solid: Solid,
    /// Initial world pose.
    pub pose: Placement,
    /// Mass (kg).
    pub mass: f64,
    /// Sliding friction coefficient.
    pub friction: f64,
    /// Colour.
    pub rgb: [u8; 3],
}

/// A disc on the table that the camera sees (a placing task's target; no collision).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetDisc {
    /// Centre (x, y) on the table (m).
    pub centre: [f64; 2],
    /// Radius (m).
    pub radius: f64,
    /// Colour.
    pub rgb: [u8; 3],
}

/// One hand joint's servo and transmission (the quantities of `nestdex-sim`'s hand model).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointDrive {
    /// Position gain k_p (N·m/rad).
    pub kp: f64,
    /// Velocity gain k_d (N·m·s/rad).
    pub kd: f64,
    /// Torque limit τ_max (N·m).
    pub torque_limit: f64,
    /// Transmission stiffness k_t (N·m/rad).
    pub transmission_k: f64,
    /// Transmission damping b_t (N·m·s/rad).
    pub transmission_b: f64,
    /// Reflected motor inertia I_m (kg·m²).
    pub motor_inertia: f64,
    /// Finger-link inertia I_l (kg·m²), the link joint's armature.
    pub link_inertia: f64,
    /// Link viscous friction b_l (N·m·s/rad).
    pub link_damping: f64,
}

/// How the hand is driven: one [`JointDrive`] per hand degree of freedom, in the tree's order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandDrive {
    /// Per joint.
    pub joints: Vec<JointDrive>,
    /// First-order lag of the command (s): the actuator's filter time constant.
    pub command_lag_s: f64,
    /// Give the finger links their URDF masses and inertias (on top of the armature I_l).
    /// `false` (as `nestdex-sim` models the hand): each link joint's inertia is I_l alone and
    /// the finger links are massless, so one joint's dynamics do not depend on the posture of
    /// the joints beyond it.
    pub urdf_link_inertia: bool,
}

/// How the arm is driven: every joint a position servo with this natural frequency, damping
/// ratio and reflected inertia.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmDrive {
    /// Natural frequency ω (rad/s).
    pub omega: f64,
    /// Damping ratio ζ.
    pub zeta: f64,
    /// Reflected inertia I (kg·m²), the joints' armature.
    pub inertia: f64,
}

/// One arm–hand pair.
#[derive(Clone, Debug, PartialEq)]
pub struct PairBody {
    /// Arm base pose in the world.
    pub base: Placement,
    /// Initial arm joints.
    pub arm_q: Vec<f64>,
    /// Initial hand joints.
    pub hand_q: Vec<f64>,
}

/// A whole scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSpec {
    /// The pairs (MJCF names are prefixed `p<k>_`).
    pub pairs: Vec<PairBody>,
    /// The objects.
    pub objects: Vec<ObjectBody>,
    /// Target discs the camera sees.
    pub targets: Vec<TargetDisc>,
    /// The hand's drive.
    pub hand: HandDrive,
    /// The arm's drive.
    pub arm: ArmDrive,
    /// The palm's pose on the arm's flange link.
    pub palm_mount: Placement,
    /// Name of the arm link the hand mounts on.
    pub flange: String,
    /// Physics time step (s): 5e-4 for 2 kHz.
    pub timestep: f64,
    /// Half extents (x, y) of the table top, whose surface is z = 0, centred at the origin.
    pub table_half: [f64; 2],
    /// The table's colour.
    pub table_rgb: [u8; 3],
    /// The friction model ([`Contacts::default`]: MuJoCo's defaults).
    pub contacts: Contacts,
}

/// MuJoCo's friction model for the whole scene (`<option cone impratio>`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contacts {
    /// Elliptic friction cones instead of MuJoCo's default pyramidal ones.
    pub elliptic: bool,
    /// The ratio of frictional to normal constraint impedance (MuJoCo's default 1; larger
    /// makes friction stiffer than the normal force, so a held object creeps less).
    pub impratio: f64,
}

impl Default for Contacts {
    /// MuJoCo's defaults: pyramidal cones, impratio 1.
    fn default() -> Self {
        Contacts {
            elliptic: false,
            impratio: 1.0,
        }
    }
}

/// The prefix of pair `k`'s MJCF names.
pub fn pair_prefix(k: usize) -> String {
    format!("p{k}_")
}

/// MJCF name of the motor joint (and of the actuator) that drives hand joint `joint` of a pair
/// with prefix `prefix`.
pub fn motor_name(prefix: &str, joint: &str) -> String {
    format!("{prefix}{joint}_motor")
}

/// MJCF body name of object `name`.
pub fn object_body(name: &str) -> String {
    format!("object_{name}")
}

// Collision classes: the hands collide with objects and the table, not with themselves.
const HAND_CONTYPE: u32 = 2;
const HAND_CONAFFINITY: u32 = 1;
const WORLD_CONTYPE: u32 = 1;
const WORLD_CONAFFINITY: u32 = 3;
// A massless-looking body MuJoCo accepts (mass and inertia above mjMINVAL).
const TINY_MASS: f64 = 1e-6;
const TINY_INERTIA: f64 = 1e-12;

fn fmt_list(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn quat(rot: &Matrix3<f64>) -> String {
    let q = UnitQuaternion::from_matrix(rot);
    fmt_list(&[q.w, q.i, q.j, q.k])
}

fn rgba(rgb: [u8; 3]) -> String {
    let c = |v: u8| f64::from(v) / 255.0;
    format!("{:.4} {:.4} {:.4} 1", c(rgb[0]), c(rgb[1]), c(rgb[2]))
}

fn finite(what: &str, v: &[f64]) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::Scene(format!("{what} is not finite")))
    }
}

fn check_placement(what: &str, p: &Placement) -> Result<()> {
    finite(what, p.rot.as_slice())?;
    finite(what, p.pos.as_slice())?;
    let err = (p.rot.transpose() * p.rot - Matrix3::identity())
        .abs()
        .max();
    if err > 1e-6 {
        return Err(Error::Scene(format!(
            "{what}'s rotation is not orthonormal (RᵀR − I up to {err:.2e})"
        )));
    }
    Ok(())
}

/// Checks a scene against the trees it will be built from: sizes, finiteness, positivity.
pub fn check_spec(
    spec: &SceneSpec,
    arm: &KinematicTree,
    hand: &KinematicTree,
    capsules: &[HandCapsule],
) -> Result<()> {
    if spec.pairs.is_empty() {
        return Err(Error::Scene("the scene has no arm–hand pair".into()));
    }
    if !(spec.contacts.impratio.is_finite() && spec.contacts.impratio >= 1.0) {
        return Err(Error::Scene(format!(
            "impratio {} is not a finite value ≥ 1",
            spec.contacts.impratio
        )));
    }
    if !(spec.timestep.is_finite() && spec.timestep > 0.0 && spec.timestep <= 0.01) {
        return Err(Error::Scene(format!(
            "timestep {} s is not in (0, 0.01]",
            spec.timestep
        )));
    }
    if spec.hand.joints.len() != hand.dof() {
        return Err(Error::Scene(format!(
            "the hand drive has {} joints, the hand {}",
            spec.hand.joints.len(),
            hand.dof()
        )));
    }
    for (j, d) in spec.hand.joints.iter().enumerate() {
        let v = [
            d.kp,
            d.kd,
            d.torque_limit,
            d.transmission_k,
            d.transmission_b,
            d.motor_inertia,
            d.link_inertia,
            d.link_damping,
        ];
        if v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) || d.motor_inertia <= 0.0 {
            return Err(Error::Scene(format!(
                "hand joint {j}'s drive has a negative, zero-inertia or non-finite parameter"
            )));
        }
    }
    let a = spec.arm;
    if ![a.omega, a.zeta, a.inertia, spec.hand.command_lag_s]
        .iter()
        .all(|x| x.is_finite() && *x > 0.0)
    {
        return Err(Error::Scene(
            "the arm drive and the command lag must be positive and finite".into(),
        ));
    }
    arm.link(&spec.flange)
        .map_err(|_| Error::Scene(format!("the arm has no link '{}'", spec.flange)))?;
    check_placement("the palm mount", &spec.palm_mount)?;
    for (k, p) in spec.pairs.iter().enumerate() {
        check_placement(&format!("pair {k}'s base"), &p.base)?;
        if p.arm_q.len() != arm.dof() || p.hand_q.len() != hand.dof() {
            return Err(Error::Scene(format!(
                "pair {k} starts with {} arm and {} hand joints; the trees have {} and {}",
                p.arm_q.len(),
                p.hand_q.len(),
                arm.dof(),
                hand.dof()
            )));
        }
        finite(&format!("pair {k}'s initial joints"), &p.arm_q)?;
        finite(&format!("pair {k}'s initial joints"), &p.hand_q)?;
    }
    if let Some(j) = hand
        .joints()
        .iter()
        .find(|j| !matches!(j.kind, JointKind::Revolute | JointKind::Fixed))
    {
        return Err(Error::Scene(format!(
            "hand joint '{}' is {:?}; the motor-and-transmission hand model takes revolute joints",
            j.name, j.kind
        )));
    }
    let unsafe_name = |n: &str| n.is_empty() || n.contains(['"', '<', '>', '&']);
    for tree in [arm, hand] {
        if let Some(n) = tree
            .link_names()
            .iter()
            .map(String::as_str)
            .chain(tree.joints().iter().map(|j| j.name.as_str()))
            .find(|n| unsafe_name(n))
        {
            return Err(Error::Scene(format!(
                "'{n}' of '{}' cannot be an MJCF name (empty, or a quote, <, > or &)",
                tree.name()
            )));
        }
    }
    for tree in [arm, hand] {
        if let Some(j) = tree
            .joints()
            .iter()
            .find(|j| matches!(j.actuation, Actuation::Mimic { .. }))
        {
            return Err(Error::Scene(format!(
                "joint '{}' of '{}' mimics another; mimic joints are not supported in MuJoCo scenes",
                j.name,
                tree.name()
            )));
        }
    }
    for (i, c) in capsules.iter().enumerate() {
        if c.link.is_some_and(|l| l >= hand.link_count()) {
            return Err(Error::Scene(format!(
                "capsule {i} names link {} of a hand with {} links",
                c.link.unwrap_or(0),
                hand.link_count()
            )));
        }
        finite(
            &format!("capsule {i}"),
            &[c.a.x, c.a.y, c.a.z, c.b.x, c.b.y, c.b.z],
        )?;
        if !(c.radius.is_finite() && c.radius > 0.0) {
            return Err(Error::Scene(format!("capsule {i} has radius {}", c.radius)));
        }
    }
    let mut names = std::collections::HashSet::new();
    for o in &spec.objects {
        if !names.insert(o.name.as_str()) {
            return Err(Error::Scene(format!("object '{}' is named twice", o.name)));
        }
        if o.name.is_empty()
            || !o
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return Err(Error::Scene(format!(
                "object name '{}' must be non-empty ASCII letters, digits and '_'",
                o.name
            )));
        }
        check_placement(&format!("object '{}'", o.name), &o.pose)?;
        let positive = o.solid.sizes().iter().all(|x| x.is_finite() && *x > 0.0);
        let mass = o.mass.is_finite() && o.mass > 0.0;
        let friction = o.friction.is_finite() && o.friction >= 0.0;
        if !(positive && mass && friction) {
            return Err(Error::Scene(format!(
                "object '{}' needs positive sizes and mass and a friction ≥ 0",
                o.name
            )));
        }
    }
    Ok(())
}

struct Writer<'a> {
    spec: &'a SceneSpec,
    hand: &'a KinematicTree,
    capsules: &'a [HandCapsule],
    out: String,
    tendons: String,
    actuators: String,
}

impl Writer<'_> {
    fn line(&mut self, depth: usize, text: &str) {
        for _ in 0..depth {
            self.out.push_str("  ");
        }
        self.out.push_str(text);
        self.out.push('\n');
    }

    fn inertial(&mut self, depth: usize, tree: &KinematicTree, link: usize, massless: bool) {
        let i = tree.inertial(link);
        let (mass, inertia) = if i.mass > TINY_MASS && !massless {
            let t = &i.inertia;
            (
                i.mass,
                [
                    t[(0, 0)].max(TINY_INERTIA),
                    t[(1, 1)].max(TINY_INERTIA),
                    t[(2, 2)].max(TINY_INERTIA),
                    t[(0, 1)],
                    t[(0, 2)],
                    t[(1, 2)],
                ],
            )
        } else {
            (
                TINY_MASS,
                [TINY_INERTIA, TINY_INERTIA, TINY_INERTIA, 0.0, 0.0, 0.0],
            )
        };
        let line = format!(
            r#"<inertial pos="{}" mass="{mass}" fullinertia="{}"/>"#,
            fmt_list(i.com.as_slice()),
            fmt_list(&inertia)
        );
        self.line(depth, &line);
    }

    /// The bodies below `link` of `tree`; `hand` selects the hand's extras (motors, capsules).
    fn children(
        &mut self,
        depth: usize,
        tree: &KinematicTree,
        link: usize,
        k: usize,
        is_hand: bool,
    ) {
        let prefix = pair_prefix(k);
        let joints: Vec<usize> = (0..tree.joints().len())
            .filter(|&j| tree.joints()[j].parent == link)
            .collect();
        for j in joints {
            let joint = &tree.joints()[j];
            let child = joint.child;
            let frame = format!(
                r#"pos="{}" quat="{}""#,
                fmt_list(joint.origin_pos.as_slice()),
                quat(&joint.origin_rot)
            );
            let dof = match joint.actuation {
                Actuation::Independent { dof } => Some(dof),
                _ => None,
            };
            // The hand's motor: a sibling body at the link's joint frame, turning about the same
            // axis, coupled to the link by the transmission tendon.
            if let (true, Some(d)) = (is_hand, dof) {
                let drive = self.spec.hand.joints[d];
                let motor = motor_name(&prefix, &joint.name);
                self.line(
                    depth,
                    &format!(r#"<body name="{motor}" {frame} gravcomp="1">"#),
                );
                self.line(
                    depth + 1,
                    &format!(
                        r#"<inertial pos="0 0 0" mass="{TINY_MASS}" diaginertia="{TINY_INERTIA} {TINY_INERTIA} {TINY_INERTIA}"/>"#
                    ),
                );
                self.line(
                    depth + 1,
                    &format!(
                        r#"<joint name="{motor}" type="hinge" axis="{}" range="{} {}" limited="true" armature="{}" damping="0"/>"#,
                        fmt_list(joint.axis.as_slice()),
                        joint.lower,
                        joint.upper,
                        drive.motor_inertia
                    ),
                );
                self.line(depth, "</body>");
                let _ = writeln!(
                    self.tendons,
                    r#"    <fixed name="{prefix}{}_transmission" stiffness="{}" damping="{}" springlength="0 0"><joint joint="{motor}" coef="1"/><joint joint="{prefix}{}" coef="-1"/></fixed>"#,
                    joint.name, drive.transmission_k, drive.transmission_b, joint.name
                );
                let _ = writeln!(
                    self.actuators,
                    r#"    <position name="{motor}" joint="{motor}" kp="{}" kv="{}" forcelimited="true" forcerange="{} {}" ctrlrange="{} {}" ctrllimited="true" timeconst="{}"/>"#,
                    drive.kp,
                    drive.kd,
                    -drive.torque_limit,
                    drive.torque_limit,
                    joint.lower,
                    joint.upper,
                    self.spec.hand.command_lag_s
                );
            }
            let name = &tree.link_names()[child];
            self.line(
                depth,
                &format!(r#"<body name="{prefix}{name}" {frame} gravcomp="1">"#),
            );
            let massless = is_hand && !self.spec.hand.urdf_link_inertia;
            self.inertial(depth + 1, tree, child, massless);
            if dof.is_some() {
                let axis = fmt_list(joint.axis.as_slice());
                let (kind, range) = match joint.kind {
                    JointKind::Prismatic => ("slide", true),
                    JointKind::Continuous => ("hinge", false),
                    _ => ("hinge", true),
                };
                let limits = if range {
                    format!(r#" range="{} {}" limited="true""#, joint.lower, joint.upper)
                } else {
                    r#" limited="false""#.to_string()
                };
                let extra = if is_hand {
                    let d = self.spec.hand.joints[dof.unwrap_or(0)];
                    format!(
                        r#" armature="{}" damping="{}""#,
                        d.link_inertia, d.link_damping
                    )
                } else {
                    let a = self.spec.arm;
                    let _ = writeln!(
                        self.actuators,
                        r#"    <position name="{prefix}{}" joint="{prefix}{}" kp="{}" kv="{}"/>"#,
                        joint.name,
                        joint.name,
                        a.inertia * a.omega * a.omega,
                        2.0 * a.zeta * a.omega * a.inertia
                    );
                    format!(r#" armature="{}""#, a.inertia)
                };
                self.line(
                    depth + 1,
                    &format!(
                        r#"<joint name="{prefix}{}" type="{kind}" axis="{axis}"{limits}{extra}/>"#,
                        joint.name
                    ),
                );
            }
            if is_hand {
                self.capsules(depth + 1, Some(child), &prefix);
            }
            self.children(depth + 1, tree, child, k, is_hand);
            if !is_hand && *name == self.spec.flange {
                self.palm(depth + 1, k);
            }
            self.line(depth, "</body>");
        }
    }

    fn capsules(&mut self, depth: usize, link: Option<usize>, prefix: &str) {
        let mine: Vec<HandCapsule> = self
            .capsules
            .iter()
            .filter(|c| c.link == link)
            .copied()
            .collect();
        // The palm's capsules are in geom group 3, which the wrist camera does not draw.
        let group = if link.is_none() { r#" group="3""# } else { "" };
        for c in mine {
            let line = format!(
                r#"<geom class="{prefix}hand" type="capsule" fromto="{} {}" size="{:.6}"{group}/>"#,
                fmt_list(c.a.as_slice()),
                fmt_list(c.b.as_slice()),
                c.radius
            );
            self.line(depth, &line);
        }
    }

    fn palm(&mut self, depth: usize, k: usize) {
        let prefix = pair_prefix(k);
        let m = self.spec.palm_mount;
        let root = self.hand.root();
        let name = &self.hand.link_names()[root];
        self.line(
            depth,
            &format!(
                r#"<body name="{prefix}{name}" pos="{}" quat="{}" gravcomp="1">"#,
                fmt_list(m.pos.as_slice()),
                quat(&m.rot)
            ),
        );
        self.inertial(depth + 1, self.hand, root, false);
        self.capsules(depth + 1, None, &prefix);
        self.children(depth + 1, self.hand, root, k, true);
        self.line(depth, "</body>");
    }
}

/// Writes the scene as an MJCF document. Every pair is the arm tree with the hand tree on its
/// flange; the hand collides through `capsules` only (links in `hand`'s indices, `None` for the
/// palm); arm links have no geometry.
///
/// Names: pair `k`'s bodies and joints are its trees' link and joint names prefixed `p<k>_`
/// ([`pair_prefix`]); hand joint `j`'s motor joint and position actuator are
/// [`motor_name`]; arm joint actuators carry their joint's name; objects are
/// [`object_body`]`(name)`, each with one free joint of the same name.
pub fn write_mjcf(
    spec: &SceneSpec,
    arm: &KinematicTree,
    hand: &KinematicTree,
    capsules: &[HandCapsule],
) -> Result<String> {
    check_spec(spec, arm, hand, capsules)?;
    let mut w = Writer {
        spec,
        hand,
        capsules,
        out: String::new(),
        tendons: String::new(),
        actuators: String::new(),
    };
    w.line(0, r#"<mujoco model="nestdex">"#);
    w.line(1, r#"<compiler angle="radian" autolimits="true"/>"#);
    w.line(
        1,
        &format!(
            r#"<option timestep="{}" integrator="implicitfast" gravity="0 0 -9.81" cone="{}" impratio="{}"><flag autoreset="disable"/></option>"#,
            spec.timestep,
            if spec.contacts.elliptic {
                "elliptic"
            } else {
                "pyramidal"
            },
            spec.contacts.impratio
        ),
    );
    w.line(1, "<default>");
    for k in 0..spec.pairs.len() {
        let prefix = pair_prefix(k);
        w.line(
            2,
            &format!(
                r#"<default class="{prefix}hand"><geom contype="{HAND_CONTYPE}" conaffinity="{HAND_CONAFFINITY}" rgba="0.75 0.75 0.78 1" friction="0 0.005 0.0001"/></default>"#
            ),
        );
    }
    w.line(1, "</default>");
    w.line(1, "<worldbody>");
    w.line(
        2,
        r#"<light name="sun" pos="0 0 2" dir="-0.3 -0.25 -1" directional="true"/>"#,
    );
    w.line(
        2,
        &format!(
            r#"<geom name="table" type="box" pos="0 0 -0.02" size="{} {} 0.02" rgba="{}" contype="{WORLD_CONTYPE}" conaffinity="{WORLD_CONAFFINITY}"/>"#,
            spec.table_half[0],
            spec.table_half[1],
            rgba(spec.table_rgb)
        ),
    );
    for (i, t) in spec.targets.iter().enumerate() {
        w.line(
            2,
            &format!(
                r#"<geom name="target{i}" type="cylinder" pos="{} {} 0.0005" size="{} 0.0005" rgba="{}" contype="0" conaffinity="0"/>"#,
                t.centre[0],
                t.centre[1],
                t.radius,
                rgba(t.rgb)
            ),
        );
    }
    for o in &spec.objects {
        let (kind, size) = o.solid.mjcf();
        let body = object_body(&o.name);
        w.line(
            2,
            &format!(
                r#"<body name="{body}" pos="{}" quat="{}">"#,
                fmt_list(o.pose.pos.as_slice()),
                quat(&o.pose.rot)
            ),
        );
        w.line(3, &format!(r#"<freejoint name="{body}"/>"#));
        w.line(
            3,
            &format!(
                r#"<geom name="{body}" type="{kind}" size="{size}" mass="{}" friction="{} 0.005 0.0001" rgba="{}" contype="{WORLD_CONTYPE}" conaffinity="{WORLD_CONAFFINITY}"/>"#,
                o.mass,
                o.friction,
                rgba(o.rgb)
            ),
        );
        w.line(2, "</body>");
    }
    for (k, p) in spec.pairs.iter().enumerate() {
        let prefix = pair_prefix(k);
        let root = arm.root();
        let name = &arm.link_names()[root];
        w.line(
            2,
            &format!(
                r#"<body name="{prefix}{name}" pos="{}" quat="{}">"#,
                fmt_list(p.base.pos.as_slice()),
                quat(&p.base.rot)
            ),
        );
        w.inertial(3, arm, root, false);
        w.children(3, arm, root, k, false);
        if arm.link_names()[root] == spec.flange {
            w.palm(3, k);
        }
        w.line(2, "</body>");
    }
    w.line(1, "</worldbody>");
    let tendons = std::mem::take(&mut w.tendons);
    let actuators = std::mem::take(&mut w.actuators);
    w.line(1, "<tendon>");
    w.out.push_str(&tendons);
    w.line(1, "</tendon>");
    w.line(1, "<actuator>");
    w.out.push_str(&actuators);
    w.line(1, "</actuator>");
    w.line(0, "</mujoco>");
    Ok(w.out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nestdex_kinematics::robots;

    fn spec() -> (SceneSpec, KinematicTree, KinematicTree, Vec<HandCapsule>) {
        let (arm, hand) = (robots::arm(), robots::hand());
        let drive = JointDrive {
            kp: 12.0,
            kd: 0.04,
            torque_limit: 0.6,
            transmission_k: 3.0,
            transmission_b: 0.015,
            motor_inertia: 5e-5,
            link_inertia: 5e-5,
            link_damping: 2e-4,
        };
        let spec = SceneSpec {
            pairs: vec![PairBody {
                base: Placement::identity(),
                arm_q: vec![0.0; arm.dof()],
                hand_q: vec![0.0; hand.dof()],
            }],
            objects: vec![ObjectBody {
                name: "cup".into(),
                solid: Solid::Cylinder {
                    radius: 0.04,
                    half_height: 0.05,
                },
                pose: Placement::at(0.4, 0.0, 0.05),
                mass: 0.03,
                friction: 0.6,
                rgb: [235, 235, 225],
            }],
            targets: vec![TargetDisc {
                centre: [0.5, 0.1],
                radius: 0.06,
                rgb: [200, 40, 40],
            }],
            hand: HandDrive {
                joints: vec![drive; hand.dof()],
                command_lag_s: 0.015,
                urdf_link_inertia: false,
            },
            arm: ArmDrive {
                omega: 30.0,
                zeta: 1.0,
                inertia: 0.3,
            },
            palm_mount: Placement::at(0.0, 0.0, 0.012),
            flange: "flange".into(),
            timestep: 5e-4,
            table_half: [1.0, 1.0],
            table_rgb: [180, 150, 110],
            contacts: Contacts::default(),
        };
        let capsules = robots::hand_capsules(&hand);
        (spec, arm, hand, capsules)
    }

    fn refused(
        spec: &SceneSpec,
        arm: &KinematicTree,
        hand: &KinematicTree,
        caps: &[HandCapsule],
    ) -> String {
        match write_mjcf(spec, arm, hand, caps) {
            Err(Error::Scene(m)) => m,
            other => panic!("expected a scene error, got {other:?}"),
        }
    }

    #[test]
    fn the_document_holds_every_body_joint_and_drive_parameter() {
        let (spec, arm, hand, caps) = spec();
        let x = write_mjcf(&spec, &arm, &hand, &caps).unwrap();
        // Bodies: the arm's links, the hand's links, one motor body per hand joint, the cup.
        assert_eq!(
            x.matches("<body ").count(),
            arm.link_count() + hand.link_count() + hand.dof() + 1
        );
        // Hinges: arm joints + hand links + motors.
        assert_eq!(
            x.matches(r#"type="hinge""#).count(),
            arm.dof() + 2 * hand.dof()
        );
        // The arm servo's gains: k_p = I ω² = 270, k_v = 2 ζ ω I = 18.
        assert_eq!(x.matches(r#"kp="270" kv="18""#).count(), arm.dof());
        // The hand drive's numbers appear verbatim.
        assert_eq!(
            x.matches(r#"stiffness="3" damping="0.015""#).count(),
            hand.dof()
        );
        assert_eq!(x.matches(r#"forcerange="-0.6 0.6""#).count(), hand.dof());
        assert_eq!(x.matches(r#"timeconst="0.015""#).count(), hand.dof());
        // A diverging state is reported (MuJoCo's reset of a bad state is off).
        assert!(x.contains(r#"<flag autoreset="disable"/>"#));
        // The palm's three capsules are the only ones in the camera-hidden group.
        assert_eq!(x.matches(r#"group="3""#).count(), 3);
        assert!(x.contains(r#"<freejoint name="object_cup"/>"#));
        assert!(x.contains(r#"mass="0.03" friction="0.6 0.005 0.0001""#));
        assert!(x.contains(r#"name="target0" type="cylinder""#));
        // Finger links massless by default, URDF masses on request.
        let massless = x.matches(&format!(r#"mass="{TINY_MASS}""#)).count();
        let mut heavy = spec.clone();
        heavy.hand.urdf_link_inertia = true;
        let y = write_mjcf(&heavy, &arm, &hand, &caps).unwrap();
        assert!(y.matches(&format!(r#"mass="{TINY_MASS}""#)).count() < massless);
    }

    #[test]
    fn inconsistent_scenes_are_refused_with_the_reason() {
        let (spec, arm, hand, caps) = spec();
        let mut s = spec.clone();
        s.pairs[0].hand_q.pop();
        assert!(refused(&s, &arm, &hand, &caps).contains("19 hand joints"));
        let mut s = spec.clone();
        s.hand.joints.truncate(5);
        assert!(refused(&s, &arm, &hand, &caps).contains("5 joints, the hand 20"));
        let mut s = spec.clone();
        s.objects[0].pose.rot[(0, 0)] = 2.0;
        assert!(refused(&s, &arm, &hand, &caps).contains("not orthonormal"));
        let mut s = spec.clone();
        s.objects.push(s.objects[0].clone());
        assert!(refused(&s, &arm, &hand, &caps).contains("named twice"));
        let mut s = spec.clone();
        s.objects[0].mass = 0.0;
        assert!(refused(&s, &arm, &hand, &caps).contains("positive sizes and mass"));
        let mut s = spec.clone();
        s.pairs[0].arm_q[2] = f64::NAN;
        assert!(refused(&s, &arm, &hand, &caps).contains("not finite"));
        let mut s = spec.clone();
        s.flange = "wrist".into();
        assert!(refused(&s, &arm, &hand, &caps).contains("no link 'wrist'"));
        let mut s = spec.clone();
        s.timestep = 0.0;
        assert!(refused(&s, &arm, &hand, &caps).contains("timestep"));
        let mut caps2 = caps.clone();
        caps2[0].radius = -1.0;
        assert!(refused(&spec, &arm, &hand, &caps2).contains("capsule 0"));
    }
}
