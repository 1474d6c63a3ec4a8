//! The platforms `nestdex collect` / `rollout` run on by name: the simulator (made by the
//! caller: `nestdex_sim::platform::SimPlatform`, which this crate does not depend on) or the
//! kinematic stub ([`nestdex_hardware::reach::StubReach`], built here with the built-in arm
//! and hand).

use nestdex_hardware::reach::{ReachSpec, StubReach};
use nestdex_kinematics::robots;

pub use nestdex_copilot::collect::{META_FAILURE, META_SCENE_SEED};

use crate::{Result, usage};

/// The platforms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlatformKind {
    /// The kinematic stub.
    Stub,
    /// The simulator.
    Sim,
}

/// Platforms by name.
pub fn check_platform(name: &str) -> Result<PlatformKind> {
    match name {
        "stub" => Ok(PlatformKind::Stub),
        "sim" => Ok(PlatformKind::Sim),
        other => usage(format!("unknown platform '{other}' (known: sim, stub)")),
    }
}

/// The kinematic stub's `reach` task with the built-in arm and hand, goals drawn from `seed`.
pub fn stub(task: &str, seed: u64) -> Result<StubReach> {
    if task != "reach" {
        return usage(format!(
            "unknown task '{task}' on platform stub (known: reach)"
        ));
    }
    let (arm, hand) = (robots::arm(), robots::hand());
    let spec = ReachSpec {
        arm_joints: arm.dof_names().map(str::to_string).collect(),
        arm_start: arm.zero_posture(),
        arm_limits: arm.limits(),
        hand_joints: hand.dof_names().map(str::to_string).collect(),
        hand_start: hand.zero_posture(),
        hand_limits: hand.limits(),
    };
    Ok(StubReach::new(spec, seed))
}
