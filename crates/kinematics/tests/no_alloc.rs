//! FK and Jacobians allocate nothing per call once the workspace exists.

use nalgebra::{Matrix3xX, Vector3};
use nestdex_kinematics::{FkState, robots};
use nestdex_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn fk_and_jacobians_do_not_allocate() {
    let hand = robots::hand();
    let mut fk = FkState::new(&hand);
    let mut jac = Matrix3xX::zeros(hand.dof());
    let palm = hand.link("palm").unwrap();
    let tip = hand.link("ring_tip").unwrap();
    let mut q: Vec<f64> = hand
        .dofs()
        .iter()
        .map(|d| 0.5 * (d.lower + d.upper))
        .collect();
    let n = CountingAllocator::count_in(|| {
        for k in 0..200 {
            q[k % 20] += 1e-3;
            hand.forward(&q, &mut fk).unwrap();
            hand.point_jacobian(&fk, tip, &Vector3::new(0.0, 0.0, 0.01), &mut jac)
                .unwrap();
            hand.point_jacobian_in(&fk, tip, &Vector3::zeros(), palm, &mut jac)
                .unwrap();
            hand.vector_jacobian_in(&fk, palm, tip, palm, &mut jac)
                .unwrap();
        }
    });
    assert_eq!(n, 0, "{n} allocations");
}
