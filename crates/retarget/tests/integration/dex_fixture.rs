//! dex-retargeting's solutions on the recorded human sequence (the fixtures
//! `benches/peers/retarget_dex.py` writes) and how nestdex's objective scores them. Shared by
//! the parity test and the `dex_parity` example (which adds timings).

use std::path::Path;

use nalgebra::Vector3;
use nestdex_retarget::landmark_csv::LandmarkSequence;
use nestdex_retarget::landmarks::key_vectors;
use nestdex_retarget::{RetargetConfig, VectorRetargeter};
use serde::Deserialize;

/// One frame of dex-retargeting's run.
#[derive(Debug, Deserialize)]
pub struct DexFrame {
    /// Its solution (float32 values), in `joint_names` order.
    pub q: Vec<f64>,
    /// NLopt's objective value at the solution (dex-retargeting's loss, smoothness excluded).
    pub objective: f64,
    /// Its solve time (s).
    pub seconds: f64,
}

/// One config's run.
#[derive(Debug, Deserialize)]
pub struct DexFixture {
    /// The config file's name in `../shared/robots/retarget_configs`.
    pub config: String,
    /// dex-retargeting's retargeting type (lower case).
    #[serde(rename = "type")]
    pub kind: String,
    /// The optimised joints, in dex-retargeting's order.
    pub joint_names: Vec<String>,
    /// Every frame of the sequence.
    pub frames: Vec<DexFrame>,
}

/// A fixture with the solver its config builds and the human key vectors of every frame.
pub struct Case {
    pub fixture: DexFixture,
    pub solver: VectorRetargeter,
    pub human: Vec<Vec<Vector3<f64>>>,
    /// dex-retargeting's solution of each frame as a full joint vector in nestdex's order.
    pub dex_q: Vec<Vec<f64>>,
}

/// Reads a fixture and builds its case against the shared robots and sequence.
pub fn load(fixture: &Path, shared: &Path) -> Case {
    let text = std::fs::read_to_string(fixture).unwrap();
    let fixture: DexFixture = serde_json::from_str(&text).unwrap();
    let dir = shared.join("robots/retarget_configs");
    let (config, _) = RetargetConfig::from_yaml_file(dir.join(&fixture.config)).unwrap();
    let tree = config.load_tree(&dir, None).unwrap();
    let solver = config.build(tree).unwrap();
    let lms = LandmarkSequence::read(shared.join("data/human_hand_right_621.csv")).unwrap();
    assert_eq!(lms.len(), fixture.frames.len(), "{}", fixture.config);
    let human = (0..lms.len())
        .map(|t| {
            let mut v = vec![Vector3::zeros(); solver.vector_count()];
            key_vectors(&lms.landmarks(t).unwrap(), solver.human_pairs(), &mut v);
            v
        })
        .collect();
    let index: Vec<usize> = fixture
        .joint_names
        .iter()
        .map(|n| solver.tree().dof_index(n).unwrap())
        .collect();
    let dex_q = fixture
        .frames
        .iter()
        .map(|f| {
            let mut q = vec![0.0; solver.tree().dof()];
            for (&i, &v) in index.iter().zip(&f.q) {
                // The fixture holds the shortest decimal of each float32: read the float32.
                q[i] = v as f32 as f64;
            }
            q
        })
        .collect();
    Case {
        fixture,
        solver,
        human,
        dex_q,
    }
}

/// How nestdex's objective scores dex-retargeting's solutions.
pub struct DexScore {
    /// Eq. 3 at each of dex-retargeting's solutions, its previous solution as the smoothness
    /// reference (the neutral posture before the first), in nestdex's units.
    pub objective: Vec<f64>,
    /// The same with dex-retargeting's solutions clamped into the URDF's joint limits (its
    /// bounds are 10⁻³ rad wider, and its solutions use that margin on most frames).
    pub clamped: Vec<f64>,
    /// The largest relative difference between nestdex's data term (÷ M·δ, dex-retargeting's
    /// mean) and the value NLopt reported.
    pub reproduction_max_relative_error: f64,
}

