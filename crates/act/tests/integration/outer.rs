//! The outer policy on synthetic images: a bright square's position says where the arm goes.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use nestdex_act::{
    ImageInput, OuterConfig, OuterModel, OuterPolicy, OuterTraining, Preset, TrainConfig,
    train_outer,
};
use nestdex_core::{
    ActionChunk, ChunkPolicy, IdentityCodec, ImageView, Observation, ProprioHistory,
};
use nestdex_data::{
    CameraDescription, CameraFrames, DatasetDescription, Episode, PairDescription, PairRecord,
    Signal,
};
use nestdex_vision::ConvEncoderConfig;

const S: usize = 32;

fn image(cx: usize) -> Vec<u8> {
    let mut px = vec![20u8; S * S * 3];
    for y in 12..20 {
        for x in cx..cx + 8 {
            px[(y * S + x) * 3] = 250;
        }
    }
    px
}

fn description() -> DatasetDescription {
    DatasetDescription {
        name: "synthetic".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..20).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..7).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec![],
        cameras: vec![CameraDescription {
            name: "wrist".into(),
            height: S,
            width: S,
            fps: 100.0,
        }],
        meta: Default::default(),
    }
}

/// An episode whose arm command is constant and set by the square's position (left: −0.5,
/// right: +0.5); the hand command is the arm target spread over the fingers.
fn episode(cx: usize, len: usize) -> Episode {
    let target = (cx as f64 - 12.0) / 24.0;
    let zeros = |c| Signal::zeros(len, c);
    let mut pair = PairRecord::new(zeros(20), zeros(20));
    pair.arm_q = Some(zeros(7));
    pair.arm_effort = Some(zeros(7));
    pair.arm_command = Some(Signal::from_fn(len, 7, |_, j| {
        target * (1.0 + 0.1 * j as f64)
    }));
    pair.hand_command = Some(Signal::from_fn(len, 20, |_, j| {
        0.3 + target * 0.02 * j as f64
    }));
    pair.hand_command_raw = pair.hand_command.clone();
    let mut frames = CameraFrames::new(S, S);
    for t in 0..len {
        frames.push(t, &image(cx)).unwrap();
    }
    let mut ep = Episode::skill_demo(
        (0..len).map(|t| t as f64 / 100.0).collect(),
        zeros(20),
        zeros(20),
    );
    ep.pairs = vec![pair];
    ep.cameras.insert("wrist".into(), frames);
    ep
}

#[test]
fn every_parameter_receives_a_gradient() {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let cfg = OuterConfig {
        transformer: Preset::tiny().transformer,
        horizon: 5,
        pairs: 2,
        state_dim: 54,
        action_dim: 17,
        vision: ConvEncoderConfig {
            image_size: (S, S),
            channels: vec![8, 16],
            grid: 2,
        },
        cameras: 1,
        frozen: None,
        arm_actions: Default::default(),
        state_features: nestdex_act::StateFeatures::All,
        scene_state: 0,
    };
    let model =
        OuterModel::new(&cfg, nestdex_nn::seeded_builder(&vm, 2, DType::F32, &dev)).unwrap();
    let px = (Tensor::arange(0f32, (2 * 3 * S * S) as f32, &dev)
        .unwrap()
        .reshape((2, 1, 3, S, S))
        .unwrap()
        / 211.0)
        .unwrap()
        .sin()
        .unwrap();
    let st = (Tensor::arange(0f32, 216.0, &dev)
        .unwrap()
        .reshape((2, 2, 54))
        .unwrap()
        / 17.0)
        .unwrap()
        .cos()
        .unwrap();
    let y = model.forward_t(&ImageInput::Pixels(px), &st, true).unwrap();
    assert_eq!(y.dims(), &[2, 5, 34]);
    let probe = Tensor::arange(0f32, 340.0, &dev)
        .unwrap()
        .reshape((2, 5, 34))
        .unwrap();
    let grads = (y * probe).unwrap().sum_all().unwrap().backward().unwrap();
    let missing = nestdex_nn::params_without_gradient(&vm, &grads).unwrap();
    assert!(missing.is_empty(), "no gradient reaches {missing:?}");
}

