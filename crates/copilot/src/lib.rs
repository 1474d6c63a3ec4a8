//! # nestdex-copilot
//!
//! The copilot-assisted teleoperation loop of NestDex (Section 4.2) for one or more arm–hand
//! pairs, generic over the hardware traits of `nestdex-hardware`, any [`ChunkPolicy`] and
//! [`Ensembler`], and any [`SkillSelector`]. Each control step, for every pair:
//!
//! 1. the leader arm's joints map onto follower-arm commands ([`LeaderFollowerMap`]) and pass
//!    the arm's [`CommandGuard`];
//! 2. the clutch reading and the measured hand state drive the pair's [`ClutchExecutor`];
//! 3. at start-up and whenever the executor reports [`Event::Reselect`] (a full reversal), the
//!    selector picks a skill from the wrist image; the hand then travels to the new skill's start
//!    posture (forward execution is gated until it is within `start_tolerance`);
//! 4. the hand command passes the hand's guard; clamps are recorded as events;
//! 5. everything is recorded into a `nestdex-data` [`Episode`]: states, commands before and after
//!    the guards, clutch, skill, execution index, events and camera frames.
//!
//! A device error stops the episode cleanly: devices keep their last (safe) command, the episode
//! is marked with a fault event and the `fault_reason` metadata, and it is returned complete.
//! Compute time per step is accounted against the control period ([`DeadlineStats`]).
//!
//! ```
//! use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, ReplayPolicy, SkillSlot};
//! use nestdex_copilot::{Copilot, CopilotConfig, Outcome, PairDevices, PairSetup};
//! use nestdex_core::{JointMap, LeaderFollowerMap, SkillId, SkillSpec};
//! use nestdex_ensemble::TemporalEnsembler;
//! use nestdex_hardware::stub::{LagServo, ScriptedClutch, ScriptedLeader, StubCamera};
//! use nestdex_hardware::{CommandGuard, GuardConfig};
//!
//! // One pair: a 1-joint arm, a 2-joint hand, one replayed closing skill, a scripted selector.
//! let demo: Vec<Vec<f64>> = (0..11).map(|t| vec![0.1 * t as f64; 2]).collect();
//! let spec = SkillSpec { name: "close".into(), description: "close".into(), start_posture: vec![0.0; 2],
//!     t_max: 11, history_len: 1, chunk_horizon: 3, joint_names: vec![] };
//! let slot = SkillSlot { spec, policy: ReplayPolicy::new(&demo, 3)?, ensembler: TemporalEnsembler::new(3, 2, 0.01)? };
//! let executor = ClutchExecutor::new(ExecutorConfig::new(ClutchMap::new(0.0, 1.0)?), vec![slot], SkillId(0))?;
//! let devices = PairDevices {
//!     leader: ScriptedLeader::new(vec![vec![0.2]]),
//!     clutch: ScriptedClutch::new(vec![1.0]),
//!     arm: LagServo::new("arm", vec![0.0], vec![(-1.0, 1.0)], 1.0),
//!     hand: LagServo::new("hand", vec![0.0; 2], vec![(0.0, 1.5); 2], 1.0),
//!     camera: StubCamera::new(8, 8),
//! };
//! let setup = PairSetup {
//!     executor,
//!     arm_map: LeaderFollowerMap { joints: vec!["a0".into()], maps: vec![JointMap::identity(-1.0, 1.0)] },
//!     arm_guard: CommandGuard::new(GuardConfig::from_limits(&[(-1.0, 1.0)], 0.5), &[0.0])?,
//!     hand_guard: CommandGuard::new(GuardConfig::from_limits(&[(0.0, 1.5); 2], 0.5), &[0.0; 2])?,
//! };
//! let selector = nestdex_select_stub::First;
//! # mod nestdex_select_stub {
//! #     pub struct First;
//! #     impl nestdex_core::SkillSelector for First {
//! #         fn select(&mut self, _: &nestdex_core::ImageView<'_>, _: &[&str]) -> nestdex_core::Result<nestdex_core::SkillId> {
//! #             Ok(nestdex_core::SkillId(0))
//! #         }
//! #     }
//! # }
//! let mut pilot = Copilot::new(vec![devices], vec![setup], selector, CopilotConfig::default())?;
//! let result = pilot.run_episode(20, |step, _| (step == 15).then_some(true));
//! assert_eq!(result.outcome, Outcome::Labelled(true));
//! // The hand closed along the replayed skill to its last index.
//! assert_eq!(*result.episode.pairs[0].exec.as_ref().unwrap().last().unwrap(), 10);
//! # Ok::<(), nestdex_core::Error>(())
//! ```

