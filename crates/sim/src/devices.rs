//! The simulator behind the hardware traits: handles to one shared [`World`].
//!
//! The world advances one control period when every pair's hand has been commanded since the
//! last period (the copilot and the autonomous runner command each pair's arm, then its hand,
//! every step). Reads return the state as of the last period, with the read-out noise of
//! [`crate::hand::ReadoutNoise`] (hand) and [`crate::world::ArmParams`] (arm).

use std::sync::{Arc, Mutex, MutexGuard};

use nestdex_core::JointState;
use nestdex_hardware::{Camera, DexterousHand, ErrorKind, ErrorType, FollowerArm, Frame};

use crate::camera::{CameraConfig, render};
use crate::world::World;

/// A world shared by the device handles.
pub type SharedWorld = Arc<Mutex<World>>;

/// A simulated device's error.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("simulated {device} of pair {pair}: {message}")]
pub struct SimError {
    /// Which device.
    pub device: &'static str,
    /// Which pair.
    pub pair: usize,
    /// What happened.
    pub message: String,
    /// Its kind.
    pub kind: ErrorKind,
}

impl nestdex_hardware::Error for SimError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// When a simulated device starts failing (fault injection for tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimFault {
    /// Fail every exchange from this one on (counted per device); `None`: never.
    pub after: Option<u64>,
    /// The kind of failure.
    pub kind: Option<ErrorKind>,
}

struct Handle {
    world: SharedWorld,
    pair: usize,
    fault: SimFault,
    calls: u64,
}

impl Handle {
    fn new(world: SharedWorld, pair: usize) -> Self {
        Handle {
            world,
            pair,
            fault: SimFault::default(),
            calls: 0,
        }
    }

    fn lock(&mut self, device: &'static str) -> Result<MutexGuard<'_, World>, SimError> {
        let n = self.calls;
        self.calls += 1;
        if let Some(a) = self.fault.after
            && n >= a
        {
            return Err(SimError {
                device,
                pair: self.pair,
                message: format!("stopped answering at exchange {n}"),
                kind: self.fault.kind.unwrap_or(ErrorKind::Timeout),
            });
        }
        lock_shared(&self.world, device, self.pair, "the simulation panicked")
    }
}

/// Locks state shared between a pair's devices; a poisoned lock (a panic while it was held) is
/// device `device`'s disconnect, saying `what`.
pub(crate) fn lock_shared<'a, T>(
    m: &'a Mutex<T>,
    device: &'static str,
    pair: usize,
    what: &str,
) -> Result<MutexGuard<'a, T>, SimError> {
    m.lock().map_err(|_| SimError {
        device,
        pair,
        message: what.to_string(),
        kind: ErrorKind::Disconnected,
    })
}

fn check_command(
    device: &'static str,
    pair: usize,
    q: &[f64],
    lower: &[f64],
    upper: &[f64],
) -> Result<(), SimError> {
    if q.len() != lower.len() || !q.iter().all(|v| v.is_finite()) {
        return Err(SimError {
            device,
            pair,
            message: format!(
                "invalid command: {} values for {} joints, or not finite",
                q.len(),
                lower.len()
            ),
            kind: ErrorKind::InvalidCommand,
        });
    }
    if let Some(j) = (0..q.len()).find(|&j| q[j] < lower[j] - 1e-9 || q[j] > upper[j] + 1e-9) {
        return Err(SimError {
            device,
            pair,
            message: format!(
                "joint {j} command {} outside [{}, {}]",
                q[j], lower[j], upper[j]
            ),
            kind: ErrorKind::LimitViolation,
        });
    }
    Ok(())
}

/// Pair `pair`'s simulated follower arm.
pub struct SimArm {
    h: Handle,
    dof: usize,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl SimArm {
    /// The arm of pair `pair`.
    pub fn new(world: SharedWorld, pair: usize) -> Self {
        let (dof, lower, upper) = {
            let w = world.lock().expect("a fresh world is not poisoned");
            let t = w.arm_tree();
            (t.dof(), t.lower_limits(), t.upper_limits())
        };
        SimArm {
            h: Handle::new(world, pair),
            dof,
            lower,
            upper,
        }
    }

    /// Injects a fault.
    pub fn set_fault(&mut self, fault: SimFault) {
        self.h.fault = fault;
    }
}

impl ErrorType for SimArm {
    type Error = SimError;
}

impl FollowerArm for SimArm {
    fn dof(&self) -> usize {
        self.dof
    }

