//! The kinematic tree built from a URDF.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The motion a joint allows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rotation about the axis, within limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Translation along the axis, within limits.
    Prismatic,
    /// No motion.
    Fixed,
}

/// How a moving joint's value is obtained from the independent joint vector q.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Actuation {
    /// A fixed joint.
    None,
    /// θ = q\[dof\].
    Independent {
        /// Index into q.
        dof: usize,
    },
    /// θ = multiplier · q\[dof\] + offset (a URDF mimic joint, folded into its source).
    Mimic {
        /// Index into q of the (ultimate) source joint.
        dof: usize,
        /// Multiplier.
        multiplier: f64,
        /// Offset.
        offset: f64,
    },
}

/// One joint of the tree.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Joint name.
    pub name: String,
    /// Kind of motion.
    pub kind: JointKind,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Rotation of the joint frame in the parent link frame.
    pub origin_rot: Matrix3<f64>,
    /// Position of the joint frame in the parent link frame.
    pub origin_pos: Vector3<f64>,
    /// Unit axis in the joint frame (zero for fixed joints).
    pub axis: Vector3<f64>,
    /// Lower limit (−∞ for continuous joints).
    pub lower: f64,
    /// Upper limit (+∞ for continuous joints).
    pub upper: f64,
    /// How the joint is driven by q.
    pub actuation: Actuation,
    /// Derived: the axis in the parent link frame, `origin_rot · axis`.
    pub axis_in_parent: Vector3<f64>,
    /// Derived: `origin_rot · K` and `origin_rot · K²` with K the axis' cross-product matrix, so
    /// that the joint's rotation in the parent frame is `origin_rot + sin θ · A + (1 − cos θ) · B`
    /// (Rodrigues' formula folded into the fixed origin rotation).
    pub rodrigues: (Matrix3<f64>, Matrix3<f64>),
}

/// One independent degree of freedom (an entry of q).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dof {
    /// The joint's name.
    pub name: String,
    /// Index of the joint in [`KinematicTree::joints`].
    pub joint: usize,
    /// Lower limit.
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
}

/// Options for building a tree from a URDF.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BuildOptions {
    /// Fold mimic joints into their source joint (default). When false, every moving joint is
    /// an independent degree of freedom (dex-retargeting's `ignore_mimic_joint: true`).
    pub fold_mimic: bool,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions { fold_mimic: true }
    }
}

/// A kinematic tree: links, joints in topological order, and the independent joints q.
#[derive(Clone, Debug)]
pub struct KinematicTree {
    name: String,
    link_names: Vec<String>,
    link_index: HashMap<String, usize>,
    /// Joint whose child is each link (None for the root).
    parent_joint: Vec<Option<usize>>,
    /// Joints in topological order (every parent link is placed before its children).
    joints: Vec<Joint>,
    dofs: Vec<Dof>,
    root: usize,
    /// For each link, the moving joints from the root down to it (topological order).
    chains: Vec<Vec<usize>>,
    /// Each link's mass properties, as its URDF `<inertial>` gives them.
    inertials: Vec<Inertial>,
}

/// A link's mass properties (URDF `<inertial>`), in the link frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Mass (kg); 0 for a link without `<inertial>`.
    pub mass: f64,
    /// Centre of mass in the link frame (m).
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, in the link frame's axes (kg·m²): the URDF's
    /// tensor rotated by its `<origin rpy>`.
    pub inertia: Matrix3<f64>,
}

impl Inertial {
    fn from_urdf(i: &urdf_rs::Inertial) -> Self {
        let rpy = i.origin.rpy.0;
        let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner();
        let t = &i.inertia;
        let local = Matrix3::new(
            t.ixx, t.ixy, t.ixz, //
            t.ixy, t.iyy, t.iyz, //
            t.ixz, t.iyz, t.izz,
        );
        Inertial {
            mass: i.mass.value,
            com: Vector3::from(i.origin.xyz.0),
            inertia: r * local * r.transpose(),
        }
    }
}

