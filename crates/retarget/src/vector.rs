//! Vector retargeting with a Huber penalty (Eq. 3), solved by a bounded Levenberg–Marquardt
//! (projected Gauss–Newton) method with analytic Jacobians.

use nalgebra::{Matrix3xX, Vector3};
use nestdex_kinematics::{BuildOptions, FkState, KinematicTree};
use serde::{Deserialize, Serialize};

use crate::config::RetargetConfig;
use crate::error::{Error, Result};

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverSettings {
    /// Maximum accepted iterations per frame.
    pub max_iterations: usize,
    /// Stop when the infinity norm of the projected gradient falls below this.
    pub gradient_tolerance: f64,
    /// Stop when an accepted step lowers the objective by less than this fraction.
    pub relative_tolerance: f64,
    /// Stop when the step's infinity norm falls below this (rad or m).
    pub step_tolerance: f64,
    /// Initial Levenberg–Marquardt damping.
    pub initial_damping: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            max_iterations: 50,
            gradient_tolerance: 1e-10,
            relative_tolerance: 1e-9,
            step_tolerance: 1e-9,
            initial_damping: 1e-4,
        }
    }
}

/// What one solve did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolveReport {
    /// The Eq. 3 objective at the solution, smoothness term included.
    pub objective: f64,
    /// Mean key-vector error ‖α·v_i^h − v_i^r(q)‖ over the M vectors (m).
    pub mean_error: f64,
    /// Accepted iterations.
    pub iterations: usize,
    /// Whether a tolerance was met (rather than the iteration limit).
    pub converged: bool,
}

/// The stateless Eq. 3 problem for one robot hand: key vectors, weights and bounds. It holds no
/// per-sequence state; a [`Workspace`] holds the scratch memory, so one problem can serve many
/// threads, each with its own workspace.
#[derive(Clone, Debug)]
pub struct VectorRetargeter {
    tree: KinematicTree,
    base: usize,
    origins: Vec<usize>,
    tasks: Vec<usize>,
    pairs: Vec<(usize, usize)>,
    alpha: f64,
    delta: f64,
    beta: f64,
    /// Indices into q of the optimised joints.
    opt: Vec<usize>,
    /// Values of q for joints that are not optimised.
    fixed: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// Per key vector: positions in `opt` of the joints that move it.
    vec_cols: Vec<Vec<usize>>,
    settings: SolverSettings,
}

/// Scratch memory for [`VectorRetargeter`]; allocated once, reused every frame.
#[derive(Clone, Debug)]
pub struct Workspace {
    fk: FkState,
    jac: Matrix3xX<f64>,
    /// Per key vector, 3 × n_opt Jacobian rows (row-major blocks).
    jv: Vec<f64>,
    res: Vec<Vector3<f64>>,
    weights: Vec<f64>,
    hess: Vec<f64>,
    grad: Vec<f64>,
    a: Vec<f64>,
    rhs: Vec<f64>,
    free: Vec<usize>,
    step: Vec<f64>,
    q: Vec<f64>,
    q_trial: Vec<f64>,
}

fn huber(r: f64, delta: f64) -> f64 {
    if r <= delta {
        0.5 * r * r
    } else {
        delta * (r - 0.5 * delta)
    }
}

/// In-place Cholesky solve of the n × n symmetric positive definite `a` (row-major) against `b`.
/// Returns false if `a` is not positive definite.
fn cholesky_solve(a: &mut [f64], n: usize, b: &mut [f64]) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    true
}

impl VectorRetargeter {
    /// Builds the problem from a config and the hand's kinematic tree (loaded with
    /// `fold_mimic = !ignore_mimic_joint`, see [`RetargetConfig::load_tree`]).
    pub fn new(config: &RetargetConfig, tree: KinematicTree) -> Result<Self> {
        config.validate("<config>")?;
        if tree.dof() == 0 {
            return Err(Error::Config {
                source_name: "robot description".into(),
                message: format!(
                    "'{}' has no movable joint (every joint is fixed): there is nothing to retarget",
                    tree.name()
                ),
            });
        }
        let link = |n: &String| tree.link(n).map_err(Error::from);
        let origins = config
            .target_origin_link_names
            .iter()
            .map(link)
            .collect::<Result<Vec<_>>>()?;
        let tasks = config
            .target_task_link_names
            .iter()
            .map(link)
            .collect::<Result<Vec<_>>>()?;
        let opt: Vec<usize> = match &config.target_joint_names {
            None => (0..tree.dof()).collect(),
            Some(names) => names
                .iter()
                .map(|n| tree.dof_index(n).map_err(Error::from))
                .collect::<Result<_>>()?,
        };
        if opt.is_empty() {
            return Err(Error::Config {
                source_name: "<config>".into(),
                message: "target_joint_names is empty".into(),
            });
        }
        let base = tree.root();
        let lower: Vec<f64> = opt.iter().map(|&i| tree.dofs()[i].lower).collect();
        let upper: Vec<f64> = opt.iter().map(|&i| tree.dofs()[i].upper).collect();
        let vec_cols = origins
            .iter()
            .zip(&tasks)
            .map(|(&o, &t)| {
                let mut d = tree.dofs_moving(o);
                d.extend(tree.dofs_moving(t));
                d.sort_unstable();
                d.dedup();
                d.iter()
                    .filter_map(|q| opt.iter().position(|o| o == q))
                    .collect()
            })
            .collect();
        let fixed = vec![0.0; tree.dof()];
        Ok(VectorRetargeter {
            base,
            pairs: config.human_pairs(),
            alpha: config.scaling_factor,
            delta: config.huber_delta,
            beta: config.beta(),
            origins,
            tasks,
            opt,
            fixed,
            lower,
            upper,
            vec_cols,
            settings: SolverSettings::default(),
            tree,
        })
    }