    fn command(&mut self, q: &[f64]) -> Result<(), SimError> {
        let pair = self.h.pair;
        check_command("arm", pair, q, &self.lower, &self.upper)?;
        let mut w = self.h.lock("arm")?;
        w.pair_mut(pair).arm_command.copy_from_slice(q);
        Ok(())
    }

    fn read_state(&mut self, state: &mut JointState) -> Result<(), SimError> {
        let pair = self.h.pair;
        let mut w = self.h.lock("arm")?;
        w.read_arm(pair, &mut state.q, &mut state.effort);
        Ok(())
    }
}

/// Pair `pair`'s simulated hand. Commanding it completes the pair's part of a control period.
pub struct SimHand {
    h: Handle,
    dof: usize,
    limits: Vec<(f64, f64)>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl SimHand {
    /// The hand of pair `pair`.
    pub fn new(world: SharedWorld, pair: usize) -> Self {
        let (dof, lower, upper) = {
            let w = world.lock().expect("a fresh world is not poisoned");
            let t = w.hand_tree();
            (t.dof(), t.lower_limits(), t.upper_limits())
        };
        SimHand {
            h: Handle::new(world, pair),
            dof,
            limits: lower.iter().copied().zip(upper.iter().copied()).collect(),
            lower,
            upper,
        }
    }

    /// Injects a fault.
    pub fn set_fault(&mut self, fault: SimFault) {
        self.h.fault = fault;
    }

    /// The world this hand is part of.
    pub fn world(&self) -> &SharedWorld {
        &self.h.world
    }
}

impl ErrorType for SimHand {
    type Error = SimError;
}

impl DexterousHand for SimHand {
    fn dof(&self) -> usize {
        self.dof
    }

    fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }

    fn command(&mut self, q: &[f64]) -> Result<(), SimError> {
        let pair = self.h.pair;
        check_command("hand", pair, q, &self.lower, &self.upper)?;
        let mut w = self.h.lock("hand")?;
        let p = w.pair_mut(pair);
        p.hand.command.copy_from_slice(q);
        p.hand_commanded = true;
        if w.pairs().iter().all(|p| p.hand_commanded) {
            w.step();
        }
        Ok(())
    }

    fn read_state(&mut self, state: &mut JointState) -> Result<(), SimError> {
        let pair = self.h.pair;
        let mut w = self.h.lock("hand")?;
        state.q.resize(self.dof, 0.0);
        state.effort.resize(self.dof, 0.0);
        w.read_hand(pair, &mut state.q, &mut state.effort);
        Ok(())
    }
}

/// Pair `pair`'s wrist camera.
pub struct SimCamera {
    h: Handle,
    config: CameraConfig,
}

impl SimCamera {
    /// The wrist camera of pair `pair`.
    pub fn new(world: SharedWorld, pair: usize, config: CameraConfig) -> Self {
        SimCamera {
            h: Handle::new(world, pair),
            config,
        }
    }

    /// Injects a fault.
    pub fn set_fault(&mut self, fault: SimFault) {
        self.h.fault = fault;
    }
}

impl ErrorType for SimCamera {
    type Error = SimError;
}

impl Camera for SimCamera {
    fn size(&self) -> (usize, usize) {
        (self.config.width, self.config.height)
    }

    fn read_frame(&mut self, frame: &mut Frame) -> Result<(), SimError> {
        let pair = self.h.pair;
        let config = self.config.clone();
        let w = self.h.lock("camera")?;
        frame.image.width = config.width;
        frame.image.height = config.height;
        frame.timestamp = w.time();
        render(&w, pair, &config, &mut frame.image.rgb);
        Ok(())
    }
}
