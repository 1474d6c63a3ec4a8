//! The copilot-assisted teleoperation loop.

use nestdex_clutch::{ClutchExecutor, Event};
use nestdex_core::{
    ChunkPolicy, Ensembler, ImageView, JointState, LeaderFollowerMap, SelectionService,
};
use nestdex_data::{Event as Recorded, EventKind};
use nestdex_hardware::{
    Camera, Clutch, CommandGuard, DexterousHand, FollowerArm, Frame, LeaderArm,
};
use serde::{Deserialize, Serialize};

use crate::record::{self, Clock, EpisodeResult, Outcome, Recorder, fault, record_guard};

/// The devices of one arm–hand pair.
pub struct PairDevices<L, C, A, H, K> {
    /// The operator's leader arm.
    pub leader: L,
    /// The leader's clutch.
    pub clutch: C,
    /// The follower arm.
    pub arm: A,
    /// The follower hand.
    pub hand: H,
    /// The wrist camera.
    pub camera: K,
}

/// Settings of one pair.
pub struct PairSetup<P, E> {
    /// The clutch executor with the pair's inner policies.
    pub executor: ClutchExecutor<P, E>,
    /// Leader → follower arm map.
    pub arm_map: LeaderFollowerMap,
    /// The arm's guard.
    pub arm_guard: CommandGuard,
    /// The hand's guard.
    pub hand_guard: CommandGuard,
}

/// Loop settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CopilotConfig {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Record a camera frame every this many steps (5 at 100 Hz gives 20 Hz).
    pub camera_every: usize,
    /// After a reselection, forward execution waits until every hand joint is within this
    /// distance (rad) of the new start posture.
    pub start_tolerance: f64,
    /// … or at most this many steps.
    pub start_timeout_steps: usize,
    /// Pace the loop in real time (sleep to each period's start). Off for simulation, on for a
    /// real robot.
    #[serde(default)]
    pub realtime: bool,
}

impl Default for CopilotConfig {
    fn default() -> Self {
        CopilotConfig {
            rate_hz: 100.0,
            camera_every: 5,
            start_tolerance: 0.02,
            start_timeout_steps: 200,
            realtime: false,
        }
    }
}

/// The copilot loop over `pairs` with one skill-selection service.
///
/// Selection is non-blocking ([`SelectionService`]): while a pair's request is pending its
/// executor holds at r = 0 (forward execution is disabled) and the loop keeps running — the
/// follower arm still follows the leader. With two pairs reversing at once, requests are
/// served one after the other in pair order.
pub struct Copilot<L, C, A, H, K, P, E, S> {
    devices: Vec<PairDevices<L, C, A, H, K>>,
    setups: Vec<PairSetup<P, E>>,
    selector: S,
    stop: Option<nestdex_core::StopFlag>,
    config: CopilotConfig,
}

/// Per-pair loop state of one episode.
struct PairState {
    hand: JointState,
    arm: JointState,
    leader_q: Vec<f64>,
    arm_raw: Vec<f64>,
    arm_safe: Vec<f64>,
    hand_safe: Vec<f64>,
    last_event: Option<Event>,
    /// Step at which the start-posture gate opened, while it is closed.
    gate_since: Option<usize>,
    /// A selection is needed (after a reselect event) and not yet answered.
    needs_selection: bool,
}

