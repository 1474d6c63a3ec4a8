//! The platforms `nestdex collect` / `rollout` run on by name: the simulator (made by the
//! caller: `nestdex_sim::platform::SimPlatform`, which this crate does not depend on), its tasks
//! on MuJoCo (`nestdex_sim::mujoco::MujocoPlatform`, likewise) or the
//! kinematic stub ([`nestdex_hardware::reach::StubReach`], built here with the built-in arm
//! and hand).

use nestdex_hardware::reach::{ReachSpec, StubReach};
use nestdex_kinematics::robots;

pub use nestdex_copilot::collect::{META_FAILURE, META_SCENE_SEED};

use crate::{Result, usage};

/// A run that works on any [`nestdex_copilot::Platform`]: a collection ([`crate::drive::CollectSpec`])
/// or autonomous rollouts ([`crate::rollout::RolloutSpec`]). The caller builds the platform the
/// user named and hands it over.
pub trait PlatformJob {
    /// What the run returns.
    type Out;
    /// Runs on `platform`.
    fn run<P: nestdex_copilot::Platform>(self, platform: P) -> Result<Self::Out>;

    /// Runs on `platform`, behind the fault injector when `faults` (a
    /// [`nestdex_hardware::inject::FaultSpec`] text, e.g. `timeout=0.01`) asks for faults,
    /// drawn from `seed`.
    fn run_with_faults<P: nestdex_copilot::Platform>(
        self,
        platform: P,
        faults: Option<&str>,
        seed: u64,
    ) -> Result<Self::Out>
    where
        Self: Sized,
    {
        use nestdex_hardware::inject::{FaultSpec, FaultyFactory};
        match faults.map(FaultSpec::parse).transpose()? {
            None => self.run(platform),
            Some(f) => self.run(FaultyFactory::new(platform, f, seed)),
        }
    }
}

impl PlatformJob for crate::drive::CollectSpec {
    type Out = crate::drive::Collected;
    fn run<P: nestdex_copilot::Platform>(self, platform: P) -> Result<Self::Out> {
        crate::drive::collect(platform, self)
    }
}

impl PlatformJob for crate::rollout::RolloutSpec {
    type Out = crate::rollout::RolledOut;
    fn run<P: nestdex_copilot::Platform>(self, platform: P) -> Result<Self::Out> {
        crate::rollout::roll_out(platform, self)
    }
}

/// The platforms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlatformKind {
    /// The kinematic stub.
    Stub,
    /// The simulator.
    Sim,
    /// The simulator's tasks on MuJoCo physics (`nestdex_sim::mujoco`, in a build with the
    /// `mujoco` feature).
    Mujoco,
}

/// Platforms by name.
pub fn check_platform(name: &str) -> Result<PlatformKind> {
    match name {
        "stub" => Ok(PlatformKind::Stub),
        "sim" => Ok(PlatformKind::Sim),
        "mujoco" => Ok(PlatformKind::Mujoco),
        other => usage(format!(
            "unknown platform '{other}' (known: sim, mujoco, stub)"
        )),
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
