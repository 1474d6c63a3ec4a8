//! A clutch cycle allocates nothing.

mod common;

use nestdex_core::ClutchReading;
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn executor_cycles_without_allocating() {
    let mut ex = common::echo_executor(20, 300, 30, 30);
    let q = vec![0.1; 20];
    // A clutch profile with forward runs, holds and reversals.
    let profile: Vec<f64> = (0..2000)
        .map(|t| ((t as f64) * 0.005).sin().abs())
        .collect();
    let n = CountingAllocator::count_in(|| {
        for &c in &profile {
            ex.step(ClutchReading(c), &q, &q).unwrap();
        }
    });
    assert_eq!(n, 0, "{n} allocations in 2000 cycles");
    assert!(
        ex.policy_queries() > 200,
        "only {} forward steps",
        ex.policy_queries()
    );
}
