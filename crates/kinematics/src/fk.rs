//! Forward kinematics and point Jacobians, allocation-free after set-up.

use nalgebra::{Matrix3, Matrix3xX, Vector3};

use crate::error::{Error, Result};
use crate::tree::{Actuation, JointKind, KinematicTree};

/// Poses of every link for one joint configuration, plus the world axes and origins of every
/// joint: the reusable workspace of [`KinematicTree::forward`] and the Jacobians.
#[derive(Clone, Debug)]
pub struct FkState {
    link_rot: Vec<Matrix3<f64>>,
    link_pos: Vec<Vector3<f64>>,
    /// World axis of each joint (zero for fixed joints).
    joint_axis: Vec<Vector3<f64>>,
    /// Value θ of each joint.
    joint_value: Vec<f64>,
}

impl FkState {
    /// A workspace for `tree` (all links at the identity until [`KinematicTree::forward`]).
    pub fn new(tree: &KinematicTree) -> Self {
        FkState {
            link_rot: vec![Matrix3::identity(); tree.link_count()],
            link_pos: vec![Vector3::zeros(); tree.link_count()],
            joint_axis: vec![Vector3::zeros(); tree.joints().len()],
            joint_value: vec![0.0; tree.joints().len()],
        }
    }

    /// Rotation of `link` in the root frame.
    pub fn rotation(&self, link: usize) -> &Matrix3<f64> {
        &self.link_rot[link]
    }

    /// Origin of `link` in the root frame.
    pub fn position(&self, link: usize) -> &Vector3<f64> {
        &self.link_pos[link]
    }

    /// A point given in `link`'s frame, expressed in the root frame.
    pub fn point(&self, link: usize, local: &Vector3<f64>) -> Vector3<f64> {
        self.link_pos[link] + self.link_rot[link] * local
    }

    /// A point given in `link`'s frame, expressed in `base`'s frame.
    pub fn point_in(&self, link: usize, local: &Vector3<f64>, base: usize) -> Vector3<f64> {
        self.link_rot[base].tr_mul(&(self.point(link, local) - self.link_pos[base]))
    }

    /// Value of every joint (mimic joints included), by joint index.
    pub fn joint_values(&self) -> &[f64] {
        &self.joint_value
    }
}

impl KinematicTree {
    /// Computes the pose of every link for the independent joint vector `q` (root frame).
    pub fn forward(&self, q: &[f64], state: &mut FkState) -> Result<()> {
        self.check_q(q)?;
        self.forward_unchecked(q, state);
        Ok(())
    }

    /// [`forward`](Self::forward) without the length and finiteness checks (q must have
    /// [`dof`](Self::dof) finite values; a wrong length panics).
    pub fn forward_unchecked(&self, q: &[f64], state: &mut FkState) {
        let root = self.root();
        state.link_rot[root] = Matrix3::identity();
        state.link_pos[root] = Vector3::zeros();
        for (k, j) in self.joints().iter().enumerate() {
            let pr = state.link_rot[j.parent];
            let pp = state.link_pos[j.parent];
            let theta = match j.actuation {
                Actuation::None => 0.0,
                Actuation::Independent { dof } => q[dof],
                Actuation::Mimic {
                    dof,
                    multiplier,
                    offset,
                } => multiplier * q[dof] + offset,
            };
            state.joint_value[k] = theta;
            let pos = pp + pr * j.origin_pos;
            let (rot, pos) = match j.kind {
                JointKind::Fixed => (pr * j.origin_rot, pos),
                JointKind::Revolute | JointKind::Continuous => {
                    let (s, c) = theta.sin_cos();
                    let (a, b) = &j.rodrigues;
                    (pr * (j.origin_rot + a * s + b * (1.0 - c)), pos)
                }
                JointKind::Prismatic => (pr * j.origin_rot, pos + pr * (j.axis_in_parent * theta)),
            };
            state.joint_axis[k] = pr * j.axis_in_parent;
            state.link_rot[j.child] = rot;
            state.link_pos[j.child] = pos;
        }
    }

    /// The 3 × dof Jacobian of a point fixed in `link` (given in `link`'s frame) with respect to
    /// q, in the root frame. `out` must have [`dof`](Self::dof) columns; it is overwritten.
    pub fn point_jacobian(
        &self,
        state: &FkState,
        link: usize,
        local: &Vector3<f64>,
        out: &mut Matrix3xX<f64>,
    ) -> Result<()> {
        self.check_jacobian(out)?;
        out.as_mut_slice().fill(0.0);
        let p = state.point(link, local);
        self.accumulate_point(state, link, &p, 1.0, out);
        Ok(())
    }

