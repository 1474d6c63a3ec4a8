//! Training samples: inner windows (Eq. 4), outer samples, normalisation statistics.

use crate::common::{TempDir, task_description, task_episode, val};
use nestdex_data::{
    DEFAULT_STD_FLOOR, Episode, InnerWindows, NormAccumulator, NormStats, OuterSamples, Signal,
    Trajectory,
};

// ---------------------------------------------------------------------------------------------
// Inner windows
// ---------------------------------------------------------------------------------------------

/// q_t = [t, 10 + t], effort_t = [100 + t, 110 + t].
fn traj(t_len: usize) -> (Signal, Signal) {
    (
        Signal::from_fn(t_len, 2, |t, j| (10 * j + t) as f64),
        Signal::from_fn(t_len, 2, |t, j| (100 + 10 * j + t) as f64),
    )
}

#[test]
fn inner_windows_index_by_index() {
    // T = 7, h = 2, H_in = 3: exactly t ∈ {1, 2, 3}.
    let (q, e) = traj(7);
    let w = InnerWindows::new(vec![Trajectory::new(&q, &e).unwrap()], 2, 3).unwrap();
    assert_eq!(w.len(), 3);
    assert_eq!((w.obs_len(), w.target_len(), w.state_dim()), (8, 6, 4));
    let expected: [([f64; 8], [f64; 6]); 3] = [
        // t = 1: x_0, x_1 → q_2, q_3, q_4
        (
            [0., 10., 100., 110., 1., 11., 101., 111.],
            [2., 12., 3., 13., 4., 14.],
        ),
        // t = 2: x_1, x_2 → q_3, q_4, q_5
        (
            [1., 11., 101., 111., 2., 12., 102., 112.],
            [3., 13., 4., 14., 5., 15.],
        ),
        // t = 3: x_2, x_3 → q_4, q_5, q_6 (q_6 is the last step)
        (
            [2., 12., 102., 112., 3., 13., 103., 113.],
            [4., 14., 5., 15., 6., 16.],
        ),
    ];
    let mut obs = [0.0; 8];
    let mut target = [0.0; 6];
    for (i, (o, t)) in expected.iter().enumerate() {
        assert_eq!(w.sample(i).unwrap(), (0, i + 1));
        w.fill_f64(i, &mut obs, &mut target).unwrap();
        assert_eq!(&obs, o, "obs of sample {i}");
        assert_eq!(&target, t, "target of sample {i}");
        let mut obs32 = [0.0f32; 8];
        let mut target32 = [0.0f32; 6];
        w.fill(i, &mut obs32, &mut target32).unwrap();
        assert_eq!(obs32.map(f64::from), *o);
        assert_eq!(target32.map(f64::from), *t);
    }
    assert!(w.sample(3).is_err());
    assert!(w.fill(3, &mut [0.0; 8], &mut [0.0; 6]).is_err());
    assert!(w.fill(0, &mut [0.0; 7], &mut [0.0; 6]).is_err());
    assert!(w.fill(0, &mut [0.0; 8], &mut [0.0; 5]).is_err());
}

