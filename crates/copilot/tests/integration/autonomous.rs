//! The autonomous runner on the stub platform with a hand-written policy whose output is a
//! known function of its observation, so the state layout, the images, the ensembling, the
//! decode and the guards can be checked step by step.

use nestdex_copilot::{AutoSetup, Autonomous, AutonomousConfig, FaultPolicy, Outcome, RobotPair};
use nestdex_core::{
    ActionChunk, ActionCodec, ChunkPolicy, Error, IdentityCodec, Observation, Result,
};
use nestdex_data::EventKind;
use nestdex_ensemble::{FirstAction, TemporalEnsembler};
use nestdex_hardware::inject::{Injected, InjectionPlan};
use nestdex_hardware::stub::{LagServo, StubCamera};
use nestdex_hardware::{CommandGuard, GuardConfig};

const ARM: usize = 3;
const HAND: usize = 4;

/// Every row: arm command = measured arm q + 0.01 (+ 0.001 per row); hand action = the mean
/// image intensity / 255 (one latent) — or NaN from call `nan_at` on.
struct Probe {
    horizon: usize,
    calls: usize,
    nan_at: Option<usize>,
    latent: usize,
}

impl ChunkPolicy for Probe {
    fn horizon(&self) -> usize {
        self.horizon
    }
    fn action_dim(&self) -> usize {
        ARM + self.latent
    }
    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        let state = obs.history.latest().unwrap();
        // Layout: arm q, arm effort, hand q, hand effort.
        assert_eq!(state.len(), 2 * (ARM + HAND));
        assert_eq!(obs.images.len(), 1);
        let img = &obs.images[0];
        let mean = img.rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / img.rgb.len() as f64;
        let nan = self.nan_at.is_some_and(|n| self.calls >= n);
        self.calls += 1;
        for i in 0..self.horizon {
            let row = out.row_mut(i);
            for j in 0..ARM {
                row[j] = state[j] + 0.01 + 0.001 * i as f64;
            }
            for v in &mut row[ARM..] {
                *v = if nan { f64::NAN } else { mean / 255.0 };
            }
        }
        Ok(())
    }
}

/// One latent → every hand joint (a 1-D "H-VAE").
struct Spread;

impl ActionCodec for Spread {
    fn command_dim(&self) -> usize {
        HAND
    }
    fn latent_dim(&self) -> usize {
        1
    }
    fn encode(&self, command: &[f64], latent: &mut [f64]) -> Result<()> {
        latent[0] = command.iter().sum::<f64>() / HAND as f64;
        Ok(())
    }
    fn decode(&self, latent: &[f64], command: &mut [f64]) -> Result<()> {
        command.fill(latent[0]);
        Ok(())
    }
}

fn pair() -> RobotPair<LagServo, LagServo, StubCamera> {
    RobotPair {
        arm: LagServo::new("arm", vec![0.0; ARM], vec![(-1.0, 1.0); ARM], 1.0),
        hand: LagServo::new("hand", vec![0.0; HAND], vec![(0.0, 1.5); HAND], 1.0),
        camera: StubCamera::new(8, 8),
    }
}

fn setup<D>(codec: D, max_step: f64) -> AutoSetup<D> {
    AutoSetup {
        codec,
        arm_guard: CommandGuard::new(
            GuardConfig::from_limits(&[(-1.0, 1.0); ARM], max_step),
            &[0.0; ARM],
        )
        .unwrap(),
        hand_guard: CommandGuard::new(
            GuardConfig::from_limits(&[(0.0, 1.5); HAND], max_step),
            &[0.0; HAND],
        )
        .unwrap(),
    }
}

#[test]
fn the_policy_sees_its_state_and_image_and_the_decoded_commands_reach_the_devices() {
    let probe = Probe {
        horizon: 4,
        calls: 0,
        nan_at: None,
        latent: 1,
    };
    let mut auto = Autonomous::new(
        vec![pair()],
        vec![setup(Spread, 1.0)],
        probe,
        FirstAction::new(4, ARM + 1).unwrap(),
        AutonomousConfig::default(),
    )
    .unwrap();
    let result = auto.run_episode(30, |step, _| (step == 24).then_some(true));
    assert_eq!(result.outcome, Outcome::Labelled(true));
    let ep = &result.episode;
    assert_eq!(ep.len(), 25);
    let p = &ep.pairs[0];
    let (arm_q, arm_raw, arm_cmd) = (
        p.arm_q.as_ref().unwrap(),
        p.arm_command_raw.as_ref().unwrap(),
        p.arm_command.as_ref().unwrap(),
    );
    // The servo tracks exactly (alpha = 1), so the arm climbs 0.01 per step from 0.
    for t in 0..25 {
        for j in 0..ARM {
            assert!((arm_raw.row(t)[j] - (arm_q.row(t)[j] + 0.01)).abs() < 1e-12);
            assert!((arm_q.row(t)[j] - 0.01 * t as f64).abs() < 1e-9, "t {t}");
        }
        assert_eq!(arm_raw.row(t), arm_cmd.row(t));
    }
    // The stub image is mostly background 40 with a 3-column bar of 250: mean known exactly.
    let mean = (5.0 * 40.0 + 3.0 * 250.0) / 8.0 / 255.0;
    let hand_raw = p.hand_command_raw.as_ref().unwrap();
    for t in 0..25 {
        assert!(hand_raw.row(t).iter().all(|v| (v - mean).abs() < 1e-12));
    }
    // Frames every 5 steps; no assisted columns.
    assert_eq!(ep.cameras["wrist0"].len(), 5);
    assert!(p.clutch.is_none() && p.exec.is_none());
    assert_eq!(auto.policy().calls, 25);
}

