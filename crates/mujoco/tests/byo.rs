//! The Wuji hand's own MJCF (meshes absent, capsules from the mapping) on MuJoCo, driven by the
//! recorded human hand sequence retargeted with its dex-retargeting vector config, and a copilot
//! episode on it (skill demos recorded there, a tiny inner policy, the clutch).
#![cfg(feature = "engine")]

use std::path::Path;

use candle_core::Device;
use nalgebra::Vector3;
use nestdex_act::{InnerPolicy, InnerTraining, Preset, SkillInfo, TrainConfig, train_inner};
use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, SkillSlot};
use nestdex_copilot::{Copilot, CopilotConfig, PairDevices, PairSetup};
use nestdex_core::{Blocking, JointMap, LeaderFollowerMap, SkillId};
use nestdex_data::{Episode, Signal};
use nestdex_ensemble::TemporalEnsembler;
use nestdex_hardware::stub::{LagServo, ScriptedClutch, ScriptedLeader, StubCamera};
use nestdex_hardware::{CommandGuard, DexterousHand, GuardConfig};
use nestdex_mujoco::byo::{HandMapping, Servo, prepare_file};
use nestdex_mujoco::devices::MjByoHand;
use nestdex_mujoco::engine::MjHandModel;
use nestdex_retarget::RetargetConfig;
use nestdex_retarget::landmark_csv::LandmarkSequence;
use nestdex_retarget::landmarks::key_vectors;
use nestdex_select::ScriptedSelector;

fn mapping() -> HandMapping {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/wuji_right_mapping.yaml");
    HandMapping::from_yaml_file(&path).unwrap().0
}

#[test]
fn the_wuji_hand_compiles_with_its_meshes_replaced_by_the_mappings_capsules() {
    let Some(shared) = nestdex_testkit::shared_dir("the_wuji_hand_compiles") else {
        return;
    };
    let hand = prepare_file(&shared.join("robots/wuji_hand/right.xml"), &mapping()).unwrap();
    // 52 mesh geoms (a visual and a colliding one per mesh) over 26 meshes, on 21 bodies.
    assert_eq!(hand.removed_geoms, 52);
    assert_eq!(hand.replaced_meshes.len(), 26);
    let model = MjHandModel::new(&hand, 0.01).unwrap();
    let m = model.model();
    assert_eq!((m.nq(), m.nu()), (20, 20));
    assert_eq!(m.ngeom() as usize, hand.added_capsules);
    // As the copilot's hand: bad commands are refused by kind and move nothing.
    use nestdex_hardware::{Error as _, ErrorKind};
    let mut device = MjByoHand::new(model);
    let mut before = nestdex_core::JointState::default();
    device.read_state(&mut before).unwrap();
    let (lo, hi) = device.limits()[5];
    let mut q = before.q.clone();
    q[5] = hi + 0.1;
    let e = device.command(&q).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitViolation, "{e}");
    assert!(e.to_string().contains("joint 5 command"), "{e}");
    q[5] = f64::NAN;
    assert_eq!(
        device.command(&q).unwrap_err().kind(),
        ErrorKind::InvalidCommand
    );
    assert_eq!(
        device.command(&q[..19]).unwrap_err().kind(),
        ErrorKind::InvalidCommand
    );
    let mut after = nestdex_core::JointState::default();
    device.read_state(&mut after).unwrap();
    assert_eq!(before, after);
    // A good one runs one control period towards it.
    q[5] = 0.5 * (lo + hi);
    device.command(&q).unwrap();
    device.read_state(&mut after).unwrap();
    assert!((after.q[5] - before.q[5]).abs() > 1e-6);
}