impl<L, C, A, H, K, P, E, S> Copilot<L, C, A, H, K, P, E, S>
where
    L: LeaderArm,
    C: Clutch,
    A: FollowerArm,
    H: DexterousHand,
    K: Camera,
    P: ChunkPolicy,
    E: Ensembler,
    S: SelectionService,
{
    /// A copilot over matching lists of devices and setups.
    pub fn new(
        devices: Vec<PairDevices<L, C, A, H, K>>,
        setups: Vec<PairSetup<P, E>>,
        selector: S,
        config: CopilotConfig,
    ) -> nestdex_core::Result<Self> {
        if devices.is_empty() || devices.len() != setups.len() {
            return Err(nestdex_core::Error::Config(format!(
                "copilot: {} device pairs for {} setups (need the same non-zero count)",
                devices.len(),
                setups.len()
            )));
        }
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0) {
            return Err(nestdex_core::Error::Config(format!(
                "copilot: control rate must be positive, got {} Hz",
                config.rate_hz
            )));
        }
        for (k, (d, s)) in devices.iter().zip(&setups).enumerate() {
            if d.hand.dof() != s.executor.dof()
                || d.arm.dof() != s.arm_map.len()
                || d.leader.dof() != s.arm_map.len()
                || s.hand_guard.config().lower.len() != d.hand.dof()
                || s.arm_guard.config().lower.len() != d.arm.dof()
            {
                return Err(nestdex_core::Error::Config(format!(
                    "copilot pair {k}: hand has {} joints for a {}-joint executor and a {}-joint guard, arm {} and leader {} for a {}-joint map and a {}-joint guard",
                    d.hand.dof(),
                    s.executor.dof(),
                    s.hand_guard.config().lower.len(),
                    d.arm.dof(),
                    d.leader.dof(),
                    s.arm_map.len(),
                    s.arm_guard.config().lower.len(),
                )));
            }
        }
        Ok(Copilot {
            stop: None,
            devices,
            setups,
            selector,
            config,
        })
    }

    /// The pairs' setups (executors, guards).
    pub fn setups(&self) -> &[PairSetup<P, E>] {
        &self.setups
    }

    /// The devices.
    pub fn devices(&self) -> &[PairDevices<L, C, A, H, K>] {
        &self.devices
    }

    /// The devices, mutably (to reset a simulated scene between episodes).
    pub fn devices_mut(&mut self) -> &mut [PairDevices<L, C, A, H, K>] {
        &mut self.devices
    }

    /// The setups, mutably (to reset executors and guards between episodes).
    pub fn setups_mut(&mut self) -> &mut [PairSetup<P, E>] {
        &mut self.setups
    }

    /// The skill-selection service.
    pub fn selector(&self) -> &S {
        &self.selector
    }

    /// The loop settings.
    pub fn config(&self) -> &CopilotConfig {
        &self.config
    }

    /// Watches `flag`: once it is requested, the running episode ends before its next step —
    /// every pair is sent its guards' last safe commands, a stop event is recorded and the
    /// outcome is [`Outcome::Interrupted`](crate::Outcome::Interrupted) — and every later episode ends at
    /// once.
    pub fn set_stop(&mut self, flag: nestdex_core::StopFlag) {
        self.stop = Some(flag);
    }

    /// Sends every pair its guards' last safe commands (best effort: errors are ignored, the
    /// episode is already ending on a fault).
    fn hold_last_safe(&mut self) {
        for (dev, setup) in self.devices.iter_mut().zip(&self.setups) {
            let _ = dev.arm.command(setup.arm_guard.last_safe());
            let _ = dev.hand.command(setup.hand_guard.last_safe());
        }
    }

    /// Runs one episode of at most `max_steps` steps. `label(step)` may end it with a success
    /// label (Some(true/false)); it is asked after every step.
    ///
    /// On a fault every pair is sent its last safe commands, the episode is marked (a fault
    /// event and the `fault_reason` metadata) and returned complete up to the last full step.
    pub fn run_episode(
        &mut self,
        max_steps: usize,
        mut label: impl FnMut(usize, &Self) -> Option<bool>,
    ) -> EpisodeResult {
        let n = self.devices.len();
        let mut rec: Vec<Recorder> = self
            .devices
            .iter()
            .map(|d| Recorder::new(d.hand.dof(), d.arm.dof(), d.camera.size(), true))
            .collect();
        let mut pairs: Vec<PairState> = self
            .devices
            .iter()
            .zip(&self.setups)
            .map(|(d, s)| PairState {
                hand: JointState::zeros(d.hand.dof()),
                arm: JointState::zeros(d.arm.dof()),
                leader_q: vec![0.0; d.leader.dof()],
                arm_raw: vec![0.0; d.arm.dof()],
                arm_safe: s.arm_guard.last_safe().to_vec(),
                hand_safe: s.hand_guard.last_safe().to_vec(),
                last_event: None,
                gate_since: None,
                needs_selection: false,
            })
            .collect();
        let mut events: Vec<Recorded> = Vec::new();
        let mut time = Vec::new();
        let mut clock = Clock::new(self.config.rate_hz, self.config.realtime);
        let mut frame = Frame {
            width: 0,
            height: 0,
            rgb: Vec::new(),
            timestamp: 0.0,
        };
        // The pair whose selection request is in flight.
        let mut serving: Option<usize> = None;
        let mut outcome = Outcome::StepLimit;
        let descriptions: Vec<String> = self.setups[0]
            .executor
            .specs()
            .map(|s| s.description.clone())
            .collect();
        'steps: for step in 0..max_steps {
            if self.stop.as_ref().is_some_and(|f| f.is_requested()) {
                outcome = record::interrupted(step, &mut events);
                break 'steps;
            }
            clock.begin(step);
            for k in 0..n {
                let dev = &mut self.devices[k];
                let setup = &mut self.setups[k];
                let ps = &mut pairs[k];
                // 1. Sense.
                if let Err(e) = dev.leader.read_positions(&mut ps.leader_q) {
                    outcome = fault(step, k, format!("pair {k} leader arm: {e}"), &mut events);
                    break 'steps;
                }
                let clutch = match dev.clutch.read() {
                    Ok(c) => c,
                    Err(e) => {
                        outcome = fault(step, k, format!("pair {k} clutch: {e}"), &mut events);
                        break 'steps;
                    }
                };
                if let Err(e) = dev.hand.read_state(&mut ps.hand) {
                    outcome = fault(step, k, format!("pair {k} hand: {e}"), &mut events);
                    break 'steps;
                }
                if let Err(e) = dev.arm.read_state(&mut ps.arm) {
                    outcome = fault(step, k, format!("pair {k} arm: {e}"), &mut events);
                    break 'steps;
                }
                let need_frame = step.is_multiple_of(self.config.camera_every.max(1));
                // 2. Arm: leader → follower → guard.
                if let Err(e) = setup.arm_map.apply(&ps.leader_q, &mut ps.arm_raw) {
                    outcome = fault(step, k, format!("pair {k} leader map: {e}"), &mut events);
                    break 'steps;
                }
                let arm_report = match setup.arm_guard.apply(&ps.arm_raw, &mut ps.arm_safe) {
                    Ok(r) => r,
                    Err(e) => {
                        outcome = fault(step, k, format!("pair {k} arm guard: {e}"), &mut events);
                        break 'steps;
                    }
                };
                // 3. Hand: clutch executor.
                let hs = &ps.hand;
                let (mut event, mut index, mut raw) =
                    match setup.executor.step(clutch, &hs.q, &hs.effort) {
                        Ok(s) => (s.event, s.index, s.command.to_vec()),
                        Err(e) => {
                            outcome = fault(
                                step,
                                k,
                                format!("pair {k} clutch executor: {e}"),
                                &mut events,
                            );
                            break 'steps;
                        }
                    };
                if event == Event::Reselect {
                    // Hold at r = 0 until the selector has answered.
                    ps.needs_selection = true;
                    setup.executor.set_forward_enabled(false);
                }
                let mut have_frame = false;
                if ps.needs_selection && serving.is_none() {
                    if let Err(e) = dev.camera.read_frame(&mut frame) {
                        outcome = fault(step, k, format!("pair {k} camera: {e}"), &mut events);
                        break 'steps;
                    }
                    have_frame = true;
                    let descs: Vec<&str> = descriptions.iter().map(String::as_str).collect();
                    let started = ImageView::new(frame.width, frame.height, &frame.rgb)
                        .and_then(|img| self.selector.begin(&img, &descs));
                    if let Err(e) = started {
                        let msg = format!("pair {k} skill selection: {e}");
                        outcome = fault(step, k, msg, &mut events);
                        break 'steps;
                    }
                    serving = Some(k);
                }
                if serving == Some(k) {
                    match self.selector.poll().and_then(|c| {
                        c.map(|id| setup.executor.select(id).map(|_| id))
                            .transpose()
                    }) {
                        Ok(None) => {}
                        Ok(Some(id)) => {
                            events.push(Recorded {
                                step,
                                pair: Some(k),
                                kind: EventKind::Reselect,
                                value: id.0 as f64,
                            });
                            serving = None;
                            ps.needs_selection = false;
                            ps.gate_since = Some(step);
                            raw = setup.executor.current_command().to_vec();
                            index = setup.executor.index();
                            event = Event::AtStart;
                        }
                        Err(e) => {
                            let msg = format!("pair {k} skill selection: {e}");
                            outcome = fault(step, k, msg, &mut events);
                            break 'steps;
                        }
                    }
                }
                if let Some(since) = ps.gate_since {
                    let start = &setup.executor.spec().start_posture;
                    let near =
                        hs.q.iter()
                            .zip(start)
                            .all(|(q, s)| (q - s).abs() <= self.config.start_tolerance);
                    if near || step - since >= self.config.start_timeout_steps {
                        setup.executor.set_forward_enabled(true);
                        ps.gate_since = None;
                    }
                }
                let hand_report = match setup.hand_guard.apply(&raw, &mut ps.hand_safe) {
                    Ok(r) => r,
                    Err(e) => {
                        outcome = fault(step, k, format!("pair {k} hand guard: {e}"), &mut events);
                        break 'steps;
                    }
                };
                // 4. Act.
                if let Err(e) = dev.arm.command(&ps.arm_safe) {
                    outcome = fault(step, k, format!("pair {k} arm: {e}"), &mut events);
                    break 'steps;
                }
                if let Err(e) = dev.hand.command(&ps.hand_safe) {
                    outcome = fault(step, k, format!("pair {k} hand: {e}"), &mut events);
                    break 'steps;
                }
                // 5. Record.
                if need_frame && !have_frame {
                    if let Err(e) = dev.camera.read_frame(&mut frame) {
                        outcome = fault(step, k, format!("pair {k} camera: {e}"), &mut events);
                        break 'steps;
                    }
                    have_frame = true;
                }
                let r = &mut rec[k];
                if need_frame && have_frame {
                    let _ = r.frames.push(step, &frame.rgb);
                }
                r.push(
                    (&hs.q, &hs.effort, &raw, &ps.hand_safe),
                    (&ps.arm.q, &ps.arm.effort, &ps.arm_raw, &ps.arm_safe),
                );
                r.push_assisted(
                    clutch.0,
                    setup.executor.active_skill().0 as i64,
                    index.get() as i64,
                );
                if ps.last_event != Some(event) && event != Event::Reselect {
                    events.push(Recorded {
                        step,
                        pair: Some(k),
                        kind: event_kind(event),
                        value: index.get() as f64,
                    });
                }
                ps.last_event = Some(event);
                for rep in [arm_report, hand_report] {
                    record_guard(&mut events, step, k, rep);
                }
            }
            time.push(step as f64 * clock.period());
            clock.end();
            if let Some(ok) = label(step, self) {
                events.push(record::label_event(step, ok));
                outcome = Outcome::Labelled(ok);
                break;
            }
        }
        if matches!(outcome, Outcome::Fault(_) | Outcome::Interrupted) {
            self.hold_last_safe();
        }
        record::finish(time, rec, events, outcome, clock.stats())
    }
}

fn event_kind(e: Event) -> EventKind {
    match e {
        Event::Forward => EventKind::Forward,
        Event::Backward => EventKind::Backward,
        Event::Hold => EventKind::Hold,
        Event::AtStart => EventKind::AtStart,
        Event::AtEnd => EventKind::AtEnd,
        Event::Reselect => EventKind::Reselect,
        Event::Waiting => EventKind::Waiting,
        _ => EventKind::Other("executor".into()),
    }
}
