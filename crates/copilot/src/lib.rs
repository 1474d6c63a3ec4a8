//! # nestdex-copilot
//!
//! The copilot-assisted teleoperation loop of NestDex (Section 4.2) for one or more arm–hand
//! pairs, generic over the hardware traits of `nestdex-hardware`, any [`ChunkPolicy`] and
//! [`Ensembler`], and any [`SelectionService`] (a [`SkillSelector`] wrapped in
//! [`Blocking`](nestdex_core::Blocking), or a background selector for a slow server). Each
//! control step, for every pair:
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
//! The loop runs one control cycle per [`Copilot::step`], at the time a [`Clock`] gives
//! ([`SimClock`], [`WallClock`] for real-time pacing, or an [`ExternalClock`] the caller's own
//! timer advances), so a robot stack's timer callback can drive it; [`Copilot::run_episode`]
//! is the whole loop.
//!
//! Device faults are data ([`Fault`]: pair, device, [`ErrorKind`](nestdex_hardware::ErrorKind),
//! step, time, message) met by a [`FaultPolicy`]: a timeout holds every pair's last safe
//! commands and retries (5 cycles by default), a refused command is recorded, a camera timeout
//! reuses the previous frame, a disconnect ends the episode at once. An episode that ends on a
//! fault is returned complete up to its last full step, every device sent its guard's last
//! safe command, marked with a fault event and the `fault_reason` metadata. Compute time per step is accounted against the control period
//! ([`DeadlineStats`]); with `realtime` on, the loop sleeps to each period's start and reports
//! its jitter.
//!
//! [`Autonomous`] runs a trained outer policy on the same devices and guards: the policy's chunk
//! is ensembled, each pair's hand action decoded by an [`ActionCodec`] (the H-VAE or the
//! identity) and both commands guarded, with the same recording, faults and accounting.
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
//! let selector = nestdex_core::Blocking::new(nestdex_select_stub::First);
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

mod assisted;
mod autonomous;
pub mod collect;
pub mod fault;
mod record;

pub use assisted::{ControlSession, Copilot, CopilotConfig, PairDevices, PairSetup, StepStatus};
pub use autonomous::{AutoSetup, Autonomous, AutonomousConfig, RobotPair};
pub use collect::{
    Attempt, CollectDriver, Diagnosis, OperatorHand, OperatorHands, OperatorIntent, OperatorModel,
    Platform, RolloutDriver, RunError, RunSpec, StepLimits, StopRule, Summary, TaskJudge, Tasks,
    run_copilot, run_rollouts,
};
pub use fault::{Fault, FaultCounts, FaultPolicy, FaultSource};
pub use record::{
    Clock, ClockHandle, DeadlineStats, EpisodeResult, ExternalClock, META_OUTCOME, Outcome,
    SimClock, Tick, WallClock, camera_name, timing,
};

#[cfg(doc)]
use nestdex_clutch::{ClutchExecutor, Event};
#[cfg(doc)]
use nestdex_core::{
    ActionCodec, ChunkPolicy, Ensembler, LeaderFollowerMap, SelectionService, SkillSelector,
};
#[cfg(doc)]
use nestdex_data::Episode;
#[cfg(doc)]
use nestdex_hardware::CommandGuard;
