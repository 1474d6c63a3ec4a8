//! The copilot inside someone else's control loop, in the shape a ROS 2 node, a dora operator
//! or a copper task gives it: the devices are *latest-message* subscribers — a robot node on
//! another thread publishes readings and camera frames and takes commands — and a timer owned
//! by the caller steps the copilot one cycle at a time at 100 Hz.
//!
//! A device hands the copilot the newest message it holds. It waits (briefly) for the reading
//! that follows the last command, and reports [`ErrorKind::Timeout`] when what it holds is older
//! than a set age (3 cycles by default); the copilot's fault policy then holds the robot and
//! retries, and ends the episode if the publisher stays silent.
//!
//! The robot node here drives the embedded simulator (the bottle grasp), so the recorded
//! episode can be compared with [`Copilot::run_episode`] on the same scene: they are equal
//! (`tests/integration/external_loop.rs`).
//!
//! Run: `cargo run --release --example external_loop [-- --seed N --fast]` (`--fast`: step as
//! fast as the robot node answers instead of at 100 Hz).

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use nestdex::clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, ReplayPolicy, SkillSlot};
use nestdex::copilot::{
    Copilot, CopilotConfig, EpisodeResult, ExternalClock, PairDevices, PairSetup, StepStatus,
};
use nestdex::core::{Blocking, ClutchReading, JointState, SkillId, SkillSpec};
use nestdex::ensemble::TemporalEnsembler;
use nestdex::hardware::stub::{ScriptedClutch, ScriptedLeader};
use nestdex::hardware::{
    Camera, Clutch, CommandGuard, DexterousHand, ErrorKind, ErrorType, FollowerArm, Frame,
    GuardConfig, LeaderArm,
};
use nestdex::kinematics::robots;
use nestdex::select::ScriptedSelector;
use nestdex::sim::camera::CameraConfig;
use nestdex::sim::devices::{SimArm, SimCamera, SimHand};
use nestdex::sim::operator::OperatorStyle;
use nestdex::sim::scene::closing_command;
use nestdex::sim::tasks::{Judge, TaskInstance, TaskKind};
use nestdex::sim::world::WorldConfig;

/// One skill: close the hand along the simulator's closing posture over 3 s.
const SKILL_STEPS: usize = 300;
/// How many cycles old a message may be before a device reports a timeout.
pub const MAX_AGE_CYCLES: u64 = 3;

/// What the robot node publishes once per control period: every reading, stamped with the
/// number of commands it has executed, and the task judge's verdict.
#[derive(Clone, Debug)]
struct Readings {
    stamp: u64,
    leader: Vec<f64>,
    clutch: f64,
    hand: JointState,
    arm: JointState,
    frame: Frame,
    verdict: Option<bool>,
}

#[derive(Default)]
struct Topics {
    readings: Option<Readings>,
    arm_command: Option<Vec<f64>>,
    hand_command: Option<(u64, Vec<f64>)>,
    /// Hand commands sent by the copilot (one per completed cycle).
    sent: u64,
    closed: bool,
}

/// The message bus between the copilot's thread and the robot node (a stand-in for ROS 2
/// topics or dora streams): one lock, one condition variable.
#[derive(Clone, Default)]
pub struct Bus(Arc<(Mutex<Topics>, Condvar)>);

impl Bus {
    fn lock(&self) -> MutexGuard<'_, Topics> {
        self.0.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn publish(&self, r: Readings) {
        self.lock().readings = Some(r);
        self.0.1.notify_all();
    }