#[test]
fn a_hand_whose_meshes_are_missing_and_unmapped_is_refused_naming_the_mesh() {
    let Some(shared) = nestdex_testkit::shared_dir("a_hand_whose_meshes_are_missing") else {
        return;
    };
    let mut m = mapping();
    m.substitutes.remove("right_finger3_link2");
    let e = prepare_file(&shared.join("robots/wuji_hand/right.xml"), &m).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("mesh 'right_finger3_link2'")
            && text.contains("right_finger3_link2.STL")
            && text.contains("body 'right_finger3_link2'"),
        "{text}"
    );
}

/// Tracking of one run: (median RMS error over all frames, p95 over frames where no links
/// touch, frames where links touch, peak |effort|).
struct Tracking {
    median: f64,
    p95_free: f64,
    p95_touching: f64,
    touching: usize,
    peak_effort: f64,
}

fn track(shared: &Path, map: &HandMapping) -> Tracking {
    let dir = shared.join("robots/retarget_configs");
    let (config, _) = RetargetConfig::from_yaml_file(dir.join("wuji_hand_right.yml")).unwrap();
    let tree = config.load_tree(&dir, None).unwrap();
    let solver = config.build(tree).unwrap();
    // The retargeter's joints are the mapping's command order.
    let names: Vec<&str> = solver.tree().dof_names().collect();
    assert_eq!(names, map.joints);
    let hand = prepare_file(&shared.join("robots/wuji_hand/right.xml"), map).unwrap();
    let mut mj = MjHandModel::new(&hand, 0.01).unwrap();
    let lms = LandmarkSequence::read(shared.join("data/human_hand_right_621.csv")).unwrap();
    let mut ws = solver.workspace();
    let mut prev = solver.neutral();
    let mut q = vec![0.0; 20];
    let mut human = vec![Vector3::zeros(); solver.vector_count()];
    let (mut measured, mut effort) = (vec![0.0; 20], vec![0.0; 20]);
    let (mut all, mut free, mut touch) = (Vec::new(), Vec::new(), Vec::new());
    let mut peak_effort: f64 = 0.0;
    for t in 0..lms.len() {
        key_vectors(&lms.landmarks(t).unwrap(), solver.human_pairs(), &mut human);
        solver.solve(&human, &prev, &prev, &mut ws, &mut q).unwrap();
        prev.copy_from_slice(&q);
        // Each frame held for 3 control periods (30 ms), as a 33 Hz hand tracker feeds a
        // 100 Hz loop.
        mj.command(&q).unwrap();
        for _ in 0..3 {
            mj.step().unwrap();
        }
        mj.positions(&mut measured);
        mj.efforts(&mut effort);
        peak_effort = peak_effort.max(effort.iter().map(|e| e.abs()).fold(0.0, f64::max));
        let rms = (q
            .iter()
            .zip(&measured)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            / 20.0)
            .sqrt();
        all.push(rms);
        if mj.contact_count() > 0 {
            touch.push(rms)
        } else {
            free.push(rms)
        }
    }
    let pct = |v: &mut Vec<f64>, p: usize| {
        v.sort_by(f64::total_cmp);
        v[(v.len() * p / 100).min(v.len() - 1)]
    };
    Tracking {
        median: pct(&mut all, 50),
        p95_free: pct(&mut free, 95),
        p95_touching: pct(&mut touch, 95),
        touching: touch.len(),
        peak_effort,
    }
}

#[test]
fn the_retargeted_human_sequence_drives_the_wuji_hand_on_mujoco() {
    let Some(shared) = nestdex_testkit::shared_dir("the_retargeted_human_sequence") else {
        return;
    };
    // The Wuji MJCF's own position actuators (kp 0.2–0.7 N·m/rad).
    let own = track(&shared, &mapping());
    // The mapping's servo instead (kp 4 N·m/rad on every joint).
    let mut stiff = mapping();
    stiff.servo = Some(Servo {
        kp: 4.0,
        kv: 0.03,
        force_limit: None,
    });
    let servo = track(&shared, &stiff);
    for (name, t) in [("own actuators", &own), ("servo kp 4", &servo)] {
        eprintln!(
            "Wuji on MuJoCo, {name}: RMS tracking error median {:.4} rad; p95 {:.4} rad on the frames where no links touch, {:.4} rad on the {} where they do; peak effort {:.3} N·m",
            t.median, t.p95_free, t.p95_touching, t.touching, t.peak_effort
        );
    }
    // Both follow the retargeted commands; the stiffer servo closer; the hand's links touch each
    // other in the sequence's fist, and tracking is worst there.
    assert!(
        own.median < 0.05 && servo.median < own.median,
        "{} {}",
        own.median,
        servo.median
    );
    assert!(servo.p95_free < 0.05, "{}", servo.p95_free);
    assert!(own.touching > 0 && servo.p95_touching > servo.p95_free);
    assert!(
        own.peak_effort <= 0.6494 + 1e-9,
        "the forcerange caps the effort"
    );
}