    /// The same problem with other solver settings.
    pub fn with_settings(mut self, settings: SolverSettings) -> Self {
        self.settings = settings;
        self
    }

    /// The same problem with smoothness weight β (Eq. 3) instead of the config's.
    pub fn with_beta(mut self, beta: f64) -> Self {
        self.beta = beta;
        self
    }

    /// The hand's kinematic tree.
    pub fn tree(&self) -> &KinematicTree {
        &self.tree
    }

    /// Number of key vectors M.
    pub fn vector_count(&self) -> usize {
        self.tasks.len()
    }

    /// (origin landmark, task landmark) of each key vector.
    pub fn human_pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// Smoothness weight β.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// A workspace sized for this problem.
    pub fn workspace(&self) -> Workspace {
        let n = self.opt.len();
        let m = self.tasks.len();
        Workspace {
            fk: FkState::new(&self.tree),
            jac: Matrix3xX::zeros(self.tree.dof()),
            jv: vec![0.0; m * 3 * n],
            res: vec![Vector3::zeros(); m],
            weights: vec![0.0; m],
            hess: vec![0.0; n * n],
            grad: vec![0.0; n],
            a: vec![0.0; n * n],
            rhs: vec![0.0; n],
            free: Vec::with_capacity(n),
            step: vec![0.0; n],
            q: vec![0.0; self.tree.dof()],
            q_trial: vec![0.0; self.tree.dof()],
        }
    }

    /// The middle of each joint's range (0 for unlimited joints): the first frame's start.
    pub fn neutral(&self) -> Vec<f64> {
        self.tree
            .dofs()
            .iter()
            .map(|d| {
                let m = 0.5 * (d.lower + d.upper);
                if m.is_finite() { m } else { 0.0 }
            })
            .collect()
    }

    /// Robot key vectors v_i^r(q) (in the hand's root frame) for a full joint vector q.
    pub fn robot_vectors(
        &self,
        q: &[f64],
        ws: &mut Workspace,
        out: &mut [Vector3<f64>],
    ) -> Result<()> {
        self.tree.forward(q, &mut ws.fk)?;
        for (o, (&a, &b)) in out.iter_mut().zip(self.origins.iter().zip(&self.tasks)) {
            *o = ws.fk.position(b) - ws.fk.position(a);
        }
        Ok(())
    }

    fn check(&self, human: &[Vector3<f64>], q_prev: &[f64]) -> Result<()> {
        if human.len() != self.tasks.len() {
            return Err(Error::Length {
                what: "human key vectors",
                expected: self.tasks.len(),
                got: human.len(),
            });
        }
        if q_prev.len() != self.tree.dof() {
            return Err(Error::Length {
                what: "previous solution",
                expected: self.tree.dof(),
                got: q_prev.len(),
            });
        }
        if !human.iter().all(|v| v.iter().all(|x| x.is_finite())) {
            return Err(Error::NonFinite("human key vectors"));
        }
        if !q_prev.iter().all(|x| x.is_finite()) {
            return Err(Error::NonFinite("previous solution"));
        }
        Ok(())
    }