    /// Waits up to `wait` for readings stamped at least `need`; the lock and whether they came.
    fn wait_for(&self, need: impl Fn(&Topics) -> u64, wait: Duration) -> MutexGuard<'_, Topics> {
        let deadline = Instant::now() + wait;
        let mut t = self.lock();
        loop {
            if t.readings.as_ref().is_some_and(|r| r.stamp >= need(&t)) {
                return t;
            }
            let now = Instant::now();
            if now >= deadline || t.closed {
                return t;
            }
            t = self
                .0
                .1
                .wait_timeout(t, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// Ends the session: the robot node stops.
    pub fn close(&self) {
        self.lock().closed = true;
        self.0.1.notify_all();
    }
}

/// A latest-message device on the copilot's side of the bus.
#[derive(Clone)]
pub struct Subscriber {
    bus: Bus,
    /// How long a read waits for the reading after the last command.
    wait: Duration,
    max_age: u64,
    dof: usize,
    limits: Vec<(f64, f64)>,
    camera: (usize, usize),
}

impl Subscriber {
    /// The newest readings, if at most `max_age` commands old; else a timeout.
    fn latest<R>(&self, f: impl FnOnce(&Readings) -> R) -> Result<R, ErrorKind> {
        let t = self.bus.wait_for(|t| t.sent, self.wait);
        match &t.readings {
            Some(r) if t.sent.saturating_sub(r.stamp) <= self.max_age => Ok(f(r)),
            _ => Err(ErrorKind::Timeout),
        }
    }
}

// A simple driver can use the kind itself as its error (as with embedded-hal).
impl ErrorType for Subscriber {
    type Error = ErrorKind;
}

impl LeaderArm for Subscriber {
    fn dof(&self) -> usize {
        self.dof
    }
    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), ErrorKind> {
        self.latest(|r| q.copy_from_slice(&r.leader))
    }
}

impl Clutch for Subscriber {
    fn read(&mut self) -> Result<ClutchReading, ErrorKind> {
        self.latest(|r| ClutchReading(r.clutch))
    }
}

impl FollowerArm for Subscriber {
    fn dof(&self) -> usize {
        self.dof
    }
    fn command(&mut self, q: &[f64]) -> Result<(), ErrorKind> {
        let mut t = self.bus.lock();
        match &mut t.arm_command {
            Some(c) => c.copy_from_slice(q),
            None => t.arm_command = Some(q.to_vec()),
        }
        Ok(())
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), ErrorKind> {
        self.latest(|r| state.clone_from(&r.arm))
    }
}

impl DexterousHand for Subscriber {
    fn dof(&self) -> usize {
        self.dof
    }
    fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
    fn command(&mut self, q: &[f64]) -> Result<(), ErrorKind> {
        let mut t = self.bus.lock();
        let seq = t.sent;
        t.hand_command = Some((seq, q.to_vec()));
        t.sent += 1;
        drop(t);
        self.bus.0.1.notify_all();
        Ok(())
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), ErrorKind> {
        self.latest(|r| state.clone_from(&r.hand))
    }
}

impl Camera for Subscriber {
    fn size(&self) -> (usize, usize) {
        self.camera
    }
    fn read_frame(&mut self, frame: &mut Frame) -> Result<(), ErrorKind> {
        self.latest(|r| frame.clone_from(&r.frame))
    }
}

/// The simulated robot of one scene: its devices, the operator's scripted leader and clutch,
/// and the task judge.
pub struct Robot {
    devices: PairDevices<ScriptedLeader, ScriptedClutch, SimArm, SimHand, SimCamera>,
    world: nestdex::sim::devices::SharedWorld,
    judge: Judge,
    max_steps: usize,
}

/// The bottle-grasp scene drawn from `seed`.
pub fn robot(seed: u64) -> Robot {
    let kind = TaskKind::BottleGrasp;
    let instance = TaskInstance::new(
        kind,
        seed,
        &OperatorStyle::default(),
        WorldConfig::default(),
    );
    let judge = Judge::new(&instance);
    let world = Arc::new(Mutex::new(instance.world));
    let script = instance.scripts.into_iter().next().expect("one pair");
    Robot {
        devices: PairDevices {
            leader: ScriptedLeader::new(script.leader),
            clutch: ScriptedClutch::new(script.clutch),
            arm: SimArm::new(world.clone(), 0),
            hand: SimHand::new(world.clone(), 0),
            camera: SimCamera::new(world.clone(), 0, CameraConfig::default()),
        },
        world,
        judge,
        max_steps: kind.max_steps(),
    }
}

impl Robot {
    /// The judge's verdict now (the step limit counts as a failure).
    fn verdict(&mut self, step: usize) -> Option<bool> {
        let w = self.world.lock().unwrap_or_else(|p| p.into_inner());
        self.judge
            .judge(&w)
            .or_else(|| (step + 1 >= self.max_steps).then_some(false))
    }

    /// The measured arm and hand positions (the guards start from them).
    fn measured(&mut self) -> (Vec<f64>, Vec<f64>) {
        let mut a = JointState::zeros(self.devices.arm.dof());
        let mut h = JointState::zeros(self.devices.hand.dof());
        self.devices.arm.read_state(&mut a).expect("simulated arm");
        self.devices
            .hand
            .read_state(&mut h)
            .expect("simulated hand");
        (a.q, h.q)
    }

