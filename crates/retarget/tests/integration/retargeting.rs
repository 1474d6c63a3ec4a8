//! Retargeting (Eq. 3): gradients of the vector, position and DexPilot objectives against
//! finite differences, round trips on the project's hand and the shared hands, limits, missing
//! frames and the recorded sequence.

use nalgebra::Vector3;
use nestdex_kinematics::{KinematicTree, robots};
use nestdex_retarget::landmarks::Landmarks;
use nestdex_retarget::{RetargetConfig, SequenceRetargeter, VectorRetargeter};
use proptest::prelude::*;

/// SplitMix64 in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_q(tree: &KinematicTree, rng: &mut Rng) -> Vec<f64> {
    tree.dofs()
        .iter()
        .map(|d| d.lower + rng.next() * (d.upper - d.lower))
        .collect()
}

fn builtin() -> VectorRetargeter {
    RetargetConfig::builtin_hand()
        .build(robots::hand())
        .unwrap()
}

/// Human vectors that the robot reaches exactly at q: v_h = v_r(q) / α.
fn human_for(solver: &VectorRetargeter, q: &[f64], alpha: f64) -> Vec<Vector3<f64>> {
    let mut ws = solver.workspace();
    let mut v = vec![Vector3::zeros(); solver.vector_count()];
    solver.robot_vectors(q, &mut ws, &mut v).unwrap();
    v.iter().map(|x| x / alpha).collect()
}

/// Central finite differences of the objective against its analytic gradient at random
/// postures, for random human inputs of the given scale (small: quadratic Huber region; large:
/// linear region).
fn check_gradient(
    solver: &VectorRetargeter,
    human_at: impl Fn(&mut Rng, usize) -> Vec<Vector3<f64>>,
) {
    let tree = solver.tree().clone();
    let mut rng = Rng(11);
    let mut ws = solver.workspace();
    let n = solver.optimised_joints().len();
    for case in 0..6 {
        let human = human_at(&mut rng, case);
        let q = random_q(&tree, &mut rng);
        let q_prev = random_q(&tree, &mut rng);
        let mut g = vec![0.0; n];
        solver
            .gradient(&human, &q, &q_prev, &mut ws, &mut g)
            .unwrap();
        let h = 1e-6;
        for (k, &j) in solver.optimised_joints().iter().enumerate() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[j] += h;
            qm[j] -= h;
            let fp = solver.objective(&human, &qp, &q_prev, &mut ws).unwrap();
            let fm = solver.objective(&human, &qm, &q_prev, &mut ws).unwrap();
            let fd = (fp - fm) / (2.0 * h);
            assert!(
                (fd - g[k]).abs() < 1e-7 * (1.0 + fd.abs()),
                "{:?} case {case} joint {j}: gradient {} vs finite difference {fd}",
                solver.kind(),
                g[k]
            );
        }
    }
}

#[test]
fn objective_and_gradient_agree_by_finite_differences() {
    let solver = builtin().with_beta(0.37);
    let tree = solver.tree().clone();
    check_gradient(&solver, |rng, case| {
        // Perturb the targets: small (quadratic Huber region) and large (linear region).
        let q_true = random_q(&tree, rng);
        let scale = if case % 2 == 0 { 0.005 } else { 0.06 };
        human_for(&solver, &q_true, 1.05)
            .iter()
            .map(|v| v + Vector3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * scale)
            .collect()
    });
}