/// The recorded human sequence retargeted with the Wuji vector config, frame after frame from
/// frame 0 (each solve starts from the previous solution), frames `range` kept.
fn retargeted(shared: &Path, range: std::ops::RangeInclusive<usize>) -> Vec<Vec<f64>> {
    let dir = shared.join("robots/retarget_configs");
    let (config, _) = RetargetConfig::from_yaml_file(dir.join("wuji_hand_right.yml")).unwrap();
    let solver = config.build(config.load_tree(&dir, None).unwrap()).unwrap();
    let lms = LandmarkSequence::read(shared.join("data/human_hand_right_621.csv")).unwrap();
    let (mut ws, mut prev) = (solver.workspace(), solver.neutral());
    let mut human = vec![Vector3::zeros(); solver.vector_count()];
    let mut q = vec![0.0; prev.len()];
    let mut kept = Vec::new();
    for t in 0..=*range.end() {
        key_vectors(&lms.landmarks(t).unwrap(), solver.human_pairs(), &mut human);
        solver.solve(&human, &prev, &prev, &mut ws, &mut q).unwrap();
        prev.copy_from_slice(&q);
        if range.contains(&t) {
            kept.push(q.clone());
        }
    }
    kept
}

/// `frames` linearly interpolated at fraction `s` ∈ [0, 1] of the way through.
fn along(frames: &[Vec<f64>], s: f64) -> Vec<f64> {
    let x = s.clamp(0.0, 1.0) * (frames.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x.fract());
    let j = (i + 1).min(frames.len() - 1);
    frames[i]
        .iter()
        .zip(&frames[j])
        .map(|(a, b)| a + f * (b - a))
        .collect()
}

/// A skill demonstration recorded on the Wuji hand in MuJoCo: the retargeted frames played in
/// `len` control periods (after 0.5 s settling at the first), the measured joint angles and
/// actuator forces recorded at 100 Hz, as `nestdex-sim`'s demonstrator records its own.
fn wuji_demo(hand: &nestdex_mujoco::byo::PreparedHand, frames: &[Vec<f64>], len: usize) -> Episode {
    let mut mj = MjHandModel::new(hand, 0.01).unwrap();
    let n = frames[0].len();
    mj.command(&frames[0]).unwrap();
    for _ in 0..50 {
        mj.step().unwrap();
    }
    let (mut q, mut e) = (Signal::with_cols(n), Signal::with_cols(n));
    let (mut qt, mut et) = (vec![0.0; n], vec![0.0; n]);
    for t in 0..len {
        mj.positions(&mut qt);
        mj.efforts(&mut et);
        q.push_row(&qt).unwrap();
        e.push_row(&et).unwrap();
        mj.command(&along(frames, (t + 1) as f64 / (len - 1) as f64))
            .unwrap();
        mj.step().unwrap();
    }
    Episode::skill_demo((0..len).map(|t| t as f64 * 0.01).collect(), q, e)
}

