//! Test doubles shared by the clutch tests.
#![allow(dead_code)]

use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, SkillSlot};
use nestdex_core::{ActionChunk, ChunkPolicy, Observation, Result, SkillId, SkillSpec};
use nestdex_ensemble::TemporalEnsembler;

/// A policy whose chunks are pseudo-random functions of (seed, query number), so every query is
/// distinguishable and reproducible. It records the index each query was made at.
pub struct TracePolicy {
    pub seed: u64,
    pub horizon: usize,
    pub dim: usize,
    pub queries: Vec<usize>,
}

pub fn value(seed: u64, query: usize, row: usize, col: usize) -> f64 {
    // SplitMix64 of the coordinates, mapped to [-1, 1).
    let mut z = seed
        .wrapping_add((query as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add((row as u64) << 32)
        .wrapping_add((col as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

impl ChunkPolicy for TracePolicy {
    fn horizon(&self) -> usize {
        self.horizon
    }
    fn action_dim(&self) -> usize {
        self.dim
    }
    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        let q = self.queries.len();
        self.queries.push(obs.index.get());
        for i in 0..self.horizon {
            for j in 0..self.dim {
                out.row_mut(i)[j] = value(self.seed, q, i, j);
            }
        }
        Ok(())
    }
}

pub fn spec(
    name: &str,
    dof: usize,
    t_max: usize,
    h: usize,
    horizon: usize,
    start: f64,
) -> SkillSpec {
    SkillSpec {
        name: name.into(),
        description: format!("skill {name}"),
        start_posture: vec![start; dof],
        t_max,
        history_len: h,
        chunk_horizon: horizon,
        joint_names: (0..dof).map(|j| format!("j{j}")).collect(),
    }
}

pub type TraceExecutor = ClutchExecutor<TracePolicy, TemporalEnsembler>;

pub fn trace_executor(
    dof: usize,
    t_max: usize,
    h: usize,
    horizon: usize,
    m: f64,
    deadband: f64,
) -> TraceExecutor {
    let slot = |name: &str, seed: u64, start: f64| SkillSlot {
        spec: spec(name, dof, t_max, h, horizon, start),
        policy: TracePolicy {
            seed,
            horizon,
            dim: dof,
            queries: Vec::new(),
        },
        ensembler: TemporalEnsembler::new(horizon, dof, m).unwrap(),
    };
    let config = ExecutorConfig {
        clutch: ClutchMap::new(0.0, 1.0).unwrap(),
        deadband,
    };
    ClutchExecutor::new(
        config,
        vec![slot("a", 1, 0.25), slot("b", 2, -0.5)],
        SkillId(0),
    )
    .unwrap()
}

/// A policy that writes the latest measured positions into every row (no allocation).
pub struct EchoPolicy {
    pub horizon: usize,
    pub dim: usize,
}

impl ChunkPolicy for EchoPolicy {
    fn horizon(&self) -> usize {
        self.horizon
    }
    fn action_dim(&self) -> usize {
        self.dim
    }
    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        let latest = obs.history.latest().unwrap_or(&[]);
        for i in 0..self.horizon {
            for j in 0..self.dim {
                out.row_mut(i)[j] = latest.get(j).copied().unwrap_or(0.0) + 0.001 * i as f64;
            }
        }
        Ok(())
    }
}

pub fn echo_executor(
    dof: usize,
    t_max: usize,
    h: usize,
    horizon: usize,
) -> ClutchExecutor<EchoPolicy, TemporalEnsembler> {
    let slot = SkillSlot {
        spec: spec("echo", dof, t_max, h, horizon, 0.0),
        policy: EchoPolicy { horizon, dim: dof },
        ensembler: TemporalEnsembler::new(horizon, dof, 0.01).unwrap(),
    };
    let config = ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap());
    ClutchExecutor::new(config, vec![slot], SkillId(0)).unwrap()
}