#[test]
fn temporal_ensembling_averages_overlapping_chunks() {
    // A nearly frozen arm servo; every chunk made at step s predicts row i = q_s + 0.01 +
    // 0.001 i; at step t the rows in play are i = t − s for s ≤ t, and Eq. 2 weights them.
    let mut devices = pair();
    devices.arm = LagServo::new("arm", vec![0.0; ARM], vec![(-1.0, 1.0); ARM], 0.0);
    let probe = Probe {
        horizon: 4,
        calls: 0,
        nan_at: None,
        latent: HAND,
    };
    let m = 0.5;
    let mut auto = Autonomous::new(
        vec![devices],
        vec![setup(IdentityCodec::new(HAND), 1.0)],
        probe,
        TemporalEnsembler::new(4, ARM + HAND, m).unwrap(),
        AutonomousConfig::default(),
    )
    .unwrap();
    let result = auto.run_episode(8, |_, _| None);
    let p = &result.episode.pairs[0];
    let (raw, q) = (p.arm_command_raw.clone().unwrap(), p.arm_q.clone().unwrap());
    for t in 0..8usize {
        // Predictions for step t come from chunks made at s = t−3 … t (s ≥ 0), row t − s, each
        // from the state measured at s; oldest first, w_i = exp(−m i) (Eq. 2).
        let (mut num, mut den) = (0.0, 0.0);
        for (i, s) in (t.saturating_sub(3)..=t).enumerate() {
            let w = (-m * i as f64).exp();
            num += w * (q.row(s)[0] + 0.01 + 0.001 * (t - s) as f64);
            den += w;
        }
        assert!((raw.row(t)[0] - num / den).abs() < 1e-12, "t {t}");
    }
    // The first-action answer would differ from the ensembled one by the row offsets.
    assert!((raw.row(5)[0] - (q.row(5)[0] + 0.01)).abs() > 1e-4);
}

#[test]
fn a_non_finite_policy_output_never_reaches_a_device() {
    let probe = Probe {
        horizon: 2,
        calls: 0,
        nan_at: Some(5),
        latent: 1,
    };
    let mut auto = Autonomous::new(
        vec![pair()],
        vec![setup(Spread, 0.05)],
        probe,
        FirstAction::new(2, ARM + 1).unwrap(),
        AutonomousConfig::default(),
    )
    .unwrap();
    let result = auto.run_episode(20, |_, _| None);
    // Either the policy chain rejects the chunk (a fault), or the guard replaces it; the hand
    // must only ever have been commanded finite values.
    let hand = &auto.devices()[0].hand;
    assert!(hand.target().iter().all(|v| v.is_finite()));
    let ep = &result.episode;
    let cmd = ep.pairs[0].hand_command.as_ref().unwrap();
    assert!(cmd.as_slice().iter().all(|v| v.is_finite()));
    match &result.outcome {
        Outcome::Fault(f) => {
            let msg = &f.message;
            assert!(
                msg.contains("outer policy") || msg.contains("ensembler"),
                "{msg}"
            );
            assert_eq!(ep.len(), 5);
            assert_eq!(ep.events.last().unwrap().kind, EventKind::Fault);
        }
        other => {
            assert_eq!(*other, Outcome::StepLimit);
            assert!(ep.events.iter().any(|e| e.kind == EventKind::GuardClamp));
        }
    }
}

#[test]
fn mismatched_dimensions_are_named() {
    let probe = Probe {
        horizon: 2,
        calls: 0,
        nan_at: None,
        latent: 2,
    };
    let err = Autonomous::new(
        vec![pair()],
        vec![setup(Spread, 0.05)],
        probe,
        FirstAction::new(2, ARM + 2).unwrap(),
        AutonomousConfig::default(),
    )
    .err()
    .unwrap();
    assert!(matches!(err, Error::Config(_)));
    let msg = err.to_string();
    assert!(msg.contains("4-D") && msg.contains("5-D"), "{msg}");
}