impl KinematicTree {
    /// Loads a URDF file.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self> {
        Self::from_urdf_file_with(path, BuildOptions::default())
    }

    /// Loads a URDF file with options.
    pub fn from_urdf_file_with(path: impl AsRef<Path>, opts: BuildOptions) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::Parse {
            source_name: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_urdf_str_named(&text, &path.display().to_string(), opts)
    }

    /// Parses a URDF document.
    pub fn from_urdf_str(urdf: &str) -> Result<Self> {
        Self::from_urdf_str_named(urdf, "<string>", BuildOptions::default())
    }

    /// Parses a URDF document; `source_name` names it in errors.
    pub fn from_urdf_str_named(urdf: &str, source_name: &str, opts: BuildOptions) -> Result<Self> {
        check_vectors(urdf, source_name)?;
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| Error::Parse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        Self::from_robot(&robot, source_name, opts)
    }

    /// Builds the tree from a parsed `urdf_rs::Robot`.
    pub fn from_robot(
        robot: &urdf_rs::Robot,
        source_name: &str,
        opts: BuildOptions,
    ) -> Result<Self> {
        let invalid = |message: String| Error::Invalid {
            source_name: source_name.to_string(),
            message,
        };
        let mut link_index = HashMap::new();
        let mut link_names = Vec::new();
        for l in &robot.links {
            if link_index
                .insert(l.name.clone(), link_names.len())
                .is_some()
            {
                return Err(invalid(format!("link '{}' is defined twice", l.name)));
            }
            link_names.push(l.name.clone());
        }
        if link_names.is_empty() {
            return Err(invalid("the robot has no links".into()));
        }
        // Raw joints, in file order.
        struct Raw {
            name: String,
            kind: JointKind,
            parent: usize,
            child: usize,
            rot: Matrix3<f64>,
            pos: Vector3<f64>,
            axis: Vector3<f64>,
            lower: f64,
            upper: f64,
            mimic: Option<(String, f64, f64)>,
        }
        let mut raws = Vec::new();
        let mut joint_names = HashMap::new();
        let mut parent_of = vec![None; link_names.len()];
        for j in &robot.joints {
            if joint_names.insert(j.name.clone(), raws.len()).is_some() {
                return Err(invalid(format!("joint '{}' is defined twice", j.name)));
            }
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    return Err(invalid(format!(
                        "joint '{}' has unsupported type {other:?} (revolute, continuous, prismatic and fixed are supported)",
                        j.name
                    )));
                }
            };
            let link = |name: &str, role: &str| {
                link_index.get(name).copied().ok_or_else(|| {
                    invalid(format!(
                        "joint '{}' names unknown {role} link '{name}'",
                        j.name
                    ))
                })
            };
            let parent = link(&j.parent.link, "parent")?;
            let child = link(&j.child.link, "child")?;
            if parent_of[child].is_some() {
                return Err(invalid(format!(
                    "link '{}' has more than one parent joint",
                    j.child.link
                )));
            }
            parent_of[child] = Some(raws.len());
            let xyz = j.origin.xyz.0;
            let rpy = j.origin.rpy.0;
            let finite = xyz.iter().chain(rpy.iter()).all(|v| v.is_finite());
            if !finite {
                return Err(invalid(format!(
                    "joint '{}' has a non-finite origin",
                    j.name
                )));
            }
            let rot = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner();
            let mut axis = Vector3::from(j.axis.xyz.0);
            if kind != JointKind::Fixed {
                let n = axis.norm();
                if !(n.is_finite() && n > 1e-12) {
                    return Err(invalid(format!(
                        "joint '{}' has a zero or non-finite axis",
                        j.name
                    )));
                }
                axis /= n;
            } else {
                axis = Vector3::zeros();
            }
            let (lower, upper) = match kind {
                JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
                JointKind::Fixed => (0.0, 0.0),
                _ => (j.limit.lower, j.limit.upper),
            };
            if kind != JointKind::Fixed && (lower.is_nan() || upper.is_nan() || lower > upper) {
                return Err(invalid(format!(
                    "joint '{}' has invalid limits [{lower}, {upper}]",
                    j.name
                )));
            }
            let mimic = j.mimic.as_ref().map(|m| {
                (
                    m.joint.clone(),
                    m.multiplier.unwrap_or(1.0),
                    m.offset.unwrap_or(0.0),
                )
            });
            raws.push(Raw {
                name: j.name.clone(),
                kind,
                parent,
                child,
                rot,
                pos: Vector3::from(xyz),
                axis,
                lower,
                upper,
                mimic,
            });
        }
        let roots: Vec<usize> = (0..link_names.len())
            .filter(|&l| parent_of[l].is_none())
            .collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => return Err(invalid("the joints form a cycle: no root link".into())),
            many => {
                return Err(invalid(format!(
                    "the robot has {} root links ({}); a kinematic tree needs exactly one",
                    many.len(),
                    many.iter()
                        .map(|&l| link_names[l].as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
        };
        // Independent degrees of freedom, in file order.
        let moving = |r: &Raw| r.kind != JointKind::Fixed;
        let mut dof_of_raw = vec![None; raws.len()];
        let mut dofs = Vec::new();
        for (i, r) in raws.iter().enumerate() {
            if moving(r) && (r.mimic.is_none() || !opts.fold_mimic) {
                dof_of_raw[i] = Some(dofs.len());
                dofs.push(Dof {
                    name: r.name.clone(),
                    joint: usize::MAX,
                    lower: r.lower,
                    upper: r.upper,
                });
            }
        }
        // Resolve mimic chains to an independent source.
        let mut actuation = vec![Actuation::None; raws.len()];
        for (i, r) in raws.iter().enumerate() {
            if !moving(r) {
                continue;
            }
            if let Some(dof) = dof_of_raw[i] {
                actuation[i] = Actuation::Independent { dof };
                continue;
            }
            let (mut mult, mut off) = (1.0, 0.0);
            let mut cur = i;
            let mut steps = 0;
            while let Some((src, m, o)) = raws[cur].mimic.as_ref() {
                // θ_cur = m·θ_src + o, so θ_i = mult·(m·θ_src + o) + off.
                off += mult * o;
                mult *= m;
                let Some(&s) = joint_names.get(src) else {
                    return Err(invalid(format!(
                        "joint '{}' mimics unknown joint '{src}'",
                        raws[cur].name
                    )));
                };
                if !moving(&raws[s]) {
                    return Err(invalid(format!(
                        "joint '{}' mimics fixed joint '{src}'",
                        raws[cur].name
                    )));
                }
                cur = s;
                steps += 1;
                if steps > raws.len() {
                    return Err(invalid(format!(
                        "mimic joints starting at '{}' form a cycle",
                        r.name
                    )));
                }
                if dof_of_raw[cur].is_some() {
                    break;
                }
            }
            let dof = dof_of_raw[cur].ok_or_else(|| {
                invalid(format!(
                    "mimic joint '{}' has no independent source",
                    r.name
                ))
            })?;
            if !(mult.is_finite() && off.is_finite()) {
                return Err(invalid(format!(
                    "mimic joint '{}' has non-finite multiplier/offset",
                    r.name
                )));
            }
            actuation[i] = Actuation::Mimic {
                dof,
                multiplier: mult,
                offset: off,
            };
        }
        // Topological order by breadth-first walk from the root.
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); link_names.len()];
        for (i, r) in raws.iter().enumerate() {
            children[r.parent].push(i);
        }
        let mut order = Vec::with_capacity(raws.len());
        let mut queue = std::collections::VecDeque::from([root]);
        while let Some(l) = queue.pop_front() {
            for &j in &children[l] {
                order.push(j);
                queue.push_back(raws[j].child);
            }
        }
        if order.len() != raws.len() {
            return Err(invalid(
                "some links are not connected to the root (a cycle?)".into(),
            ));
        }
        let mut new_index = vec![0; raws.len()];
        for (k, &i) in order.iter().enumerate() {
            new_index[i] = k;
        }
        let joints: Vec<Joint> = order
            .iter()
            .map(|&i| {
                let r = &raws[i];
                let k = r.axis.cross_matrix();
                Joint {
                    axis_in_parent: r.rot * r.axis,
                    rodrigues: (r.rot * k, r.rot * k * k),
                    name: r.name.clone(),
                    kind: r.kind,
                    parent: r.parent,
                    child: r.child,
                    origin_rot: r.rot,
                    origin_pos: r.pos,
                    axis: r.axis,
                    lower: r.lower,
                    upper: r.upper,
                    actuation: actuation[i],
                }
            })
            .collect();
        for d in &mut dofs {
            let raw = joint_names[&d.name];
            d.joint = new_index[raw];
        }
        let parent_joint: Vec<Option<usize>> =
            parent_of.iter().map(|p| p.map(|i| new_index[i])).collect();
        let mut chains = vec![Vec::new(); link_names.len()];
        for (k, j) in joints.iter().enumerate() {
            let mut chain = chains[j.parent].clone();
            if j.kind != JointKind::Fixed {
                chain.push(k);
            }
            chains[j.child] = chain;
        }
        Ok(KinematicTree {
            name: robot.name.clone(),
            link_names,
            link_index,
            parent_joint,
            joints,
            dofs,
            root,
            chains,
            inertials: robot
                .links
                .iter()
                .map(|l| Inertial::from_urdf(&l.inertial))
                .collect(),
        })
    }

    /// The robot's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of independent joints (the length of q).
    pub fn dof(&self) -> usize {
        self.dofs.len()
    }

    /// The independent joints, in URDF order.
    pub fn dofs(&self) -> &[Dof] {
        &self.dofs
    }

    /// Names of the independent joints, in URDF order.
    pub fn dof_names(&self) -> impl ExactSizeIterator<Item = &str> + '_ {
        self.dofs.iter().map(|d| d.name.as_str())
    }

    /// Index into q of the independent joint `name`.
    pub fn dof_index(&self, name: &str) -> Result<usize> {
        self.dofs
            .iter()
            .position(|d| d.name == name)
            .ok_or_else(|| Error::UnknownJoint(name.to_string()))
    }

    /// Lower limits of q.
    pub fn lower_limits(&self) -> Vec<f64> {
        self.dofs.iter().map(|d| d.lower).collect()
    }

    /// Upper limits of q.
    pub fn upper_limits(&self) -> Vec<f64> {
        self.dofs.iter().map(|d| d.upper).collect()
    }

    /// (lower, upper) limits of q, per joint.
    pub fn limits(&self) -> Vec<(f64, f64)> {
        self.dofs.iter().map(|d| (d.lower, d.upper)).collect()
    }

    /// The posture with every joint at 0, clamped into its limits.
    pub fn zero_posture(&self) -> Vec<f64> {
        self.dofs
            .iter()
            .map(|d| 0.0_f64.clamp(d.lower, d.upper))
            .collect()
    }

    /// Clamps q into the joint limits in place.
    pub fn clamp_to_limits(&self, q: &mut [f64]) {
        for (v, d) in q.iter_mut().zip(&self.dofs) {
            *v = v.clamp(d.lower, d.upper);
        }
    }

    /// Joints in topological order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Number of links.
    pub fn link_count(&self) -> usize {
        self.link_names.len()
    }

    /// Link `link`'s mass properties (URDF `<inertial>`; a link without one has mass 0).
    pub fn inertial(&self, link: usize) -> &Inertial {
        &self.inertials[link]
    }

    /// Link names, by link index.
    pub fn link_names(&self) -> &[String] {
        &self.link_names
    }

    /// The root link's index.
    pub fn root(&self) -> usize {
        self.root
    }

    /// Index of the link called `name`.
    pub fn link(&self, name: &str) -> Result<usize> {
        self.link_index
            .get(name)
            .copied()
            .ok_or_else(|| Error::UnknownLink(name.to_string()))
    }

    /// The joint whose child is `link` (None for the root).
    pub fn parent_joint(&self, link: usize) -> Option<usize> {
        self.parent_joint[link]
    }

    /// The moving joints between the root and `link`, root first.
    pub fn chain(&self, link: usize) -> &[usize] {
        &self.chains[link]
    }

    /// Independent-joint indices that move `link` relative to the root (sorted, unique).
    pub fn dofs_moving(&self, link: usize) -> Vec<usize> {
        let mut v: Vec<usize> = self.chains[link]
            .iter()
            .filter_map(|&j| match self.joints[j].actuation {
                Actuation::Independent { dof } | Actuation::Mimic { dof, .. } => Some(dof),
                Actuation::None => None,
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Checks q's length and that it is finite.
    pub fn check_q(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.dofs.len() {
            return Err(Error::Length {
                what: "joint vector q",
                expected: self.dofs.len(),
                got: q.len(),
            });
        }
        for (v, d) in q.iter().zip(&self.dofs) {
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    joint: d.name.clone(),
                    value: *v,
                });
            }
        }
        Ok(())
    }
}

/// Names the first `xyz` / `rpy` / `axis`-style vector attribute holding something that is not a
/// number (urdf-rs only reports a wrong element count), with its line.
fn check_vectors(urdf: &str, source_name: &str) -> Result<()> {
    for (i, line) in urdf.lines().enumerate() {
        for attr in ["xyz", "rpy"] {
            let key = format!("{attr}=\"");
            let mut rest = line;
            while let Some(at) = rest.find(&key) {
                let after = &rest[at + key.len()..];
                let Some(end) = after.find('"') else { break };
                let value = &after[..end];
                if let Some(bad) = value.split_whitespace().find(|t| t.parse::<f64>().is_err()) {
                    return Err(Error::Parse {
                        source_name: source_name.to_string(),
                        message: format!(
                            "line {}: {attr}=\"{value}\": '{bad}' is not a number",
                            i + 1
                        ),
                    });
                }
                rest = &after[end..];
            }
        }
    }
    Ok(())
}