    /// The Jacobian of the same point expressed in `base`'s frame, p_B = R_Bᵀ (p − o_B):
    /// ∂p_B/∂q_j = R_Bᵀ (∂p/∂q_j − ∂o_B/∂q_j − ω_B,j × (p − o_B)).
    pub fn point_jacobian_in(
        &self,
        state: &FkState,
        link: usize,
        local: &Vector3<f64>,
        base: usize,
        out: &mut Matrix3xX<f64>,
    ) -> Result<()> {
        self.check_jacobian(out)?;
        out.as_mut_slice().fill(0.0);
        let p = state.point(link, local);
        self.accumulate_point(state, link, &p, 1.0, out);
        self.accumulate_base(state, base, &p, -1.0, out);
        self.rotate_into(state, base, out);
        Ok(())
    }

    /// The Jacobian of the key vector v = p_task − p_origin (origins of the two links, both
    /// expressed in `base`'s frame). `out` is overwritten.
    pub fn vector_jacobian_in(
        &self,
        state: &FkState,
        origin_link: usize,
        task_link: usize,
        base: usize,
        out: &mut Matrix3xX<f64>,
    ) -> Result<()> {
        self.check_jacobian(out)?;
        out.as_mut_slice().fill(0.0);
        let pt = state.link_pos[task_link];
        let po = state.link_pos[origin_link];
        self.accumulate_point(state, task_link, &pt, 1.0, out);
        self.accumulate_point(state, origin_link, &po, -1.0, out);
        // The base's own motion moves both points rigidly; only its rotation changes v_B:
        // ∂v_B/∂q_j = R_Bᵀ (∂v/∂q_j − ω_B,j × v).
        let v = pt - po;
        for &k in self.chain(base) {
            if self.joints()[k].kind == JointKind::Prismatic {
                continue; // translation of the base does not change v
            }
            let (dof, m) = self.dof_of(k);
            let mut c = out.column_mut(dof);
            c -= state.joint_axis[k].cross(&v) * m;
        }
        self.rotate_into(state, base, out);
        Ok(())
    }

    /// Expresses every column in `base`'s frame (nothing to do for the root, whose frame is the
    /// world frame of the FK state).
    fn rotate_into(&self, state: &FkState, base: usize, out: &mut Matrix3xX<f64>) {
        if base == self.root() {
            return;
        }
        let rt = state.link_rot[base].transpose();
        for mut c in out.column_iter_mut() {
            let v = rt * Vector3::new(c[0], c[1], c[2]);
            c.copy_from(&v);
        }
    }

    fn check_jacobian(&self, out: &Matrix3xX<f64>) -> Result<()> {
        if out.ncols() != self.dof() {
            return Err(Error::Length {
                what: "Jacobian columns",
                expected: self.dof(),
                got: out.ncols(),
            });
        }
        Ok(())
    }

    fn dof_of(&self, joint: usize) -> (usize, f64) {
        match self.joints()[joint].actuation {
            Actuation::Independent { dof } => (dof, 1.0),
            Actuation::Mimic {
                dof, multiplier, ..
            } => (dof, multiplier),
            Actuation::None => (usize::MAX, 0.0),
        }
    }

    /// out += sign · ∂p/∂q for a point p (root frame) rigidly attached to `link`.
    fn accumulate_point(
        &self,
        state: &FkState,
        link: usize,
        p: &Vector3<f64>,
        sign: f64,
        out: &mut Matrix3xX<f64>,
    ) {
        // Column-major 3 × dof storage: column c is out[3c .. 3c + 3].
        let cols = out.as_mut_slice();
        for &k in self.chain(link) {
            let j = &self.joints()[k];
            let (dof, m) = self.dof_of(k);
            let a = state.joint_axis[k];
            let d = match j.kind {
                JointKind::Prismatic => a,
                _ => a.cross(&(p - state.link_pos[j.child])),
            };
            let g = sign * m;
            let c = &mut cols[3 * dof..3 * dof + 3];
            c[0] += g * d.x;
            c[1] += g * d.y;
            c[2] += g * d.z;
        }
    }

    /// out += sign · (∂o_B/∂q + ω_B × (p − o_B)) — the motion of p if it were fixed to `base`.
    fn accumulate_base(
        &self,
        state: &FkState,
        base: usize,
        p: &Vector3<f64>,
        sign: f64,
        out: &mut Matrix3xX<f64>,
    ) {
        // For a point rigidly attached to the base, that motion is just its point Jacobian.
        self.accumulate_point(state, base, p, sign, out);
    }
}
