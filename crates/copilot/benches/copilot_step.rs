//! One copilot control step with the small inner-policy preset (h = H = 30, 20 joints) on the
//! stub platform, one thread; and the deadline accounting of a 5-minute (30 000-step) episode
//! of clutch sweeps (forward, hold, full reversal, reselection), with the loop thread pinned to
//! the last core (`core_affinity`), against the policy query's median measured just before in
//! the same process. The load average is printed before and after: on a busy machine the tail
//! is someone else's.

use std::hint::black_box;

use candle_core::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use nestdex_act::{InnerPolicy, InnerTraining, Preset, SkillInfo, TrainConfig, train_inner};
use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, SkillSlot};
use nestdex_copilot::{Copilot, CopilotConfig, PairDevices, PairSetup};
use nestdex_core::{ChunkPolicy, ImageView, JointState, SelectionService, SkillId};
use nestdex_data::{Episode, Signal};
use nestdex_ensemble::TemporalEnsembler;
use nestdex_hardware::stub::{LagServo, ScriptedClutch, ScriptedLeader, StubCamera};
use nestdex_hardware::{CommandGuard, GuardConfig};
use nestdex_kinematics::robots;

const T: usize = 300;

/// Always the first skill, at once.
struct First(bool);

impl SelectionService for First {
    fn begin(&mut self, _: &ImageView<'_>, _: &[&str]) -> nestdex_core::Result<()> {
        self.0 = true;
        Ok(())
    }
    fn poll(&mut self) -> nestdex_core::Result<Option<SkillId>> {
        Ok(std::mem::take(&mut self.0).then_some(SkillId(0)))
    }
}

