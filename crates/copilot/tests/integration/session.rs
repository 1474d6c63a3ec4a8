//! The copilot stepped one cycle at a time, and device faults met by the fault policy: held
//! timeouts, recovery, disconnects, non-finite readings, stale camera frames.

use crate::common;

use crate::common::{build, description, selector, stub_devices};
use nestdex_copilot::{
    ExternalClock, FaultPolicy, FaultSource, Outcome, PairDevices, StepStatus, fault,
};
use nestdex_data::{Dataset, Episode, EventKind};
use nestdex_hardware::ErrorKind;
use nestdex_hardware::inject::{Injected, InjectionPlan};

fn is_send<T: Send>(_: &T) {}

#[test]
fn stepping_records_what_run_episode_records() {
    let mut whole = common::copilot(None);
    let reference = whole.run_episode(115, |step, _| (step == 100).then_some(true));

    let mut pilot = common::copilot(None);
    is_send(&pilot);
    let (clock, time) = ExternalClock::new();
    pilot.set_clock(clock);
    assert_eq!(pilot.step(), StepStatus::Idle);
    pilot.start_episode(115).unwrap();
    assert!(pilot.start_episode(115).is_err(), "one episode at a time");
    // A caller-driven 100 Hz timer.
    let mut step = 0;
    loop {
        time.set(step as f64 * 0.01);
        match pilot.step() {
            StepStatus::Ran { step: s, held } => {
                assert_eq!((s, held), (step, false));
                if s == 100 {
                    pilot.label(true);
                }
            }
            StepStatus::Ended(o) => {
                assert_eq!(o, Outcome::Labelled(true));
                break;
            }
            StepStatus::Idle => unreachable!(),
        }
        step += 1;
    }
    assert_eq!(pilot.steps_recorded(), 101);
    let result = pilot.finish_episode().unwrap();
    assert!(!pilot.in_episode());
    assert_eq!(result.outcome, reference.outcome);
    assert_eq!(result.episode, reference.episode);
}

#[test]
fn finishing_a_running_episode_ends_it_interrupted_and_holds() {
    let mut pilot = common::copilot(None);
    pilot.start_episode(115).unwrap();
    for _ in 0..20 {
        assert!(matches!(pilot.step(), StepStatus::Ran { .. }));
    }
    let r = pilot.finish_episode().unwrap();
    assert_eq!((r.outcome, r.episode.len()), (Outcome::Interrupted, 20));
    let cmd = r.episode.pairs[0].arm_command.as_ref().unwrap();
    assert_eq!(pilot.devices()[0].arm.target(), cmd.row(19));
    assert!(pilot.finish_episode().is_none());
}

fn count(ep: &Episode, name: &str) -> usize {
    ep.events
        .iter()
        .filter(|e| e.kind == EventKind::Other(name.into()))
        .count()
}

#[test]
fn a_lasting_timeout_is_held_five_cycles_then_ends_the_episode() {
    // The hand stops answering at exchange 100 (the read of step 50) for good.
    let mut pilot = build(stub_devices(Some(100)), selector(), FaultPolicy::default());
    let result = pilot.run_episode(115, |_, _| None);
    let Outcome::Fault(f) = &result.outcome else {
        panic!("{:?}", result.outcome)
    };
    // Steps 50–54 were held (every pair re-sent its last safe commands), the sixth timeout in
    // a row at step 55 ended it.
    assert_eq!(
        (f.source, f.kind, f.step, f.pair),
        (FaultSource::Hand, ErrorKind::Timeout, 55, Some(0))
    );
    let ep = &result.episode;
    assert_eq!(ep.len(), 55);
    assert_eq!(count(ep, fault::events::HELD), 5);
    assert_eq!(count(ep, fault::events::RECOVERED), 0);
    assert_eq!(ep.metadata["faults.timeout"], "6");
    assert_eq!(ep.metadata["faults.held_cycles"], "5");
    assert!(ep.metadata["fault_reason"].contains("stopped answering"));
    // Held rows repeat the last full step's commands and readings.
    let cmd = ep.pairs[0].hand_command.as_ref().unwrap();
    let q = &ep.pairs[0].hand_q;
    for t in 50..55 {
        assert_eq!(cmd.row(t), cmd.row(49));
        assert_eq!(q.row(t), q.row(49));
    }
    // The time axis stays the control clock's.
    assert!((ep.time[54] - 0.54).abs() < 1e-12);
    let arm = ep.pairs[0].arm_command.as_ref().unwrap();
    assert_eq!(pilot.devices()[0].arm.target(), arm.row(54));
}

