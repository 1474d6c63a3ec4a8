//! The sample `fill_*` paths allocate nothing (checked with a counting global allocator).

mod common;

use common::{task_description, task_episode};
use nestdex_data::{InnerWindows, NormStats, OuterSamples};
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn filling_samples_does_not_allocate() {
    let d = task_description(2, 20, 7, &[("wrist0", 8, 8)]);
    let episodes: Vec<_> = (0..3).map(|e| task_episode(&d, 30 + e, 1, 5)).collect();
    let inner = InnerWindows::from_episodes(&episodes, 0, 4, 8).unwrap();
    let outer = OuterSamples::new(&episodes, &d, 10).unwrap();
    let mut obs = vec![0.0f32; inner.obs_len()];
    let mut target = vec![0.0f32; inner.target_len()];
    let mut state = vec![0.0f32; outer.state_dim()];
    let mut actions = vec![0.0f32; outer.actions_len()];
    let mut mask = vec![0.0f32; outer.horizon()];
    let mut hand = vec![0.0f32; outer.horizon() * 20];
    let stats = NormStats::identity(outer.state_dim());
    let mut bytes = 0usize;
    let n = CountingAllocator::count_in(|| {
        for i in 0..inner.len() {
            inner.fill(i, &mut obs, &mut target).unwrap();
        }
        for i in 0..outer.len() {
            outer.fill_state(i, &mut state).unwrap();
            stats.normalize_f32(&mut state).unwrap();
            outer.fill_actions(i, &mut actions, &mut mask).unwrap();
            outer.fill_hand_actions(i, 1, &mut hand).unwrap();
            bytes += outer.frame(i, 0).unwrap().len();
        }
    });
    assert_eq!(n, 0, "fill paths allocated {n} times");
    assert_eq!(outer.state_dim(), 2 * 54);
    assert_eq!(outer.action_dim(), 2 * 27);
    assert_eq!(bytes, outer.len() * 8 * 8 * 3);
    assert!(!inner.is_empty() && !outer.is_empty());
}