    /// Evaluates Eq. 3 at the full joint vector in `ws.q` (FK included); fills residuals and
    /// IRLS weights. Returns (objective, mean key-vector error).
    fn evaluate(
        &self,
        q: &[f64],
        human: &[Vector3<f64>],
        q_prev: &[f64],
        ws: &mut Workspace,
    ) -> (f64, f64) {
        self.tree.forward_unchecked(q, &mut ws.fk);
        let mut f = 0.0;
        let mut err = 0.0;
        for (i, h) in human.iter().enumerate() {
            let v = ws.fk.position(self.tasks[i]) - ws.fk.position(self.origins[i]);
            let e = v - h * self.alpha;
            let r = e.norm();
            f += huber(r, self.delta);
            err += r;
            ws.res[i] = e;
            ws.weights[i] = if r <= self.delta { 1.0 } else { self.delta / r };
        }
        for &j in &self.opt {
            let d = q[j] - q_prev[j];
            f += self.beta * d * d;
        }
        (f, err / self.tasks.len() as f64)
    }

    /// Jacobians, gradient and Gauss–Newton Hessian at the configuration last evaluated.
    fn linearise(&self, q: &[f64], q_prev: &[f64], ws: &mut Workspace) {
        let n = self.opt.len();
        ws.hess.iter_mut().for_each(|h| *h = 0.0);
        for (g, &j) in ws.grad.iter_mut().zip(&self.opt) {
            *g = 2.0 * self.beta * (q[j] - q_prev[j]);
        }
        for i in 0..self.tasks.len() {
            // The base is the root, so this never fails once shapes were checked.
            let _ = self.tree.vector_jacobian_in(
                &ws.fk,
                self.origins[i],
                self.tasks[i],
                self.base,
                &mut ws.jac,
            );
            let cols = &self.vec_cols[i];
            let block = &mut ws.jv[i * 3 * n..(i + 1) * 3 * n];
            for &c in cols {
                let col = ws.jac.column(self.opt[c]);
                block[c] = col[0];
                block[n + c] = col[1];
                block[2 * n + c] = col[2];
            }
            let w = ws.weights[i];
            let e = ws.res[i];
            for &a in cols {
                let ja = [block[a], block[n + a], block[2 * n + a]];
                ws.grad[a] += w * (ja[0] * e.x + ja[1] * e.y + ja[2] * e.z);
                for &b in cols {
                    ws.hess[a * n + b] +=
                        w * (ja[0] * block[b] + ja[1] * block[n + b] + ja[2] * block[2 * n + b]);
                }
            }
        }
        for a in 0..n {
            ws.hess[a * n + a] += 2.0 * self.beta;
        }
    }

    /// Solves Eq. 3 for one frame, warm-started from `q_init`, with smoothness towards `q_prev`
    /// (both full joint vectors). Writes the solution (always inside the joint limits) into
    /// `q_out`. Inputs are checked: a wrong length or a non-finite value is an error and nothing
    /// is written.
    pub fn solve(
        &self,
        human: &[Vector3<f64>],
        q_init: &[f64],
        q_prev: &[f64],
        ws: &mut Workspace,
        q_out: &mut [f64],
    ) -> Result<SolveReport> {
        self.check(human, q_prev)?;
        self.tree.check_q(q_init).map_err(Error::from)?;
        if q_out.len() != self.tree.dof() {
            return Err(Error::Length {
                what: "solution buffer",
                expected: self.tree.dof(),
                got: q_out.len(),
            });
        }
        let s = self.settings;
        let n = self.opt.len();
        let mut q = std::mem::take(&mut ws.q);
        let mut qt = std::mem::take(&mut ws.q_trial);
        q.copy_from_slice(&self.fixed);
        for (k, &j) in self.opt.iter().enumerate() {
            q[j] = q_init[j].clamp(self.lower[k], self.upper[k]);
        }
        let (mut f, mut err) = self.evaluate(&q, human, q_prev, ws);
        let mut mu = s.initial_damping;
        let mut iterations = 0;
        let mut converged = false;
        while iterations < s.max_iterations {
            self.linearise(&q, q_prev, ws);
            // Free variables: not pinned at a bound by a gradient pushing outwards.
            ws.free.clear();
            let mut pg: f64 = 0.0;
            for k in 0..n {
                let (x, g) = (q[self.opt[k]], ws.grad[k]);
                let projected = x - (x - g).clamp(self.lower[k], self.upper[k]);
                pg = pg.max(projected.abs());
                let pinned = (x <= self.lower[k] && g > 0.0) || (x >= self.upper[k] && g < 0.0);
                if !pinned {
                    ws.free.push(k);
                }
            }
            if pg < s.gradient_tolerance || ws.free.is_empty() {
                converged = true;
                break;
            }
            let nf = ws.free.len();
            let mut accepted = false;
            for _ in 0..12 {
                for (r, &a) in ws.free.iter().enumerate() {
                    for (c, &b) in ws.free.iter().enumerate() {
                        ws.a[r * nf + c] = ws.hess[a * n + b];
                    }
                    ws.a[r * nf + r] += mu * (1.0 + ws.hess[a * n + a]);
                    ws.rhs[r] = -ws.grad[a];
                }
                if !cholesky_solve(&mut ws.a[..nf * nf], nf, &mut ws.rhs[..nf]) {
                    mu *= 10.0;
                    continue;
                }
                ws.step.iter_mut().for_each(|x| *x = 0.0);
                for (r, &a) in ws.free.iter().enumerate() {
                    ws.step[a] = ws.rhs[r];
                }
                qt.copy_from_slice(&q);
                let mut step_norm: f64 = 0.0;
                for k in 0..n {
                    let j = self.opt[k];
                    qt[j] = (q[j] + ws.step[k]).clamp(self.lower[k], self.upper[k]);
                    step_norm = step_norm.max((qt[j] - q[j]).abs());
                }
                let (ft, et) = self.evaluate(&qt, human, q_prev, ws);
                if ft < f {
                    let decrease = f - ft;
                    std::mem::swap(&mut q, &mut qt);
                    iterations += 1;
                    accepted = true;
                    mu = (mu / 3.0).max(1e-12);
                    let small = decrease <= s.relative_tolerance * f.max(1e-300)
                        || step_norm < s.step_tolerance;
                    f = ft;
                    err = et;
                    if small {
                        converged = true;
                    }
                    break;
                }
                mu *= 4.0;
            }
            if !accepted {
                // No step lowers the objective: at a (numerical) minimum. Restore the FK state.
                let _ = self.evaluate(&q, human, q_prev, ws);
                converged = true;
                break;
            }
            if converged {
                break;
            }
        }
        q_out.copy_from_slice(&q);
        ws.q = q;
        ws.q_trial = qt;
        Ok(SolveReport {
            objective: f,
            mean_error: err,
            iterations,
            converged,
        })
    }