fn rms(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

/// A copilot episode on the Wuji hand: skill demonstrations of the human sequence's closing
/// (frames 248–266, open hand to fist) retargeted with the Wuji vector config and recorded on
/// the hand in MuJoCo at about the tracker's pace, a tiny inner policy trained on them, then
/// the copilot loop driving the hand through `MjByoHand` with the clutch pushed to its end,
/// held and pulled back.
///
/// Measured while writing it (not asserted): with demos 1.2× slower or more (56–77 steps and
/// up) the policy's hand stops a fifth to a third of the way, at the rows where the demos'
/// finger links begin to touch each other (MuJoCo's contact count rising from 2 to 10), its
/// actuator forces there a fraction of the demos' at the same rows. Untested guess: the measured
/// postures it learned to command lead the hand too little to push its links past each other.
#[test]
fn a_copilot_episode_closes_and_reopens_the_wuji_hand_on_mujoco() {
    let Some(shared) = nestdex_testkit::shared_dir("a_copilot_episode_on_the_wuji_hand") else {
        return;
    };
    // The mapping's stiff servo (kp 4 N·m/rad): the MJCF's own actuators (kp 0.2–0.7) leave
    // the fist 0.24 rad short of its commands (the tracking test above), and the inner policy
    // commands the measured postures it was shown.
    let mut map = mapping();
    map.servo = Some(Servo {
        kp: 4.0,
        kv: 0.03,
        force_limit: None,
    });
    let hand = prepare_file(&shared.join("robots/wuji_hand/right.xml"), &map).unwrap();
    let frames = retargeted(&shared, 248..=266);
    // The 19 frames take 0.57 s from a 33 Hz tracker; the demos last 0.48–0.66 s.
    let demos: Vec<Episode> = [48, 54, 60, 66]
        .iter()
        .map(|&len| wuji_demo(&hand, &frames, len))
        .collect();
    let dof = map.joints.len();

    let out = std::env::temp_dir().join(format!("nestdex-mujoco-wuji-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 1000,
        lr: 2e-3,
        ..preset.inner_train.clone()
    };
    let skill = SkillInfo {
        name: "close".into(),
        description: "close the hand into a fist".into(),
        joint_names: map.joints.clone(),
    };
    let (h, horizon) = (10, 10);
    let report = train_inner(
        &demos,
        &InnerTraining {
            pair: 0,
            skill: &skill,
            transformer: &preset.transformer,
            history: h,
            horizon,
            train: &train,
            device: &Device::Cpu,
            out: &out,
            progress: false,
            options: &Default::default(),
        },
    )
    .unwrap();
    let policy = InnerPolicy::load(&out, &Device::Cpu).unwrap();
    let spec = policy.skill().clone();
    let _ = std::fs::remove_dir_all(&out);

    let slot = SkillSlot {
        ensembler: TemporalEnsembler::new(horizon, dof, 0.01).unwrap(),
        policy,
        spec: spec.clone(),
    };
    let executor = ClutchExecutor::new(
        ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap()),
        vec![slot],
        SkillId(0),
    )
    .unwrap();
    let device = MjByoHand::new(MjHandModel::new(&hand, 0.01).unwrap());
    let limits = device.limits().to_vec();
    let start = vec![0.0f64; dof]
        .iter()
        .zip(&limits)
        .map(|(v, (lo, hi))| v.clamp(*lo, *hi))
        .collect::<Vec<_>>();
    // Travel to the start posture, push the clutch to its end in 1.5 s, hold 0.5 s, pull it
    // back in 1.5 s, hold.
    let (travel, push, hold, pull) = (100usize, 150usize, 50usize, 150usize);
    let mut clutch = vec![0.0; travel];
    clutch.extend((0..push).map(|t| (t + 1) as f64 / push as f64));
    clutch.extend(std::iter::repeat_n(1.0, hold));
    clutch.extend((0..pull).map(|t| 1.0 - (t + 1) as f64 / pull as f64));
    clutch.extend(std::iter::repeat_n(0.0, 50));
    let steps = clutch.len();
    let devices = PairDevices {
        leader: ScriptedLeader::new(vec![vec![0.0]]),
        clutch: ScriptedClutch::new(clutch),
        arm: LagServo::new("arm", vec![0.0], vec![(-1.0, 1.0)], 1.0),
        hand: device,
        camera: StubCamera::new(8, 8),
    };
    let setup = PairSetup {
        executor,
        arm_map: LeaderFollowerMap {
            joints: vec!["a0".into()],
            maps: vec![JointMap::identity(-1.0, 1.0)],
        },
        arm_guard: CommandGuard::new(GuardConfig::from_limits(&[(-1.0, 1.0)], 0.5), &[0.0])
            .unwrap(),
        hand_guard: CommandGuard::new(GuardConfig::from_limits(&limits, 0.3), &start).unwrap(),
    };
    let selector = Blocking::new(ScriptedSelector::new(vec![SkillId(0); 4]));
    let config = CopilotConfig {
        start_tolerance: 0.05,
        start_timeout_steps: travel,
        ..CopilotConfig::default()
    };
    let mut pilot = Copilot::new(vec![devices], vec![setup], selector, config).unwrap();
    let result = pilot.run_episode(steps, |_, _| None);
    let pair = &result.episode.pairs[0];
    let exec = pair.exec.as_ref().unwrap();
    let commands = pair.hand_command.as_ref().unwrap();
    assert_eq!(result.episode.len(), steps);

    // The executed commands against the demonstrations' measured path (the nearest row of any
    // demo), while the clutch is pushed and held; then the posture at the clutch's end and
    // after the pull, against the demos' last and first rows.
    let rows: Vec<&[f64]> = demos
        .iter()
        .flat_map(|d| d.pairs[0].hand_q.iter_rows())
        .collect();
    let nearest = |c: &[f64]| rows.iter().map(|r| rms(c, r)).fold(f64::INFINITY, f64::min);
    let mut off: Vec<f64> = (travel..travel + push + hold)
        .map(|t| nearest(commands.row(t)))
        .collect();
    off.sort_by(f64::total_cmp);
    let p95 = off[off.len() * 95 / 100];
    let mean_last: Vec<f64> = (0..dof)
        .map(|j| {
            demos
                .iter()
                .map(|d| d.pairs[0].hand_q.row(d.len() - 1)[j])
                .sum::<f64>()
                / 4.0
        })
        .collect();
    let closed = pair.hand_q.row(travel + push + hold - 1);
    let reopened = pair.hand_q.row(steps - 1);
    let max_exec = exec[..travel + push + hold].iter().copied().max().unwrap();
    let closed_command = commands.row(travel + push + hold - 1);
    eprintln!(
        "Wuji copilot on MuJoCo: inner loss {:.3} → {:.3}; index reached {max_exec} of T_max {}; executed commands within {p95:.4} rad RMS (p95) of the demos' path; closed posture {:.4} rad RMS from the demos' last (command {:.4}; the skill travels {:.4}), reopened {:.4} from the start posture; final index {}",
        report.initial_loss,
        report.final_loss,
        spec.t_max,
        rms(closed, &mean_last),
        rms(closed_command, &mean_last),
        rms(&mean_last, &spec.start_posture),
        rms(reopened, &spec.start_posture),
        exec[steps - 1],
    );
    // The clutch's end reaches the skill's last index and the hand the demos' fist; pulled back,
    // the index returns to 0 and the hand to the skill's start posture.
    assert_eq!(max_exec as usize, spec.t_max - 1);
    assert!(
        p95 < 0.06,
        "executed commands {p95} rad RMS off the demos' path"
    );
    let travelled = rms(&mean_last, &spec.start_posture);
    assert!(
        travelled > 0.3,
        "the skill moves the hand {travelled} rad RMS"
    );
    assert!(rms(closed, &mean_last) < 0.15 * travelled);
    assert_eq!(exec[steps - 1], 0);
    assert!(rms(reopened, &spec.start_posture) < 0.15 * travelled);
}