/// Scores dex-retargeting's run with nestdex's objective.
pub fn score_dex(case: &Case) -> DexScore {
    let solver = &case.solver;
    let mut ws = solver.workspace();
    let scale = solver.loss_scale();
    let mut prev = solver.neutral();
    let mut clamped_prev = prev.clone();
    let mut objective = Vec::with_capacity(case.dex_q.len());
    let mut clamped = Vec::with_capacity(case.dex_q.len());
    let mut worst: f64 = 0.0;
    for ((q, h), f) in case.dex_q.iter().zip(&case.human).zip(&case.fixture.frames) {
        let data = solver.objective(h, q, q, &mut ws).unwrap();
        worst = worst.max((data / scale - f.objective).abs() / f.objective.abs().max(1e-12));
        objective.push(solver.objective(h, q, &prev, &mut ws).unwrap());
        prev.copy_from_slice(q);
        let qc: Vec<f64> = q
            .iter()
            .zip(solver.tree().dofs())
            .map(|(v, d)| v.clamp(d.lower, d.upper))
            .collect();
        clamped.push(solver.objective(h, &qc, &clamped_prev, &mut ws).unwrap());
        clamped_prev = qc;
    }
    DexScore {
        objective,
        clamped,
        reproduction_max_relative_error: worst,
    }
}

/// nestdex's run over the same frames (warm start and smoothness towards the previous solution,
/// filter off).
pub struct OurRun {
    /// Eq. 3 at each frame's solution.
    pub objective: Vec<f64>,
    /// Each frame's solution.
    pub q: Vec<Vec<f64>>,
    /// Accepted iterations, summed over the frames.
    pub iterations: usize,
    /// Frames that stopped at the iteration limit.
    pub unconverged: usize,
}

/// Retargets every frame of the case with `solver` (the case's own or one with other settings),
/// calling `time` around each solve.
pub fn run_ours(
    case: &Case,
    solver: &VectorRetargeter,
    mut time: impl FnMut(usize, &mut dyn FnMut()),
) -> OurRun {
    let mut ws = solver.workspace();
    let mut last = solver.neutral();
    let mut q = last.clone();
    let mut run = OurRun {
        objective: Vec::with_capacity(case.human.len()),
        q: Vec::with_capacity(case.human.len()),
        iterations: 0,
        unconverged: 0,
    };
    for (t, h) in case.human.iter().enumerate() {
        let mut report = None;
        time(t, &mut || {
            report = Some(solver.solve(h, &last, &last, &mut ws, &mut q).unwrap());
        });
        let r = report.unwrap();
        run.objective.push(r.objective);
        run.iterations += r.iterations;
        run.unconverged += usize::from(!r.converged);
        run.q.push(q.clone());
        last.copy_from_slice(&q);
    }
    run
}

/// Each frame solved on its own from dex-retargeting's previous solution (clamped into the
/// joint limits: the warm start and the smoothness reference dex-retargeting's clamped score
/// uses), so frame t compares the two optimisers on the same problem whatever their
/// trajectories did before. Returns Eq. 3 at each frame's solution.
pub fn per_frame_from_dex(case: &Case, solver: &VectorRetargeter) -> Vec<f64> {
    let mut ws = solver.workspace();
    let mut prev = solver.neutral();
    let mut q = prev.clone();
    let mut out = Vec::with_capacity(case.human.len());
    for (h, dq) in case.human.iter().zip(&case.dex_q) {
        let r = solver.solve(h, &prev, &prev, &mut ws, &mut q).unwrap();
        out.push(r.objective);
        for ((p, v), d) in prev.iter_mut().zip(dq).zip(solver.tree().dofs()) {
            *p = v.clamp(d.lower, d.upper);
        }
    }
    out
}

/// The mean of a slice.
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}