#[test]
fn position_objective_gradient_agrees_with_finite_differences() {
    let yaml = "retargeting:\n  type: position\n  target_link_names: [thumb_tip, index_tip, middle_tip, ring_tip, little_tip, index_link3]\n  target_link_human_indices: [4, 8, 12, 16, 20, 6]\n  add_dummy_free_joint: false\n";
    let cfg = RetargetConfig::from_yaml_str(yaml, "position.yml").unwrap();
    let solver = cfg.build(robots::hand()).unwrap().with_beta(0.21);
    assert_eq!(solver.kind(), nestdex_retarget::RetargetKind::Position);
    let tree = solver.tree().clone();
    check_gradient(&solver, |rng, case| {
        // Landmark positions near the robot's own link positions (vectors from the root).
        let q = random_q(&tree, rng);
        let scale = if case % 2 == 0 { 0.01 } else { 0.08 };
        human_for(&solver, &q, 1.0)
            .iter()
            .map(|v| v + Vector3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * scale)
            .collect()
    });
}

#[test]
fn dexpilot_objective_gradient_agrees_with_finite_differences() {
    let yaml = "retargeting:\n  type: DexPilot\n  wrist_link_name: palm\n  finger_tip_link_names: [thumb_tip, index_tip, middle_tip, ring_tip, little_tip]\n  scaling_factor: 1.05\n";
    let cfg = RetargetConfig::from_yaml_str(yaml, "dexpilot.yml").unwrap();
    let solver = cfg.build(robots::hand()).unwrap().with_beta(0.13);
    assert_eq!(solver.vector_count(), 15);
    let tree = solver.tree().clone();
    check_gradient(&solver, |rng, case| {
        let q = random_q(&tree, rng);
        let mut h: Vec<Vector3<f64>> = human_for(&solver, &q, 1.05)
            .iter()
            .map(|v| v + Vector3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * 0.02)
            .collect();
        // Odd cases pinch: thumb pairs within 1 cm, so their switched terms (targets of 0.1 mm
        // with weight 200, and the pairs of other fingers with weight 400) are differentiated.
        if case % 2 == 1 {
            for v in h.iter_mut().take(4) {
                *v = *v / v.norm() * 0.01;
            }
            for v in h.iter_mut().skip(4).take(6) {
                *v = *v / v.norm() * 0.02;
            }
        }
        h
    });
}

fn round_trip(solver: &VectorRetargeter, alpha: f64, seed: u64, trials: usize) -> f64 {
    let tree = solver.tree().clone();
    let mut rng = Rng(seed);
    let mut ws = solver.workspace();
    let mut worst: f64 = 0.0;
    for _ in 0..trials {
        let q_true = random_q(&tree, &mut rng);
        let human = human_for(solver, &q_true, alpha);
        // Start from q_true perturbed by up to ±0.25 rad, clamped.
        let mut q0: Vec<f64> = q_true
            .iter()
            .map(|q| q + 0.5 * (rng.next() - 0.5))
            .collect();
        tree.clamp_to_limits(&mut q0);
        let mut q = vec![0.0; tree.dof()];
        let r = solver.solve(&human, &q0, &q0, &mut ws, &mut q).unwrap();
        for (v, d) in q.iter().zip(tree.dofs()) {
            assert!(
                *v >= d.lower && *v <= d.upper,
                "{} = {v} outside its limits",
                d.name
            );
        }
        worst = worst.max(r.mean_error);
    }
    worst
}

#[test]
fn round_trip_on_the_project_hand_is_below_a_millimetre() {
    let solver = builtin().with_beta(0.0);
    let worst = round_trip(&solver, 1.05, 11, 40);
    assert!(worst < 1e-3, "worst mean key-vector error {worst} m");
}

#[test]
fn round_trip_on_the_shared_hands() {
    let Some(shared) = nestdex_testkit::shared_dir("round_trip_on_the_shared_hands") else {
        return;
    };
    let dir = shared.join("robots/retarget_configs");
    for name in [
        "wuji_hand_right.yml",
        "allegro_hand_right.yml",
        "leap_hand_right.yml",
    ] {
        let (cfg, cfg_dir) = RetargetConfig::from_yaml_file(dir.join(name)).unwrap();
        let tree = cfg.load_tree(&cfg_dir, None).unwrap();
        let solver = cfg.build(tree).unwrap().with_beta(0.0);
        let worst = round_trip(&solver, cfg.scaling_factor, 3, 20);
        assert!(
            worst < 1e-3,
            "{name}: worst mean key-vector error {worst} m"
        );
    }
}