    /// Every reading, in the order the copilot reads its devices.
    fn readings(&mut self, stamp: u64, verdict: Option<bool>) -> Readings {
        let d = &mut self.devices;
        let mut frame = Frame {
            image: nestdex_core::RgbImage {
                width: 0,
                height: 0,
                rgb: Vec::new(),
            },
            timestamp: 0.0,
        };
        d.camera.read_frame(&mut frame).expect("simulated camera");
        let mut leader = vec![0.0; d.leader.dof()];
        d.leader
            .read_positions(&mut leader)
            .expect("scripted leader");
        let clutch = d.clutch.read().expect("scripted clutch").0;
        let mut hand = JointState::zeros(d.hand.dof());
        d.hand.read_state(&mut hand).expect("simulated hand");
        let mut arm = JointState::zeros(d.arm.dof());
        d.arm.read_state(&mut arm).expect("simulated arm");
        Readings {
            stamp,
            leader,
            clutch,
            hand,
            arm,
            frame,
            verdict,
        }
    }

    /// The robot node: publish, wait for the cycle's commands, execute them, publish again —
    /// until the bus closes or, to simulate a dead publisher, after `stop_after` cycles.
    fn serve(mut self, bus: Bus, stop_after: Option<u64>) {
        bus.publish(self.readings(0, None));
        for n in 0u64.. {
            if stop_after == Some(n) {
                return;
            }
            let (arm, hand) = {
                let mut t = bus.lock();
                loop {
                    if t.closed {
                        return;
                    }
                    if t.hand_command.as_ref().is_some_and(|(seq, _)| *seq >= n) {
                        break;
                    }
                    t = bus.0.1.wait(t).unwrap_or_else(|p| p.into_inner());
                }
                let hand = t.hand_command.take().map(|(_, q)| q);
                (t.arm_command.clone(), hand)
            };
            if let Some(q) = arm {
                let _ = self.devices.arm.command(&q);
            }
            if let Some(q) = hand {
                // Commanding the hand completes the simulator's control period.
                let _ = self.devices.hand.command(&q);
            }
            let verdict = self.verdict(n as usize);
            bus.publish(self.readings(n + 1, verdict));
        }
    }
}

/// Any error, for the example's functions.
pub type BoxError = Box<dyn std::error::Error>;

/// The copilot with the replayed skill, over devices of types `L, C, A, H, K`.
type SkillPilot<L, C, A, H, K> =
    Copilot<L, C, A, H, K, ReplayPolicy, TemporalEnsembler, Blocking<ScriptedSelector>>;

/// The copilot over one pair of devices (all five of type `D`, or the simulator's own for the
/// reference run) with the closing skill, the simulator's arm map and guards at the `nestdex
/// collect` defaults.
fn copilot<L, C, A, H, K>(
    devices: PairDevices<L, C, A, H, K>,
    arm_start: &[f64],
    hand_start: &[f64],
) -> Result<SkillPilot<L, C, A, H, K>, BoxError>
where
    L: LeaderArm,
    C: Clutch,
    A: FollowerArm,
    H: DexterousHand,
    K: Camera,
{
    let demo: Vec<Vec<f64>> = (0..SKILL_STEPS)
        .map(|t| closing_command(t as f64 / (SKILL_STEPS - 1) as f64))
        .collect();
    let dof = demo[0].len();
    let slot = SkillSlot {
        spec: SkillSpec {
            name: "grasp".into(),
            description: "close the hand around the object".into(),
            start_posture: demo[0].clone(),
            t_max: SKILL_STEPS,
            history_len: 1,
            chunk_horizon: 10,
            joint_names: vec![],
        },
        policy: ReplayPolicy::new(&demo, 10)?,
        ensembler: TemporalEnsembler::new(10, dof, 0.01)?,
    };
    let executor = ClutchExecutor::new(
        ExecutorConfig::new(ClutchMap::new(0.0, 1.0)?),
        vec![slot],
        SkillId(0),
    )?;
    let setup = PairSetup {
        executor,
        arm_map: robots::arm_map(),
        arm_guard: CommandGuard::new(
            GuardConfig::from_limits(&robots::arm().limits(), 0.05),
            arm_start,
        )?,
        hand_guard: CommandGuard::new(
            GuardConfig::from_limits(devices.hand.limits(), 0.1),
            hand_start,
        )?,
    };
    let selector = Blocking::new(ScriptedSelector::new(vec![SkillId(0)]));
    Ok(Copilot::new(
        vec![devices],
        vec![setup],
        selector,
        CopilotConfig::default(),
    )?)
}

/// The reference: the copilot driving the simulator's devices directly with
/// [`Copilot::run_episode`].
pub fn run_direct(seed: u64) -> Result<EpisodeResult, BoxError> {
    let mut robot = robot(seed);
    let (arm0, hand0) = robot.measured();
    let max = robot.max_steps;
    let Robot {
        devices,
        world,
        mut judge,
        ..
    } = robot;
    let mut pilot = copilot(devices, &arm0, &hand0)?;
    Ok(pilot.run_episode(max, |step, _| {
        let w = world.lock().unwrap_or_else(|p| p.into_inner());
        judge
            .judge(&w)
            .or_else(|| (step + 1 >= max).then_some(false))
    }))
}

/// How the caller's timer runs.
#[derive(Clone, Copy, Debug)]
pub struct Loop {
    /// Tick at 100 Hz in real time (false: as fast as the robot node answers).
    pub realtime: bool,
    /// How long a device read waits for the reading after the last command.
    pub wait: Duration,
    /// The robot node stops publishing after this many cycles (a dead publisher).
    pub publisher_stops_after: Option<u64>,
}

/// The copilot on latest-message devices, stepped by the caller's timer; the robot node runs on
/// its own thread.
pub fn run_external(seed: u64, how: Loop) -> Result<EpisodeResult, BoxError> {
    let mut robot = robot(seed);
    let (arm0, hand0) = robot.measured();
    let max = robot.max_steps;
    let bus = Bus::default();
    let device = Subscriber {
        bus: bus.clone(),
        wait: how.wait,
        max_age: MAX_AGE_CYCLES,
        dof: 0,
        limits: robot.devices.hand.limits().to_vec(),
        camera: robot.devices.camera.size(),
    };
    let with = |dof| Subscriber {
        dof,
        ..device.clone()
    };
    let devices = PairDevices {
        leader: with(robot.devices.leader.dof()),
        clutch: with(0),
        arm: with(robot.devices.arm.dof()),
        hand: with(robot.devices.hand.dof()),
        camera: with(0),
    };
    let node = {
        let bus = bus.clone();
        std::thread::spawn(move || robot.serve(bus, how.publisher_stops_after))
    };
    let mut pilot: SkillPilot<Subscriber, Subscriber, Subscriber, Subscriber, Subscriber> =
        copilot(devices, &arm0, &hand0)?;
    let (clock, time) = ExternalClock::new();
    pilot.set_clock(clock);
    pilot.start_episode(max)?;
    let period = Duration::from_millis(10);
    let t0 = Instant::now();
    // The caller's 100 Hz timer: one copilot cycle per tick.
    for tick in 0u64.. {
        if how.realtime {
            let due = t0 + period * tick as u32;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            time.set(t0.elapsed().as_secs_f64());
        } else {
            time.set(tick as f64 * 0.01);
        }
        match pilot.step() {
            StepStatus::Ran { step, .. } => {
                // The task judge's verdict on this cycle comes with the next readings.
                let verdict = bus
                    .wait_for(|_| step as u64 + 1, how.wait)
                    .readings
                    .as_ref()
                    .filter(|r| r.stamp == step as u64 + 1)
                    .and_then(|r| r.verdict);
                if let Some(ok) = verdict {
                    pilot.label(ok);
                }
            }
            StepStatus::Ended(_) | StepStatus::Idle => break,
        }
    }
    let result = pilot.finish_episode().expect("the episode started above");
    bus.close();
    node.join().map_err(|_| "the robot node panicked")?;
    Ok(result)
}

fn main() -> Result<(), BoxError> {
    let args: Vec<String> = std::env::args().collect();
    let seed = args
        .iter()
        .position(|a| a == "--seed")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(0);
    let how = Loop {
        realtime: !args.iter().any(|a| a == "--fast"),
        wait: Duration::from_millis(30),
        publisher_stops_after: None,
    };
    let started = Instant::now();
    let r = run_external(seed, how)?;
    let ep = &r.episode;
    println!(
        "seed {seed}: {:?} after {} steps ({:.2} s of robot time) in {:.2} s wall; compute per cycle median {:.3} ms, p99 {:.3} ms",
        r.outcome,
        ep.len(),
        ep.time.last().copied().unwrap_or(0.0),
        started.elapsed().as_secs_f64(),
        r.timing.median_s * 1e3,
        r.timing.p99_s * 1e3,
    );
    Ok(())
}
