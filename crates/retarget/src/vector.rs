//! Retargeting with a Huber penalty (Eq. 3), solved by a bounded Levenberg–Marquardt
//! (projected Gauss–Newton) method with analytic Jacobians: dex-retargeting's vector, position
//! and DexPilot objectives, each written as terms on link-to-link vectors (a position is the
//! vector from the hand's root).

use nalgebra::{Matrix3xX, Vector3};
use nestdex_kinematics::{BuildOptions, FkState, KinematicTree};
use serde::{Deserialize, Serialize};

use crate::config::{RetargetConfig, RetargetKind};
use crate::error::{Error, Result};

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverSettings {
    /// Maximum accepted iterations per frame.
    pub max_iterations: usize,
    /// Stop when the infinity norm of the projected gradient falls below this.
    pub gradient_tolerance: f64,
    /// Stop when an accepted step lowers the objective by less than this fraction of it.
    ///
    /// The default, 1e-6, is about 30× stricter than dex-retargeting's own stopping rule on the
    /// Allegro and LEAP vector configs (NLopt's `ftol_abs` 1e-6 on its mean loss, ≈ 3e-5 of the
    /// objective there). Tighter values buy little: beyond it the steps creep along directions
    /// only the smoothness term constrains (on the Allegro hand, 1e-9 took 40 iterations per
    /// frame against 10 for a mean objective lower by 2e-5 of itself; `docs/benchmarks.md`).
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
            relative_tolerance: 1e-6,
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
    /// Mean residual length ‖y_i − v_i^r(q)‖ over the M terms (m), where y_i is the frame's
    /// target: α·v_i^h for vector retargeting (the mean key-vector error), the landmark position
    /// for position retargeting, the (possibly switched) DexPilot target.
    pub mean_error: f64,
    /// Accepted iterations.
    pub iterations: usize,
    /// Whether a tolerance was met (rather than the iteration limit).
    pub converged: bool,
}

/// DexPilot's pinch switching (dex-retargeting's `DexPilotOptimizer`): which of the
/// fingertip-pair terms are switched, and their targets.
#[derive(Clone, Debug)]
struct DexPilot {
    /// Thumb pairs (the first `thumb_pairs` terms): one per other finger.
    thumb_pairs: usize,
    /// Pairs of two other fingers (the next terms): the thumb pairs they depend on.
    other_pairs: Vec<(usize, usize)>,
    project_dist: f64,
    escape_dist: f64,
}

/// DexPilot's target length of a switched thumb pair (dex-retargeting's η₁, m).
const DEXPILOT_ETA1: f64 = 1e-4;
/// DexPilot's target length of a switched pair of two other fingers (η₂, m).
const DEXPILOT_ETA2: f64 = 3e-2;
/// The human distance (m) under which a pair of two other fingers may switch.
const DEXPILOT_OTHER_PAIR_DIST: f64 = 0.03;

/// The stateless Eq. 3 problem for one robot hand: terms, weights and bounds, for any of
/// dex-retargeting's three objectives ([`RetargetKind`]). It holds no per-sequence state; a
/// [`Workspace`] holds the scratch memory (and DexPilot's switches), so one problem can serve
/// many threads, each with its own workspace.
#[derive(Clone, Debug)]
pub struct VectorRetargeter {
    tree: KinematicTree,
    base: usize,
    kind: RetargetKind,
    origins: Vec<usize>,
    tasks: Vec<usize>,
    pairs: Vec<(usize, usize)>,
    alpha: f64,
    delta: f64,
    beta: f64,
    /// dex-retargeting's loss × this = Eq. 3's data term.
    loss_scale: f64,
    dexpilot: Option<DexPilot>,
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

/// Scratch memory for [`VectorRetargeter`]; allocated once, reused every frame. For DexPilot it
/// also keeps the pinch switches from one frame to the next, as dex-retargeting's optimiser
/// does: use one workspace per sequence and [`Workspace::reset`] it between sequences.
#[derive(Clone, Debug)]
pub struct Workspace {
    fk: FkState,
    jac: Matrix3xX<f64>,
    /// Per key vector, 3 × n_opt Jacobian rows (row-major blocks).
    jv: Vec<f64>,
    res: Vec<Vector3<f64>>,
    /// Per term and coordinate: IRLS weight × term weight.
    weights: Vec<Vector3<f64>>,
    /// Per term: the frame's target vector.
    targets: Vec<Vector3<f64>>,
    /// Per term: the frame's weight.
    term_weights: Vec<f64>,
    /// DexPilot: whether each fingertip-pair term is switched.
    projected: Vec<bool>,
    hess: Vec<f64>,
    grad: Vec<f64>,
    a: Vec<f64>,
    rhs: Vec<f64>,
    free: Vec<usize>,
    step: Vec<f64>,
    q: Vec<f64>,
    q_trial: Vec<f64>,
}

impl Workspace {
    /// Forgets what the previous frames left (DexPilot's switches), for a new sequence.
    pub fn reset(&mut self) {
        self.projected.iter_mut().for_each(|p| *p = false);
    }

