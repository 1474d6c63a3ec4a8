//! The autonomous runner: an outer (visuomotor) policy drives the same devices alone.

use nestdex_core::{
    ActionChunk, ActionCodec, ChunkPolicy, Ensembler, Error, ExecIndex, ImageView, JointState,
    Observation, ProprioHistory,
};
use nestdex_data::Event as Recorded;
use nestdex_hardware::{Camera, CommandGuard, DexterousHand, FollowerArm, Frame};
use serde::{Deserialize, Serialize};

use crate::fault::{self as faults, Fault, FaultCounts, FaultPolicy, FaultSource, Reaction};
use crate::record::{
    self, EpisodeResult, Outcome, RESERVED_STEPS, Recorder, Timer, copy_state, device_fault, fault,
    fault_event, named_event, pair_stage_fault, record_guard, stage_fault,
};

pub use nestdex_hardware::RobotPair;

/// Per-pair settings of the autonomous runner.
pub struct AutoSetup<D> {
    /// Decodes the policy's hand actions into hand commands: an H-VAE, or
    /// [`nestdex_core::IdentityCodec`] for a policy trained on commands.
    pub codec: D,
    /// The arm's guard.
    pub arm_guard: CommandGuard,
    /// The hand's guard.
    pub hand_guard: CommandGuard,
}

/// Settings of the autonomous runner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AutonomousConfig {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Read (and record) camera frames every this many steps; the policy sees the latest
    /// frame, as in training.
    pub camera_every: usize,
    /// Query the policy every this many steps (1: every step, as temporal ensembling
    /// expects); between queries the ensembler coasts on stored predictions.
    pub query_every: usize,
    /// Pace the loop in real time.
    #[serde(default)]
    pub realtime: bool,
    /// What device faults do, as in the copilot ([`FaultPolicy::default`]: a timeout or an
    /// unusable reading holds every pair's last safe commands and retries for up to 5 cycles,
    /// a camera timeout reuses the previous frame up to 3 times, a refused command is recorded,
    /// a disconnect ends the episode).
    #[serde(default)]
    pub faults: FaultPolicy,
}

impl Default for AutonomousConfig {
    fn default() -> Self {
        AutonomousConfig {
            rate_hz: 100.0,
            camera_every: 5,
            query_every: 1,
            realtime: false,
            faults: FaultPolicy::default(),
        }
    }
}

/// Outer policy + ensembler + per-pair [`ActionCodec`] decode → guards → arm and hand commands.
///
/// The policy's observation history holds one entry per step: for each pair in order
/// `[arm q, arm effort, hand q, hand effort]` (the layout `nestdex-data`'s outer samples use);
/// `images` holds the latest frame of each pair's camera. Its chunk rows hold, per pair,
/// `[arm command (arm dof), hand action (codec latent dim)]`. The ensembled row is split, each
/// hand action decoded into a full hand command, and both pass the pair's guards.
pub struct Autonomous<A, H, K, P, E, D> {
    devices: Vec<RobotPair<A, H, K>>,
    setups: Vec<AutoSetup<D>>,
    policy: P,
    ensembler: E,
    config: AutonomousConfig,
    stop: Option<nestdex_core::StopFlag>,
    history: ProprioHistory,
    chunk: ActionChunk,
}

