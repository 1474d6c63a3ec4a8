//! The copilot's steady-state cycle — hold, backward and forward cycles, recording on, a camera
//! frame every 5th cycle — allocates nothing in the loop's own code.

mod common;

use nestdex_data::EventKind;
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn steady_state_cycles_do_not_allocate() {
    let mut pilot = common::copilot(None);
    let max = 115;
    pilot.start_episode(max).unwrap();
    let mut per_step = Vec::with_capacity(max);
    loop {
        let mut status = None;
        let n = CountingAllocator::count_in(|| status = Some(pilot.step()));
        match status.unwrap() {
            nestdex_copilot::StepStatus::Ran { .. } => per_step.push(n),
            _ => break,
        }
    }
    let result = pilot.finish_episode().unwrap();
    let ep = &result.episode;
    assert_eq!(ep.len(), max);
    // Cycles that asked the selector (start-up and the reselection after the full release)
    // may allocate: they build the request. Every other cycle must not.
    let selecting: Vec<usize> = ep
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Reselect)
        .map(|e| e.step)
        .collect();
    assert_eq!(selecting.len(), 2, "{:?}", ep.events);
    let kinds = |k: EventKind| ep.events.iter().filter(|e| e.kind == k).count();
    assert!(kinds(EventKind::Forward) >= 2 && kinds(EventKind::Backward) >= 1);
    assert!(kinds(EventKind::Hold) >= 1);
    let allocating: Vec<(usize, u64)> = per_step
        .iter()
        .enumerate()
        .filter(|&(t, &n)| n > 0 && !selecting.contains(&t))
        .map(|(t, &n)| (t, n))
        .collect();
    // The counter is live: the selection requests did allocate.
    assert!(selecting.iter().any(|&t| per_step[t] > 0), "{per_step:?}");
    assert!(
        allocating.is_empty(),
        "steady-state cycles allocated: {allocating:?}"
    );
    assert_eq!(ep.cameras["wrist0"].len(), max.div_ceil(5));
}