use nestdex_hardware::stub::{LagServo, ScriptedClutch, ScriptedLeader, StubCamera};

/// The stub pair, every device with faults injected.
type FaultyPair = PairDevices<
    Injected<ScriptedLeader>,
    Injected<ScriptedClutch>,
    Injected<LagServo>,
    Injected<LagServo>,
    Injected<StubCamera>,
>;

/// The stub pair with every device wrapped in the same injection plan (seeded per device).
fn injected(plan: &InjectionPlan, seed: u64) -> FaultyPair {
    let d = stub_devices(None);
    PairDevices {
        leader: Injected::new(d.leader, plan.clone(), seed),
        clutch: Injected::new(d.clutch, plan.clone(), seed + 1),
        arm: Injected::new(d.arm, plan.clone(), seed + 2),
        hand: Injected::new(d.hand, plan.clone(), seed + 3),
        camera: Injected::new(d.camera, plan.clone(), seed + 4),
    }
}

#[test]
fn transient_timeouts_on_every_device_are_survived_and_recorded() {
    let plan = InjectionPlan {
        timeout: 0.02,
        ..InjectionPlan::default()
    };
    let mut injected_total = 0;
    let mut held_total = 0;
    for seed in 0..8 {
        let mut pilot = build(
            injected(&plan, 10 * seed),
            selector(),
            FaultPolicy::default(),
        );
        let result = pilot.run_episode(115, |step, _| (step == 110).then_some(true));
        assert_eq!(result.outcome, Outcome::Labelled(true), "seed {seed}");
        let ep = &result.episode;
        assert_eq!(ep.len(), 111);
        let d = &pilot.devices()[0];
        let injected: u64 = [
            d.leader.counts().timeouts,
            d.clutch.counts().timeouts,
            d.arm.counts().timeouts,
            d.hand.counts().timeouts,
            d.camera.counts().timeouts,
        ]
        .iter()
        .sum();
        let met: usize = ep
            .metadata
            .get("faults.timeout")
            .map_or(0, |v| v.parse().unwrap());
        // Every injected timeout was met and counted, except those of the best-effort hold
        // commands re-sent in held cycles (not answered, not counted as new faults).
        assert!(met as u64 <= injected, "seed {seed}: {met} > {injected}");
        let held: usize = ep
            .metadata
            .get("faults.held_cycles")
            .map_or(0, |v| v.parse().unwrap());
        assert_eq!(count(ep, fault::events::HELD), held, "seed {seed}");
        let recovered: usize = ep
            .metadata
            .get("faults.recoveries")
            .map_or(0, |v| v.parse().unwrap());
        assert_eq!(count(ep, fault::events::RECOVERED), recovered);
        injected_total += injected;
        held_total += held;
        // Every command the episode sent is finite.
        for s in [
            ep.pairs[0].hand_command.as_ref().unwrap(),
            ep.pairs[0].arm_command.as_ref().unwrap(),
        ] {
            assert!(s.as_slice().iter().all(|v| v.is_finite()));
        }
    }
    assert!(injected_total > 40, "{injected_total} timeouts injected");
    assert!(held_total > 20, "{held_total} cycles held");
}

