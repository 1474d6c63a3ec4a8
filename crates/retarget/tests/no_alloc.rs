//! A warm-started retargeting solve allocates nothing once the workspace exists.

use nalgebra::Vector3;
use nestdex_kinematics::robots;
use nestdex_retarget::RetargetConfig;
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn solve_does_not_allocate() {
    let solver = RetargetConfig::builtin_hand()
        .build(robots::hand())
        .unwrap();
    let mut ws = solver.workspace();
    let mut q = solver.neutral();
    let mut last = q.clone();
    let mut target = q.clone();
    let mut v = vec![Vector3::zeros(); solver.vector_count()];
    let n = CountingAllocator::count_in(|| {
        for t in 0..100 {
            for (x, d) in target.iter_mut().zip(solver.tree().dofs()) {
                *x = d.lower + (0.3 + 0.3 * (t as f64 * 0.05).sin().abs()) * (d.upper - d.lower);
            }
            solver.robot_vectors(&target, &mut ws, &mut v).unwrap();
            solver.solve(&v, &last, &last, &mut ws, &mut q).unwrap();
            last.copy_from_slice(&q);
        }
    });
    assert_eq!(n, 0, "{n} allocations in 100 solves");
}
