//! The copilot-assisted teleoperation loop.

use nestdex_clutch::{ClutchExecutor, Event};
use nestdex_core::{
    ChunkPolicy, Ensembler, ImageView, JointState, LeaderFollowerMap, SelectionService, SkillId,
};
use nestdex_data::{Event as Recorded, EventKind};
use nestdex_hardware::{
    Camera, Clutch, CommandGuard, DexterousHand, ErrorKind, FollowerArm, Frame, GuardReport,
    LeaderArm,
};
use serde::{Deserialize, Serialize};

use crate::fault::{self, Fault, FaultCounts, FaultPolicy, FaultSource, Reaction};
use crate::record::{
    self, Clock, EpisodeResult, Outcome, RESERVED_STEPS, Recorder, Tick, Timer, copy_state,
    device_fault, fault_event, named_event, pair_stage_fault, record_guard,
};

pub use nestdex_hardware::PairDevices;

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
    /// Pace the loop in real time (sleep to each period's start: a [`WallClock`]). Off for
    /// simulation ([`SimClock`]); [`Copilot::set_clock`] installs any other clock.
    #[serde(default)]
    pub realtime: bool,
    /// What device faults do ([`FaultPolicy::default`]: timeouts hold and retry 5 cycles).
    #[serde(default)]
    pub faults: FaultPolicy,
}

impl Default for CopilotConfig {
    fn default() -> Self {
        CopilotConfig {
            rate_hz: 100.0,
            camera_every: 5,
            start_tolerance: 0.02,
            start_timeout_steps: 200,
            realtime: false,
            faults: FaultPolicy::default(),
        }
    }
}

/// What one [`Copilot::step`] did.
#[derive(Clone, Debug, PartialEq)]
#[must_use]
pub enum StepStatus {
    /// The cycle of control step `step` ran. `held`: a device timed out and every pair was
    /// re-sent its last safe commands instead (the fault policy retries next cycle).
    Ran {
        /// The step that ran (0-based).
        step: usize,
        /// It was a held cycle.
        held: bool,
    },
    /// The episode has ended (at the step limit, on a fault, a stop request or a label); take
    /// it with [`Copilot::finish_episode`].
    Ended(Outcome),
    /// No episode is running ([`Copilot::start_episode`] first).
    Idle,
}

/// The copilot loop over `pairs` with one skill-selection service.
///
/// An episode runs one control cycle per [`step`](Self::step) — sense → arm map and guard →
/// clutch executor and selection → hand guard → command → record — so a robot stack's own timer
/// (a ROS 2 timer callback, a dora event, a copper task) can drive it:
/// [`start_episode`](Self::start_episode), `step` until it returns [`StepStatus::Ended`] (or
/// [`label`](Self::label) it), then [`finish_episode`](Self::finish_episode).
/// [`run_episode`](Self::run_episode) is that loop.
///
/// Selection is non-blocking ([`SelectionService`]): while a pair's request is pending its
/// executor holds at r = 0 (forward execution is disabled) and the loop keeps running — the
/// follower arm still follows the leader. With two pairs reversing at once, requests are
/// served one after the other in pair order.
///
/// Device faults follow the configured [`FaultPolicy`]; every fault, held cycle and recovery
/// is an event of the recorded episode and a count in its metadata.
pub struct Copilot<L, C, A, H, K, P, E, S> {
    devices: Vec<PairDevices<L, C, A, H, K>>,
    setups: Vec<PairSetup<P, E>>,
    selector: S,
    stop: Option<nestdex_core::StopFlag>,
    config: CopilotConfig,
    clock: Box<dyn Clock>,
    episode: Option<EpisodeState>,
}

