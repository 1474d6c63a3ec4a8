//! The synthetic human hand: landmark geometry, skill templates, retargeting onto the built-in
//! robot hand, and the human pace.

use nalgebra::Vector3;
use nestdex_kinematics::{FkState, KinematicTree, robots};
use nestdex_retarget::landmarks::{Handedness, Landmark, Landmarks, to_hand_frame};
use nestdex_retarget::{RetargetConfig, SequenceRetargeter, VectorRetargeter};
use nestdex_sim::geometry::{Pose, rot_x, rot_y, rot_z};
use nestdex_sim::human::{
    DIP_PIP_RATIO, FingerPose, HandPose, HumanHand, HumanSkill, HumanTiming, NOMINAL_HAND_LENGTH,
    POSE_ANGLES, ThumbPose, landmark_sequence, landmark_sequence_at, pose,
};
use proptest::prelude::*;

const TIPS: [usize; 5] = [4, 8, 12, 16, 20];

fn hand(size: f64) -> HumanHand {
    HumanHand::new(size).unwrap()
}

/// Distances between consecutive landmarks of each digit's chain, thumb first.
fn chain_lengths(lm: &Landmarks) -> [[f64; 4]; 5] {
    let mut out = [[0.0; 4]; 5];
    for (d, row) in out.iter_mut().enumerate() {
        let first = 1 + 4 * d;
        row[0] = (lm[first] - lm[0]).norm();
        for k in 1..4 {
            row[k] = (lm[first + k] - lm[first + k - 1]).norm();
        }
    }
    out
}

/// Centre of the palm's surface: the mean of the wrist and the four finger MCPs (joint
/// centres), moved 1.5 cm out of the palm (+x), where the palm's skin lies.
fn palm_centre(lm: &Landmarks) -> Vector3<f64> {
    [0, 5, 9, 13, 17]
        .iter()
        .map(|&i| lm[i])
        .sum::<Vector3<f64>>()
        / 5.0
        + Vector3::new(0.015, 0.0, 0.0)
}

