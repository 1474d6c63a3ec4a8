//! Faults as data: what failed, where and when, and what the loop does about each kind.

use nestdex_hardware::ErrorKind;
use serde::{Deserialize, Serialize};

/// Where a fault came from: a device of a pair, or a stage of the loop's own computation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum FaultSource {
    /// The operator's leader arm.
    Leader,
    /// The leader's clutch.
    Clutch,
    /// The follower arm.
    Arm,
    /// The hand.
    Hand,
    /// The wrist camera.
    Camera,
    /// The leader → follower arm map.
    ArmMap,
    /// The arm's command guard.
    ArmGuard,
    /// The hand's command guard.
    HandGuard,
    /// The clutch executor (inner policies, ensembler).
    Executor,
    /// The skill-selection service.
    Selector,
    /// The outer policy (autonomous runner).
    Policy,
    /// The outer policy's ensembler (autonomous runner).
    Ensembler,
    /// A hand-action decoder (autonomous runner).
    Decoder,
}

impl FaultSource {
    /// True for the five devices of a pair (leader, clutch, arm, hand, camera).
    pub fn is_device(self) -> bool {
        matches!(
            self,
            FaultSource::Leader
                | FaultSource::Clutch
                | FaultSource::Arm
                | FaultSource::Hand
                | FaultSource::Camera
        )
    }
}

/// One fault: which pair and source, its [`ErrorKind`], when, and the driver's message.
///
/// Displays as its message (`pair 0 hand: stub device 'hand': stopped answering …`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// The pair (None: the whole robot, e.g. the outer policy).
    pub pair: Option<usize>,
    /// The device or stage.
    pub source: FaultSource,
    /// The kind (software stages report [`ErrorKind::Other`], guards
    /// [`ErrorKind::InvalidCommand`]).
    pub kind: ErrorKind,
    /// The control step.
    pub step: usize,
    /// The step's time (s since the episode's start).
    pub time: f64,
    /// What happened, naming the pair and the device.
    pub message: String,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Fault {}

/// What the copilot does about device faults of each kind.
///
/// Software faults (executor, selection, guards, the arm map) always end the episode, as do
/// [`ErrorKind::Disconnected`] and [`ErrorKind::Other`] device errors.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultPolicy {
    /// A device timeout, or a reading that is not finite
    /// ([`ErrorKind::InvalidReading`]), holds the cycle — every pair is re-sent its last safe commands, the
    /// readings of the last full step are kept — and the next cycle retries. After this many
    /// consecutive held cycles the episode ends (default 5: 50 ms at 100 Hz; 0 ends it at the
    /// first timeout).
    pub timeout_retries: usize,
    /// A command refused as [`ErrorKind::InvalidCommand`] or [`ErrorKind::LimitViolation`] is
    /// recorded and the loop goes on (the device keeps its previous target); with this set, it
    /// ends the episode instead.
    pub stop_on_refused_command: bool,
    /// A camera timeout reuses the pair's previous frame for up to this many consecutive reads
    /// (default 3), then ends the episode.
    pub camera_stale_frames: usize,
}

impl Default for FaultPolicy {
    fn default() -> Self {
        FaultPolicy {
            timeout_retries: 5,
            stop_on_refused_command: false,
            camera_stale_frames: 3,
        }
    }
}

impl FaultPolicy {
    /// Every device error ends the episode (the behaviour before fault policies).
    pub fn strict() -> Self {
        FaultPolicy {
            timeout_retries: 0,
            stop_on_refused_command: true,
            camera_stale_frames: 0,
        }
    }

    /// How a device error of `kind` is met after `held_in_a_row` consecutive held cycles.
    pub(crate) fn reaction(&self, kind: ErrorKind, held_in_a_row: usize) -> Reaction {
        match kind {
            ErrorKind::Timeout | ErrorKind::InvalidReading
                if held_in_a_row < self.timeout_retries =>
            {
                Reaction::Hold
            }
            ErrorKind::InvalidCommand | ErrorKind::LimitViolation
                if !self.stop_on_refused_command =>
            {
                Reaction::Record
            }
            _ => Reaction::Stop,
        }
    }
}

/// How a device error is met.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Reaction {
    /// Hold this cycle (a timeout within the retries).
    Hold,
    /// Record it and go on (a refused command).
    Record,
    /// End the episode.
    Stop,
}

/// Counts of the faults an episode met and survived; written to the episode's metadata
/// (`faults.<kind>`, `faults.held_cycles`, `faults.recoveries`, `faults.reused_frames`) when any
/// is non-zero.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultCounts {
    /// Device faults by kind, in [`ErrorKind::ALL`] order.
    pub by_kind: [usize; 6],
    /// Cycles held after a timeout.
    pub held_cycles: usize,
    /// Times the loop resumed normal cycles after holding.
    pub recoveries: usize,
    /// Camera frames reused after a camera timeout.
    pub reused_frames: usize,
    /// Commands a device refused and the loop went on.
    pub refused_commands: usize,
}

impl FaultCounts {
    /// Counts one fault of `kind`.
    pub fn count(&mut self, kind: ErrorKind) {
        if let Some(i) = ErrorKind::ALL.iter().position(|&k| k == kind) {
            self.by_kind[i] += 1;
        }
    }

    /// Faults of `kind` met.
    pub fn of(&self, kind: ErrorKind) -> usize {
        ErrorKind::ALL
            .iter()
            .position(|&k| k == kind)
            .map_or(0, |i| self.by_kind[i])
    }

    /// All device faults met.
    pub fn total(&self) -> usize {
        self.by_kind.iter().sum()
    }

    /// The metadata entries (empty when nothing happened).
    pub fn metadata(&self) -> Vec<(String, String)> {
        if self.total() == 0 && self.held_cycles == 0 && self.reused_frames == 0 {
            return Vec::new();
        }
        let mut m: Vec<(String, String)> = ErrorKind::ALL
            .iter()
            .zip(&self.by_kind)
            .filter(|(_, n)| **n > 0)
            .map(|(k, n)| (format!("faults.{}", k.name()), n.to_string()))
            .collect();
        m.push(("faults.held_cycles".into(), self.held_cycles.to_string()));
        m.push(("faults.recoveries".into(), self.recoveries.to_string()));
        m.push((
            "faults.reused_frames".into(),
            self.reused_frames.to_string(),
        ));
        m.push((
            "faults.refused_commands".into(),
            self.refused_commands.to_string(),
        ));
        m
    }
}

/// Recorded event names of survived faults ([`nestdex_data::EventKind::Other`]); the value is
/// the [`ErrorKind`]'s position in [`ErrorKind::ALL`], or for a recovery the number of cycles
/// held.
pub mod events {
    /// A cycle held after a device timeout.
    pub const HELD: &str = "fault_hold";
    /// Normal cycles resumed after holding.
    pub const RECOVERED: &str = "fault_recovered";
    /// A camera frame reused after a camera timeout.
    pub const FRAME_REUSED: &str = "camera_frame_reused";
    /// A device refused a command and the loop went on.
    pub const REFUSED: &str = "command_refused";
}

/// The position of `kind` in [`ErrorKind::ALL`] as an event value.
pub(crate) fn kind_code(kind: ErrorKind) -> f64 {
    ErrorKind::ALL
        .iter()
        .position(|&k| k == kind)
        .unwrap_or(ErrorKind::ALL.len() - 1) as f64
}
