//! What both runners share: per-pair recording, episode assembly, guard events, deadline
//! accounting, and the clocks that pace a loop.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use nestdex_data::{
    CameraFrames, Episode, Event as Recorded, EventKind, META_FAULT_REASON, PairRecord, Signal,
};
use nestdex_hardware::GuardReport;
use serde::{Deserialize, Serialize};

use crate::fault::{Fault, FaultCounts, FaultSource};

/// How an episode ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// The stop condition labelled it (true: success).
    Labelled(bool),
    /// The step limit was reached unlabelled.
    StepLimit,
    /// A device, the policy or the selector failed; the fault says which, how and when.
    Fault(Fault),
    /// A stop was requested ([`nestdex_core::StopFlag`]: Ctrl-C, SIGTERM, an operator's
    /// button): the episode ended at the step it was noticed, with a stop event.
    Interrupted,
}

/// Per-episode compute-time accounting against the control period.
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
    /// Standard deviation of the step start times around their ideal schedule (s); 0 unless
    /// the loop is paced in real time.
    pub jitter_s: f64,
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

/// The signals of one pair, grown row by row during an episode.
pub(crate) struct Recorder {
    pub hand_q: Signal,
    pub hand_e: Signal,
    pub hand_raw: Signal,
    pub hand_cmd: Signal,
    pub arm_q: Signal,
    pub arm_e: Signal,
    pub arm_raw: Signal,
    pub arm_cmd: Signal,
    /// Clutch, skill and execution index: only in assisted episodes.
    pub assisted: Option<(Vec<f64>, Vec<i64>, Vec<i64>)>,
    pub frames: CameraFrames,
}

impl Recorder {
    pub fn new(hand_dof: usize, arm_dof: usize, camera: (usize, usize), assisted: bool) -> Self {
        let (w, h) = camera;
        Recorder {
            hand_q: Signal::with_cols(hand_dof),
            hand_e: Signal::with_cols(hand_dof),
            hand_raw: Signal::with_cols(hand_dof),
            hand_cmd: Signal::with_cols(hand_dof),
            arm_q: Signal::with_cols(arm_dof),
            arm_e: Signal::with_cols(arm_dof),
            arm_raw: Signal::with_cols(arm_dof),
            arm_cmd: Signal::with_cols(arm_dof),
            assisted: assisted.then(|| (Vec::new(), Vec::new(), Vec::new())),
            frames: CameraFrames::new(h, w),
        }
    }

    /// Reserves room for `steps` rows and `frames` camera frames, so recording that many
    /// does not allocate.
    pub fn reserve(&mut self, steps: usize, frames: usize) {
        for s in [
            &mut self.hand_q,
            &mut self.hand_e,
            &mut self.hand_raw,
            &mut self.hand_cmd,
            &mut self.arm_q,
            &mut self.arm_e,
            &mut self.arm_raw,
            &mut self.arm_cmd,
        ] {
            s.reserve(steps);
        }
        if let Some((c, k, r)) = &mut self.assisted {
            c.reserve(steps);
            k.reserve(steps);
            r.reserve(steps);
        }
        self.frames.reserve(frames);
    }

    /// One row of every signal. Rows have the widths given at construction (the runners
    /// check the devices' sizes up front), so pushing cannot fail.
    pub fn push(
        &mut self,
        hand: (&[f64], &[f64], &[f64], &[f64]),
        arm: (&[f64], &[f64], &[f64], &[f64]),
    ) {
        let _ = self.hand_q.push_row(hand.0);
        let _ = self.hand_e.push_row(hand.1);
        let _ = self.hand_raw.push_row(hand.2);
        let _ = self.hand_cmd.push_row(hand.3);
        let _ = self.arm_q.push_row(arm.0);
        let _ = self.arm_e.push_row(arm.1);
        let _ = self.arm_raw.push_row(arm.2);
        let _ = self.arm_cmd.push_row(arm.3);
    }

    /// The assisted columns of one row.
    pub fn push_assisted(&mut self, clutch: f64, skill: i64, exec: i64) {
        if let Some((c, s, r)) = &mut self.assisted {
            c.push(clutch);
            s.push(skill);
            r.push(exec);
        }
    }

    fn into_record(self) -> (PairRecord, CameraFrames) {
        let mut p = PairRecord::new(self.hand_q, self.hand_e);
        p.hand_command_raw = Some(self.hand_raw);
        p.hand_command = Some(self.hand_cmd);
        if self.arm_q.cols() > 0 {
            p.arm_q = Some(self.arm_q);
            p.arm_effort = Some(self.arm_e);
            p.arm_command_raw = Some(self.arm_raw);
            p.arm_command = Some(self.arm_cmd);
        }
        if let Some((c, s, r)) = self.assisted {
            p.clutch = Some(c);
            p.skill = Some(s);
            p.exec = Some(r);
        }
        (p, self.frames)
    }
}

