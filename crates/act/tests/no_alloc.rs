//! An inner-policy query on the fast CPU path allocates nothing once the policy is loaded.

use candle_core::Device;
use nestdex_act::{InnerPolicy, InnerTraining, Preset, SkillInfo, TrainConfig, train_inner};
use nestdex_core::{ActionChunk, ChunkPolicy, ExecIndex, Observation, ProprioHistory};
use nestdex_data::{Episode, Signal};
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const DOF: usize = 6;

#[test]
fn a_loaded_inner_policy_queries_without_allocating() {
    let episodes: Vec<Episode> = (0..2)
        .map(|k| {
            let q = Signal::from_fn(40, DOF, |t, j| 0.02 * t as f64 + 0.01 * (j + k) as f64);
            let e = Signal::from_fn(40, DOF, |t, _| if t > 30 { 0.5 } else { 0.0 });
            Episode::skill_demo((0..40).map(|t| t as f64 / 100.0).collect(), q, e)
        })
        .collect();
    let out = std::env::temp_dir().join(format!("nestdex-act-noalloc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 2,
        batch: 4,
        ..preset.inner_train.clone()
    };
    let skill = SkillInfo {
        name: "close".into(),
        description: "close the hand".into(),
        joint_names: vec![],
    };
    train_inner(
        &episodes,
        &InnerTraining {
            pair: 0,
            skill: &skill,
            transformer: &preset.transformer,
            history: 3,
            horizon: 5,
            train: &train,
            device: &Device::Cpu,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    let mut policy = InnerPolicy::load(&out, &Device::Cpu).unwrap();
    let mut history = ProprioHistory::new(3, 2 * DOF).unwrap();
    let mut chunk = ActionChunk::zeros(5, DOF);
    let mut state = vec![0.0; 2 * DOF];
    for t in 0..3 {
        state[0] = t as f64 * 0.1;
        history.push(&state).unwrap();
    }
    // The first query after loading may size lazily; count the next hundred.
    let obs = Observation {
        history: &history,
        images: &[],
        index: ExecIndex(0),
    };
    policy.predict(&obs, &mut chunk).unwrap();
    let first = chunk.as_slice().to_vec();
    let n = CountingAllocator::count_in(|| {
        for _ in 0..100 {
            policy.predict(&obs, &mut chunk).unwrap();
        }
    });
    assert_eq!(n, 0, "{n} allocations in 100 inner-policy queries");
    // The queries computed something: the same chunk each time, finite and not all zero.
    assert_eq!(chunk.as_slice(), &first[..]);
    assert!(first.iter().all(|v| v.is_finite()) && first.iter().any(|v| *v != 0.0));
    let _ = std::fs::remove_dir_all(&out);
}