#[test]
fn solutions_stay_in_limits_for_unreachable_targets() {
    let solver = builtin();
    let tree = solver.tree().clone();
    let mut ws = solver.workspace();
    // Targets far outside the workspace push joints into their limits.
    let human = vec![Vector3::new(0.5, -0.5, 0.3); 15];
    let q0 = solver.neutral();
    let mut q = vec![0.0; 20];
    let r = solver.solve(&human, &q0, &q0, &mut ws, &mut q).unwrap();
    assert!(r.objective.is_finite());
    for (v, d) in q.iter().zip(tree.dofs()) {
        assert!(*v >= d.lower && *v <= d.upper);
    }
    assert!(
        q.iter()
            .zip(tree.dofs())
            .any(|(v, d)| *v == d.lower || *v == d.upper)
    );
}

#[test]
fn bad_inputs_are_errors_and_write_nothing() {
    let solver = builtin();
    let mut ws = solver.workspace();
    let q0 = solver.neutral();
    let mut q = vec![7.0; 20];
    let mut human = vec![Vector3::new(0.0, 0.0, 0.1); 15];
    human[3].y = f64::NAN;
    let e = solver
        .solve(&human, &q0, &q0, &mut ws, &mut q)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not finite"), "{e}");
    assert_eq!(q, vec![7.0; 20]);
    assert!(
        solver
            .solve(&human[..14], &q0, &q0, &mut ws, &mut q)
            .is_err()
    );
}

#[test]
fn sequence_skips_missing_frames_and_keeps_the_last_solution() {
    let solver = builtin().with_beta(0.0);
    let q_true = {
        let mut rng = Rng(5);
        random_q(solver.tree(), &mut rng)
    };
    let human = human_for(&solver, &q_true, 1.05);
    // Build landmarks whose key vectors (from the wrist, landmark 0 at the origin) are `human`.
    let mut lm: Landmarks = [Vector3::zeros(); 21];
    for (v, &(_, task)) in human.iter().zip(solver.human_pairs()) {
        lm[task] = *v;
    }
    let mut seq = SequenceRetargeter::new(solver, Some(0.5));
    let r = seq.step(Some(&lm)).unwrap().unwrap();
    assert!(r.mean_error < 2e-3, "{}", r.mean_error);
    let first = seq.output().to_vec();
    assert!(seq.step(None).unwrap().is_none());
    let mut bad = lm;
    bad[8].x = f64::NAN;
    assert!(seq.step(Some(&bad)).unwrap().is_none());
    assert_eq!(seq.output(), &first[..]);
    seq.step(Some(&lm)).unwrap().unwrap();
    let s = seq.stats();
    assert_eq!((s.frames, s.solved, s.skipped), (4, 2, 2));
    assert!(seq.output().iter().all(|v| v.is_finite()));
}