/// Assembles the episode: pair records, cameras `wrist{k}`, events (clamped to the recorded
/// steps), outcome and the fault reason.
pub(crate) fn finish(
    time: Vec<f64>,
    recorders: Vec<Recorder>,
    mut events: Vec<Recorded>,
    outcome: Outcome,
    timing: DeadlineStats,
    faults: &FaultCounts,
) -> EpisodeResult {
    let steps = time.len();
    let mut episode = Episode::skill_demo(time, Signal::with_cols(0), Signal::with_cols(0));
    episode.pairs = recorders
        .into_iter()
        .enumerate()
        .map(|(k, r)| {
            let (p, frames) = r.into_record();
            if !frames.is_empty() {
                episode.cameras.insert(camera_name(k), frames);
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
        Outcome::StepLimit | Outcome::Interrupted => None,
    };
    if outcome == Outcome::Interrupted {
        episode
            .metadata
            .insert(META_OUTCOME.into(), "interrupted".into());
    }
    if let Outcome::Fault(f) = &outcome {
        episode
            .metadata
            .insert(META_FAULT_REASON.into(), f.message.clone());
    }
    for (k, v) in faults.metadata() {
        episode.metadata.insert(k, v);
    }
    EpisodeResult {
        episode,
        outcome,
        timing,
    }
}

/// The recorded name of pair `k`'s wrist camera.
pub fn camera_name(k: usize) -> String {
    format!("wrist{k}")
}

/// The metadata key an interrupted episode carries (value `interrupted`).
pub const META_OUTCOME: &str = "outcome";

/// The stop event at `step` (every pair), and the interrupted outcome.
pub(crate) fn interrupted(step: usize, events: &mut Vec<Recorded>) -> Outcome {
    events.push(Recorded {
        step,
        pair: None,
        kind: EventKind::OperatorStop,
        value: 0.0,
    });
    Outcome::Interrupted
}

/// The fault event of `f` (the episode ends on it), and the outcome naming it.
pub(crate) fn fault(f: Fault, events: &mut Vec<Recorded>) -> Outcome {
    events.push(Recorded {
        step: f.step,
        pair: f.pair,
        kind: EventKind::Fault,
        value: crate::fault::kind_code(f.kind),
    });
    Outcome::Fault(f)
}

/// The fault of pair `pair`'s device `source` (`what` names it in the message) at `step`.
pub(crate) fn device_fault<E: nestdex_hardware::Error>(
    (step, time): (usize, f64),
    pair: usize,
    source: FaultSource,
    what: &str,
    e: &E,
) -> Fault {
    Fault {
        pair: Some(pair),
        source,
        kind: e.kind(),
        step,
        time,
        message: format!("pair {pair} {what}: {e}"),
    }
}

/// A fault of a software stage (kind [`ErrorKind::Other`](nestdex_hardware::ErrorKind), or
/// `InvalidCommand` for a guard).
pub(crate) fn stage_fault(
    (step, time): (usize, f64),
    pair: Option<usize>,
    source: FaultSource,
    message: String,
) -> Fault {
    let kind = match source {
        FaultSource::ArmGuard | FaultSource::HandGuard => {
            nestdex_hardware::ErrorKind::InvalidCommand
        }
        _ => nestdex_hardware::ErrorKind::Other,
    };
    Fault {
        pair,
        source,
        kind,
        step,
        time,
        message,
    }
}

/// A fault of pair `pair`'s software stage `source` (`what` names it in the message).
pub(crate) fn pair_stage_fault(
    at: (usize, f64),
    pair: usize,
    source: FaultSource,
    what: &str,
    e: &dyn std::fmt::Display,
) -> Fault {
    stage_fault(at, Some(pair), source, format!("pair {pair} {what}: {e}"))
}

/// The [`EventKind::Other`] event `name` recording fault `f`, survived (the value is its
/// kind's code).
pub(crate) fn fault_event(f: &Fault, name: &str) -> Recorded {
    named_event(f.step, f.pair, name, crate::fault::kind_code(f.kind))
}

/// The clock a runner uses unless told otherwise: a [`WallClock`] when it paces in real time,
/// else a [`SimClock`].
pub(crate) fn default_clock(realtime: bool) -> Box<dyn Clock> {
    if realtime {
        Box::new(WallClock::new())
    } else {
        Box::new(SimClock)
    }
}

/// An [`EventKind::Other`] event named `name` for pair `pair` at `step`.
pub(crate) fn named_event(step: usize, pair: Option<usize>, name: &str, value: f64) -> Recorded {
    Recorded {
        step,
        pair,
        kind: EventKind::Other(name.into()),
        value,
    }
}

/// One [`EventKind::GuardClamp`] event per guard application that changed anything; the value
/// is the number of clamped (or rejected) joints.
pub(crate) fn record_guard(events: &mut Vec<Recorded>, step: usize, pair: usize, r: GuardReport) {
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

/// The success label event at `step`.
pub(crate) fn label_event(step: usize, ok: bool) -> Recorded {
    Recorded {
        step,
        pair: None,
        kind: EventKind::SuccessLabel,
        value: f64::from(u8::from(ok)),
    }
}

/// The time stamp of one control step, from a [`Clock`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tick {
    /// The step's time, in seconds since the episode started (what is recorded).
    pub time: f64,
    /// How late the step started against its slot (s), for a clock that paces the loop; its
    /// spread is the episode's jitter.
    pub late_s: Option<f64>,
}

/// Where a loop's steps get their time from, and whether it waits for them.
///
/// Three clocks come with the crate: [`SimClock`] (no waiting; step k is at k / rate, for
/// simulation and tests), [`WallClock`] (sleeps to each period's start: real-time pacing on a
/// robot), and [`ExternalClock`] (the caller's own timer sets the time through a
/// [`ClockHandle`]: a ROS 2 timer, a dora tick, a copper task).
pub trait Clock: Send {
    /// The episode starts now.
    fn start(&mut self) {}
    /// Step `step` begins; its slot on the ideal schedule starts `due` s after the episode's
    /// start. A pacing clock waits for the slot first.
    fn begin_step(&mut self, step: usize, due: f64) -> Tick;
}

impl<T: Clock + ?Sized> Clock for Box<T> {
    fn start(&mut self) {
        (**self).start()
    }
    fn begin_step(&mut self, step: usize, due: f64) -> Tick {
        (**self).begin_step(step, due)
    }
}

impl<T: Clock + ?Sized> Clock for &mut T {
    fn start(&mut self) {
        (**self).start()
    }
    fn begin_step(&mut self, step: usize, due: f64) -> Tick {
        (**self).begin_step(step, due)
    }
}

/// Simulated time: no waiting, step k is stamped k · period.
#[derive(Clone, Copy, Debug, Default)]
pub struct SimClock;

impl Clock for SimClock {
    fn begin_step(&mut self, _step: usize, due: f64) -> Tick {
        Tick {
            time: due,
            late_s: None,
        }
    }
}

/// Real-time pacing: each step waits for its slot (episode start + k · period) and is stamped
/// with the slot's time; how late it started is measured.
#[derive(Clone, Copy, Debug)]
pub struct WallClock {
    start: Instant,
}

impl Default for WallClock {
    fn default() -> Self {
        WallClock {
            start: Instant::now(),
        }
    }
}

impl WallClock {
    /// A wall clock (its episode start is set when the episode starts).
    pub fn new() -> Self {
        Self::default()
    }
}

impl Clock for WallClock {
    fn start(&mut self) {
        self.start = Instant::now();
    }

    fn begin_step(&mut self, _step: usize, due: f64) -> Tick {
        let slot = self.start + Duration::from_secs_f64(due);
        let now = Instant::now();
        if slot > now {
            std::thread::sleep(slot - now);
        }
        let late = Instant::now().saturating_duration_since(slot).as_secs_f64();
        Tick {
            time: due,
            late_s: Some(late),
        }
    }
}

/// The caller's time, shared with an [`ExternalClock`]: the caller's timer sets it before each
/// step. Cloning shares it.
#[derive(Clone, Debug, Default)]
pub struct ClockHandle(Arc<AtomicU64>);

impl ClockHandle {
    /// Sets the present time (s, any origin; the episode's first step is its zero).
    pub fn set(&self, seconds: f64) {
        self.0.store(seconds.to_bits(), Ordering::Release);
    }

    /// The present time.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Acquire))
    }
}

/// Time set from outside: steps are stamped with the handle's time, relative to the time at the
/// episode's first step; nothing waits (the caller's timer paces the loop).
#[derive(Clone, Debug, Default)]
pub struct ExternalClock {
    handle: ClockHandle,
    origin: Option<f64>,
}

impl ExternalClock {
    /// A clock and the handle its caller advances.
    pub fn new() -> (Self, ClockHandle) {
        let c = ExternalClock::default();
        let h = c.handle.clone();
        (c, h)
    }
}

impl Clock for ExternalClock {
    fn start(&mut self) {
        self.origin = None;
    }

    fn begin_step(&mut self, _step: usize, _due: f64) -> Tick {
        let now = self.handle.get();
        let origin = *self.origin.get_or_insert(now);
        Tick {
            time: now - origin,
            late_s: None,
        }
    }
}

/// Compute-time and schedule accounting of one episode.
pub(crate) struct Timer {
    period: f64,
    step_start: Instant,
    compute: Vec<f64>,
    lateness: Vec<f64>,
}

impl Timer {
    /// Accounting for `steps` steps at `rate_hz` (room reserved for them).
    pub fn new(rate_hz: f64, steps: usize) -> Self {
        Timer {
            period: 1.0 / rate_hz,
            step_start: Instant::now(),
            compute: Vec::with_capacity(steps),
            lateness: Vec::new(),
        }
    }

    /// The control period (s).
    pub fn period(&self) -> f64 {
        self.period
    }

    /// Marks the start of a step's computation (after any wait for its slot).
    pub fn begin(&mut self, tick: &Tick) {
        if let Some(late) = tick.late_s {
            if self.lateness.capacity() == 0 {
                self.lateness.reserve(self.compute.capacity());
            }
            self.lateness.push(late);
        }
        self.step_start = Instant::now();
    }

    /// Marks the end of the step's computation.
    pub fn end(&mut self) {
        self.compute.push(self.step_start.elapsed().as_secs_f64());
    }

    pub fn stats(&self) -> DeadlineStats {
        let mut stats = timing(&self.compute, self.period);
        if !self.lateness.is_empty() {
            let n = self.lateness.len() as f64;
            let mean = self.lateness.iter().sum::<f64>() / n;
            let var = self
                .lateness
                .iter()
                .map(|l| (l - mean).powi(2))
                .sum::<f64>()
                / n;
            stats.jitter_s = var.sqrt();
        }
        stats
    }
}

/// Steps whose recording room is reserved up front (10 min 55 s at 100 Hz); longer episodes
/// grow their buffers as they go.
pub(crate) const RESERVED_STEPS: usize = 1 << 16;

/// Median, p99, maximum and missed deadlines of per-step compute times.
pub fn timing(compute: &[f64], period: f64) -> DeadlineStats {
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
        jitter_s: 0.0,
    }
}