fn injected_pair(
    plan: &InjectionPlan,
    seed: u64,
) -> RobotPair<Injected<LagServo>, Injected<LagServo>, Injected<StubCamera>> {
    let d = pair();
    RobotPair {
        arm: Injected::new(d.arm, plan.clone(), seed),
        hand: Injected::new(d.hand, plan.clone(), seed + 1),
        camera: Injected::new(d.camera, plan.clone(), seed + 2),
    }
}

fn faulty_runner(
    plan: &InjectionPlan,
    seed: u64,
    faults: FaultPolicy,
) -> Autonomous<
    Injected<LagServo>,
    Injected<LagServo>,
    Injected<StubCamera>,
    Probe,
    FirstAction,
    Spread,
> {
    let probe = Probe {
        horizon: 4,
        calls: 0,
        nan_at: None,
        latent: 1,
    };
    Autonomous::new(
        vec![injected_pair(plan, seed)],
        vec![setup(Spread, 0.05)],
        probe,
        FirstAction::new(4, ARM + 1).unwrap(),
        AutonomousConfig {
            faults,
            ..AutonomousConfig::default()
        },
    )
    .unwrap()
}

#[test]
fn transient_device_faults_hold_the_robot_and_the_rollout_goes_on() {
    // 3 % timeouts and 1 % NaN readings on every device exchange, over 6 seeded 120-step
    // rollouts: each runs to its step limit, every held cycle is recorded with a hold event and
    // counted, no non-finite value is recorded or sent, and the arm still climbs.
    let plan = InjectionPlan {
        timeout: 0.03,
        nan: 0.01,
        ..InjectionPlan::default()
    };
    let mut held_total = 0;
    for seed in 0..6 {
        let mut auto = faulty_runner(&plan, 10 * seed, FaultPolicy::default());
        let result = auto.run_episode(120, |_, _| None);
        assert_eq!(result.outcome, Outcome::StepLimit, "seed {seed}");
        let ep = &result.episode;
        assert_eq!(ep.len(), 120);
        let held: usize = ep.metadata["faults.held_cycles"].parse().unwrap();
        let hold_events = ep
            .events
            .iter()
            .filter(|e| matches!(&e.kind, EventKind::Other(n) if n == "fault_hold"))
            .count();
        assert!(
            held > 0 && hold_events >= held,
            "{held} held, {hold_events} events"
        );
        held_total += held;
        let p = &ep.pairs[0];
        for s in [
            p.arm_q.as_ref().unwrap(),
            p.arm_command.as_ref().unwrap(),
            p.hand_command.as_ref().unwrap(),
            &p.hand_q,
        ] {
            assert!(s.as_slice().iter().all(|v| v.is_finite()));
        }
        let d = &auto.devices()[0];
        assert!(d.arm.inner().target().iter().all(|v| v.is_finite()));
        assert!(d.hand.inner().target().iter().all(|v| v.is_finite()));
        // 0.01 rad per non-held step: well past a third of the fault-free climb of 1.19 rad.
        let q = p.arm_q.as_ref().unwrap();
        assert!(q.row(119)[0] > 0.4, "arm at {}", q.row(119)[0]);
    }
    assert!(held_total > 6);

    // The same faults under the strict policy end the first rollout at its first fault.
    let mut strict = faulty_runner(&plan, 0, FaultPolicy::strict());
    let result = strict.run_episode(120, |_, _| None);
    assert!(
        matches!(result.outcome, Outcome::Fault(_)),
        "{:?}",
        result.outcome
    );
    assert!(result.episode.len() < 120);
}

#[test]
fn a_disconnect_ends_the_rollout_at_its_step_with_the_last_safe_commands_sent() {
    let plan = InjectionPlan {
        disconnect_at: Some(40),
        ..InjectionPlan::default()
    };
    let mut auto = faulty_runner(&InjectionPlan::default(), 0, FaultPolicy::default());
    auto.devices_mut()[0].hand = Injected::new(pair().hand, plan, 0);
    let result = auto.run_episode(120, |_, _| None);
    let Outcome::Fault(f) = &result.outcome else {
        panic!("{:?}", result.outcome);
    };
    assert_eq!(f.kind, nestdex_hardware::ErrorKind::Disconnected);
    assert!(f.message.contains("hand"), "{}", f.message);
    // The hand's 41st exchange (step 20's command: a read and a command per step) failed.
    let ep = &result.episode;
    assert_eq!(ep.len(), 20);
    let last = ep.pairs[0].arm_command.as_ref().unwrap().row(19).to_vec();
    assert_eq!(auto.devices()[0].arm.inner().target(), &last[..]);
}