    /// Each term's target vector in the last frame solved or scored with this workspace
    /// (α·v_i^h for vector retargeting, the landmark position for position retargeting,
    /// DexPilot's possibly switched target).
    pub fn targets(&self) -> &[Vector3<f64>] {
        &self.targets
    }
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
        let root = tree.root();
        let link_pairs = config.link_pairs();
        let origins = link_pairs
            .iter()
            .map(|p| p.origin.as_ref().map_or(Ok(root), link))
            .collect::<Result<Vec<_>>>()?;
        let tasks = link_pairs
            .iter()
            .map(|p| link(&p.task))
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
        let base = root;
        // Without joint limits dex-retargeting bounds every joint at ±10⁴.
        let (lower, upper): (Vec<f64>, Vec<f64>) = if config.has_joint_limits {
            opt.iter()
                .map(|&i| (tree.dofs()[i].lower, tree.dofs()[i].upper))
                .unzip()
        } else {
            opt.iter().map(|_| (-1e4, 1e4)).unzip()
        };
        let dexpilot = (config.kind == RetargetKind::DexPilot).then(|| {
            let f = config.finger_tip_link_names.len();
            let mut other_pairs = Vec::new();
            for i in 0..f.saturating_sub(2) {
                for j in i + 1..f - 1 {
                    other_pairs.push((j, i));
                }
            }
            DexPilot {
                thumb_pairs: f - 1,
                other_pairs,
                project_dist: config.project_dist,
                escape_dist: config.escape_dist,
            }
        });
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
            kind: config.kind,
            pairs: config.human_pairs(),
            alpha: match config.kind {
                RetargetKind::Position => 1.0,
                _ => config.scaling_factor,
            },
            delta: config.huber(),
            beta: config.beta(),
            loss_scale: config.loss_scale(),
            dexpilot,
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

    /// Number of terms M (key vectors; links for position retargeting).
    pub fn vector_count(&self) -> usize {
        self.tasks.len()
    }

    /// Which of dex-retargeting's objectives this is.
    pub fn kind(&self) -> RetargetKind {
        self.kind
    }

