//! End to end through the execution core: a noisy chunk policy driven by the clutch executor,
//! with temporal ensembling and with first-action execution, measured with nestdex-eval.
//!
//! The policy's chunks each carry their own random offset, as a learned policy's chunks disagree
//! slightly. Ensembling averages overlapping chunks, so its executed commands must have a much
//! lower P95 jerk than executing the first action of each chunk — the effect of the paper's Q4 —
//! and both must close the hand along the same path.

use nestdex::clutch::{ClutchExecutor, ClutchMap, Event, ExecutorConfig, SkillSlot};
use nestdex::core::{
    ActionChunk, ChunkPolicy, ClutchReading, Ensembler, Observation, Result, SkillId, SkillSpec,
};
use nestdex::ensemble::{EnsembleMode, TemporalEnsembler};
use nestdex::eval::{JerkConfig, p95_jerk};

const DOF: usize = 4;
const T_MAX: usize = 200;
const H: usize = 30;

fn closing(t: usize) -> f64 {
    let s = (t as f64 / (T_MAX - 1) as f64).min(1.0);
    0.5 - 0.5 * (std::f64::consts::PI * s).cos()
}

struct NoisyClosing {
    queries: u64,
}

impl ChunkPolicy for NoisyClosing {
    fn horizon(&self) -> usize {
        H
    }
    fn action_dim(&self) -> usize {
        DOF
    }
    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        self.queries += 1;
        let k = obs.index.get();
        let x = (self.queries as f64 * 12.9898).sin() * 43_758.545_3;
        let offset = 0.01 * (2.0 * (x - x.floor()) - 1.0);
        for i in 0..H {
            for j in 0..DOF {
                out.row_mut(i)[j] = (1.0 + 0.2 * j as f64) * closing(k + 1 + i) + offset;
            }
        }
        Ok(())
    }
}

fn run<E: Ensembler>(ensembler: E) -> (Vec<f64>, Vec<Vec<f64>>) {
    let spec = SkillSpec {
        name: "grasp".into(),
        description: "close the hand".into(),
        start_posture: vec![0.0; DOF],
        t_max: T_MAX,
        history_len: 5,
        chunk_horizon: H,
        joint_names: vec![],
    };
    let slot = SkillSlot {
        spec,
        policy: NoisyClosing { queries: 0 },
        ensembler,
    };
    let config = ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap());
    let mut ex = ClutchExecutor::new(config, vec![slot], SkillId(0)).unwrap();
    let (mut t, mut cols) = (Vec::new(), vec![Vec::new(); DOF]);
    let mut measured = vec![0.0; DOF];
    for cycle in 0..260 {
        let step = ex.step(ClutchReading(1.0), &measured, &measured).unwrap();
        if cycle > 0 {
            assert!(matches!(
                step.event,
                Event::Forward | Event::AtEnd | Event::Waiting
            ));
        }
        measured.copy_from_slice(step.command);
        t.push(cycle as f64 / 100.0);
        for (c, v) in cols.iter_mut().zip(step.command) {
            c.push(*v);
        }
    }
    assert_eq!(ex.index().get(), T_MAX - 1);
    (t, cols)
}

#[test]
fn ensembling_smooths_closed_loop_commands() {
    let (t, ens) = run(EnsembleMode::default().build(H, DOF).unwrap());
    let (_, first) = run(EnsembleMode::FirstAction.build(H, DOF).unwrap());
    let cfg = JerkConfig::default();
    let j_ens = p95_jerk(&t, &ens, &cfg).unwrap().p95;
    let j_first = p95_jerk(&t, &first, &cfg).unwrap().p95;
    // Measured here: first-action P95 jerk is about 4× the ensembled one (81 vs 20 rad/s³) for
    // ±0.01 rad of chunk disagreement; an ensembler that ignores older chunks gives 1×.
    assert!(
        j_first > 3.0 * j_ens,
        "first action {j_first} vs ensembled {j_ens}"
    );
    // Both follow the same closing path to within the chunk noise.
    for j in 0..DOF {
        let end = *ens[j].last().unwrap();
        assert!(
            (end - (1.0 + 0.2 * j as f64)).abs() < 0.02,
            "joint {j} ends at {end}"
        );
        for (a, b) in ens[j].iter().zip(&first[j]) {
            assert!((a - b).abs() < 0.03);
        }
    }
    // And a plain TemporalEnsembler is what EnsembleMode::default() builds.
    let (_, direct) = run(TemporalEnsembler::new(H, DOF, 0.01).unwrap());
    assert_eq!(direct, ens);
}
