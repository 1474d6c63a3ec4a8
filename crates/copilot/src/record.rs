//! What both runners share: per-pair recording, episode assembly, guard events, deadline
//! accounting and real-time pacing.

use std::time::{Duration, Instant};

use nestdex_data::{
    CameraFrames, Episode, Event as Recorded, EventKind, META_FAULT_REASON, PairRecord, Signal,
};
use nestdex_hardware::GuardReport;
use serde::{Deserialize, Serialize};

/// How an episode ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// The stop condition labelled it (true: success).
    Labelled(bool),
    /// The step limit was reached unlabelled.
    StepLimit,
    /// A device, the policy or the selector failed; the message names it.
    Fault(String),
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
    if let Outcome::Fault(msg) = &outcome {
        episode
            .metadata
            .insert(META_FAULT_REASON.into(), msg.clone());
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

/// A fault event for pair `pair` at `step`, and the outcome naming it.
pub(crate) fn fault(step: usize, pair: usize, msg: String, events: &mut Vec<Recorded>) -> Outcome {
    events.push(Recorded {
        step,
        pair: Some(pair),
        kind: EventKind::Fault,
        value: 0.0,
    });
    Outcome::Fault(msg)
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

/// Compute-time and schedule accounting of one episode.
pub(crate) struct Clock {
    period: f64,
    realtime: bool,
    start: Instant,
    step_start: Instant,
    compute: Vec<f64>,
    lateness: Vec<f64>,
}

impl Clock {
    pub fn new(rate_hz: f64, realtime: bool) -> Self {
        let now = Instant::now();
        Clock {
            period: 1.0 / rate_hz,
            realtime,
            start: now,
            step_start: now,
            compute: Vec::new(),
            lateness: Vec::new(),
        }
    }

    /// The control period (s).
    pub fn period(&self) -> f64 {
        self.period
    }

    /// Marks the start of step `step`; in real time, first waits for its slot.
    pub fn begin(&mut self, step: usize) {
        if self.realtime {
            let due = self.start + Duration::from_secs_f64(step as f64 * self.period);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            let now = Instant::now();
            self.lateness
                .push(now.saturating_duration_since(due).as_secs_f64());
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
        let mut clock = Clock::new(500.0, true);
        let t0 = Instant::now();
        for step in 0..10 {
            clock.begin(step);
            clock.end();
        }
        // Step 9 starts no earlier than 9 periods after the start.
        assert!(t0.elapsed().as_secs_f64() >= 9.0 * 0.002 - 1e-4);
        assert!(clock.stats().jitter_s < 0.002);
    }
}
