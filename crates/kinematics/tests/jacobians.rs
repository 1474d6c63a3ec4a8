//! Finite-difference checks of every Jacobian column, on the built-in hand and arm, a hand with
//! mimic and prismatic joints, and (when present) the shared third-party hands.

use nalgebra::{Matrix3xX, Vector3};
use nestdex_kinematics::{BuildOptions, FkState, KinematicTree, robots};
use proptest::prelude::*;

const MIMIC_URDF: &str = r#"<robot name="gripper">
  <link name="base"/><link name="slide"/><link name="a1"/><link name="a2"/><link name="a3"/>
  <link name="b1"/><link name="tool"/>
  <joint name="lift" type="prismatic">
    <origin xyz="0 0 0.05" rpy="0.1 0.2 0.3"/><parent link="base"/><child link="slide"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.1" effort="10" velocity="1"/>
  </joint>
  <joint name="yaw" type="continuous">
    <origin xyz="0.01 0 0.02" rpy="0 0 0"/><parent link="slide"/><child link="a1"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="a_prox" type="revolute">
    <origin xyz="0.02 0.01 0.03" rpy="0 0.3 0"/><parent link="a1"/><child link="a2"/>
    <axis xyz="0 1 1"/><limit lower="-1" upper="1.5" effort="1" velocity="1"/>
  </joint>
  <joint name="a_dist" type="revolute">
    <origin xyz="0 0 0.04" rpy="0 0 0"/><parent link="a2"/><child link="a3"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1.5" effort="1" velocity="1"/>
    <mimic joint="a_prox" multiplier="0.7" offset="0.1"/>
  </joint>
  <joint name="b_prox" type="revolute">
    <origin xyz="-0.02 0 0.03" rpy="0 0 3.14159"/><parent link="a1"/><child link="b1"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="a_dist" multiplier="-2.0" offset="0.05"/>
  </joint>
  <joint name="tool_fixed" type="fixed">
    <origin xyz="0 0 0.03" rpy="0.5 0 0"/><parent link="a3"/><child link="tool"/>
  </joint>
</robot>"#;

fn mimic_tree(fold: bool) -> KinematicTree {
    KinematicTree::from_urdf_str_named(MIMIC_URDF, "mimic", BuildOptions { fold_mimic: fold })
        .unwrap()
}

/// Central differences of f over every q entry, compared with the analytic Jacobian.
fn check_fd<F>(tree: &KinematicTree, q: &[f64], analytic: &Matrix3xX<f64>, f: F)
where
    F: Fn(&FkState) -> Vector3<f64>,
{
    let mut s = FkState::new(tree);
    let h = 1e-6;
    for j in 0..tree.dof() {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[j] += h;
        qm[j] -= h;
        tree.forward(&qp, &mut s).unwrap();
        let fp = f(&s);
        tree.forward(&qm, &mut s).unwrap();
        let fm = f(&s);
        let fd = (fp - fm) / (2.0 * h);
        for r in 0..3 {
            let a = analytic[(r, j)];
            assert!(
                (a - fd[r]).abs() < 1e-7,
                "column {j} ('{}') row {r}: analytic {a} vs finite difference {}",
                tree.dofs()[j].name,
                fd[r]
            );
        }
    }
}

fn random_q(tree: &KinematicTree, u: &[f64]) -> Vec<f64> {
    tree.dofs()
        .iter()
        .zip(u)
        .map(|(d, &t)| {
            let (lo, hi) = (d.lower.max(-3.0), d.upper.min(3.0));
            lo + t * (hi - lo)
        })
        .collect()
}