/// Per-pair loop state of one episode.
struct PairState {
    hand: JointState,
    arm: JointState,
    leader_q: Vec<f64>,
    clutch: f64,
    /// The readings of the last cycle whose sensing succeeded (what a held cycle records).
    good_hand: JointState,
    good_arm: JointState,
    good_clutch: f64,
    arm_raw: Vec<f64>,
    arm_safe: Vec<f64>,
    hand_raw: Vec<f64>,
    hand_safe: Vec<f64>,
    last_event: Option<Event>,
    /// Step at which the start-posture gate opened, while it is closed.
    gate_since: Option<usize>,
    /// A selection is needed (after a reselect event) and not yet answered.
    needs_selection: bool,
    /// The pair's latest camera frame, and whether it holds one.
    frame: Frame,
    has_frame: bool,
    /// This cycle read (or reused) a frame.
    frame_this_cycle: bool,
    /// Consecutive camera timeouts.
    camera_misses: usize,
    /// This cycle's executor event, guard reports and execution index.
    event: Event,
    reports: [GuardReport; 2],
    index: i64,
}

/// One running episode.
struct EpisodeState {
    max_steps: usize,
    /// The next step to run.
    step: usize,
    rec: Vec<Recorder>,
    pairs: Vec<PairState>,
    events: Vec<Recorded>,
    time: Vec<f64>,
    timer: Timer,
    /// The pair whose selection request is in flight.
    serving: Option<usize>,
    outcome: Option<Outcome>,
    descriptions: Vec<String>,
    faults: FaultCounts,
    /// Consecutive cycles that met a device timeout.
    timeouts_in_a_row: usize,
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
        let clock = record::default_clock(config.realtime);
        Ok(Copilot {
            stop: None,
            devices,
            setups,
            selector,
            config,
            clock,
            episode: None,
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

    /// Replaces the clock the steps take their time from (by default a [`SimClock`], or a
    /// [`WallClock`] with `realtime` on); for example an
    /// [`ExternalClock`](crate::ExternalClock) that the caller's timer advances.
    pub fn set_clock(&mut self, clock: impl Clock + 'static) {
        self.clock = Box::new(clock);
    }

    /// Watches `flag`: once it is requested, the running episode ends before its next step —
    /// every pair is sent its guards' last safe commands, a stop event is recorded and the
    /// outcome is [`Outcome::Interrupted`](crate::Outcome::Interrupted) — and every later episode ends at
    /// once.
    pub fn set_stop(&mut self, flag: nestdex_core::StopFlag) {
        self.stop = Some(flag);
    }

    /// Sends every pair its guards' last safe commands (best effort: errors are ignored, the
    /// episode is already ending or holding on a fault).
    fn hold_last_safe(&mut self) {
        for (dev, setup) in self.devices.iter_mut().zip(&self.setups) {
            let _ = dev.arm.command(setup.arm_guard.last_safe());
            let _ = dev.hand.command(setup.hand_guard.last_safe());
        }
    }

    /// True while an episode is running or ended but not yet finished.
    pub fn in_episode(&self) -> bool {
        self.episode.is_some()
    }

    /// Steps recorded so far in the current episode.
    pub fn steps_recorded(&self) -> usize {
        self.episode.as_ref().map_or(0, |e| e.time.len())
    }

    /// Starts an episode of at most `max_steps` steps. Its recording buffers are reserved up
    /// front (up to 65 536 steps), so the steady-state cycle does not allocate. Refused while
    /// another episode has not been finished.
    pub fn start_episode(&mut self, max_steps: usize) -> nestdex_core::Result<()> {
        if self.episode.is_some() {
            return Err(nestdex_core::Error::Config(
                "copilot: an episode is still open; finish_episode() it first".into(),
            ));
        }
        let reserve = max_steps.min(RESERVED_STEPS);
        let every = self.config.camera_every.max(1);
        let rec: Vec<Recorder> = self
            .devices
            .iter()
            .map(|d| {
                let mut r = Recorder::new(d.hand.dof(), d.arm.dof(), d.camera.size(), true);
                r.reserve(reserve, reserve / every + 1);
                r
            })
            .collect();
        let pairs: Vec<PairState> = self
            .devices
            .iter()
            .zip(&self.setups)
            .map(|(d, s)| {
                let (w, h) = d.camera.size();
                PairState {
                    hand: JointState::zeros(d.hand.dof()),
                    arm: JointState::zeros(d.arm.dof()),
                    leader_q: vec![0.0; d.leader.dof()],
                    clutch: 0.0,
                    good_hand: JointState::zeros(d.hand.dof()),
                    good_arm: JointState::zeros(d.arm.dof()),
                    good_clutch: 0.0,
                    arm_raw: vec![0.0; d.arm.dof()],
                    arm_safe: s.arm_guard.last_safe().to_vec(),
                    hand_raw: s.hand_guard.last_safe().to_vec(),
                    hand_safe: s.hand_guard.last_safe().to_vec(),
                    last_event: None,
                    gate_since: None,
                    needs_selection: false,
                    frame: Frame {
                        image: nestdex_core::RgbImage {
                            width: 0,
                            height: 0,
                            rgb: Vec::with_capacity(w * h * 3),
                        },
                        timestamp: 0.0,
                    },
                    has_frame: false,
                    frame_this_cycle: false,
                    camera_misses: 0,
                    event: Event::Hold,
                    reports: [GuardReport::default(); 2],
                    index: 0,
                }
            })
            .collect();
        let descriptions: Vec<String> = self.setups[0]
            .executor
            .specs()
            .map(|s| s.description.clone())
            .collect();
        self.clock.start();
        self.episode = Some(EpisodeState {
            max_steps,
            step: 0,
            rec,
            pairs,
            events: Vec::with_capacity(reserve.min(4096) + 16),
            time: Vec::with_capacity(reserve),
            timer: Timer::new(self.config.rate_hz, reserve),
            serving: None,
            outcome: None,
            descriptions,
            faults: FaultCounts::default(),
            timeouts_in_a_row: 0,
        });
        Ok(())
    }

    /// Runs one control cycle of the current episode, at the time the clock gives.
    ///
    /// Before the cycle, a requested stop ends the episode ([`Outcome::Interrupted`]) and so
    /// does the step limit ([`Outcome::StepLimit`]). A fault that the policy does not survive
    /// ends it ([`Outcome::Fault`]) with every pair sent its last safe commands and the episode
    /// complete up to the last full step.
    pub fn step(&mut self) -> StepStatus {
        let Some(mut st) = self.episode.take() else {
            return StepStatus::Idle;
        };
        let status = self.advance(&mut st);
        self.episode = Some(st);
        status
    }

    /// Ends the running episode with a success label at its last step (the operator's or the
    /// task judge's verdict). No effect once it has ended.
    pub fn label(&mut self, ok: bool) {
        if let Some(st) = &mut self.episode
            && st.outcome.is_none()
        {
            let step = st.time.len().saturating_sub(1);
            st.events.push(record::label_event(step, ok));
            st.outcome = Some(Outcome::Labelled(ok));
        }
    }

    /// The episode, complete up to its last full step, and how it ended; None if none was
    /// started. An episode still running is ended here as interrupted (with the stop event and
    /// every pair sent its last safe commands).
    pub fn finish_episode(&mut self) -> Option<EpisodeResult> {
        let mut st = self.episode.take()?;
        if st.outcome.is_none() {
            st.outcome = Some(record::interrupted(st.step, &mut st.events));
            self.hold_last_safe();
        }
        let outcome = st.outcome.unwrap_or(Outcome::StepLimit);
        Some(record::finish(
            st.time,
            st.rec,
            st.events,
            outcome,
            st.timer.stats(),
            &st.faults,
        ))
    }

    /// Runs one episode of at most `max_steps` steps: [`start_episode`](Self::start_episode),
    /// [`step`](Self::step) until it ends, [`finish_episode`](Self::finish_episode).
    /// `label(step)` may end it with a success label (Some(true/false)); it is asked after every
    /// step. An episode left open by the stepping API is finished (and dropped) first.
    ///
    /// On a fault every pair is sent its last safe commands, the episode is marked (a fault
    /// event and the `fault_reason` metadata) and returned complete up to the last full step.
    pub fn run_episode(
        &mut self,
        max_steps: usize,
        mut label: impl FnMut(usize, &Self) -> Option<bool>,
    ) -> EpisodeResult {
        let _ = self.finish_episode();
        self.start_episode(max_steps)
            .expect("no episode is open after finish_episode");
        while let StepStatus::Ran { step, .. } = self.step() {
            if let Some(ok) = label(step, self) {
                self.label(ok);
                break;
            }
        }
        self.finish_episode()
            .expect("the episode started above is open")
    }

    /// One step of `st`: the checks before it, the cycle, and the end on a fault.
    fn advance(&mut self, st: &mut EpisodeState) -> StepStatus {
        if let Some(o) = &st.outcome {
            return StepStatus::Ended(o.clone());
        }
        let step = st.step;
        if self.stop.as_ref().is_some_and(|f| f.is_requested()) {
            let o = record::interrupted(step, &mut st.events);
            self.hold_last_safe();
            st.outcome = Some(o.clone());
            return StepStatus::Ended(o);
        }
        if step >= st.max_steps {
            st.outcome = Some(Outcome::StepLimit);
            return StepStatus::Ended(Outcome::StepLimit);
        }
        let tick = self.clock.begin_step(step, step as f64 * st.timer.period());
        st.timer.begin(&tick);
        match self.cycle(st, step, tick) {
            Ok(held) => {
                st.time.push(tick.time);
                st.timer.end();
                st.step += 1;
                StepStatus::Ran { step, held }
            }
            Err(f) => {
                let o = record::fault(f, &mut st.events);
                self.hold_last_safe();
                st.outcome = Some(o.clone());
                StepStatus::Ended(o)
            }
        }
    }

    /// How the policy meets device fault `f` (counting it).
    fn react(&self, st: &mut EpisodeState, f: &Fault) -> Reaction {
        st.faults.count(f.kind);
        self.config.faults.reaction(f.kind, st.timeouts_in_a_row)
    }

    /// Reads every pair's devices; the first error is returned.
    fn sense(&mut self, st: &mut EpisodeState, at: (usize, f64)) -> Result<(), Fault> {
        for k in 0..self.devices.len() {
            let dev = &mut self.devices[k];
            let ps = &mut st.pairs[k];
            dev.leader
                .read_positions(&mut ps.leader_q)
                .map_err(|e| device_fault(at, k, FaultSource::Leader, "leader arm", &e))?;
            ps.clutch = dev
                .clutch
                .read()
                .map_err(|e| device_fault(at, k, FaultSource::Clutch, "clutch", &e))?
                .0;
            dev.hand
                .read_state(&mut ps.hand)
                .map_err(|e| device_fault(at, k, FaultSource::Hand, "hand", &e))?;
            dev.arm
                .read_state(&mut ps.arm)
                .map_err(|e| device_fault(at, k, FaultSource::Arm, "arm", &e))?;
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            let bad = if !finite(&ps.leader_q) {
                Some((FaultSource::Leader, "leader arm"))
            } else if !ps.clutch.is_finite() {
                Some((FaultSource::Clutch, "clutch"))
            } else if !(finite(&ps.hand.q) && finite(&ps.hand.effort)) {
                Some((FaultSource::Hand, "hand"))
            } else if !(finite(&ps.arm.q) && finite(&ps.arm.effort)) {
                Some((FaultSource::Arm, "arm"))
            } else {
                None
            };
            if let Some((source, what)) = bad {
                return Err(device_fault(
                    at,
                    k,
                    source,
                    what,
                    &ErrorKind::InvalidReading,
                ));
            }
        }
        Ok(())
    }

    /// Reads pair `k`'s camera into its frame; a timeout within the policy reuses the previous
    /// frame (if any). Ok(false): no frame this cycle.
    fn read_camera(
        &mut self,
        st: &mut EpisodeState,
        k: usize,
        at: (usize, f64),
    ) -> Result<bool, Fault> {
        let ps = &mut st.pairs[k];
        match self.devices[k].camera.read_frame(&mut ps.frame) {
            Ok(()) => {
                ps.has_frame = true;
                ps.camera_misses = 0;
                Ok(true)
            }
            Err(e) => {
                let f = device_fault(at, k, FaultSource::Camera, "camera", &e);
                st.faults.count(f.kind);
                let ps = &mut st.pairs[k];
                if f.kind == ErrorKind::Timeout
                    && ps.camera_misses < self.config.faults.camera_stale_frames
                {
                    ps.camera_misses += 1;
                    let reused = ps.has_frame;
                    if reused {
                        st.faults.reused_frames += 1;
                    }
                    st.events.push(named_event(
                        at.0,
                        Some(k),
                        fault::events::FRAME_REUSED,
                        f64::from(u8::from(reused)),
                    ));
                    Ok(reused)
                } else {
                    Err(f)
                }
            }
        }
    }

    /// A command error of pair `k`'s `source`: recorded and survived, or the episode's end.
    fn command_failed(
        &self,
        st: &mut EpisodeState,
        f: Fault,
        held: &mut bool,
    ) -> Result<(), Fault> {
        match self.react(st, &f) {
            Reaction::Hold => {
                *held = true;
                st.events.push(fault_event(&f, fault::events::HELD));
                Ok(())
            }
            Reaction::Record => {
                st.faults.refused_commands += 1;
                st.events.push(fault_event(&f, fault::events::REFUSED));
                Ok(())
            }
            Reaction::Stop => Err(f),
        }
    }

    /// One control cycle. Ok(true): a held cycle.
    fn cycle(&mut self, st: &mut EpisodeState, step: usize, tick: Tick) -> Result<bool, Fault> {
        let at = (step, tick.time);
        let n = self.devices.len();
        // 1. Sense every pair. A timeout the policy survives holds the whole cycle.
        if let Err(f) = self.sense(st, at) {
            return match self.react(st, &f) {
                Reaction::Hold => {
                    self.hold_cycle(st, &f);
                    Ok(true)
                }
                _ => Err(f),
            };
        }
        for ps in &mut st.pairs {
            copy_state(&ps.hand, &mut ps.good_hand);
            copy_state(&ps.arm, &mut ps.good_arm);
            ps.good_clutch = ps.clutch;
        }
        let mut held = false;
        for k in 0..n {
            self.act(st, k, at, &mut held)?;
        }
        // 5. Record every pair (only once every pair's cycle completed).
        let need_frame = step.is_multiple_of(self.config.camera_every.max(1));
        for k in 0..n {
            if need_frame && !st.pairs[k].frame_this_cycle {
                let got = self.read_camera(st, k, at)?;
                st.pairs[k].frame_this_cycle = got;
            }
            let ps = &mut st.pairs[k];
            let setup = &self.setups[k];
            let r = &mut st.rec[k];
            if need_frame && ps.frame_this_cycle {
                let _ = r.frames.push(step, &ps.frame.image.rgb);
            }
            ps.frame_this_cycle = false;
            r.push(
                (&ps.hand.q, &ps.hand.effort, &ps.hand_raw, &ps.hand_safe),
                (&ps.arm.q, &ps.arm.effort, &ps.arm_raw, &ps.arm_safe),
            );
            r.push_assisted(ps.clutch, setup.executor.active_skill().0 as i64, ps.index);
            let event = ps.event;
            if ps.last_event != Some(event) && event != Event::Reselect {
                st.events.push(Recorded {
                    step,
                    pair: Some(k),
                    kind: event_kind(event),
                    value: ps.index as f64,
                });
            }
            ps.last_event = Some(event);
            for rep in ps.reports {
                record_guard(&mut st.events, step, k, rep);
            }
        }
        if held {
            st.timeouts_in_a_row += 1;
            st.faults.held_cycles += 1;
        } else if st.timeouts_in_a_row > 0 {
            st.events.push(named_event(
                step,
                None,
                fault::events::RECOVERED,
                st.timeouts_in_a_row as f64,
            ));
            st.faults.recoveries += 1;
            st.timeouts_in_a_row = 0;
        }
        Ok(held)
    }

    /// A held cycle after a sensing timeout: every pair is re-sent its last safe commands and
    /// recorded with the readings of the last full step.
    fn hold_cycle(&mut self, st: &mut EpisodeState, f: &Fault) {
        st.timeouts_in_a_row += 1;
        st.faults.held_cycles += 1;
        st.events.push(fault_event(f, fault::events::HELD));
        self.hold_last_safe();
        for k in 0..self.devices.len() {
            let ps = &st.pairs[k];
            let setup = &self.setups[k];
            let r = &mut st.rec[k];
            r.push(
                (
                    &ps.good_hand.q,
                    &ps.good_hand.effort,
                    &ps.hand_raw,
                    &ps.hand_safe,
                ),
                (
                    &ps.good_arm.q,
                    &ps.good_arm.effort,
                    &ps.arm_raw,
                    &ps.arm_safe,
                ),
            );
            r.push_assisted(
                ps.good_clutch,
                setup.executor.active_skill().0 as i64,
                setup.executor.index().get() as i64,
            );
        }
    }

    /// Steps 2–4 for pair `k`: arm map and guard, clutch executor and selection, hand guard,
    /// commands.
    fn act(
        &mut self,
        st: &mut EpisodeState,
        k: usize,
        at: (usize, f64),
        held: &mut bool,
    ) -> Result<(), Fault> {
        let step = at.0;
        // 2. Arm: leader → follower → guard.
        {
            let setup = &mut self.setups[k];
            let ps = &mut st.pairs[k];
            setup
                .arm_map
                .apply(&ps.leader_q, &mut ps.arm_raw)
                .map_err(|e| pair_stage_fault(at, k, FaultSource::ArmMap, "leader map", &e))?;
            ps.reports[0] = setup
                .arm_guard
                .apply(&ps.arm_raw, &mut ps.arm_safe)
                .map_err(|e| pair_stage_fault(at, k, FaultSource::ArmGuard, "arm guard", &e))?;
            // 3. Hand: clutch executor.
            let s = setup
                .executor
                .step(
                    nestdex_core::ClutchReading(ps.clutch),
                    &ps.hand.q,
                    &ps.hand.effort,
                )
                .map_err(|e| {
                    pair_stage_fault(at, k, FaultSource::Executor, "clutch executor", &e)
                })?;
            ps.event = s.event;
            ps.index = s.index.get() as i64;
            ps.hand_raw.copy_from_slice(s.command);
            if ps.event == Event::Reselect {
                // Hold at r = 0 until the selector has answered.
                ps.needs_selection = true;
                setup.executor.set_forward_enabled(false);
            }
        }
        if st.pairs[k].needs_selection && st.serving.is_none() && self.read_camera(st, k, at)? {
            st.pairs[k].frame_this_cycle = true;
            let ps = &st.pairs[k];
            let descs: Vec<&str> = st.descriptions.iter().map(String::as_str).collect();
            ImageView::new(
                ps.frame.image.width,
                ps.frame.image.height,
                &ps.frame.image.rgb,
            )
            .and_then(|img| self.selector.begin_for(k, &img, &descs))
            .map_err(|e| pair_stage_fault(at, k, FaultSource::Selector, "skill selection", &e))?;
            st.serving = Some(k);
        }
        let setup = &mut self.setups[k];
        let ps = &mut st.pairs[k];
        if st.serving == Some(k) {
            let answer: nestdex_core::Result<Option<SkillId>> =
                self.selector.poll().and_then(|c| {
                    c.map(|id| setup.executor.select(id).map(|_| id))
                        .transpose()
                });
            match answer {
                Ok(None) => {}
                Ok(Some(id)) => {
                    st.events.push(Recorded {
                        step,
                        pair: Some(k),
                        kind: EventKind::Reselect,
                        value: id.0 as f64,
                    });
                    st.serving = None;
                    ps.needs_selection = false;
                    ps.gate_since = Some(step);
                    ps.hand_raw
                        .copy_from_slice(setup.executor.current_command());
                    ps.index = setup.executor.index().get() as i64;
                    ps.event = Event::AtStart;
                }
                Err(e) => {
                    return Err(pair_stage_fault(
                        at,
                        k,
                        FaultSource::Selector,
                        "skill selection",
                        &e,
                    ));
                }
            }
        }
        if let Some(since) = ps.gate_since {
            let start = &setup.executor.spec().start_posture;
            let near = ps
                .hand
                .q
                .iter()
                .zip(start)
                .all(|(q, s)| (q - s).abs() <= self.config.start_tolerance);
            if near || step - since >= self.config.start_timeout_steps {
                setup.executor.set_forward_enabled(true);
                ps.gate_since = None;
            }
        }
        ps.reports[1] = setup
            .hand_guard
            .apply(&ps.hand_raw, &mut ps.hand_safe)
            .map_err(|e| pair_stage_fault(at, k, FaultSource::HandGuard, "hand guard", &e))?;
        // 4. Act.
        let dev = &mut self.devices[k];
        let arm = dev
            .arm
            .command(&ps.arm_safe)
            .map_err(|e| device_fault(at, k, FaultSource::Arm, "arm", &e));
        let hand = dev
            .hand
            .command(&ps.hand_safe)
            .map_err(|e| device_fault(at, k, FaultSource::Hand, "hand", &e));
        for r in [arm, hand] {
            if let Err(f) = r {
                self.command_failed(st, f, held)?;
            }
        }
        Ok(())
    }
}

/// One control cycle at a time, whatever the devices and policies: what a robot stack's timer
/// callback needs from the copilot, object-safe so a node can hold a
/// `Box<dyn ControlSession>` without naming the copilot's eight type parameters.
pub trait ControlSession: Send {
    /// Starts an episode of at most `max_steps` steps ([`Copilot::start_episode`]).
    fn start_episode(&mut self, max_steps: usize) -> nestdex_core::Result<()>;
    /// Runs one control cycle ([`Copilot::step`]).
    fn step(&mut self) -> StepStatus;
    /// Ends the episode with a success label ([`Copilot::label`]).
    fn label(&mut self, ok: bool);
    /// The recorded episode ([`Copilot::finish_episode`]).
    fn finish_episode(&mut self) -> Option<EpisodeResult>;
}

impl<L, C, A, H, K, P, E, S> ControlSession for Copilot<L, C, A, H, K, P, E, S>
where
    L: LeaderArm + Send,
    C: Clutch + Send,
    A: FollowerArm + Send,
    H: DexterousHand + Send,
    K: Camera + Send,
    P: ChunkPolicy + Send,
    E: Ensembler + Send,
    S: SelectionService + Send,
{
    fn start_episode(&mut self, max_steps: usize) -> nestdex_core::Result<()> {
        Copilot::start_episode(self, max_steps)
    }
    fn step(&mut self) -> StepStatus {
        Copilot::step(self)
    }
    fn label(&mut self, ok: bool) {
        Copilot::label(self, ok)
    }
    fn finish_episode(&mut self) -> Option<EpisodeResult> {
        Copilot::finish_episode(self)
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