#[test]
fn a_whole_landmark_file_is_retargeted_frame_by_frame() {
    let solver = builtin().with_beta(0.0);
    let q_true = random_q(solver.tree(), &mut Rng(9));
    let human = human_for(&solver, &q_true, 1.0);
    let mut lm: Landmarks = [Vector3::zeros(); 21];
    for (v, &(_, task)) in human.iter().zip(solver.human_pairs()) {
        lm[task] = *v;
    }
    // Frames 3, 4, 7: the middle one far outside any hand (1e308: not a solve, output held).
    let mut csv = String::from("frame");
    for i in 0..21 {
        csv.push_str(&format!(",x{i},y{i},z{i}"));
    }
    for (frame, scale) in [(3, 1.0), (4, 1e308), (7, 1.0)] {
        csv.push_str(&format!("\n{frame}"));
        for p in &lm {
            for v in p.iter() {
                csv.push_str(&format!(",{:e}", v * scale));
            }
        }
    }
    let file =
        nestdex_retarget::landmark_csv::LandmarkSequence::parse(csv.as_bytes(), "inline").unwrap();
    let mut seq = SequenceRetargeter::new(solver.clone(), None);
    let out = seq.retarget_all(&file).unwrap();
    assert_eq!(out.frames, vec![3, 4, 7]);
    assert_eq!(out.solved, vec![true, false, true]);
    assert_eq!(out.joints.len(), 20);
    for (j, col) in out.joints.iter().enumerate() {
        assert_eq!(col.len(), 3);
        assert_eq!(
            col[1], col[0],
            "joint {j}: a skipped frame holds the output"
        );
    }
    // The same as stepping frame by frame.
    let mut by_hand = SequenceRetargeter::new(solver, None);
    by_hand.step(Some(&lm)).unwrap();
    let want = by_hand.output().to_vec();
    let got: Vec<f64> = out.joints.iter().map(|c| c[0]).collect();
    assert_eq!(got, want);
    assert_eq!(seq.stats().solved, 2);
}

