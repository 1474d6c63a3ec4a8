//! Every task is solvable: the scripted operator's arm path with a hand that closes in
//! proportion to the clutch (a stand-in for the inner policy) succeeds, and a hand that never
//! closes fails.

use nestdex_sim::operator::OperatorStyle;
use nestdex_sim::scene::{closing_command, open_hand};
use nestdex_sim::tasks::{Diagnosis, FailureMode, Judge, TaskInstance, TaskKind};
use nestdex_sim::world::WorldConfig;

/// Runs `kind` with the operator's arm script and a hand command open + clutch · (closed −
/// open), `fraction` per skill.
fn run(kind: TaskKind, seed: u64, fractions: &[f64]) -> (Option<bool>, usize, Diagnosis) {
    let mut task = TaskInstance::new(
        kind,
        seed,
        &OperatorStyle::default(),
        WorldConfig::default(),
    );
    assert!(
        task.scripts.iter().all(|s| s.ik_error < 2e-3),
        "IK: {:?}",
        task.scripts.iter().map(|s| s.ik_error).collect::<Vec<_>>()
    );
    // The leader path is continuous: no joint moves more than the arm guard's 0.05 rad a step.
    for script in &task.scripts {
        for w in script.leader.windows(2) {
            let jump = w[0]
                .iter()
                .zip(&w[1])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                jump < 0.05,
                "{}: a {jump} rad step in the leader path",
                kind.name()
            );
        }
    }
    let mut judge = Judge::new(&task);
    let open = open_hand();
    let mut stage = vec![0usize; kind.pairs()];
    let mut released = vec![false; kind.pairs()];
    for step in 0..kind.max_steps() {
        for k in 0..kind.pairs() {
            let s = &task.scripts[k];
            let i = step.min(s.len() - 1);
            let c = s.clutch[i];
            // A new stage begins after a full release.
            if c < 1e-3 && released[k] {
                stage[k] = (stage[k] + 1).min(fractions.len() - 1);
                released[k] = false;
            }
            if c > 0.5 {
                released[k] = true;
            }
            let closed = closing_command(fractions[stage[k]]);
            let cmd: Vec<f64> = open
                .iter()
                .zip(&closed)
                .map(|(o, z)| o + c * (z - o))
                .collect();
            let p = task.world.pair_mut(k);
            p.arm_command.copy_from_slice(&s.leader[i]);
            p.hand.command.copy_from_slice(&cmd);
        }
        task.world.step();
        if let Some(v) = judge.judge(&task.world) {
            return (Some(v), step, judge.diagnose(&task.world, v));
        }
    }
    let d = judge.diagnose(&task.world, false);
    (None, kind.max_steps(), d)
}

#[test]
fn the_bottle_grasp_succeeds_with_a_firm_hand_and_fails_with_a_weak_one() {
    let (ok, step, d) = run(TaskKind::BottleGrasp, 1, &[0.5]);
    assert_eq!(ok, Some(true), "step {step}");
    assert_eq!(d.failure, None);
    // Held 5.5 s before success, at 100 Hz.
    let held = d.first_hold_s.expect("held");
    assert!(
        (step as f64 / 100.0 - held - 5.5).abs() < 0.011,
        "{held} s, step {step}"
    );
    assert!(d.max_lift_m >= 0.03 && d.peak_force_n > 0.0, "{d:?}");
    // The 10 cm lift takes 1 s of the 5.5 s hold: at least 5 cm up for most of the hold, never
    // longer than the hold itself.
    assert!(d.max_lift_m >= 0.05, "{d:?}");
    assert!(d.up_5cm_s > 4.0 && d.up_5cm_s <= 5.5, "{d:?}");
    let (weak, _, d) = run(TaskKind::BottleGrasp, 1, &[0.15]);
    assert_ne!(weak, Some(true));
    // A weak hand touches the bottle but cannot carry its weight.
    assert_eq!(d.failure, Some(FailureMode::NeverHeld), "{d:?}");
    assert!(d.peak_force_n > 0.5, "{d:?}");
    let (open, _, d) = run(TaskKind::BottleGrasp, 1, &[0.0]);
    assert_ne!(open, Some(true));
    assert_eq!(d.failure, Some(FailureMode::NeverHeld), "{d:?}");
    assert_eq!((d.first_hold_s, d.max_lift_m, d.up_5cm_s), (None, 0.0, 0.0));
}

#[test]
fn failure_modes_round_trip_by_name() {
    for m in FailureMode::ALL {
        assert_eq!(FailureMode::named(m.name()), Some(m));
        assert_eq!(
            serde_json::to_string(&m).unwrap(),
            format!("\"{}\"", m.name())
        );
    }
}