impl<A, H, K, P, E, D> Autonomous<A, H, K, P, E, D>
where
    A: FollowerArm,
    H: DexterousHand,
    K: Camera,
    P: ChunkPolicy,
    E: Ensembler,
    D: ActionCodec,
{
    /// A runner over matching lists of devices and setups. Checks that the policy's action
    /// dimension is Σ (arm dof + codec latent dim) and each codec's command dimension the hand's.
    pub fn new(
        devices: Vec<RobotPair<A, H, K>>,
        setups: Vec<AutoSetup<D>>,
        policy: P,
        ensembler: E,
        config: AutonomousConfig,
    ) -> nestdex_core::Result<Self> {
        if devices.is_empty() || devices.len() != setups.len() {
            return Err(Error::Config(format!(
                "autonomous runner: {} device pairs for {} setups (need the same non-zero count)",
                devices.len(),
                setups.len()
            )));
        }
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0) || config.query_every == 0 {
            return Err(Error::Config(format!(
                "autonomous runner: rate {} Hz and query interval {} must be positive",
                config.rate_hz, config.query_every
            )));
        }
        let mut action_dim = 0;
        let mut state_dim = 0;
        for (k, (d, s)) in devices.iter().zip(&setups).enumerate() {
            if s.codec.command_dim() != d.hand.dof()
                || s.hand_guard.config().lower.len() != d.hand.dof()
                || s.arm_guard.config().lower.len() != d.arm.dof()
            {
                return Err(Error::Config(format!(
                    "autonomous pair {k}: hand has {} joints, its codec decodes {} and its guard has {}; arm has {} joints, its guard {}",
                    d.hand.dof(),
                    s.codec.command_dim(),
                    s.hand_guard.config().lower.len(),
                    d.arm.dof(),
                    s.arm_guard.config().lower.len()
                )));
            }
            action_dim += d.arm.dof() + s.codec.latent_dim();
            state_dim += 2 * (d.arm.dof() + d.hand.dof());
        }
        if policy.action_dim() != action_dim || ensembler.dim() != action_dim {
            return Err(Error::Config(format!(
                "autonomous runner: the pairs need {action_dim}-D actions (arm commands + hand actions), the policy predicts {}-D and the ensembler holds {}-D",
                policy.action_dim(),
                ensembler.dim()
            )));
        }
        let chunk = ActionChunk::zeros(policy.horizon(), action_dim);
        Ok(Autonomous {
            stop: None,
            devices,
            setups,
            policy,
            ensembler,
            config,
            history: ProprioHistory::new(1, state_dim)?,
            chunk,
        })
    }

    /// The devices.
    pub fn devices(&self) -> &[RobotPair<A, H, K>] {
        &self.devices
    }

    /// The devices, mutably (to reset a simulated scene between episodes).
    pub fn devices_mut(&mut self) -> &mut [RobotPair<A, H, K>] {
        &mut self.devices
    }

    /// The setups, mutably (to reset guards between episodes).
    pub fn setups_mut(&mut self) -> &mut [AutoSetup<D>] {
        &mut self.setups
    }

    /// The policy.
    pub fn policy(&self) -> &P {
        &self.policy
    }

    /// Ends the runner and hands back its policy (to run it on the next episode's devices
    /// without loading it again).
    pub fn into_policy(self) -> P {
        self.policy
    }

    /// Watches `flag`: once it is requested, the running episode ends before its next step —
    /// every pair is sent its guards' last safe commands, a stop event is recorded and the
    /// outcome is [`Outcome::Interrupted`] — and every later episode ends at once.
    pub fn set_stop(&mut self, flag: nestdex_core::StopFlag) {
        self.stop = Some(flag);
    }

    fn hold_last_safe(&mut self) {
        for (dev, setup) in self.devices.iter_mut().zip(&self.setups) {
            let _ = dev.arm.command(setup.arm_guard.last_safe());
            let _ = dev.hand.command(setup.hand_guard.last_safe());
        }
    }

    /// Runs one episode of at most `max_steps` steps; `label(step)` may end it with a success
    /// label. The ensembler and the policy are reset first. A device or policy error holds the
    /// last safe commands and ends the episode marked, as in the copilot.
    pub fn run_episode(
        &mut self,
        max_steps: usize,
        mut label: impl FnMut(usize, &Self) -> Option<bool>,
    ) -> EpisodeResult {
        self.ensembler.clear();
        self.policy.reset();
        self.history.clear();
        let n = self.devices.len();
        let mut rec: Vec<Recorder> = self
            .devices
            .iter()
            .map(|d| Recorder::new(d.hand.dof(), d.arm.dof(), d.camera.size(), false))
            .collect();
        let mut hand: Vec<JointState> = self
            .devices
            .iter()
            .map(|d| JointState::zeros(d.hand.dof()))
            .collect();
        let mut arm: Vec<JointState> = self
            .devices
            .iter()
            .map(|d| JointState::zeros(d.arm.dof()))
            .collect();
        let mut frames: Vec<Frame> = (0..n)
            .map(|_| Frame {
                image: nestdex_core::RgbImage {
                    width: 0,
                    height: 0,
                    rgb: Vec::new(),
                },
                timestamp: 0.0,
            })
            .collect();
        let mut state = vec![0.0; self.history.dim()];
        let mut action = vec![0.0; self.chunk.dim()];
        let mut hand_raw: Vec<Vec<f64>> = hand.iter().map(|s| vec![0.0; s.dof()]).collect();
        let mut hand_safe: Vec<Vec<f64>> = self
            .setups
            .iter()
            .map(|s| s.hand_guard.last_safe().to_vec())
            .collect();
        let mut arm_safe: Vec<Vec<f64>> = self
            .setups
            .iter()
            .map(|s| s.arm_guard.last_safe().to_vec())
            .collect();
        let mut events: Vec<Recorded> = Vec::new();
        let reserve = max_steps.min(RESERVED_STEPS);
        for r in &mut rec {
            r.reserve(reserve, reserve / self.config.camera_every.max(1) + 1);
        }
        let mut time = Vec::with_capacity(reserve);
        let mut timer = Timer::new(self.config.rate_hz, reserve);
        let mut clock = record::default_clock(self.config.realtime);
        clock.start();
        let policy = self.config.faults.clone();
        let mut counts = FaultCounts::default();
        let mut held_in_a_row = 0usize;
        // The readings of the last cycle whose sensing succeeded (what a held cycle records),
        // the last raw arm command of each pair, and each camera's misses in a row.
        let mut good_arm = arm.clone();
        let mut good_hand = hand.clone();
        let mut arm_raw_last = arm_safe.clone();
        let mut camera_misses = vec![0usize; n];
        let mut has_frame = vec![false; n];
        let mut outcome = Outcome::StepLimit;
        'steps: for step in 0..max_steps {
            if self.stop.as_ref().is_some_and(|f| f.is_requested()) {
                outcome = record::interrupted(step, &mut events);
                break 'steps;
            }
            let tick = clock.begin_step(step, step as f64 * timer.period());
            timer.begin(&tick);
            let when = (step, tick.time);
            // 1. Sense every pair. A timeout or unusable reading within the fault policy's
            //    retries holds the whole cycle: every pair is re-sent its last safe commands
            //    and recorded with the last good readings.
            // Steps 1–3 of the cycle; a held cycle leaves the block early.
            let mut cycle_held = false;
            'cycle: {
                if let Err(f) = sense(&mut self.devices, &mut arm, &mut hand, when) {
                    counts.count(f.kind);
                    if policy.reaction(f.kind, held_in_a_row) != Reaction::Hold {
                        outcome = fault(f, &mut events);
                        break 'steps;
                    }
                    events.push(fault_event(&f, faults::events::HELD));
                    self.hold_last_safe();
                    for k in 0..n {
                        rec[k].push(
                            (
                                &good_hand[k].q,
                                &good_hand[k].effort,
                                &hand_raw[k],
                                &hand_safe[k],
                            ),
                            (
                                &good_arm[k].q,
                                &good_arm[k].effort,
                                &arm_raw_last[k],
                                &arm_safe[k],
                            ),
                        );
                    }
                    cycle_held = true;
                    break 'cycle;
                }
                let mut at = 0;
                for k in 0..n {
                    copy_state(&arm[k], &mut good_arm[k]);
                    copy_state(&hand[k], &mut good_hand[k]);
                    for part in [&arm[k].q, &arm[k].effort, &hand[k].q, &hand[k].effort] {
                        state[at..at + part.len()].copy_from_slice(part);
                        at += part.len();
                    }
                    if !step.is_multiple_of(self.config.camera_every.max(1)) {
                        continue;
                    }
                    match self.devices[k].camera.read_frame(&mut frames[k]) {
                        Ok(()) => {
                            has_frame[k] = true;
                            camera_misses[k] = 0;
                        }
                        Err(e) => {
                            let f = device_fault(when, k, FaultSource::Camera, "camera", &e);
                            counts.count(f.kind);
                            if f.kind != nestdex_hardware::ErrorKind::Timeout
                                || camera_misses[k] >= policy.camera_stale_frames
                            {
                                outcome = fault(f, &mut events);
                                break 'steps;
                            }
                            // Reuse the previous frame (the policy sees it again).
                            camera_misses[k] += 1;
                            if has_frame[k] {
                                counts.reused_frames += 1;
                            }
                            events.push(named_event(
                                step,
                                Some(k),
                                faults::events::FRAME_REUSED,
                                f64::from(u8::from(has_frame[k])),
                            ));
                        }
                    }
                }
                if let Err(e) = self.history.push(&state) {
                    outcome = fault(
                        stage_fault(when, None, FaultSource::Policy, format!("robot state: {e}")),
                        &mut events,
                    );
                    break 'steps;
                }
                // 2. Policy → ensembler.
                if step.is_multiple_of(self.config.query_every) || self.ensembler.is_empty() {
                    let images: Result<Vec<ImageView<'_>>, _> = frames
                        .iter()
                        .map(|f| ImageView::new(f.image.width, f.image.height, &f.image.rgb))
                        .collect();
                    let predicted = images.and_then(|images| {
                        let obs = Observation {
                            history: &self.history,
                            images: &images,
                            index: ExecIndex(step),
                        };
                        self.policy.predict(&obs, &mut self.chunk)?;
                        self.ensembler.add(&self.chunk)
                    });
                    if let Err(e) = predicted {
                        outcome = fault(
                            stage_fault(
                                when,
                                None,
                                FaultSource::Policy,
                                format!("outer policy: {e}"),
                            ),
                            &mut events,
                        );
                        break 'steps;
                    }
                }
                if let Err(e) = self.ensembler.next(&mut action) {
                    outcome = fault(
                        stage_fault(
                            when,
                            None,
                            FaultSource::Ensembler,
                            format!("ensembler: {e}"),
                        ),
                        &mut events,
                    );
                    break 'steps;
                }
                // 3. Split, decode, guard, act, record.
                let mut at = 0;
                for k in 0..n {
                    let dev = &mut self.devices[k];
                    let setup = &mut self.setups[k];
                    let (ad, ld) = (dev.arm.dof(), setup.codec.latent_dim());
                    let arm_raw = &action[at..at + ad];
                    let latent = &action[at + ad..at + ad + ld];
                    at += ad + ld;
                    if let Err(e) = setup.codec.decode(latent, &mut hand_raw[k]) {
                        outcome = fault(
                            pair_stage_fault(when, k, FaultSource::Decoder, "hand decode", &e),
                            &mut events,
                        );
                        break 'steps;
                    }
                    let arm_report = match setup.arm_guard.apply(arm_raw, &mut arm_safe[k]) {
                        Ok(r) => r,
                        Err(e) => {
                            outcome = fault(
                                pair_stage_fault(when, k, FaultSource::ArmGuard, "arm guard", &e),
                                &mut events,
                            );
                            break 'steps;
                        }
                    };
                    let hand_report = match setup.hand_guard.apply(&hand_raw[k], &mut hand_safe[k])
                    {
                        Ok(r) => r,
                        Err(e) => {
                            outcome = fault(
                                pair_stage_fault(when, k, FaultSource::HandGuard, "hand guard", &e),
                                &mut events,
                            );
                            break 'steps;
                        }
                    };
                    arm_raw_last[k].copy_from_slice(arm_raw);
                    // A refused command is recorded and the loop goes on (the device keeps its
                    // previous target); a timeout on a command is survived like a sensing timeout.
                    let sent = [
                        dev.arm
                            .command(&arm_safe[k])
                            .map_err(|e| device_fault(when, k, FaultSource::Arm, "arm", &e)),
                        dev.hand
                            .command(&hand_safe[k])
                            .map_err(|e| device_fault(when, k, FaultSource::Hand, "hand", &e)),
                    ];
                    for f in sent.into_iter().filter_map(Result::err) {
                        counts.count(f.kind);
                        match policy.reaction(f.kind, held_in_a_row) {
                            Reaction::Record => {
                                counts.refused_commands += 1;
                                events.push(fault_event(&f, faults::events::REFUSED));
                            }
                            Reaction::Hold => {
                                cycle_held = true;
                                events.push(fault_event(&f, faults::events::HELD));
                            }
                            Reaction::Stop => {
                                outcome = fault(f, &mut events);
                                break 'steps;
                            }
                        }
                    }
                    let r = &mut rec[k];
                    if step.is_multiple_of(self.config.camera_every.max(1)) {
                        let _ = r.frames.push(step, &frames[k].image.rgb);
                    }
                    r.push(
                        (&hand[k].q, &hand[k].effort, &hand_raw[k], &hand_safe[k]),
                        (&arm[k].q, &arm[k].effort, arm_raw, &arm_safe[k]),
                    );
                    for rep in [arm_report, hand_report] {
                        record_guard(&mut events, step, k, rep);
                    }
                }
            }
            if cycle_held {
                held_in_a_row += 1;
                counts.held_cycles += 1;
            } else if held_in_a_row > 0 {
                events.push(named_event(
                    step,
                    None,
                    faults::events::RECOVERED,
                    held_in_a_row as f64,
                ));
                counts.recoveries += 1;
                held_in_a_row = 0;
            }
            time.push(tick.time);
            timer.end();
            if let Some(ok) = label(step, self) {
                events.push(record::label_event(step, ok));
                outcome = Outcome::Labelled(ok);
                break;
            }
        }
        if matches!(outcome, Outcome::Fault(_) | Outcome::Interrupted) {
            self.hold_last_safe();
        }
        record::finish(time, rec, events, outcome, timer.stats(), &counts)
    }
}