#[test]
fn inner_windows_skip_short_trajectories() {
    let (q7, e7) = traj(7);
    let (q4, e4) = traj(4); // 4 − 2 − 3 + 1 = 0 samples
    let (q6, e6) = traj(6); // 2 samples: t ∈ {1, 2}
    let trajs = vec![
        Trajectory::new(&q7, &e7).unwrap(),
        Trajectory::new(&q4, &e4).unwrap(),
        Trajectory::new(&q6, &e6).unwrap(),
    ];
    let w = InnerWindows::new(trajs, 2, 3).unwrap();
    assert_eq!(w.len(), 5);
    let got: Vec<(usize, usize)> = (0..5).map(|i| w.sample(i).unwrap()).collect();
    assert_eq!(got, vec![(0, 1), (0, 2), (0, 3), (2, 1), (2, 2)]);
    assert_eq!(w.sample_range(1).unwrap(), 3..3);
    assert_eq!(w.sample_range(2).unwrap(), 3..5);
    // h = 1, H_in = 1 uses every t ∈ {0, …, T − 2}.
    let w = InnerWindows::new(vec![Trajectory::new(&q4, &e4).unwrap()], 1, 1).unwrap();
    assert_eq!(w.len(), 3);
    assert_eq!(w.sample(2).unwrap(), (0, 2));
    // Configuration and shape errors.
    assert!(InnerWindows::new(vec![], 2, 3).is_err());
    assert!(InnerWindows::new(vec![Trajectory::new(&q4, &e4).unwrap()], 0, 3).is_err());
    assert!(InnerWindows::new(vec![Trajectory::new(&q4, &e4).unwrap()], 2, 0).is_err());
    let wide = Signal::zeros(4, 3);
    assert!(Trajectory::new(&q4, &wide).is_err());
    assert!(
        InnerWindows::new(
            vec![
                Trajectory::new(&q4, &e4).unwrap(),
                Trajectory::new(&wide, &wide).unwrap()
            ],
            1,
            1
        )
        .is_err()
    );
    let mut nan = q4.clone();
    nan.row_mut(1)[0] = f64::NAN;
    assert!(Trajectory::new(&nan, &e4).is_err());
}

#[test]
fn inner_targets_are_measured_positions_not_commands() {
    let d = task_description(1, 2, 0, &[]);
    let ep = task_episode(&d, 6, 0, 1);
    let episodes = vec![ep.clone(), ep];
    let w = InnerWindows::from_episodes(&episodes, 0, 2, 2).unwrap();
    assert_eq!(w.len(), 2 * 3);
    assert_eq!(w.sample(4).unwrap(), (1, 2));
    let mut obs = vec![0.0; w.obs_len()];
    let mut target = vec![0.0; w.target_len()];
    w.fill_f64(4, &mut obs, &mut target).unwrap();
    // hand_q = step + col/100 (field 0); commands would be 200+ / 300+.
    let q = |t| [val(0, 0, t, 0), val(0, 0, t, 1)];
    let e = |t| [val(0, 1, t, 0), val(0, 1, t, 1)];
    assert_eq!(target, [q(3), q(4)].concat());
    assert_eq!(obs, [q(1), e(1), q(2), e(2)].concat());
    assert_eq!(q(3), [3.0, 3.0 + 0.01]);
    assert!(InnerWindows::from_episodes(&episodes, 1, 2, 2).is_err());
}

// ---------------------------------------------------------------------------------------------
// Outer samples
// ---------------------------------------------------------------------------------------------