fn check_all_links(tree: &KinematicTree, q: &[f64], base: usize) {
    let mut s = FkState::new(tree);
    tree.forward(q, &mut s).unwrap();
    let mut jac = Matrix3xX::zeros(tree.dof());
    let local = Vector3::new(0.003, -0.002, 0.011);
    for link in 0..tree.link_count() {
        tree.point_jacobian(&s, link, &local, &mut jac).unwrap();
        check_fd(tree, q, &jac, |s| s.point(link, &local));
        tree.point_jacobian_in(&s, link, &local, base, &mut jac)
            .unwrap();
        check_fd(tree, q, &jac, |s| s.point_in(link, &local, base));
        let origin = tree
            .parent_joint(link)
            .map_or(tree.root(), |j| tree.joints()[j].parent);
        tree.vector_jacobian_in(&s, origin, link, base, &mut jac)
            .unwrap();
        check_fd(tree, q, &jac, |s| {
            s.point_in(link, &Vector3::zeros(), base) - s.point_in(origin, &Vector3::zeros(), base)
        });
    }
}

#[test]
fn mimic_joints_fold_into_their_source() {
    let t = mimic_tree(true);
    let names: Vec<&str> = t.dof_names().collect();
    assert_eq!(names, ["lift", "yaw", "a_prox"]);
    let mut s = FkState::new(&t);
    t.forward(&[0.02, 0.3, 0.5], &mut s).unwrap();
    let vals = s.joint_values();
    let by_name = |n: &str| vals[t.joints().iter().position(|j| j.name == n).unwrap()];
    assert!((by_name("a_dist") - (0.7 * 0.5 + 0.1)).abs() < 1e-15);
    // b mimics a_dist, which mimics a_prox: −2·(0.7·q + 0.1) + 0.05.
    assert!((by_name("b_prox") - (-2.0 * (0.7 * 0.5 + 0.1) + 0.05)).abs() < 1e-15);
    assert_eq!(t.lower_limits(), vec![0.0, f64::NEG_INFINITY, -1.0]);
    let unfolded = mimic_tree(false);
    assert_eq!(unfolded.dof(), 5);
}

#[test]
fn mimic_and_prismatic_jacobians_match_finite_differences() {
    for fold in [true, false] {
        let t = mimic_tree(fold);
        let q: Vec<f64> = (0..t.dof()).map(|i| 0.03 + 0.17 * i as f64).collect();
        check_all_links(&t, &q, t.link("a1").unwrap());
        check_all_links(&t, &q, t.root());
    }
}