use std::time::Instant;

use nestdex_clutch::{ClutchExecutor, Event};
use nestdex_core::{
    ChunkPolicy, Ensembler, ImageView, JointState, LeaderFollowerMap, SkillSelector,
};
use nestdex_data::{
    CameraFrames, Episode, Event as Recorded, EventKind, META_FAULT_REASON, PairRecord, Signal,
};
use nestdex_hardware::{
    Camera, Clutch, CommandGuard, DexterousHand, FollowerArm, Frame, GuardReport, LeaderArm,
};
use serde::{Deserialize, Serialize};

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
}

impl Default for CopilotConfig {
    fn default() -> Self {
        CopilotConfig {
            rate_hz: 100.0,
            camera_every: 5,
            start_tolerance: 0.02,
            start_timeout_steps: 200,
        }
    }
}

/// How an episode ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// The stop condition labelled it (true: success).
    Labelled(bool),
    /// The step limit was reached unlabelled.
    StepLimit,
    /// A device or selector failed; the message names it.
    Fault(String),
}

/// Per-episode compute-time accounting.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DeadlineStats {
    /// Steps run.
    pub steps: usize,
    /// Median compute time per step (s).
    pub median_s: f64,
    /// 99th percentile (s).
    pub p99_s: f64,
    /// Maximum (s).
    pub max_s: f64,
    /// Steps whose compute time exceeded the control period.
    pub missed: usize,
}

/// A recorded episode and how it went.
#[derive(Clone, Debug)]
pub struct EpisodeResult {
    /// The recording.
    pub episode: Episode,
    /// How it ended.
    pub outcome: Outcome,
    /// Compute-time accounting.
    pub timing: DeadlineStats,
}

struct Recorder {
    hand_q: Signal,
    hand_e: Signal,
    hand_raw: Signal,
    hand_cmd: Signal,
    arm_q: Signal,
    arm_e: Signal,
    arm_cmd: Signal,
    clutch: Vec<f64>,
    skill: Vec<i64>,
    exec: Vec<i64>,
    frames: CameraFrames,
}