#[test]
fn outer_samples_by_hand() {
    // One pair: 1 arm joint, 2 hand joints; one 1×1 camera with frames at steps 1 and 3.
    let d = task_description(1, 2, 1, &[("wrist0", 1, 1)]);
    let ep = task_episode(&d, 5, 1, 2);
    let episodes = [ep];
    let s = OuterSamples::new(&episodes, &d, 3).unwrap();
    // t₀ = 1 (first frame), T − 2 = 3: t ∈ {1, 2, 3}.
    assert_eq!(s.len(), 3);
    assert_eq!((s.state_dim(), s.action_dim(), s.actions_len()), (6, 3, 9));
    assert_eq!(s.camera_names(), ["wrist0".to_string()]);
    assert_eq!(s.frame_len(0).unwrap(), 3);
    let mut state = [0.0; 6];
    let mut actions = [0.0; 9];
    let mut mask = [0.0; 3];
    // Action row for step s: [arm_command 600 + s, hand_command 300 + s, 300.01 + s].
    let row = |s: usize| [val(0, 6, s, 0), val(0, 3, s, 0), val(0, 3, s, 1)];
    assert_eq!(row(2), [602.0, 302.0, 302.0 + 0.01]);
    type Case = (usize, [usize; 3], [f64; 3], usize, u8);
    let cases: [Case; 3] = [
        // (t, action steps, mask, frame index, frame byte)
        (1, [2, 3, 4], [1., 1., 1.], 0, 1),
        (2, [3, 4, 4], [1., 1., 0.], 0, 1),
        (3, [4, 4, 4], [1., 0., 0.], 1, 3),
    ];
    for (i, (t, steps, m, frame, byte)) in cases.into_iter().enumerate() {
        assert_eq!(s.sample(i).unwrap(), (0, t));
        s.fill_state_f64(i, &mut state).unwrap();
        let want = [
            val(0, 4, t, 0),
            val(0, 5, t, 0),
            val(0, 0, t, 0),
            val(0, 0, t, 1),
            val(0, 1, t, 0),
            val(0, 1, t, 1),
        ];
        assert_eq!(state, want, "state of sample {i}");
        assert_eq!(want[..2], [400.0 + t as f64, 500.0 + t as f64]);
        s.fill_actions_f64(i, &mut actions, &mut mask).unwrap();
        let want: Vec<f64> = steps.iter().flat_map(|&st| row(st)).collect();
        assert_eq!(actions.to_vec(), want, "actions of sample {i}");
        assert_eq!(mask, m, "mask of sample {i}");
        assert_eq!(
            s.valid_rows(i).unwrap(),
            m.iter().filter(|&&v| v == 1.0).count()
        );
        assert_eq!(s.frame_index(i, 0).unwrap(), frame);
        assert_eq!(s.frame(i, 0).unwrap(), &[byte; 3]);

        // The split parts agree with the joint actions (f32).
        let mut arm = [0.0f32; 3];
        let mut hand = [0.0f32; 6];
        s.fill_arm_actions(i, 0, &mut arm).unwrap();
        s.fill_hand_actions(i, 0, &mut hand).unwrap();
        let mut a32 = [0.0f32; 9];
        let mut m32 = [0.0f32; 3];
        s.fill_actions(i, &mut a32, &mut m32).unwrap();
        for k in 0..3 {
            assert_eq!(arm[k], a32[3 * k]);
            assert_eq!(&hand[2 * k..2 * k + 2], &a32[3 * k + 1..3 * k + 3]);
        }
        assert_eq!(m32.map(f64::from), m);
        let mut s32 = [0.0f32; 6];
        s.fill_state(i, &mut s32).unwrap();
        assert_eq!(s32, state.map(|v| v as f32));
    }
    assert!(s.sample(3).is_err());
    assert!(s.fill_state(0, &mut [0.0; 5]).is_err());
    assert!(s.fill_actions(0, &mut [0.0; 9], &mut [0.0; 2]).is_err());
    assert!(s.fill_hand_actions(0, 1, &mut [0.0; 6]).is_err());
    assert!(s.frame(0, 1).is_err());
}