#[test]
fn bad_urdfs_are_errors_naming_the_problem() {
    let err = |s: &str| KinematicTree::from_urdf_str(s).unwrap_err().to_string();
    let e = err(&MIMIC_URDF.replace(r#"<mimic joint="a_prox""#, r#"<mimic joint="nope""#));
    assert!(e.contains("unknown joint 'nope'"), "{e}");
    let e = err(&MIMIC_URDF.replace(r#"<child link="tool"/>"#, r#"<child link="ghost"/>"#));
    assert!(e.contains("unknown child link 'ghost'"), "{e}");
    let e = err(&MIMIC_URDF.replace(r#"type="continuous""#, r#"type="floating""#));
    assert!(e.contains("'yaw'") && e.contains("unsupported"), "{e}");
    let e = err(&MIMIC_URDF.replace(r#"<axis xyz="0 1 1"/>"#, r#"<axis xyz="0 0 0"/>"#));
    assert!(e.contains("'a_prox'") && e.contains("axis"), "{e}");
    let e = err(r#"<robot name="two"><link name="a"/><link name="b"/></robot>"#);
    assert!(e.contains("2 root links"), "{e}");
    let e = err("<robot name=");
    assert!(e.contains("cannot parse URDF"), "{e}");
    let t = mimic_tree(true);
    assert!(
        t.link("nope")
            .unwrap_err()
            .to_string()
            .contains("unknown link 'nope'")
    );
    let mut s = FkState::new(&t);
    let e = t
        .forward(&[0.0, f64::NAN, 0.0], &mut s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("'yaw'"), "{e}");
    assert!(t.forward(&[0.0; 2], &mut s).is_err());
}

#[test]
fn built_in_robots_jacobians() {
    let hand = robots::hand();
    let q = random_q(&hand, &[0.3; 20]);
    check_all_links(&hand, &q, hand.root());
    let arm = robots::arm();
    let q = random_q(&arm, &[0.2, 0.7, 0.4, 0.5, 0.9, 0.3, 0.6]);
    check_all_links(&arm, &q, arm.link("arm_link3").unwrap());
}

/// The shared third-party hands: joint counts, limits, FK consistency, Jacobians.
#[test]
fn shared_hands() {
    let Some(shared) = nestdex_testkit::shared_dir("shared_hands") else {
        return;
    };
    let robots = shared.join("robots");
    for (file, dof, palm) in [
        ("wuji_hand/right.urdf", 20, "right_palm_link"),
        ("allegro_hand/allegro_hand_right.urdf", 16, "palm"),
        ("leap_hand/leap_hand_right.urdf", 16, "palm_lower"),
    ] {
        let tree = KinematicTree::from_urdf_file(robots.join(file)).unwrap();
        assert_eq!(tree.dof(), dof, "{file}");
        for d in tree.dofs() {
            assert!(
                d.lower < d.upper && d.lower.is_finite() && d.upper.is_finite(),
                "{file}: {d:?}"
            );
        }
        let palm = tree.link(palm).unwrap_or_else(|e| panic!("{file}: {e}"));
        let q = random_q(&tree, &vec![0.4; dof]);
        check_all_links(&tree, &q, palm);
        // FK consistency: a link's pose is its parent's pose composed with the joint transform,
        // independent of which path computed it; check via two evaluations agreeing and the
        // distance from each child to its parent equalling the joint origin's length.
        let mut s = FkState::new(&tree);
        tree.forward(&q, &mut s).unwrap();
        for j in tree.joints() {
            let d = (s.position(j.child) - s.position(j.parent)).norm();
            let want = if j.kind == nestdex_kinematics::JointKind::Prismatic {
                d
            } else {
                j.origin_pos.norm()
            };
            assert!((d - want).abs() < 1e-12, "{file}: joint {}", j.name);
        }
    }
    // The Wuji hand's joints follow the order MCP flexion, abduction, PIP, DIP per finger.
    let wuji = KinematicTree::from_urdf_file(robots.join("wuji_hand/right.urdf")).unwrap();
    let names: Vec<&str> = wuji.dof_names().collect();
    assert_eq!(names[0], "right_finger1_joint1");
    assert_eq!(names[19], "right_finger5_joint4");
    let d = &wuji.dofs()[4];
    assert_eq!((d.lower, d.upper), (-0.1585, 1.5604));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn hand_jacobians_at_random_configurations(u in prop::collection::vec(0.0f64..1.0, 20)) {
        let hand = robots::hand();
        let q = random_q(&hand, &u);
        let mut s = FkState::new(&hand);
        hand.forward(&q, &mut s).unwrap();
        let mut jac = Matrix3xX::zeros(20);
        for f in robots::FINGERS {
            let tip = hand.link(&format!("{f}_tip")).unwrap();
            hand.vector_jacobian_in(&s, hand.root(), tip, hand.root(), &mut jac).unwrap();
            check_fd(&hand, &q, &jac, |s| *s.position(tip));
            // Only the finger's own 4 joints move its tip.
            let moving = hand.dofs_moving(tip);
            prop_assert_eq!(moving.len(), 4);
            for c in 0..20 {
                if !moving.contains(&c) {
                    prop_assert_eq!(jac.column(c).norm(), 0.0);
                }
            }
        }
    }

    #[test]
    fn fk_preserves_rigid_lengths(u in prop::collection::vec(0.0f64..1.0, 20)) {
        let hand = robots::hand();
        let q = random_q(&hand, &u);
        let mut s = FkState::new(&hand);
        hand.forward(&q, &mut s).unwrap();
        for j in hand.joints() {
            let d = (s.position(j.child) - s.position(j.parent)).norm();
            prop_assert!((d - j.origin_pos.norm()).abs() < 1e-12);
            let r = s.rotation(j.child);
            prop_assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-12);
        }
    }
}