#[test]
fn learns_where_to_go_from_the_image() {
    let dev = Device::Cpu;
    let desc = description();
    let episodes = vec![
        episode(2, 30),
        episode(22, 30),
        episode(4, 30),
        episode(20, 30),
    ];
    let out = std::env::temp_dir().join(format!("nestdex-outer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 150,
        batch: 8,
        lr: 2e-3,
        warmup: 10,
        ..preset.outer_train.clone()
    };
    // The identity codec stands in for an H-VAE: the latent path is exercised end to end.
    let codec = IdentityCodec::new(20);
    let report = train_outer(
        &episodes,
        &OuterTraining {
            description: &desc,
            codec: Some(&codec),
            transformer: &preset.transformer,
            horizon: 6,
            train: &train,
            device: &dev,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    assert!(report.final_loss < 0.5 * report.initial_loss, "{report:?}");
    let mut policy = OuterPolicy::load(&out, &dev).unwrap();
    assert_eq!(policy.checkpoint().hand_latent_dim, Some(20));
    let mut hist = ProprioHistory::new(1, 54).unwrap();
    hist.push(&[0.0; 54]).unwrap();
    let mut chunk = ActionChunk::zeros(6, 27);
    let mut first_arm = Vec::new();
    for cx in [2, 22] {
        let px = image(cx);
        let views = [ImageView::new(S, S, &px).unwrap()];
        let obs = Observation {
            history: &hist,
            images: &views,
            index: Default::default(),
        };
        policy.predict(&obs, &mut chunk).unwrap();
        first_arm.push(chunk.row(0)[0]);
    }
    // Targets are −0.417 (left) and +0.417 (right): the policy must at least order them.
    assert!(first_arm[0] < -0.2 && first_arm[1] > 0.2, "{first_arm:?}");
    // Save → load gives identical outputs.
    let again = OuterPolicy::load(&out, &dev).unwrap();
    let px = image(2);
    let views = [ImageView::new(S, S, &px).unwrap()];
    assert_eq!(
        policy.predict_raw(&[0.0; 54], &views).unwrap(),
        again.predict_raw(&[0.0; 54], &views).unwrap()
    );
    // The dedicated CPU path computes what the candle model computes.
    let mut moved = [0.0; 54];
    moved[14] = 0.3;
    for px in [image(2), image(22)] {
        let views = [ImageView::new(S, S, &px).unwrap()];
        let fast = policy.predict_raw(&moved, &views).unwrap();
        let reference = policy.predict_raw_reference(&moved, &views).unwrap();
        assert_eq!(fast.len(), reference.len());
        let scale = reference.iter().fold(0f32, |m, v| m.max(v.abs()));
        let diff = fast
            .iter()
            .zip(&reference)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            diff <= 1e-4 * scale.max(1.0),
            "fast path differs by {diff} (scale {scale})"
        );
    }
    // By default the policy reads positions only: efforts leave its chunk unchanged, a joint
    // position does not.
    assert_eq!(
        policy.checkpoint().model.state_features,
        nestdex_act::StateFeatures::Positions
    );
    assert_eq!(policy.checkpoint().model.state_dim, 27);
    let mut efforts = [0.0; 54];
    efforts[7..14].fill(25.0);
    efforts[34..54].fill(3.0);
    assert_eq!(
        policy.predict_raw(&efforts, &views).unwrap(),
        policy.predict_raw(&[0.0; 54], &views).unwrap()
    );
    let mut moved = [0.0; 54];
    moved[14] = 0.5;
    assert_ne!(
        policy.predict_raw(&moved, &views).unwrap(),
        policy.predict_raw(&[0.0; 54], &views).unwrap()
    );
    // Wrong observations are errors.
    assert!(policy.predict_raw(&[0.0; 53], &views).is_err());
    let small = vec![0u8; 16 * 16 * 3];
    assert!(
        policy
            .predict_raw(&[0.0; 54], &[ImageView::new(16, 16, &small).unwrap()])
            .is_err()
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// An oracle policy: every episode shows the same image, and only its recorded scene state
/// says where the arm goes; the policy learns it from that state and needs it at run time.
#[test]
fn an_oracle_reads_the_scene_state() {
    use nestdex_act::OuterOptions;
    let dev = Device::Cpu;
    let desc = description();
    let with_scene = |target: f64| {
        let mut ep = episode(12, 30);
        let pair = &mut ep.pairs[0];
        pair.arm_command = Some(Signal::from_fn(30, 7, |_, j| {
            target * (1.0 + 0.1 * j as f64)
        }));
        ep.metadata
            .insert("scene_state".into(), format!("[{target}, 0.25]"));
        ep
    };
    let episodes: Vec<Episode> = [-0.4, 0.4, -0.3, 0.3].map(with_scene).into();
    let out = std::env::temp_dir().join(format!("nestdex-oracle-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 150,
        batch: 8,
        lr: 2e-3,
        warmup: 10,
        ..preset.outer_train.clone()
    };
    let options = OuterOptions {
        scene_state: true,
        ..OuterOptions::default()
    };
    let training = OuterTraining {
        description: &desc,
        codec: None,
        transformer: &preset.transformer,
        horizon: 6,
        train: &train,
        device: &dev,
        out: &out,
        progress: false,
        options: &options,
    };
    // Every episode must record a scene state of one length.
    let mut missing = episodes.clone();
    missing[2].metadata.remove("scene_state");
    let e = train_outer(&missing, &training).unwrap_err().to_string();
    assert!(
        e.contains("training episode 2 records no scene state"),
        "{e}"
    );
    let mut longer = episodes.clone();
    longer[1]
        .metadata
        .insert("scene_state".into(), "[0.4, 0.25, 1.0]".into());
    let e = train_outer(&longer, &training).unwrap_err().to_string();
    assert!(e.contains("episode 1 records 3 scene-state values"), "{e}");

    train_outer(&episodes, &training).unwrap();
    let mut policy = OuterPolicy::load(&out, &dev).unwrap();
    assert_eq!(policy.scene_state_dim(), 2);
    // Positions (27 values) and the two scene-state values.
    assert_eq!(policy.checkpoint().model.state_dim, 29);
    let px = image(12);
    let views = [ImageView::new(S, S, &px).unwrap()];
    let e = policy
        .predict_raw(&[0.0; 54], &views)
        .unwrap_err()
        .to_string();
    assert!(e.contains("set them for the episode first"), "{e}");
    assert!(policy.set_scene_state(Some(&[0.4])).is_err());
    assert!(policy.set_scene_state(Some(&[f64::NAN, 0.25])).is_err());
    let mut arm = Vec::new();
    for target in [-0.4, 0.4] {
        policy.set_scene_state(Some(&[target, 0.25])).unwrap();
        arm.push(policy.predict_raw(&[0.0; 54], &views).unwrap()[0]);
    }
    assert!(arm[0] < -0.2 && arm[1] > 0.2, "{arm:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Relative arm actions, a held-out curve, a step snapshot and the convergence rule together:
/// the policy still returns absolute commands.
#[test]
fn relative_arm_actions_with_held_out_curve_and_snapshots() {
    use nestdex_act::{ArmActions, Convergence, OuterOptions, OuterTraining};
    let dev = Device::Cpu;
    let desc = description();
    let q0 = |j: usize| 0.6 + 0.01 * j as f64;
    let with_q = |cx: usize| {
        let mut ep = episode(cx, 30);
        ep.pairs[0].arm_q = Some(Signal::from_fn(30, 7, |_, j| q0(j)));
        ep
    };
    let episodes = vec![with_q(2), with_q(22), with_q(4), with_q(20)];
    let held = vec![with_q(3), with_q(21)];
    let out = std::env::temp_dir().join(format!("nestdex-outer-rel-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 240,
        batch: 8,
        lr: 2e-3,
        warmup: 10,
        ..preset.outer_train.clone()
    };
    let options = OuterOptions {
        arm_actions: ArmActions::Relative,
        held_out: &held,
        eval_every: 20,
        eval_samples: 0,
        converge: Some(Convergence {
            min_steps: 100,
            ..Convergence::default()
        }),
        snapshots: vec![60],
        fresh: false,
        stop: None,
        image_shift: 2,
        state_features: nestdex_act::StateFeatures::NoArmEffort,
        scene_state: false,
        trim_pauses: None,
    };
    let report = train_outer(
        &episodes,
        &OuterTraining {
            description: &desc,
            codec: None,
            transformer: &preset.transformer,
            horizon: 6,
            train: &train,
            options: &options,
            device: &dev,
            out: &out,
            progress: false,
        },
    )
    .unwrap();
    let h = &report.held_out;
    assert_eq!(h[0].step, 0);
    assert!(h.len() >= 6, "{h:?}");
    assert!(h.last().unwrap().loss < 0.5 * h[0].loss, "{h:?}");
    assert!(h.iter().all(|p| p.arm.is_finite() && p.hand.is_finite()));
    // Stopped by the rule (then at a measurement step) or ran to the cap.
    match report.converged_at {
        Some(s) => {
            assert_eq!(report.steps, s);
            assert!(s >= 100 && s.is_multiple_of(20));
        }
        None => assert_eq!(report.steps, 240),
    }
    let snap = OuterPolicy::load(&out.join("steps").join("60"), &dev).unwrap();
    assert_eq!(snap.checkpoint().steps_done, 60);
    let policy = OuterPolicy::load(&out, &dev).unwrap();
    assert_eq!(policy.checkpoint().model.arm_actions, ArmActions::Relative);
    assert_eq!(policy.checkpoint().steps_done, report.steps);
    // Absolute commands come back: targets −0.417 (left) and +0.417 (right) on joint 0, from a
    // state whose arm sits at q0.
    let mut state = vec![0.0; 54];
    for (j, s) in state[..7].iter_mut().enumerate() {
        *s = q0(j);
    }
    let mut first_arm = Vec::new();
    for cx in [2, 22] {
        let px = image(cx);
        let views = [ImageView::new(S, S, &px).unwrap()];
        first_arm.push(policy.predict_raw(&state, &views).unwrap()[0]);
    }
    // (Displacements returned as they are would be 0.6 lower: about −1.02 and −0.18.)
    assert!(
        first_arm[0] < -0.2 && first_arm[0] > -0.75 && first_arm[1] > 0.2,
        "{first_arm:?}"
    );
    // The same frame twice reuses its tokens and gives the same chunk.
    let px = image(22);
    let views = [ImageView::new(S, S, &px).unwrap()];
    assert_eq!(
        policy.predict_raw(&state, &views).unwrap(),
        policy.predict_raw(&state, &views).unwrap()
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// A pause whose end nothing observable announces: the arm rests at 0 for 40 steps, with the
/// same frame and state throughout, then ramps to 1. Trained on every step, the policy at the
/// resting state predicts rest (most of the pause's chunks are still); with the pauses trimmed,
/// the rest's first step is followed by the ramp and the policy predicts the move.
#[test]
fn trimming_pauses_lets_the_policy_move_on_from_a_rest() {
    use nestdex_act::{OuterOptions, OuterTraining};
    use nestdex_data::PauseRule;
    let dev = Device::Cpu;
    let desc = description();
    let len = 70;
    let arm = |t: usize| ((t as f64 - 40.0) / 10.0).clamp(0.0, 1.0);
    let resting = || {
        let mut ep = episode(12, len);
        let pair = &mut ep.pairs[0];
        pair.arm_command = Some(Signal::from_fn(len, 7, |t, _| arm(t + 1)));
        pair.arm_q = Some(Signal::from_fn(len, 7, |t, _| arm(t)));
        ep
    };
    let episodes = vec![resting(), resting()];
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 150,
        batch: 8,
        lr: 2e-3,
        warmup: 10,
        ..preset.outer_train.clone()
    };
    let mut first_moves = Vec::new();
    for trim in [None, Some(PauseRule::default())] {
        let out = std::env::temp_dir().join(format!(
            "nestdex-outer-pause-{}-{}",
            trim.is_some(),
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&out);
        let options = OuterOptions {
            trim_pauses: trim,
            state_features: nestdex_act::StateFeatures::Positions,
            ..OuterOptions::default()
        };
        let report = train_outer(
            &episodes,
            &OuterTraining {
                description: &desc,
                codec: None,
                transformer: &preset.transformer,
                horizon: 5,
                train: &train,
                options: &options,
                device: &dev,
                out: &out,
                progress: false,
            },
        )
        .unwrap();
        // The rest: steps 0..=39 hold command 0 (the command at t is arm(t + 1)) and q 0; the
        // command moves at step 40 (arm(41) = 0.1): steps 1..40 go, per episode.
        assert_eq!(
            report.pause_steps_removed,
            if trim.is_some() { 78 } else { 0 }
        );
        let policy = OuterPolicy::load(&out, &dev).unwrap();
        let px = image(12);
        let views = [ImageView::new(S, S, &px).unwrap()];
        // The resting state: arm and hand at 0.
        let chunk = policy.predict_raw(&[0.0; 54], &views).unwrap();
        // Row 4 (five steps ahead), arm joint 0: 0.5 on the trimmed ramp, 0 at rest.
        first_moves.push(chunk[4 * 27]);
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(first_moves[0].abs() < 0.1, "{first_moves:?}");
    assert!(first_moves[1] > 0.3, "{first_moves:?}");
}