#[test]
fn outer_samples_with_two_pairs_and_cameras() {
    // Pair 1 has no arm; camera a starts at step 0, camera b at step 2 → t₀ = 2.
    let mut d = task_description(2, 2, 1, &[("a", 1, 1), ("b", 1, 2)]);
    d.pairs[1].arm_joints.clear();
    let mut ep = task_episode(&d, 6, 0, 1);
    let mut b = nestdex_data::CameraFrames::new(1, 2);
    b.push(2, &[2; 6]).unwrap();
    b.push(5, &[5; 6]).unwrap();
    ep.cameras.insert("b".into(), b);
    let short = task_episode(&d, 1, 0, 1); // T = 1: no samples (its camera b: step 0)
    let episodes = [ep, short];
    let s = OuterSamples::new(&episodes, &d, 2).unwrap();
    assert_eq!(s.len(), 3); // t ∈ {2, 3, 4}
    assert_eq!(s.sample_range(1).unwrap(), 3..3);
    // State: pair 0 [arm_q, arm_effort, hand_q×2, hand_effort×2], pair 1 [hand_q×2, effort×2].
    assert_eq!((s.state_dim(), s.action_dim()), (6 + 4, 3 + 2));
    assert_eq!((s.arm_dof(1).unwrap(), s.hand_dof(1).unwrap()), (0, 2));
    let mut state = vec![0.0; 10];
    s.fill_state_f64(0, &mut state).unwrap();
    let v = |k, f, j| val(k, f, 2, j);
    assert_eq!(
        state,
        vec![
            v(0, 4, 0),
            v(0, 5, 0),
            v(0, 0, 0),
            v(0, 0, 1),
            v(0, 1, 0),
            v(0, 1, 1),
            v(1, 0, 0),
            v(1, 0, 1),
            v(1, 1, 0),
            v(1, 1, 1)
        ]
    );
    assert_eq!(state[6], 1002.0);
    let mut actions = vec![0.0; 10];
    let mut mask = vec![0.0; 2];
    s.fill_actions_f64(2, &mut actions, &mut mask).unwrap(); // t = 4: steps 5, 5(pad)
    let row5 = [
        val(0, 6, 5, 0),
        val(0, 3, 5, 0),
        val(0, 3, 5, 1),
        val(1, 3, 5, 0),
        val(1, 3, 5, 1),
    ];
    assert_eq!(actions, [row5, row5].concat());
    assert_eq!(row5[..2], [605.0, 305.0]);
    assert_eq!(mask, vec![1.0, 0.0]);
    let mut arm = [0.0f32; 0];
    s.fill_arm_actions(0, 1, &mut arm).unwrap();
    // Camera b at t = 4 uses its frame at step 2; camera a its frame at step 4.
    assert_eq!(s.frame(2, 1).unwrap(), &[2; 6]);
    assert_eq!(s.frame(2, 0).unwrap(), &[4; 3]);
    // Only camera b, selected by name.
    let sb = OuterSamples::with_cameras(&episodes, &d, 2, &["b"]).unwrap();
    assert_eq!(sb.len(), 3);
    assert_eq!(sb.frame(0, 0).unwrap(), &[2; 6]);
    // No cameras: every t from 0 to T − 2.
    let none = OuterSamples::with_cameras(&episodes, &d, 2, &[]).unwrap();
    assert_eq!(none.len(), 5);
    assert_eq!(none.sample(0).unwrap(), (0, 0));
}