/// The copilot loop over `pairs` with one skill selector.
pub struct Copilot<L, C, A, H, K, P, E, S> {
    devices: Vec<PairDevices<L, C, A, H, K>>,
    setups: Vec<PairSetup<P, E>>,
    selector: S,
    config: CopilotConfig,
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
    S: SkillSelector,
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
        for (k, (d, s)) in devices.iter().zip(&setups).enumerate() {
            if d.hand.dof() != s.executor.dof()
                || d.arm.dof() != s.arm_map.len()
                || d.leader.dof() != s.arm_map.len()
            {
                return Err(nestdex_core::Error::Config(format!(
                    "copilot pair {k}: hand has {} joints for a {}-joint executor, arm {} and leader {} for a {}-joint map",
                    d.hand.dof(),
                    s.executor.dof(),
                    d.arm.dof(),
                    d.leader.dof(),
                    s.arm_map.len()
                )));
            }
        }
        Ok(Copilot {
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
    pub fn devices_mut(&mut self) -> &mut [PairDevices<L, C, A, H, K>] {
        &mut self.devices
    }

    /// Runs one episode of at most `max_steps` steps. `label(step)` may end it with a success
    /// label (Some(true/false)); it is asked after every step.
    pub fn run_episode(
        &mut self,
        max_steps: usize,
        mut label: impl FnMut(usize, &Self) -> Option<bool>,
    ) -> EpisodeResult {
        let n = self.devices.len();
        let mut rec: Vec<Recorder> = (0..n)
            .map(|k| {
                let (hd, ad) = (self.devices[k].hand.dof(), self.devices[k].arm.dof());
                let (w, h) = self.devices[k].camera.size();
                Recorder {
                    hand_q: Signal::with_cols(hd),
                    hand_e: Signal::with_cols(hd),
                    hand_raw: Signal::with_cols(hd),
                    hand_cmd: Signal::with_cols(hd),
                    arm_q: Signal::with_cols(ad),
                    arm_e: Signal::with_cols(ad),
                    arm_cmd: Signal::with_cols(ad),
                    clutch: Vec::new(),
                    skill: Vec::new(),
                    exec: Vec::new(),
                    frames: CameraFrames::new(h, w),
                }
            })
            .collect();
        let mut events: Vec<Recorded> = Vec::new();
        let mut time = Vec::new();
        let mut compute = Vec::new();
        let period = 1.0 / self.config.rate_hz;
        let mut frame = Frame {
            width: 0,
            height: 0,
            rgb: Vec::new(),
            timestamp: 0.0,
        };
        let mut hand_state: Vec<JointState> = (0..n)
            .map(|k| JointState::zeros(self.devices[k].hand.dof()))
            .collect();
        let mut arm_state: Vec<JointState> = (0..n)
            .map(|k| JointState::zeros(self.devices[k].arm.dof()))
            .collect();
        let mut leader_q: Vec<Vec<f64>> = (0..n)
            .map(|k| vec![0.0; self.devices[k].leader.dof()])
            .collect();
        let mut arm_raw: Vec<Vec<f64>> = leader_q.clone();
        let mut arm_safe: Vec<Vec<f64>> = leader_q.clone();
        let mut hand_safe: Vec<Vec<f64>> = hand_state.iter().map(|s| s.q.clone()).collect();
        let mut last_event: Vec<Option<Event>> = vec![None; n];
        let mut gate_since: Vec<Option<usize>> = vec![None; n];
        let mut outcome = Outcome::StepLimit;
        let descriptions: Vec<String> = self.setups[0]
            .executor
            .specs()
            .map(|s| s.description.clone())
            .collect();
        let fault =
            |step: usize, pair: usize, msg: String, events: &mut Vec<Recorded>| -> Outcome {
                events.push(Recorded {
                    step,
                    pair: Some(pair),
                    kind: EventKind::Fault,
                    value: 0.0,
                });
                Outcome::Fault(msg)
            };
        'steps: for step in 0..max_steps {
            let t0 = Instant::now();
            for k in 0..n {
                let dev = &mut self.devices[k];
                let setup = &mut self.setups[k];
                // 1. Sense.
                if let Err(e) = dev.leader.read_positions(&mut leader_q[k]) {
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
                if let Err(e) = dev.hand.read_state(&mut hand_state[k]) {
                    outcome = fault(step, k, format!("pair {k} hand: {e}"), &mut events);
                    break 'steps;
                }
                if let Err(e) = dev.arm.read_state(&mut arm_state[k]) {
                    outcome = fault(step, k, format!("pair {k} arm: {e}"), &mut events);
                    break 'steps;
                }
                let need_frame = step % self.config.camera_every.max(1) == 0;
                // 2. Arm: leader → follower → guard.
                if let Err(e) = setup.arm_map.apply(&leader_q[k], &mut arm_raw[k]) {
                    outcome = fault(step, k, format!("pair {k} leader map: {e}"), &mut events);
                    break 'steps;
                }
                let arm_report = match setup.arm_guard.apply(&arm_raw[k], &mut arm_safe[k]) {
                    Ok(r) => r,
                    Err(e) => {
                        outcome = fault(step, k, format!("pair {k} arm guard: {e}"), &mut events);
                        break 'steps;
                    }
                };
                // 3. Hand: clutch executor.
                let hs = &hand_state[k];
                let st = match setup.executor.step(clutch, &hs.q, &hs.effort) {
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
                let (mut event, mut index, mut raw) = st;
                let mut have_frame = false;
                if event == Event::Reselect {
                    if let Err(e) = dev.camera.read_frame(&mut frame) {
                        outcome = fault(step, k, format!("pair {k} camera: {e}"), &mut events);
                        break 'steps;
                    }
                    have_frame = true;
                    let descs: Vec<&str> = descriptions.iter().map(String::as_str).collect();
                    let choice = ImageView::new(frame.width, frame.height, &frame.rgb)
                        .and_then(|img| self.selector.select(&img, &descs));
                    match choice.and_then(|id| setup.executor.select(id).map(|_| id)) {
                        Ok(id) => {
                            events.push(Recorded {
                                step,
                                pair: Some(k),
                                kind: EventKind::Reselect,
                                value: id.0 as f64,
                            });
                            setup.executor.set_forward_enabled(false);
                            gate_since[k] = Some(step);
                            raw = setup.executor.current_command().to_vec();
                            index = setup.executor.index();
                            event = Event::AtStart;
                        }
                        Err(e) => {
                            outcome = fault(
                                step,
                                k,
                                format!("pair {k} skill selection: {e}"),
                                &mut events,
                            );
                            break 'steps;
                        }
                    }
                }
                if let Some(since) = gate_since[k] {
                    let start = &setup.executor.spec().start_posture;
                    let near =
                        hs.q.iter()
                            .zip(start)
                            .all(|(q, s)| (q - s).abs() <= self.config.start_tolerance);
                    if near || step - since >= self.config.start_timeout_steps {
                        setup.executor.set_forward_enabled(true);
                        gate_since[k] = None;
                    }
                }
                let hand_report = match setup.hand_guard.apply(&raw, &mut hand_safe[k]) {
                    Ok(r) => r,
                    Err(e) => {
                        outcome = fault(step, k, format!("pair {k} hand guard: {e}"), &mut events);
                        break 'steps;
                    }
                };
                // 4. Act.
                if let Err(e) = dev.arm.command(&arm_safe[k]) {
                    outcome = fault(step, k, format!("pair {k} arm: {e}"), &mut events);
                    break 'steps;
                }
                if let Err(e) = dev.hand.command(&hand_safe[k]) {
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
                let _ = r.hand_q.push_row(&hs.q);
                let _ = r.hand_e.push_row(&hs.effort);
                let _ = r.hand_raw.push_row(&raw);
                let _ = r.hand_cmd.push_row(&hand_safe[k]);
                let _ = r.arm_q.push_row(&arm_state[k].q);
                let _ = r.arm_e.push_row(&arm_state[k].effort);
                let _ = r.arm_cmd.push_row(&arm_safe[k]);
                r.clutch.push(clutch.0);
                r.skill.push(setup.executor.active_skill().0 as i64);
                r.exec.push(index.get() as i64);
                if last_event[k] != Some(event) && event != Event::Reselect {
                    events.push(Recorded {
                        step,
                        pair: Some(k),
                        kind: event_kind(event),
                        value: index.get() as f64,
                    });
                }
                last_event[k] = Some(event);
                for rep in [arm_report, hand_report] {
                    record_guard(&mut events, step, k, rep);
                }
            }
            time.push(step as f64 * period);
            compute.push(t0.elapsed().as_secs_f64());
            if let Some(ok) = label(step, self) {
                events.push(Recorded {
                    step,
                    pair: None,
                    kind: EventKind::SuccessLabel,
                    value: f64::from(u8::from(ok)),
                });
                outcome = Outcome::Labelled(ok);
                break;
            }
        }
        let steps = time.len();
        let mut episode = Episode::skill_demo(time, Signal::with_cols(0), Signal::with_cols(0));
        episode.pairs = rec
            .into_iter()
            .enumerate()
            .map(|(k, r)| {
                let mut p = PairRecord::new(r.hand_q, r.hand_e);
                p.hand_command_raw = Some(r.hand_raw);
                p.hand_command = Some(r.hand_cmd);
                p.arm_q = Some(r.arm_q);
                p.arm_effort = Some(r.arm_e);
                p.arm_command = Some(r.arm_cmd);
                p.clutch = Some(r.clutch);
                p.skill = Some(r.skill);
                p.exec = Some(r.exec);
                if !r.frames.is_empty() {
                    episode.cameras.insert(format!("wrist{k}"), r.frames);
                }
                p
            })
            .collect();
        // Events of a step that did not complete (a fault) refer to the last recorded step.
        for e in &mut events {
            e.step = e.step.min(steps.saturating_sub(1));
        }
        episode.events = events;
        episode.success = match outcome {
            Outcome::Labelled(ok) => Some(ok),
            Outcome::Fault(_) => Some(false),
            Outcome::StepLimit => None,
        };
        if let Outcome::Fault(msg) = &outcome {
            episode
                .metadata
                .insert(META_FAULT_REASON.into(), msg.clone());
        }
        EpisodeResult {
            episode,
            outcome,
            timing: timing(&compute, period),
        }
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

fn record_guard(events: &mut Vec<Recorded>, step: usize, pair: usize, r: GuardReport) {
    let n = r.limit_clamps + r.rate_clamps + u32::from(r.rejected_non_finite);
    if n > 0 {
        events.push(Recorded {
            step,
            pair: Some(pair),
            kind: EventKind::GuardClamp,
            value: f64::from(n),
        });
    }
}

fn timing(compute: &[f64], period: f64) -> DeadlineStats {
    if compute.is_empty() {
        return DeadlineStats::default();
    }
    let mut v = compute.to_vec();
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    DeadlineStats {
        steps: v.len(),
        median_s: at(0.5),
        p99_s: at(0.99),
        max_s: v[v.len() - 1],
        missed: compute.iter().filter(|&&c| c > period).count(),
    }
}