fn any_pose() -> impl Strategy<Value = HandPose> {
    prop::collection::vec(-0.5f64..2.0, POSE_ANGLES).prop_map(|v| {
        let mut a = [0.0; POSE_ANGLES];
        a.copy_from_slice(&v);
        HandPose::from_array(&a)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn bone_lengths_hold_for_every_pose_and_size(p in any_pose(), size in 0.85f64..1.15) {
        let h = hand(size);
        let lm = h.landmarks(&p);
        let expected = h.bone_lengths();
        let got = chain_lengths(&lm);
        for d in 0..5 {
            for k in 0..4 {
                prop_assert!((got[d][k] - expected[d][k]).abs() < 1e-12,
                    "digit {} bone {}: {} vs {}", d, k, got[d][k], expected[d][k]);
            }
        }
        // The palm is rigid, so the landmarks are already in the retargeter's hand frame.
        let back = to_hand_frame(&lm, Handedness::Right).unwrap();
        for (a, b) in back.iter().zip(&lm) {
            prop_assert!((a - b).norm() < 1e-12);
        }
    }

    #[test]
    fn placed_landmarks_come_back_to_the_hand_frame(
        p in any_pose(),
        e in prop::collection::vec(-3.0f64..3.0, 3),
        t in prop::collection::vec(-1.0f64..1.0, 3),
    ) {
        let h = HumanHand::default();
        let wrist = Pose::new(rot_z(e[0]) * rot_y(e[1]) * rot_x(e[2]), Vector3::new(t[0], t[1], t[2]));
        let world = h.landmarks_at(&p, &wrist);
        prop_assert!((world[0] - wrist.pos).norm() < 1e-12);
        let back = to_hand_frame(&world, Handedness::Right).unwrap();
        for (a, b) in back.iter().zip(&h.landmarks(&p)) {
            prop_assert!((a - b).norm() < 1e-12);
        }
    }

    #[test]
    fn templates_are_monotone_in_each_finger_and_ignore_the_others(
        others in prop::collection::vec(0.0f64..1.0, 5),
        finger in 0usize..5,
    ) {
        for skill in HumanSkill::ALL {
            let mut prev: Option<[f64; POSE_ANGLES]> = None;
            for k in 0..=20 {
                let mut c = [0.0; 5];
                c.copy_from_slice(&others);
                c[finger] = k as f64 / 20.0;
                let a = pose(skill, c).to_array();
                // Digit `finger` owns angles 4·finger … 4·finger + 3; nothing else may move.
                let mut base = [0.0; 5];
                base.copy_from_slice(&others);
                base[finger] = 0.0;
                let b = pose(skill, base).to_array();
                for j in 0..POSE_ANGLES {
                    if j / 4 != finger {
                        prop_assert_eq!(a[j], b[j]);
                    }
                }
                if let Some(p) = prev {
                    let closed = skill.pose([1.0; 5]).to_array();
                    for j in 4 * finger..4 * finger + 4 {
                        // Each angle moves monotonically from open (0) towards its closed value.
                        prop_assert!((a[j] - p[j]) * closed[j].signum() >= -1e-15,
                            "{} joint {}: {} after {}", skill.name(), j, a[j], p[j]);
                    }
                }
                prev = Some(a);
            }
        }
    }
}

#[test]
fn bone_lengths_are_the_anthropometric_fractions_times_size() {
    for size in [0.9, 1.0, 1.1] {
        let hl = NOMINAL_HAND_LENGTH * size;
        let b = hand(size).bone_lengths();
        // Buchholz et al. (1992) coefficients: thumb metacarpal, proximal, distal …
        let thumb = [0.251, 0.196, 0.158];
        for k in 0..3 {
            assert!((b[0][k + 1] - thumb[k] * hl).abs() < 1e-12);
        }
        // … index, middle, ring, little proximal, middle, distal phalanges.
        let fingers = [
            [0.265, 0.143, 0.097],
            [0.277, 0.170, 0.108],
            [0.259, 0.165, 0.107],
            [0.206, 0.117, 0.093],
        ];
        for f in 0..4 {
            for k in 0..3 {
                assert!((b[f + 1][k + 1] - fingers[f][k] * hl).abs() < 1e-12);
            }
        }
        // Every length scales with size, including the palm.
        let unit = hand(1.0).bone_lengths();
        for d in 0..5 {
            for k in 0..4 {
                assert!((b[d][k] - size * unit[d][k]).abs() < 1e-12);
            }
        }
    }
    assert!(HumanHand::new(0.0).is_none());
    assert!(HumanHand::new(f64::NAN).is_none());
    assert!(HumanHand::new(3.0).is_none());
    assert_eq!(HumanHand::default().size(), 1.0);
}

#[test]
fn the_open_hand_is_flat_and_points_along_z() {
    for size in [0.9, 1.1] {
        let h = hand(size);
        let lm = h.landmarks(&HandPose::flat());
        assert_eq!(lm[0], Vector3::zeros());
        // Fingers lie in the palm plane (x = 0) within the small metacarpal arch …
        for (i, p) in lm.iter().enumerate().skip(5) {
            assert!(
                p.x.abs() < 0.005 * size,
                "landmark {i} off the palm plane: {p}"
            );
        }
        // … the thumb close to it, on the +y side.
        for (i, p) in lm.iter().enumerate().take(5).skip(1) {
            assert!(p.x.abs() < 0.02 * size, "thumb landmark {i}: {p}");
            assert!(p.y > 0.02 * size);
        }
        // Middle fingertip exactly one hand length along +z; the fingers point distally.
        assert!((lm[12] - Vector3::new(0.0, 0.0, h.hand_length())).norm() < 1e-12);
        for f in 0..4 {
            let (mcp, tip) = (lm[5 + 4 * f], lm[8 + 4 * f]);
            assert!((tip - mcp).normalize().z > 0.95, "finger {f}");
        }
        // Index on the thumb side, little finger on the other.
        assert!(lm[Landmark::IndexMcp.index()].y > 0.0 && lm[Landmark::PinkyMcp.index()].y < 0.0);
    }
}

#[test]
fn closing_moves_the_fingertips_towards_the_palm() {
    let h = HumanHand::default();
    for skill in HumanSkill::ALL {
        let open = h.landmarks(&skill.pose([0.0; 5]));
        let mut prev = open;
        for k in 1..=10 {
            let lm = h.landmarks(&skill.pose([k as f64 / 10.0; 5]));
            for (f, &tip) in TIPS.iter().enumerate().skip(1) {
                let d = (lm[tip] - palm_centre(&lm)).norm();
                let d_prev = (prev[tip] - palm_centre(&prev)).norm();
                assert!(
                    d < d_prev,
                    "{} finger {f} step {k}: {d} ≥ {d_prev}",
                    skill.name()
                );
            }
            prev = lm;
        }
    }
    // A closed grasp brings every fingertip within ~5 cm of the palm centre, and the thumb in
    // front of the palm; a closed pinch brings the thumb and index tips together.
    let grasp = h.landmarks(&HumanSkill::Grasp.pose([1.0; 5]));
    for f in 1..5 {
        let d = (grasp[TIPS[f]] - palm_centre(&grasp)).norm();
        assert!(d < 0.055, "finger {f}: {d}");
        // On the palm side (fingers flex towards +x).
        assert!(grasp[TIPS[f]].x > 0.02, "finger {f}: {}", grasp[TIPS[f]]);
    }
    assert!(grasp[4].x > 0.04, "thumb tip {}", grasp[4]);
    let pinch = h.landmarks(&HumanSkill::Pinch.pose([1.0; 5]));
    let open = h.landmarks(&HandPose::flat());
    let gap = (pinch[4] - pinch[8]).norm();
    assert!(gap < 0.015, "pinch gap {gap}");
    assert!((open[4] - open[8]).norm() > 0.06);
}

#[test]
fn templates_clamp_their_input_and_couple_the_dip() {
    for skill in HumanSkill::ALL {
        assert_eq!(skill.pose([2.0; 5]), skill.pose([1.0; 5]));
        assert_eq!(skill.pose([-1.0; 5]), HandPose::flat());
        assert_eq!(skill.pose([f64::NAN; 5]), HandPose::flat());
        for c in [0.3, 1.0] {
            for f in skill.pose([c; 5]).fingers {
                assert!((f.dip - DIP_PIP_RATIO * f.pip).abs() < 1e-12);
            }
        }
    }
    let f = FingerPose::coupled(0.5, 0.9, 0.1);
    assert!((f.dip - 0.6).abs() < 1e-12);
    let p = HandPose {
        thumb: ThumbPose {
            opposition: 1.0,
            abduction: 2.0,
            mcp: 3.0,
            ip: 4.0,
        },
        fingers: [f; 4],
    };
    assert_eq!(HandPose::from_array(&p.to_array()), p);
    assert!(p.is_finite());
}

// ---------------------------------------------------------------------------------------------
// Retargeting onto the built-in robot hand.

struct Robot {
    solver: VectorRetargeter,
    tree: KinematicTree,
    flexion: Vec<usize>,
}

fn robot(alpha: f64) -> Robot {
    let mut cfg = RetargetConfig::builtin_hand();
    cfg.scaling_factor = alpha;
    let solver = cfg.build(robots::hand()).unwrap();
    let tree = solver.tree().clone();
    let flexion = tree
        .dof_names()
        .enumerate()
        .filter(|(_, n)| n.ends_with("_mcp") || n.ends_with("_pip") || n.ends_with("_dip"))
        .map(|(i, _)| i)
        .collect();
    Robot {
        solver,
        tree,
        flexion,
    }
}

/// Retargets the skill's closure ramp 0, 1/steps, …, 1 as a sequence (warm start and the
/// config's smoothness, no output filter): one robot posture per step.
fn retarget_ramp(r: &Robot, h: &HumanHand, skill: HumanSkill, steps: usize) -> Vec<Vec<f64>> {
    let mut seq = SequenceRetargeter::new(r.solver.clone(), None);
    (0..=steps)
        .map(|k| {
            let lm = h.landmarks(&skill.pose([k as f64 / steps as f64; 5]));
            // A few solves per step, as a camera would deliver several frames of a slow motion.
            for _ in 0..3 {
                seq.step(Some(&lm)).unwrap().unwrap();
            }
            seq.output().to_vec()
        })
        .collect()
}

fn mean_flexion(r: &Robot, q: &[f64]) -> f64 {
    r.flexion.iter().map(|&i| q[i]).sum::<f64>() / r.flexion.len() as f64
}

fn tip_gap(r: &Robot, q: &[f64]) -> f64 {
    let mut fk = FkState::new(&r.tree);
    r.tree.forward(q, &mut fk).unwrap();
    let a = r.tree.link("thumb_tip").unwrap();
    let b = r.tree.link("index_tip").unwrap();
    (fk.position(a) - fk.position(b)).norm()
}

#[test]
fn a_human_grasp_closes_the_robot_hand() {
    let r = robot(1.05);
    let qs = retarget_ramp(&r, &HumanHand::default(), HumanSkill::Grasp, 10);
    let means: Vec<f64> = qs.iter().map(|q| mean_flexion(&r, q)).collect();
    eprintln!("grasp: mean robot flexion per step {means:.3?}");
    for w in means.windows(2) {
        assert!(w[1] > w[0] - 0.005, "mean flexion fell: {means:?}");
    }
    assert!(means[10] - means[0] > 0.6, "{means:?}");
    let last = &qs[10];
    let dofs = r.tree.dofs();
    let mut well = 0;
    for &i in &r.flexion {
        let d = &dofs[i];
        let frac = (last[i] - d.lower) / (d.upper - d.lower);
        eprintln!(
            "  {:<11} {:6.3} rad ({:3.0} % of range)",
            d.name,
            last[i],
            100.0 * frac
        );
        if frac > 0.4 {
            well += 1;
        } else {
            assert!(d.name.starts_with("thumb"), "{} only at {frac}", d.name);
        }
    }
    assert!(
        well >= 12,
        "only {well} of {} flexion joints past 40 %",
        r.flexion.len()
    );
    // And the open hand retargets to a nearly open robot hand (MCPs and PIPs near zero).
    let first = &qs[0];
    for f in ["index", "middle", "ring", "little"] {
        for j in ["mcp", "pip"] {
            let i = r.tree.dof_index(&format!("{f}_{j}")).unwrap();
            assert!(
                first[i].abs() < 0.25,
                "{f}_{j} = {} for the open hand",
                first[i]
            );
        }
    }
}

#[test]
fn a_human_pinch_brings_the_robot_thumb_and_index_tips_together() {
    let r = robot(1.05);
    let qs = retarget_ramp(&r, &HumanHand::default(), HumanSkill::Pinch, 10);
    let gaps: Vec<f64> = qs.iter().map(|q| tip_gap(&r, q)).collect();
    eprintln!("pinch: robot thumb–index tip gap per step (m) {gaps:.4?}");
    assert!(gaps[10] < 0.03, "{gaps:?}");
    assert!(gaps[0] > 0.08, "{gaps:?}");
    // The gap closes steadily.
    for w in gaps.windows(2) {
        assert!(w[1] < w[0] + 1e-3, "{gaps:?}");
    }
}

#[test]
fn hand_size_does_not_change_the_retargeted_posture_once_alpha_is_scaled() {
    // The config's α is the human → robot size ratio; calibrated per demonstrator it is
    // 1.05 / size, and then a small and a large hand give the same robot postures.
    let small = retarget_ramp(&robot(1.05 / 0.9), &hand(0.9), HumanSkill::Grasp, 5);
    let large = retarget_ramp(&robot(1.05 / 1.1), &hand(1.1), HumanSkill::Grasp, 5);
    let mut worst: f64 = 0.0;
    for (a, b) in small.iter().zip(&large) {
        for (x, y) in a.iter().zip(b) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst < 1e-6, "calibrated α: postures differ by {worst} rad");
    // With the default α the postures still agree roughly: closure dominates hand size.
    let r = robot(1.05);
    let small = retarget_ramp(&r, &hand(0.9), HumanSkill::Grasp, 5);
    let large = retarget_ramp(&r, &hand(1.1), HumanSkill::Grasp, 5);
    let mut worst_mean: f64 = 0.0;
    for (a, b) in small.iter().zip(&large) {
        worst_mean = worst_mean.max((mean_flexion(&r, a) - mean_flexion(&r, b)).abs());
    }
    eprintln!("fixed α = 1.05: size 0.9 vs 1.1 mean flexion differs by up to {worst_mean:.3} rad");
    assert!(worst_mean < 0.3, "{worst_mean}");
}

#[test]
fn a_demonstration_sequence_retargets_frame_by_frame() {
    let h = HumanHand::default();
    let timing = HumanTiming::sample(3);
    let frames = landmark_sequence(&h, HumanSkill::Grasp, &timing, 30.0, 3.0);
    assert_eq!(frames.len(), 91);
    let r = robot(1.05);
    let mut seq = SequenceRetargeter::new(r.solver.clone(), Some(0.5));
    for f in &frames {
        seq.step(Some(f)).unwrap().unwrap();
    }
    assert_eq!(seq.stats().solved, 91);
    assert!(mean_flexion(&r, seq.output()) > 0.7);
    // Placed by a moving wrist, the frames come back to the same hand-frame landmarks
    // (up to the wrist tremor, which moves the whole hand rigidly).
    let placed = landmark_sequence_at(&h, HumanSkill::Grasp, &timing, 30.0, 3.0, |t| {
        Pose::new(rot_z(0.3 * t) * rot_x(1.2), Vector3::new(0.5, 0.1 * t, 0.8))
    });
    assert_eq!(placed.len(), frames.len());
    for (p, f) in placed.iter().zip(&frames) {
        let back = to_hand_frame(p, Handedness::Right).unwrap();
        for (a, b) in back.iter().zip(f) {
            assert!((a - b).norm() < 1e-9);
        }
    }
    assert!(landmark_sequence(&h, HumanSkill::Pinch, &timing, 0.0, 1.0).is_empty());
    assert!(landmark_sequence(&h, HumanSkill::Pinch, &timing, 30.0, f64::NAN).is_empty());
    assert_eq!(
        landmark_sequence(&h, HumanSkill::Pinch, &timing, 30.0, 0.0).len(),
        1
    );
}

// ---------------------------------------------------------------------------------------------
// The human pace.

#[test]
fn timing_is_deterministic_per_seed_and_varies_across_seeds() {
    assert_eq!(HumanTiming::sample(7), HumanTiming::sample(7));
    assert_ne!(HumanTiming::sample(7), HumanTiming::sample(8));
    let a = HumanTiming::sample(7);
    let b = HumanTiming::sample(8);
    assert_ne!(a.closure(1.0), b.closure(1.0));
    // Across seeds: the rise duration and the delay spread over their ranges.
    let durations: Vec<f64> = (0..200)
        .map(|s| HumanTiming::sample(s).duration_s)
        .collect();
    let lo = durations.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = durations.iter().copied().fold(0.0, f64::max);
    assert!(
        (1.2..1.3).contains(&lo) && (1.9..=2.0).contains(&hi),
        "{lo} {hi}"
    );
    for s in 0..200 {
        let t = HumanTiming::sample(s);
        assert!((0.05..0.3).contains(&t.delay_s));
    }
}

#[test]
fn closure_rises_from_zero_to_one_with_ordered_finger_lags() {
    for seed in 0..50 {
        let t = HumanTiming::sample(seed);
        let lags = t.lags_s;
        // Index ≤ middle ≤ ring < little; all small.
        assert!(
            lags[1] <= lags[2] && lags[2] <= lags[3] && lags[3] < lags[4],
            "{lags:?}"
        );
        assert!(lags.iter().all(|&l| (0.0..0.25).contains(&l)), "{lags:?}");
        assert_eq!(t.closure(0.0), [0.0; 5]);
        assert_eq!(t.closure(t.end_s()), [1.0; 5]);
        assert_eq!(t.closure(t.end_s() + 5.0), [1.0; 5]);
        // Monotone and in [0, 1]; the little finger is never ahead of the index.
        let mut prev = [0.0; 5];
        for k in 0..=400 {
            let c = t.closure(k as f64 * t.end_s() / 400.0);
            for f in 0..5 {
                assert!((0.0..=1.0).contains(&c[f]), "{c:?}");
                assert!(c[f] >= prev[f] - 1e-15, "{c:?} after {prev:?}");
            }
            assert!(c[4] <= c[1]);
            prev = c;
        }
        // Minimum-jerk: half closed at mid-rise, gentle start.
        let mid = t.delay_s + lags[1] + 0.5 * t.duration_s;
        assert!((t.closure(mid)[1] - 0.5).abs() < 1e-12);
        let early = t.delay_s + lags[1] + 0.05 * t.duration_s;
        assert!(t.closure(early)[1] < 0.002);
    }
    assert_eq!(HumanTiming::nominal().closure(f64::NAN), [0.0; 5]);
}

#[test]
fn tremor_is_small_and_in_the_physiological_band() {
    let h = HumanHand::default();
    let t = HumanTiming::sample(11);
    let t0 = t.end_s() + 0.1;
    // Hold the closed grasp for 2 s at 500 Hz.
    let n = 1000;
    let times: Vec<f64> = (0..n).map(|k| t0 + k as f64 / 500.0).collect();
    let still = h.landmarks(&HumanSkill::Grasp.pose([1.0; 5]));
    let mut worst_joint: f64 = 0.0;
    let mut worst_tip: f64 = 0.0;
    let mut crossings = 0;
    let mut last = 0.0;
    for &time in &times {
        let offsets = t.tremor.joint_offsets(time);
        worst_joint = worst_joint.max(offsets.iter().fold(0.0, |m, o| m.max(o.abs())));
        let lm = h.landmarks(&t.pose(HumanSkill::Grasp, time));
        for tip in TIPS {
            worst_tip = worst_tip.max((lm[tip] - still[tip]).norm());
        }
        if offsets[6] * last < 0.0 {
            crossings += 1;
        }
        last = offsets[6];
        let w = t.tremor.wrist_offset(time);
        assert!(w.norm() < 0.0025, "{w}");
    }
    eprintln!(
        "tremor: joints ≤ {worst_joint:.4} rad, fingertips ≤ {:.2} mm",
        worst_tip * 1e3
    );
    assert!(worst_joint > 0.004 && worst_joint <= 0.012, "{worst_joint}");
    assert!(worst_tip > 2e-4 && worst_tip < 4e-3, "{worst_tip}");
    // 8–12 Hz over 2 s: 32–48 zero crossings (with detuning margin).
    assert!((28..=52).contains(&crossings), "{crossings}");
    // Without tremor the pose is exactly the template.
    let quiet = t.without_tremor();
    assert_eq!(
        quiet.pose(HumanSkill::Pinch, 0.7),
        HumanSkill::Pinch.pose(quiet.closure(0.7))
    );
}