/// Reads every pair's arm and hand; the first error, or the first reading that is not finite
/// ([`nestdex_hardware::ErrorKind::InvalidReading`]), is returned as a fault.
fn sense<A: FollowerArm, H: DexterousHand, K>(
    devices: &mut [RobotPair<A, H, K>],
    arm: &mut [JointState],
    hand: &mut [JointState],
    when: (usize, f64),
) -> Result<(), Fault> {
    let finite = |s: &JointState| s.q.iter().chain(&s.effort).all(|v| v.is_finite());
    for (k, dev) in devices.iter_mut().enumerate() {
        dev.arm
            .read_state(&mut arm[k])
            .map_err(|e| device_fault(when, k, FaultSource::Arm, "arm", &e))?;
        dev.hand
            .read_state(&mut hand[k])
            .map_err(|e| device_fault(when, k, FaultSource::Hand, "hand", &e))?;
        for (ok, source, what) in [
            (finite(&arm[k]), FaultSource::Arm, "arm"),
            (finite(&hand[k]), FaultSource::Hand, "hand"),
        ] {
            if !ok {
                return Err(device_fault(
                    when,
                    k,
                    source,
                    what,
                    &nestdex_hardware::ErrorKind::InvalidReading,
                ));
            }
        }
    }
    Ok(())
}
