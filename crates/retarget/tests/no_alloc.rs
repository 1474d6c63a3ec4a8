//! A warm-started retargeting solve allocates nothing once the workspace exists, for each of
//! the three objectives (vector, position, DexPilot with its switches).

use nalgebra::Vector3;
use nestdex_kinematics::robots;
use nestdex_retarget::{RetargetConfig, VectorRetargeter};
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn count_solves(solver: &VectorRetargeter, shrink: f64) -> u64 {
    let mut ws = solver.workspace();
    let mut q = solver.neutral();
    let mut last = q.clone();
    let mut target = q.clone();
    let mut v = vec![Vector3::zeros(); solver.vector_count()];
    CountingAllocator::count_in(|| {
        for t in 0..100 {
            for (x, d) in target.iter_mut().zip(solver.tree().dofs()) {
                *x = d.lower + (0.3 + 0.3 * (t as f64 * 0.05).sin().abs()) * (d.upper - d.lower);
            }
            solver.robot_vectors(&target, &mut ws, &mut v).unwrap();
            // Every other frame shorter vectors: DexPilot's pairs switch on and off.
            let s = if t % 2 == 0 { 1.0 } else { shrink };
            v.iter_mut().for_each(|x| *x *= s);
            solver.solve(&v, &last, &last, &mut ws, &mut q).unwrap();
            last.copy_from_slice(&q);
        }
    })
}

#[test]
fn solve_does_not_allocate() {
    let vector = RetargetConfig::builtin_hand()
        .build(robots::hand())
        .unwrap();
    let n = count_solves(&vector, 1.0);
    assert_eq!(n, 0, "vector: {n} allocations in 100 solves");
    let position = RetargetConfig::from_yaml_str(
        "retargeting:\n  type: position\n  target_link_names: [thumb_tip, index_tip, middle_tip]\n  target_link_human_indices: [4, 8, 12]\n",
        "position.yml",
    )
    .unwrap()
    .build(robots::hand())
    .unwrap();
    let n = count_solves(&position, 1.0);
    assert_eq!(n, 0, "position: {n} allocations in 100 solves");
    let dexpilot = RetargetConfig::from_yaml_str(
        "retargeting:\n  type: DexPilot\n  wrist_link_name: palm\n  finger_tip_link_names: [thumb_tip, index_tip, middle_tip, ring_tip, little_tip]\n",
        "dexpilot.yml",
    )
    .unwrap()
    .build(robots::hand())
    .unwrap();
    let n = count_solves(&dexpilot, 0.2);
    assert_eq!(n, 0, "DexPilot: {n} allocations in 100 solves");
}
