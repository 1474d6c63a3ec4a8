//! The ensemblers allocate nothing per step.

use nestdex_core::{ActionChunk, Ensembler};
use nestdex_ensemble::{FirstAction, TemporalEnsembler};
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn steps_allocate_nothing<E: Ensembler>(mut e: E, h: usize, d: usize) {
    let mut chunk = ActionChunk::zeros(h, d);
    let mut out = vec![0.0; d];
    let n = CountingAllocator::count_in(|| {
        for k in 0..500 {
            chunk.as_mut_slice()[0] = k as f64;
            e.add(&chunk).unwrap();
            e.next(&mut out).unwrap();
            if k % 97 == 0 {
                e.clear();
            }
        }
    });
    assert_eq!(n, 0, "{n} heap allocations in 500 steps");
}

#[test]
fn temporal_ensembler_steps_without_allocating() {
    steps_allocate_nothing(TemporalEnsembler::new(30, 20, 0.01).unwrap(), 30, 20);
    steps_allocate_nothing(TemporalEnsembler::new(100, 34, 0.01).unwrap(), 100, 34);
}

#[test]
fn first_action_steps_without_allocating() {
    steps_allocate_nothing(FirstAction::new(30, 20).unwrap(), 30, 20);
}

#[test]
fn the_counter_counts() {
    let n = CountingAllocator::count_in(|| {
        std::hint::black_box(vec![0u8; 16]);
    });
    assert!(n >= 1);
}