/// A small-preset inner policy (one training step: the weights' values do not matter for
/// timing) with h = H = 30 over 3-second demos.
fn policy(dir: &std::path::Path) -> InnerPolicy {
    let hand = robots::hand();
    let hi = hand.upper_limits().to_vec();
    let demos: Vec<Episode> = (0..4)
        .map(|k| {
            let s = |t: usize| t as f64 / (T - 1) as f64;
            Episode::skill_demo(
                (0..T).map(|t| t as f64 / 100.0).collect(),
                Signal::from_fn(T, 20, |t, j| s(t) * 0.5 * hi[j].max(0.0)),
                Signal::from_fn(T, 20, |t, _| 0.01 * k as f64 * s(t)),
            )
        })
        .collect();
    let preset = Preset::small();
    let train = TrainConfig {
        steps: 1,
        batch: 4,
        warmup: 0,
        ..preset.inner_train.clone()
    };
    let info = SkillInfo {
        name: "grasp".into(),
        description: "close the hand".into(),
        joint_names: vec![],
    };
    train_inner(
        &demos,
        &InnerTraining {
            pair: 0,
            skill: &info,
            transformer: &preset.transformer,
            history: 30,
            horizon: 30,
            train: &train,
            device: &Device::Cpu,
            out: dir,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    InnerPolicy::load(dir, &Device::Cpu).unwrap()
}

type Pilot = Copilot<
    ScriptedLeader,
    ScriptedClutch,
    LagServo,
    LagServo,
    StubCamera,
    InnerPolicy,
    TemporalEnsembler,
    First,
>;

/// Clutch sweeps: 3 s closing, 1 s hold, 3 s full release (back to r = 0, reselection).
fn clutch(steps: usize) -> Vec<f64> {
    (0..steps)
        .map(|t| match t % 700 {
            p if p < 300 => p as f64 / 299.0,
            p if p < 400 => 1.0,
            _ => 0.0,
        })
        .collect()
}

fn copilot(policy: InnerPolicy, steps: usize) -> Pilot {
    let (hand, arm) = (robots::hand(), robots::arm());
    let (hl, al) = (hand.limits(), arm.limits());
    let (hand0, arm0) = (hand.zero_posture(), arm.zero_posture());
    let spec = policy.skill().clone();
    let slot = SkillSlot {
        ensembler: TemporalEnsembler::new(spec.chunk_horizon, 20, 0.01).unwrap(),
        spec,
        policy,
    };
    let executor = ClutchExecutor::new(
        ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap()),
        vec![slot],
        SkillId(0),
    )
    .unwrap();
    let devices = PairDevices {
        leader: ScriptedLeader::new(vec![arm0.clone()]),
        clutch: ScriptedClutch::new(clutch(steps)),
        arm: LagServo::new("arm", arm0.clone(), al.clone(), 0.5),
        hand: LagServo::new("hand", hand0.clone(), hl.clone(), 0.8),
        camera: StubCamera::new(64, 64),
    };
    let setup = PairSetup {
        executor,
        arm_map: robots::arm_map(),
        arm_guard: CommandGuard::new(GuardConfig::from_limits(&al, 0.05), &arm0).unwrap(),
        hand_guard: CommandGuard::new(GuardConfig::from_limits(&hl, 0.1), &hand0).unwrap(),
    };
    Copilot::new(
        vec![devices],
        vec![setup],
        First(false),
        CopilotConfig {
            start_tolerance: 0.5,
            ..CopilotConfig::default()
        },
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("nestdex-bench-copilot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // A 5-minute episode: deadline accounting over 30 000 steps.
    let steps = 30_000;
    let cores = core_affinity::get_core_ids().unwrap_or_default();
    let pinned = cores
        .last()
        .is_some_and(|&c| core_affinity::set_for_current(c));
    let load = || std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut pilot = copilot(policy(&dir), steps);
    let mut policy = InnerPolicy::load(&dir, &Device::Cpu).unwrap();
    let mut hist = nestdex_core::ProprioHistory::new(30, 40).unwrap();
    let state = JointState::zeros(20);
    for _ in 0..30 {
        hist.push_parts(&[&state.q, &state.effort]).unwrap();
    }
    let mut chunk = nestdex_core::ActionChunk::zeros(30, 20);
    // The query's median over 300 calls, on the same pinned thread, just before the episode.
    let mut query: Vec<f64> = (0..300)
        .map(|_| {
            let t0 = std::time::Instant::now();
            let obs = nestdex_core::Observation::proprio(&hist);
            policy.predict(black_box(&obs), &mut chunk).unwrap();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    query.sort_by(f64::total_cmp);
    let query_median = query[query.len() / 2];
    let load_before = load();
    let r = pilot.run_episode(steps, |_, _| None);
    let t = &r.timing;
    let queries = pilot.setups()[0].executor.policy_queries();
    eprintln!(
        "copilot 5-minute episode ({} steps, {queries} policy queries, small preset, 1 thread, \
         pinned to the last of {} cores: {pinned}): median {:.3} ms, p99 {:.3} ms, max {:.3} ms, \
         missed deadlines {}; policy query median {:.3} ms (p99 / query median {:.2}); load \
         average before {} after {}",
        t.steps,
        cores.len(),
        t.median_s * 1e3,
        t.p99_s * 1e3,
        t.max_s * 1e3,
        t.missed,
        query_median * 1e3,
        t.p99_s / query_median,
        load_before.trim(),
        load().trim()
    );
    c.bench_function("inner_policy_query_small_h30_H30", |b| {
        b.iter(|| {
            let obs = nestdex_core::Observation::proprio(&hist);
            policy.predict(black_box(&obs), &mut chunk).unwrap();
        })
    });
    // A whole 700-step sweep (300 forward steps with a query each, 100 holds, 300 backward).
    c.bench_function("copilot_sweep_700_steps_small", |b| {
        b.iter_batched(
            || copilot(InnerPolicy::load(&dir, &Device::Cpu).unwrap(), 700),
            |mut p| black_box(p.run_episode(700, |_, _| None).timing.steps),
            criterion::BatchSize::PerIteration,
        )
    });
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
