//! A full copilot episode on the stub platform with replay policies: reselection, hesitation,
//! reversal, guard clamps, recording and read-back, and a fault mid-episode.

use crate::common;

use crate::common::{HAND, build, copilot, copilot_with, description, stub_devices};
use nestdex_copilot::{FaultPolicy, FaultSource, Outcome};
use nestdex_core::{ImageView, SelectionService, SkillId};
use nestdex_data::{Dataset, EventKind};
use nestdex_hardware::ErrorKind;

#[test]
fn a_full_episode_with_reversal_and_reselection() {
    let mut pilot = copilot(None);
    let result = pilot.run_episode(115, |step, _| (step == 110).then_some(true));
    assert_eq!(result.outcome, Outcome::Labelled(true));
    let ep = &result.episode;
    assert_eq!(ep.len(), 111);
    let pair = &ep.pairs[0];
    // Reselection at start-up (skill 0) and after the full reversal (skill 1).
    let reselects: Vec<(usize, f64)> = ep
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Reselect)
        .map(|e| (e.step, e.value))
        .collect();
    assert_eq!(reselects.len(), 2, "{reselects:?}");
    assert_eq!(reselects[0], (0, 0.0));
    assert_eq!(reselects[1].1, 1.0);
    // The second reselection happens when the execution index returns to 0 after the release at
    // step 45: the index had reached T_max − 1 = 20, so 20 backward steps later.
    let exec = pair.exec.as_ref().unwrap();
    assert_eq!(exec[reselects[1].0], 0);
    assert!(exec[..45].contains(&20));
    assert_eq!(reselects[1].0, 45 + 19, "index trace {:?}", &exec[40..70]);
    let skill = pair.skill.as_ref().unwrap();
    assert_eq!(skill[10], 0);
    assert_eq!(*skill.last().unwrap(), 1);
    // Hesitation: while the index holds, the raw command repeats (buffer[r], not the measurement).
    let raw = pair.hand_command_raw.as_ref().unwrap();
    let mut holds = 0;
    for t in 1..ep.len() {
        if exec[t] == exec[t - 1] && exec[t] > 0 && skill[t] == skill[t - 1] {
            assert_eq!(raw.row(t), raw.row(t - 1), "step {t}");
            holds += 1;
        }
    }
    assert!(holds > 10, "{holds} hold steps");
    // The guard slowed the jumps towards the start postures, and said so.
    assert!(ep.events.iter().any(|e| e.kind == EventKind::GuardClamp));
    let cmd = pair.hand_command.as_ref().unwrap();
    for t in 1..ep.len() {
        for j in 0..HAND {
            assert!((cmd.row(t)[j] - cmd.row(t - 1)[j]).abs() <= 0.04 + 1e-12);
        }
    }
    // Forward execution of skill 1 waited for the hand to reach its start posture.
    let waits = ep
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Waiting && e.step > reselects[1].0)
        .count();
    assert!(waits >= 1);
    assert_eq!(ep.cameras["wrist0"].len(), 23);
    assert!(result.timing.steps == 111 && result.timing.missed == 0);

    // Written and read back identical.
    let dir = std::env::temp_dir().join(format!("nestdex-copilot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut ds = Dataset::create(&dir, description()).unwrap();
    let i = ds.append(ep).unwrap();
    let back = Dataset::open(&dir).unwrap().episode(i).unwrap();
    assert_eq!(&back, ep);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_fault_mid_episode_leaves_a_complete_marked_episode() {
    // The hand stops answering at its 100th exchange (two per step: read, command); with the
    // strict policy the first timeout ends the episode.
    let mut pilot = build(
        stub_devices(Some(100)),
        common::selector(),
        FaultPolicy::strict(),
    );
    let result = pilot.run_episode(115, |_, _| None);
    let Outcome::Fault(fault) = &result.outcome else {
        panic!("expected a fault, got {:?}", result.outcome)
    };
    let msg = &fault.message;
    assert!(
        msg.contains("hand") && msg.contains("stopped answering"),
        "{msg}"
    );
    assert_eq!(
        (fault.pair, fault.source, fault.kind, fault.step),
        (Some(0), FaultSource::Hand, ErrorKind::Timeout, 50)
    );
    assert!((fault.time - 0.5).abs() < 1e-12);
    let ep = &result.episode;
    assert_eq!(ep.len(), 50);
    assert_eq!(ep.success, Some(false));
    assert!(ep.metadata["fault_reason"].contains("hand"));
    assert_eq!(ep.events.last().unwrap().kind, EventKind::Fault);
    let dir = std::env::temp_dir().join(format!("nestdex-copilot-fault-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut ds = Dataset::create(&dir, description()).unwrap();
    let i = ds.append(ep).unwrap();
    assert_eq!(&Dataset::open(&dir).unwrap().episode(i).unwrap(), ep);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Answers skill 0 after `delay` polls of each request (a slow server behind a background
/// selector), counting requests.
struct Slow {
    delay: usize,
    polls: usize,
    requests: usize,
    pending: bool,
}

impl SelectionService for Slow {
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> nestdex_core::Result<()> {
        assert_eq!((image.width, image.height), (16, 16));
        assert_eq!(descriptions, ["grasp skill", "pinch skill"]);
        self.requests += 1;
        self.polls = 0;
        self.pending = true;
        Ok(())
    }

    fn poll(&mut self) -> nestdex_core::Result<Option<SkillId>> {
        assert!(self.pending, "polled without a request");
        self.polls += 1;
        if self.polls > self.delay {
            self.pending = false;
            Ok(Some(SkillId(0)))
        } else {
            Ok(None)
        }
    }
}

#[test]
fn a_slow_selection_holds_the_hand_while_the_arm_keeps_following() {
    let slow = Slow {
        delay: 30,
        polls: 0,
        requests: 0,
        pending: false,
    };
    let mut pilot = copilot_with(None, slow);
    // 50 steps: the full release at step 45 does not get back to r = 0 before the end.
    let result = pilot.run_episode(50, |_, _| None);
    assert_eq!(result.outcome, Outcome::StepLimit);
    let ep = &result.episode;
    let pair = &ep.pairs[0];
    let exec = pair.exec.as_ref().unwrap();
    // The clutch is squeezed from step 5, but nothing moves forward until the answer (the
    // 31st poll, at step 30) and the hand is at the start posture.
    let first_forward = exec.iter().position(|&r| r > 0).unwrap();
    assert!(first_forward > 30, "moved at step {first_forward}");
    let reselect = ep
        .events
        .iter()
        .find(|e| e.kind == EventKind::Reselect)
        .unwrap();
    assert_eq!((reselect.step, reselect.value), (30, 0.0));
    // Meanwhile the follower arm tracked the leader (0.005 rad per step, within the guard).
    let arm = pair.arm_command.as_ref().unwrap();
    for t in 0..30 {
        assert!((arm.row(t)[0] - 0.005 * t as f64).abs() < 1e-12, "step {t}");
    }
    // One request, polled until it answered.
    assert_eq!((pilot.selector().requests, pilot.selector().polls), (1, 31));
}

#[test]
fn a_fault_sends_the_last_safe_commands() {
    let mut pilot = build(
        stub_devices(Some(100)),
        common::selector(),
        FaultPolicy::strict(),
    );
    let result = pilot.run_episode(115, |_, _| None);
    assert!(matches!(result.outcome, Outcome::Fault(_)));
    let ep = &result.episode;
    let arm_cmd = ep.pairs[0].arm_command.as_ref().unwrap();
    let last = arm_cmd.row(ep.len() - 1);
    // The fault happened in the hand read of step 50, after which the arm was re-sent the last
    // safe command of step 49.
    let arm = &pilot.devices()[0].arm;
    assert_eq!(arm.target(), last);
    assert!(arm.target().iter().all(|v| v.is_finite()));
}

#[test]
fn a_stop_request_ends_the_episode_complete_with_a_stop_event_and_holds() {
    let mut pilot = copilot(None);
    let stop = nestdex_core::StopFlag::new();
    pilot.set_stop(stop.clone());
    // Requested while step 37 is judged (as a signal handler would, between steps).
    let result = pilot.run_episode(115, |step, _| {
        if step == 37 {
            stop.request();
        }
        None
    });
    assert_eq!(result.outcome, Outcome::Interrupted);
    let ep = &result.episode;
    // Steps 0..=37 are complete; the stop event sits on the last one.
    assert_eq!(ep.len(), 38);
    let ev = ep.events.last().unwrap();
    assert_eq!(
        (ev.kind.clone(), ev.step, ev.pair),
        (EventKind::OperatorStop, 37, None)
    );
    assert_eq!(ep.success, None);
    assert_eq!(
        ep.metadata
            .get(nestdex_copilot::META_OUTCOME)
            .map(String::as_str),
        Some("interrupted")
    );
    // The arm was re-sent the last safe command it was given.
    let arm_cmd = ep.pairs[0].arm_command.as_ref().unwrap();
    assert_eq!(pilot.devices()[0].arm.target(), arm_cmd.row(37));
    // Every later episode ends before its first step.
    let again = pilot.run_episode(115, |_, _| None);
    assert_eq!(
        (again.outcome, again.episode.len()),
        (Outcome::Interrupted, 0)
    );
}