    /// The factor between Eq. 3's data term and the loss dex-retargeting reports
    /// ([`RetargetConfig::loss_scale`]).
    pub fn loss_scale(&self) -> f64 {
        self.loss_scale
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
            weights: vec![Vector3::zeros(); m],
            targets: vec![Vector3::zeros(); m],
            term_weights: vec![1.0; m],
            projected: vec![false; m],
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

    /// The middle of each joint's range (0 for unlimited joints, and for every optimised joint
    /// when the config turns joint limits off): the first frame's start, as in dex-retargeting.
    pub fn neutral(&self) -> Vec<f64> {
        let mut q: Vec<f64> = self
            .tree
            .dofs()
            .iter()
            .map(|d| {
                let m = 0.5 * (d.lower + d.upper);
                if m.is_finite() { m } else { 0.0 }
            })
            .collect();
        for (k, &j) in self.opt.iter().enumerate() {
            let m = 0.5 * (self.lower[k] + self.upper[k]);
            q[j] = if m.is_finite() { m } else { 0.0 };
        }
        q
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

    /// Positions (in the hand's root frame) of each term's origin and task link at the full
    /// joint vector q: the robot vector of term i runs from `origins[i]` to `tasks[i]` (the
    /// origin is the root itself for position retargeting).
    pub fn endpoints(
        &self,
        q: &[f64],
        ws: &mut Workspace,
        origins: &mut [Vector3<f64>],
        tasks: &mut [Vector3<f64>],
    ) -> Result<()> {
        let m = self.tasks.len();
        for (what, got) in [
            ("origin buffer", origins.len()),
            ("task buffer", tasks.len()),
        ] {
            if got != m {
                return Err(Error::Length {
                    what,
                    expected: m,
                    got,
                });
            }
        }
        self.tree.forward(q, &mut ws.fk)?;
        for i in 0..m {
            origins[i] = *ws.fk.position(self.origins[i]);
            tasks[i] = *ws.fk.position(self.tasks[i]);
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

    /// The frame's targets and term weights from the human key vectors (and, for DexPilot, its
    /// switches, updated from the human fingertip distances; repeating a frame changes nothing).
    fn prepare(&self, human: &[Vector3<f64>], ws: &mut Workspace) {
        let Some(dp) = &self.dexpilot else {
            for (t, h) in ws.targets.iter_mut().zip(human) {
                *t = h * self.alpha;
            }
            return;
        };
        let s1 = dp.thumb_pairs;
        let pairs = s1 + dp.other_pairs.len();
        for (p, h) in ws.projected.iter_mut().zip(human).take(s1) {
            let d = h.norm();
            if d < dp.project_dist {
                *p = true;
            } else if d > dp.escape_dist {
                *p = false;
            }
        }
        for (k, &(a, b)) in dp.other_pairs.iter().enumerate() {
            ws.projected[s1 + k] = ws.projected[a]
                && ws.projected[b]
                && human[s1 + k].norm() <= DEXPILOT_OTHER_PAIR_DIST;
        }
        let m = self.tasks.len();
        for (k, &h) in human.iter().enumerate().take(m) {
            if k < pairs && ws.projected[k] {
                let (eta, w) = if k < s1 {
                    (DEXPILOT_ETA1, 200.0)
                } else {
                    (DEXPILOT_ETA2, 400.0)
                };
                ws.targets[k] = h / (h.norm() + 1e-6) * eta;
                ws.term_weights[k] = w;
            } else {
                ws.targets[k] = h * self.alpha;
                ws.term_weights[k] = if k < pairs { 1.0 } else { m as f64 };
            }
        }
    }

    /// Evaluates Eq. 3 at the full joint vector `q` (FK included) against the prepared targets;
    /// fills residuals and IRLS weights. Returns (objective, mean residual length).
    fn evaluate(&self, q: &[f64], q_prev: &[f64], ws: &mut Workspace) -> (f64, f64) {
        self.tree.forward_unchecked(q, &mut ws.fk);
        let mut f = 0.0;
        let mut err = 0.0;
        let elementwise = self.kind == RetargetKind::Position;
        for i in 0..self.tasks.len() {
            let v = ws.fk.position(self.tasks[i]) - ws.fk.position(self.origins[i]);
            let e = v - ws.targets[i];
            let r = e.norm();
            let tw = ws.term_weights[i];
            err += r;
            ws.res[i] = e;
            if elementwise {
                let mut w = Vector3::zeros();
                for c in 0..3 {
                    let a = e[c].abs();
                    f += tw * huber(a, self.delta);
                    w[c] = tw * if a <= self.delta { 1.0 } else { self.delta / a };
                }
                ws.weights[i] = w;
            } else {
                f += tw * huber(r, self.delta);
                let w = tw * if r <= self.delta { 1.0 } else { self.delta / r };
                ws.weights[i] = Vector3::repeat(w);
            }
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
                let ja = [w.x * block[a], w.y * block[n + a], w.z * block[2 * n + a]];
                ws.grad[a] += ja[0] * e.x + ja[1] * e.y + ja[2] * e.z;
                for &b in cols {
                    ws.hess[a * n + b] +=
                        ja[0] * block[b] + ja[1] * block[n + b] + ja[2] * block[2 * n + b];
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
        self.prepare(human, ws);
        let (mut f, mut err) = self.evaluate(&q, q_prev, ws);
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
                let (ft, et) = self.evaluate(&qt, q_prev, ws);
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
                let _ = self.evaluate(&q, q_prev, ws);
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
        self.prepare(human, ws);
        Ok(self.evaluate(q, q_prev, ws).0)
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
        self.prepare(human, ws);
        self.evaluate(q, q_prev, ws);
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