/// Copies a joint state into another of the same size (no allocation then).
pub(crate) fn copy_state(from: &nestdex_core::JointState, to: &mut nestdex_core::JointState) {
    to.q.clone_from(&from.q);
    to.effort.clone_from(&from.effort);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_counts_misses_and_orders_percentiles() {
        let compute: Vec<f64> = (1..=100).map(|i| f64::from(i) * 1e-4).collect();
        let t = timing(&compute, 0.0095);
        assert_eq!(t.steps, 100);
        assert_eq!(t.missed, 5); // 0.0096 … 0.0100
        assert!((t.max_s - 0.01).abs() < 1e-15);
        assert!((t.median_s - 0.0051).abs() < 1e-12 || (t.median_s - 0.0050).abs() < 1e-12);
        assert!((t.p99_s - 0.0099).abs() < 1e-12);
    }

    #[test]
    fn a_paced_clock_keeps_the_schedule() {
        let mut clock = WallClock::new();
        let mut timer = Timer::new(500.0, 10);
        let t0 = Instant::now();
        clock.start();
        for step in 0..10 {
            let tick = clock.begin_step(step, step as f64 * timer.period());
            assert_eq!(tick.time, step as f64 * 0.002);
            timer.begin(&tick);
            timer.end();
        }
        // Step 9 starts no earlier than 9 periods after the start.
        assert!(t0.elapsed().as_secs_f64() >= 9.0 * 0.002 - 1e-4);
        assert!(timer.stats().jitter_s < 0.002);
    }

    #[test]
    fn an_external_clock_stamps_the_callers_time_from_the_first_step() {
        let (mut clock, handle) = ExternalClock::new();
        clock.start();
        handle.set(100.5);
        assert_eq!(clock.begin_step(0, 0.0).time, 0.0);
        handle.set(100.53);
        let t = clock.begin_step(1, 0.01).time;
        assert!((t - 0.03).abs() < 1e-12, "{t}");
        // A new episode starts from zero again.
        clock.start();
        assert_eq!(clock.begin_step(0, 0.0).time, 0.0);
        assert_eq!(SimClock.begin_step(7, 0.07).time, 0.07);
    }
}