    /// The Eq. 3 objective at a full joint vector q (for checks and reports).
    pub fn objective(
        &self,
        human: &[Vector3<f64>],
        q: &[f64],
        q_prev: &[f64],
        ws: &mut Workspace,
    ) -> Result<f64> {
        self.check(human, q_prev)?;
        self.tree.check_q(q).map_err(Error::from)?;
        Ok(self.evaluate(q, human, q_prev, ws).0)
    }

    /// The gradient of the Eq. 3 objective with respect to the optimised joints, the gradient
    /// the solver sees (written into `out`, one entry per optimised joint).
    pub fn gradient(
        &self,
        human: &[Vector3<f64>],
        q: &[f64],
        q_prev: &[f64],
        ws: &mut Workspace,
        out: &mut [f64],
    ) -> Result<()> {
        self.check(human, q_prev)?;
        self.tree.check_q(q).map_err(Error::from)?;
        if out.len() != self.opt.len() {
            return Err(Error::Length {
                what: "gradient buffer",
                expected: self.opt.len(),
                got: out.len(),
            });
        }
        self.evaluate(q, human, q_prev, ws);
        self.linearise(q, q_prev, ws);
        out.copy_from_slice(&ws.grad);
        Ok(())
    }

    /// Indices into q of the optimised joints.
    pub fn optimised_joints(&self) -> &[usize] {
        &self.opt
    }
}

impl RetargetConfig {
    /// Loads the hand's URDF named by the config (relative to `config_dir`), or `urdf` when
    /// given, folding mimic joints unless `ignore_mimic_joint` is set.
    pub fn load_tree(
        &self,
        config_dir: &std::path::Path,
        urdf: Option<&std::path::Path>,
    ) -> Result<KinematicTree> {
        let path = match urdf {
            Some(p) => p.to_path_buf(),
            None => self
                .resolved_urdf(config_dir)
                .ok_or_else(|| Error::Config {
                    source_name: "<config>".into(),
                    message: "no urdf_path in the config and no URDF given".into(),
                })?,
        };
        let opts = BuildOptions {
            fold_mimic: !self.ignore_mimic_joint,
        };
        Ok(KinematicTree::from_urdf_file_with(&path, opts)?)
    }

    /// Builds the solver for this config on `tree`.
    pub fn build(&self, tree: KinematicTree) -> Result<VectorRetargeter> {
        VectorRetargeter::new(self, tree)
    }

    /// The [`SequenceRetargeter`](crate::SequenceRetargeter) this config describes on `tree`:
    /// its solver ([`RetargetConfig::build`]) and its low-pass filter
    /// ([`RetargetConfig::filter_alpha`]).
    pub fn build_sequence(&self, tree: KinematicTree) -> Result<crate::SequenceRetargeter> {
        Ok(crate::SequenceRetargeter::new(
            self.build(tree)?,
            self.filter_alpha(),
        ))
    }
}