#[test]
fn pick_and_place_puts_the_radish_in_the_target() {
    let (ok, step, d) = run(TaskKind::PickPlace, 2, &[0.5]);
    assert_eq!(ok, Some(true), "step {step}");
    assert_eq!(d.failure, None);
    assert!(d.first_hold_s.is_some(), "{d:?}");
    let (never, _, d) = run(TaskKind::PickPlace, 2, &[0.0]);
    assert_ne!(never, Some(true));
    assert_eq!(d.failure, Some(FailureMode::NeverHeld), "{d:?}");
}

#[test]
fn the_two_stage_task_needs_both_objects_placed() {
    let (ok, step, _) = run(TaskKind::TwoStage, 3, &[0.5, 0.5]);
    assert_eq!(ok, Some(true), "step {step}");
}

#[test]
fn the_three_stage_task_returns_to_the_first_skill_and_needs_all_three_placed() {
    assert_eq!(TaskKind::ThreeStage.skills(), ["grasp", "pinch", "grasp"]);
    let (ok, step, d) = run(TaskKind::ThreeStage, 3, &[0.5, 0.5, 0.5]);
    assert_eq!(ok, Some(true), "step {step} {d:?}");
    // Success waits for the third object: on the same scene and operator the two-stage task
    // (the first two stages) succeeds at least 8 s earlier.
    let (two, two_step, _) = run(TaskKind::TwoStage, 3, &[0.5, 0.5]);
    assert_eq!(two, Some(true));
    assert!(step > two_step + 800, "{step} vs {two_step}");
}

#[test]
fn the_bimanual_lift_needs_both_hands() {
    let (ok, step, _) = run(TaskKind::BimanualLift, 4, &[0.5]);
    assert_eq!(ok, Some(true), "step {step}");
}

#[test]
fn every_tasks_operator_plan_is_reachable_on_forty_scenes() {
    // Each waypoint of the scripted operator's plan is solved by the arm's IK to within 2 mm
    // (an object drawn too close to the robot leaves the palm short of its grasp pose).
    for kind in TaskKind::ALL.into_iter().chain(TaskKind::SELECTION) {
        for seed in 0..40 {
            let task = TaskInstance::new(
                kind,
                seed,
                &OperatorStyle::default(),
                WorldConfig::default(),
            );
            for s in &task.scripts {
                assert!(
                    s.ik_error < 2e-3,
                    "{kind:?} seed {seed}: IK residual {}",
                    s.ik_error
                );
            }
        }
    }
}

#[test]
fn task_names_round_trip() {
    for t in TaskKind::ALL.into_iter().chain(TaskKind::SELECTION) {
        assert_eq!(TaskKind::named(t.name()), Some(t));
    }
    assert_eq!(TaskKind::named("juggle"), None);
}

/// The platform's scene state is each object's drawn position and size scale, after a
/// perturbation: the objects move by its offset and grow by its scale, and the state says so.
#[test]
fn the_scene_state_is_the_drawn_placement() {
    use nestdex_copilot::Platform;
    use nestdex_hardware::DeviceFactory;
    use nestdex_sim::platform::{SCENE_STATE_PER_OBJECT, SimPlatform};
    use nestdex_sim::tasks::ScenePerturbation;
    let state = |p: ScenePerturbation, task: TaskKind| {
        let mut platform = SimPlatform::new(task, 7).with_perturbation(p);
        assert_eq!(platform.scene_state(), None, "no episode drawn yet");
        platform.robot_episode(3).unwrap();
        platform.scene_state().unwrap()
    };
    let plain = state(ScenePerturbation::default(), TaskKind::BottleGrasp);
    assert_eq!(plain.len(), SCENE_STATE_PER_OBJECT);
    // The bottle stands at (0.40, 0.00) ± 1.5 cm, its size within ±5 %.
    assert!(
        (plain[0] - 0.40).abs() <= 0.015 && plain[1].abs() <= 0.015,
        "{plain:?}"
    );
    assert!((plain[3] - 1.0).abs() <= 0.05, "{plain:?}");
    let moved = state(
        ScenePerturbation {
            offset_m: 0.02,
            scale: 1.1,
        },
        TaskKind::BottleGrasp,
    );
    assert!(
        (moved[0] - plain[0] - 0.02).abs() < 1e-12,
        "{moved:?} {plain:?}"
    );
    assert!((moved[1] - plain[1]).abs() < 1e-12);
    assert!(
        (moved[3] / plain[3] - 1.1).abs() < 1e-9,
        "{moved:?} {plain:?}"
    );
    // Every object of a task with several has its four values.
    for task in TaskKind::ALL.into_iter().chain(TaskKind::SELECTION) {
        let mut platform = SimPlatform::new(task, 7);
        platform.robot_episode(0).unwrap();
        let s = platform.scene_state().unwrap();
        assert!(
            !s.is_empty() && s.len().is_multiple_of(SCENE_STATE_PER_OBJECT),
            "{task:?}: {s:?}"
        );
    }
}