#[test]
fn outer_samples_report_what_is_missing() {
    let d = task_description(1, 2, 1, &[("wrist0", 1, 1)]);
    let ep = task_episode(&d, 4, 0, 1);
    let mut no_cmd = ep.clone();
    no_cmd.pairs[0].hand_command = None;
    let e = OuterSamples::new(std::slice::from_ref(&no_cmd), &d, 2)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "<episode 0>: required tensor 'pair0/hand_command' is missing"
    );
    let mut no_arm = ep.clone();
    no_arm.pairs[0].arm_effort = None;
    let e = OuterSamples::new(&[ep.clone(), no_arm], &d, 2)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "<episode 1>: required tensor 'pair0/arm_effort' is missing"
    );
    let mut no_cam = ep.clone();
    no_cam.cameras.clear();
    let e = OuterSamples::new(&[no_cam], &d, 2).unwrap_err().to_string();
    assert_eq!(
        e,
        "<episode 0>: required tensor 'camera/wrist0/images' is missing"
    );
    let mut empty_cam = ep.clone();
    empty_cam
        .cameras
        .insert("wrist0".into(), nestdex_data::CameraFrames::new(1, 1));
    let e = OuterSamples::new(&[empty_cam], &d, 2)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("camera/wrist0/steps: the camera has no frames"),
        "{e}"
    );
    let e = OuterSamples::with_cameras(std::slice::from_ref(&ep), &d, 2, &["top"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown camera 'top'"), "{e}");
    assert!(OuterSamples::new(std::slice::from_ref(&ep), &d, 0).is_err());
    let mut bad = ep;
    bad.pairs[0].hand_q.row_mut(1)[0] = f64::NAN;
    let e = OuterSamples::new(&[bad], &d, 2).unwrap_err().to_string();
    assert!(
        e.starts_with("<episode 0>: tensor 'pair0/hand_q': value at step 1"),
        "{e}"
    );
}

#[test]
fn outer_state_statistics_fit_with_an_accumulator() {
    let d = task_description(1, 2, 1, &[]);
    let episodes: Vec<Episode> = (0..3).map(|_| task_episode(&d, 5, 0, 1)).collect();
    let s = OuterSamples::new(&episodes, &d, 2).unwrap();
    let mut acc = NormAccumulator::new(s.state_dim()).unwrap();
    let mut state = vec![0.0f32; s.state_dim()];
    for i in 0..s.len() {
        s.fill_state(i, &mut state).unwrap();
        acc.push_f32(&state).unwrap();
    }
    let stats = acc.finish(DEFAULT_STD_FLOOR).unwrap();
    // t ∈ {0, 1, 2, 3} in each episode: arm_q = 400 + t → mean 401.5, std √1.25.
    assert!((stats.mean[0] - 401.5).abs() < 1e-9);
    assert!((stats.std[0] - 1.25f64.sqrt()).abs() < 1e-9);
}

// ---------------------------------------------------------------------------------------------
// Normalisation statistics on disk
// ---------------------------------------------------------------------------------------------

#[test]
fn norm_stats_save_and_load_with_validation() {
    let dir = TempDir::new("norm");
    let path = dir.join("state_norm.json");
    let stats = NormStats::fit(&[0.0, 1.0, 2.0, 1.0, 4.0, 1.0], 2).unwrap();
    assert_eq!(stats.std[1], DEFAULT_STD_FLOOR);
    stats.save(&path).unwrap();
    assert_eq!(NormStats::load(&path).unwrap(), stats);
    assert_eq!(NormStats::load_expecting(&path, 2).unwrap(), stats);
    let e = NormStats::load_expecting(&path, 54)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!(
            "{}: mean: has 2 features, the model expects 54",
            path.display()
        )
    );
    std::fs::write(&path, r#"{"mean": [0.0, 1.0], "std": [1.0]}"#).unwrap();
    let e = NormStats::load(&path).unwrap_err().to_string();
    assert_eq!(
        e,
        format!("{}: std: has 1 values but mean has 2", path.display())
    );
    std::fs::write(&path, r#"{"mean": [0.0], "std": [0.0]}"#).unwrap();
    let e = NormStats::load(&path).unwrap_err().to_string();
    assert!(e.contains("std[0]: must be finite and > 0"), "{e}");
    std::fs::write(&path, r#"{"mean": [0.0], "stdev": [1.0]}"#).unwrap();
    let e = NormStats::load(&path).unwrap_err().to_string();
    assert!(e.contains("invalid JSON") && e.contains("stdev"), "{e}");
    let missing = dir.join("nope.json");
    let e = NormStats::load(&missing).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}: reading", missing.display())),
        "{e}"
    );
    let bad = NormStats {
        mean: vec![0.0],
        std: vec![-1.0],
    };
    assert!(bad.save(&path).is_err());
    // Only the last good or bad text is there; no temp files remain.
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(names.len(), 1);
}

#[test]
fn norm_stats_identity_changes_nothing() {
    let id = NormStats::identity(3);
    let mut x = [1.5, -2.0, 3.25, 0.0, 1.0, 2.0];
    id.normalize(&mut x).unwrap();
    assert_eq!(x, [1.5, -2.0, 3.25, 0.0, 1.0, 2.0]);
}
