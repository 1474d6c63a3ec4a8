//! The stub platform shared by the copilot's episode and session tests: one pair (7-joint arm,
//! 20-joint hand), two replayed skills, a scripted clutch and leader.
#![allow(dead_code)]

use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, ReplayPolicy, SkillSlot};
use nestdex_copilot::{Copilot, CopilotConfig, FaultPolicy, PairDevices, PairSetup};
use nestdex_core::{Blocking, JointMap, LeaderFollowerMap, SelectionService, SkillId, SkillSpec};
use nestdex_data::{CameraDescription, DatasetDescription, PairDescription};
use nestdex_ensemble::TemporalEnsembler;
use nestdex_hardware::stub::{Fault, LagServo, ScriptedClutch, ScriptedLeader, StubCamera};
use nestdex_hardware::{
    Camera, Clutch, CommandGuard, DexterousHand, ErrorKind, FollowerArm, GuardConfig, LeaderArm,
};
use nestdex_select::ScriptedSelector;

pub const HAND: usize = 20;
pub const ARM: usize = 7;
pub const T_MAX: usize = 21;

pub fn skill(name: &str, start: f64, end: f64) -> SkillSlot<ReplayPolicy, TemporalEnsembler> {
    let demo: Vec<Vec<f64>> = (0..T_MAX)
        .map(|t| vec![start + (end - start) * t as f64 / (T_MAX - 1) as f64; HAND])
        .collect();
    SkillSlot {
        spec: SkillSpec {
            name: name.into(),
            description: format!("{name} skill"),
            start_posture: vec![start; HAND],
            t_max: T_MAX,
            history_len: 2,
            chunk_horizon: 5,
            joint_names: vec![],
        },
        policy: ReplayPolicy::new(&demo, 5).unwrap(),
        ensembler: TemporalEnsembler::new(5, HAND, 0.01).unwrap(),
    }
}

/// Clutch: rest, squeeze to 50 %, hesitate, squeeze fully, release fully (reselection), squeeze.
pub fn clutch_profile() -> Vec<f64> {
    let mut c = vec![0.0; 5];
    c.extend(std::iter::repeat_n(0.5, 20));
    c.extend(std::iter::repeat_n(1.0, 20));
    c.extend(std::iter::repeat_n(0.0, 21));
    c.extend(std::iter::repeat_n(1.0, 40));
    c
}

pub type StubPair = PairDevices<ScriptedLeader, ScriptedClutch, LagServo, LagServo, StubCamera>;

pub type Pilot<S = Blocking<ScriptedSelector>> = Copilot<
    ScriptedLeader,
    ScriptedClutch,
    LagServo,
    LagServo,
    StubCamera,
    ReplayPolicy,
    TemporalEnsembler,
    S,
>;

/// The stub devices; the hand times out from exchange `hand_fault` on.
pub fn stub_devices(hand_fault: Option<u64>) -> StubPair {
    let hand_limits = vec![(0.0, 1.6); HAND];
    let arm_limits = vec![(-2.0, 2.0); ARM];
    let leader: Vec<Vec<f64>> = (0..120).map(|t| vec![0.005 * t as f64; ARM]).collect();
    let mut hand = LagServo::new("hand", vec![0.0; HAND], hand_limits, 0.5);
    hand.fault = Fault {
        after: hand_fault,
        kind: Some(ErrorKind::Timeout),
    };
    PairDevices {
        leader: ScriptedLeader::new(leader),
        clutch: ScriptedClutch::new(clutch_profile()),
        arm: LagServo::new("arm", vec![0.0; ARM], arm_limits, 0.5),
        hand,
        camera: StubCamera::new(16, 16),
    }
}

pub fn selector() -> Blocking<ScriptedSelector> {
    Blocking::new(ScriptedSelector::new(vec![SkillId(0), SkillId(1)]))
}

pub fn copilot(hand_fault: Option<u64>) -> Pilot {
    copilot_with(hand_fault, selector())
}

pub fn copilot_with<S: SelectionService>(hand_fault: Option<u64>, selector: S) -> Pilot<S> {
    build(stub_devices(hand_fault), selector, FaultPolicy::default())
}

/// A copilot over any devices of the stub's shape, with `faults`.
pub fn build<L, C, A, H, K, S>(
    devices: PairDevices<L, C, A, H, K>,
    selector: S,
    faults: FaultPolicy,
) -> Copilot<L, C, A, H, K, ReplayPolicy, TemporalEnsembler, S>
where
    L: LeaderArm,
    C: Clutch,
    A: FollowerArm,
    H: DexterousHand,
    K: Camera,
    S: SelectionService,
{
    let hand_limits = vec![(0.0, 1.6); HAND];
    let arm_limits = vec![(-2.0, 2.0); ARM];
    let executor = ClutchExecutor::new(
        ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap()),
        vec![skill("grasp", 0.1, 1.1), skill("pinch", 0.3, 0.8)],
        SkillId(0),
    )
    .unwrap();
    let setup = PairSetup {
        executor,
        arm_map: LeaderFollowerMap {
            joints: (0..ARM).map(|j| format!("a{j}")).collect(),
            maps: vec![JointMap::identity(-2.0, 2.0); ARM],
        },
        arm_guard: CommandGuard::new(GuardConfig::from_limits(&arm_limits, 0.1), &[0.0; ARM])
            .unwrap(),
        // A tight per-step limit so the jump to a start posture is rate-limited (clamps recorded).
        hand_guard: CommandGuard::new(GuardConfig::from_limits(&hand_limits, 0.04), &[0.0; HAND])
            .unwrap(),
    };
    let cfg = CopilotConfig {
        camera_every: 5,
        start_tolerance: 0.03,
        faults,
        ..CopilotConfig::default()
    };
    Copilot::new(vec![devices], vec![setup], selector, cfg).unwrap()
}

pub fn description() -> DatasetDescription {
    DatasetDescription {
        name: "copilot-test".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..HAND).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..ARM).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec!["grasp".into(), "pinch".into()],
        cameras: vec![CameraDescription {
            name: "wrist0".into(),
            height: 16,
            width: 16,
            fps: 20.0,
        }],
        meta: Default::default(),
    }
}