#[test]
fn recorded_sequence_on_the_project_hand() {
    let Some(shared) = nestdex_testkit::shared_dir("recorded_sequence_on_the_project_hand") else {
        return;
    };
    let recorded = nestdex_retarget::landmark_csv::LandmarkSequence::read(
        shared.join("data/human_hand_right_621.csv"),
    )
    .unwrap();
    assert_eq!(recorded.len(), 621);
    assert_eq!(recorded.frames()[620], 620);
    let frames: Vec<Landmarks> = (0..recorded.len())
        .map(|i| recorded.landmarks(i).unwrap())
        .collect();
    let mut seq = SequenceRetargeter::new(builtin(), None);
    for f in &frames {
        seq.step(Some(f)).unwrap();
    }
    let s = seq.stats().clone();
    let mean = s.mean_error().unwrap();
    let median_us = s.solve_time_percentile(50.0).unwrap() * 1e6;
    // The statistics stay a fixed size: counts in the histogram add up to the solved frames.
    assert_eq!(s.solve_histogram.iter().sum::<u64>(), 621);
    // The solver iterated, never past its limit of 50 per frame.
    let iterations = s.mean_iterations().unwrap();
    assert!(iterations > 0.0 && iterations <= 50.0, "{iterations}");
    assert!(s.unconverged <= s.solved);
    assert!(s.error_max >= mean && s.solve_seconds_max * 1e6 >= median_us);
    // After a reset the sequence replays exactly as a fresh one built from the config.
    let outputs = |seq: &mut SequenceRetargeter| -> Vec<Vec<f64>> {
        frames
            .iter()
            .map(|f| {
                seq.step(Some(f)).unwrap();
                seq.output().to_vec()
            })
            .collect()
    };
    seq.reset();
    assert_eq!(seq.stats().frames, 0);
    let again = outputs(&mut seq);
    let mut fresh = SequenceRetargeter::new(builtin(), None);
    assert_eq!(again, outputs(&mut fresh));
    // build_sequence applies the config's filter: its first frame is unfiltered, the next is
    // α · x + (1 − α) · y of the unfiltered solutions.
    let config = RetargetConfig::builtin_hand();
    let alpha = config.filter_alpha().expect("the built-in config filters");
    let mut filtered = config.build_sequence(robots::hand()).unwrap();
    let f = outputs(&mut filtered);
    assert_eq!(f[0], again[0]);
    for (j, y) in f[1].iter().enumerate() {
        let want = alpha * again[1][j] + (1.0 - alpha) * again[0][j];
        assert!((y - want).abs() < 1e-12, "joint {j}: {y} vs {want}");
    }
    eprintln!(
        "recorded sequence: mean key-vector error {:.2} mm, median solve {median_us:.1} µs",
        mean * 1e3
    );
    // The human and robot hands differ in proportions, so the error does not vanish; a few
    // millimetres per key vector is a good fit (measured: see docs/benchmarks.md).
    assert!(mean < 0.012, "mean key-vector error {mean} m");
    assert_eq!(s.solved, 621);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn any_finite_targets_give_a_finite_solution_in_limits(
        targets in prop::collection::vec(-0.3f64..0.3, 45),
        beta in 0.0f64..1.0,
    ) {
        let solver = builtin().with_beta(beta);
        let mut ws = solver.workspace();
        let human: Vec<Vector3<f64>> = targets.chunks(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect();
        let q0 = solver.neutral();
        let mut q = vec![0.0; 20];
        let r = solver.solve(&human, &q0, &q0, &mut ws, &mut q).unwrap();
        prop_assert!(r.objective.is_finite());
        // The solution is no worse than the start.
        let f0 = solver.objective(&human, &q0, &q0, &mut ws).unwrap();
        prop_assert!(r.objective <= f0 + 1e-15);
        for (v, d) in q.iter().zip(solver.tree().dofs()) {
            prop_assert!(v.is_finite() && *v >= d.lower && *v <= d.upper);
        }
    }
}

/// DexPilot's switch keeps between frames: a thumb pair switches on below `project_dist`, stays
/// on between it and `escape_dist`, and off above; `Workspace::reset` forgets it.
#[test]
fn dexpilot_switches_with_hysteresis_between_frames() {
    let yaml = "retargeting:\n  type: DexPilot\n  wrist_link_name: palm\n  finger_tip_link_names: [thumb_tip, index_tip]\n";
    let cfg = RetargetConfig::from_yaml_str(yaml, "dexpilot.yml").unwrap();
    let solver = cfg.build(robots::hand()).unwrap().with_beta(0.0);
    // One pair (index → thumb) and two wrist vectors.
    assert_eq!(solver.vector_count(), 3);
    let q = solver.neutral();
    let mut ws = solver.workspace();
    let mut robot = vec![Vector3::zeros(); 3];
    solver.robot_vectors(&q, &mut ws, &mut robot).unwrap();
    let frame = |d: f64| {
        let dir = robot[0] / robot[0].norm();
        vec![dir * d, robot[1], robot[2]]
    };
    let f = |d: f64, ws: &mut nestdex_retarget::Workspace| {
        solver.objective(&frame(d), &q, &q, ws).unwrap()
    };
    let delta = cfg.huber();
    let pair = robot[0].norm();
    // Unswitched at 4 cm: the pair's residual against the human vector, weight 1.
    let off = f(0.04, &mut ws);
    let huber = |r: f64| {
        if r <= delta {
            0.5 * r * r
        } else {
            delta * (r - 0.5 * delta)
        }
    };
    let wrist = f(0.04, &mut ws) - huber((pair - 0.04).abs());
    assert!(
        wrist.abs() < 1e-12,
        "the wrist vectors are matched exactly: {wrist}"
    );
    // 2 cm < project_dist: switched to 0.1 mm along the human direction with weight 200.
    let on = f(0.02, &mut ws);
    assert!(
        (on - 200.0 * huber(pair - 1e-4 / (0.02 + 1e-6) * 0.02)).abs() < 1e-12,
        "{on}"
    );
    // 4 cm, between project_dist and escape_dist: still switched (the target's length is
    // 0.1 mm · d / (d + 10⁻⁶), so it moves by a hair with d).
    let still = f(0.04, &mut ws);
    assert!(
        (still - on).abs() < 1e-6 * on && still > 100.0 * off,
        "{still} {on} {off}"
    );
    // 6 cm > escape_dist: off again, and 4 cm stays off.
    f(0.06, &mut ws);
    assert!((f(0.04, &mut ws) - off).abs() < 1e-15);
    // A reset forgets a switch.
    f(0.02, &mut ws);
    ws.reset();
    assert!((f(0.04, &mut ws) - off).abs() < 1e-15);
}