#[test]
fn a_disconnect_ends_the_episode_within_the_cycle_with_last_safe_commands() {
    let plan = InjectionPlan::default();
    let mut devices = injected(&plan, 0);
    // The arm's exchanges are read + command per step: exchange 80 is step 40's read.
    devices.arm = Injected::new(
        stub_devices(None).arm,
        InjectionPlan {
            disconnect_at: Some(80),
            ..InjectionPlan::default()
        },
        0,
    );
    let mut pilot = build(devices, selector(), FaultPolicy::default());
    let result = pilot.run_episode(115, |_, _| None);
    let Outcome::Fault(f) = &result.outcome else {
        panic!("{:?}", result.outcome)
    };
    assert_eq!(
        (f.source, f.kind, f.step),
        (FaultSource::Arm, ErrorKind::Disconnected, 40)
    );
    let ep = &result.episode;
    assert_eq!(ep.len(), 40);
    assert_eq!(ep.events.last().unwrap().kind, EventKind::Fault);
    // The hand was re-sent its last safe command; the episode reads back whole.
    let hand = ep.pairs[0].hand_command.as_ref().unwrap();
    assert_eq!(pilot.devices()[0].hand.inner().target(), hand.row(39));
    let dir = std::env::temp_dir().join(format!("nestdex-session-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut ds = Dataset::create(&dir, description()).unwrap();
    let i = ds.append(ep).unwrap();
    assert_eq!(&Dataset::open(&dir).unwrap().episode(i).unwrap(), ep);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_non_finite_reading_never_reaches_a_command_or_the_recording() {
    let plan = InjectionPlan {
        nan: 0.02,
        ..InjectionPlan::default()
    };
    for seed in 0..6 {
        let mut pilot = build(
            injected(&plan, 100 + seed),
            selector(),
            FaultPolicy::default(),
        );
        let result = pilot.run_episode(115, |step, _| (step == 110).then_some(true));
        assert_eq!(result.outcome, Outcome::Labelled(true), "seed {seed}");
        let ep = &result.episode;
        let p = &ep.pairs[0];
        for s in [
            Some(&p.hand_q),
            Some(&p.hand_effort),
            p.hand_command.as_ref(),
            p.hand_command_raw.as_ref(),
            p.arm_q.as_ref(),
            p.arm_command.as_ref(),
        ]
        .into_iter()
        .flatten()
        {
            assert!(s.as_slice().iter().all(|v| v.is_finite()), "seed {seed}");
        }
        assert!(p.clutch.as_ref().unwrap().iter().all(|v| v.is_finite()));
        let d = &pilot.devices()[0];
        let poisoned = d.leader.counts().nans
            + d.clutch.counts().nans
            + d.arm.counts().nans
            + d.hand.counts().nans;
        let met: u64 = ep
            .metadata
            .get("faults.invalid_reading")
            .map_or(0, |v| v.parse().unwrap());
        // One poisoned reading holds the cycle; the others of that cycle are not read.
        assert!(
            met > 0 && met <= poisoned,
            "seed {seed}: {met} of {poisoned}"
        );
        assert!(d.hand.inner().target().iter().all(|v| v.is_finite()));
        assert!(d.arm.inner().target().iter().all(|v| v.is_finite()));
    }
}

#[test]
fn camera_timeouts_reuse_the_previous_frame() {
    let mut devices = injected(&InjectionPlan::default(), 0);
    // Every camera read times out.
    devices.camera = Injected::new(
        stub_devices(None).camera,
        InjectionPlan {
            timeout: 1.0,
            ..InjectionPlan::default()
        },
        0,
    );
    let mut pilot = build(devices, selector(), FaultPolicy::default());
    let result = pilot.run_episode(115, |_, _| None);
    let Outcome::Fault(f) = &result.outcome else {
        panic!("{:?}", result.outcome)
    };
    assert_eq!(
        (f.source, f.kind),
        (FaultSource::Camera, ErrorKind::Timeout)
    );
    let ep = &result.episode;
    // Three misses in a row are tolerated (with no frame yet there is nothing to reuse, so the
    // selection waits), the fourth — the selection read of step 2 — ends the episode.
    assert_eq!(count(ep, fault::events::FRAME_REUSED), 3);
    assert_eq!(ep.metadata["faults.timeout"], "4");
    assert_eq!(ep.metadata["faults.reused_frames"], "0");
    assert_eq!((f.step, ep.len()), (2, 2));
    assert!(ep.cameras.get("wrist0").is_none_or(|c| c.is_empty()));
}
