//! One clutch-executor cycle with a trivial policy (the executor's own overhead).

use criterion::{Criterion, criterion_group, criterion_main};
use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, SkillSlot};
use nestdex_core::{
    ActionChunk, ChunkPolicy, ClutchReading, Observation, Result, SkillId, SkillSpec,
};
use nestdex_ensemble::TemporalEnsembler;
use std::hint::black_box;

/// Writes nothing: the chunk keeps its previous (finite) contents.
struct Noop {
    horizon: usize,
    dim: usize,
}

impl ChunkPolicy for Noop {
    fn horizon(&self) -> usize {
        self.horizon
    }
    fn action_dim(&self) -> usize {
        self.dim
    }
    fn predict(&mut self, _: &Observation<'_>, _: &mut ActionChunk) -> Result<()> {
        Ok(())
    }
}

fn bench(c: &mut Criterion) {
    let (dof, h, horizon, t_max) = (20, 30, 30, 2000);
    let spec = SkillSpec {
        name: "noop".into(),
        description: String::new(),
        start_posture: vec![0.0; dof],
        t_max,
        history_len: h,
        chunk_horizon: horizon,
        joint_names: vec![],
    };
    let slot = SkillSlot {
        spec,
        policy: Noop { horizon, dim: dof },
        ensembler: TemporalEnsembler::new(horizon, dof, 0.01).unwrap(),
    };
    let cfg = ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap());
    let mut ex = ClutchExecutor::new(cfg, vec![slot], SkillId(0)).unwrap();
    let q = vec![0.1; dof];
    for _ in 0..h {
        ex.step(ClutchReading(0.0), &q, &q).unwrap();
    }
    let mut g = c.benchmark_group("clutch_executor_cycle");
    // Forward steps only (policy query + ensembler add/next + buffer push), the most expensive
    // kind of cycle; at T_max − 1 the executor is walked back to 0 outside the timed region.
    g.bench_function("forward_noop_policy_dof20_H30_h30", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            let mut done = 0;
            while done < iters {
                let start = std::time::Instant::now();
                while done < iters && ex.index().get() + 1 < t_max {
                    let s = ex.step(black_box(ClutchReading(1.0)), &q, &q).unwrap();
                    black_box(s.command[0]);
                    done += 1;
                }
                total += start.elapsed();
                if ex.index().get() + 1 == t_max {
                    while ex.index().get() > 0 {
                        ex.step(ClutchReading(0.0), &q, &q).unwrap();
                    }
                }
            }
            total
        })
    });
    g.bench_function("hold_dof20_h30", |b| {
        let mut hold = ClutchExecutor::new(
            cfg,
            vec![SkillSlot {
                spec: ex.spec().clone(),
                policy: Noop { horizon, dim: dof },
                ensembler: TemporalEnsembler::new(horizon, dof, 0.01).unwrap(),
            }],
            SkillId(0),
        )
        .unwrap();
        b.iter(|| {
            let s = hold.step(black_box(ClutchReading(0.0)), &q, &q).unwrap();
            black_box(s.command[0]);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
