//! One small trait per device class, each with an error that maps onto [`ErrorKind`].

use nestdex_core::{ClutchReading, JointState};
use serde::{Deserialize, Serialize};

/// What generic code needs to know about a device error, whatever the driver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device did not answer in time; it may answer later.
    Timeout,
    /// The device is gone (cable, power, process).
    Disconnected,
    /// The device refused a command outside its limits.
    LimitViolation,
    /// The command was malformed (wrong length, not finite).
    InvalidCommand,
    /// Anything else.
    Other,
}

/// A device error: any error type that can say its [`ErrorKind`].
pub trait Error: std::error::Error + Send + Sync + 'static {
    /// The kind, for generic reactions (retry, hold, stop).
    fn kind(&self) -> ErrorKind;
}

/// Devices name their error type here (as embedded-hal does).
pub trait ErrorType {
    /// The driver's error.
    type Error: Error;
}

impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}

/// The operator's leader arm: joint positions only.
pub trait LeaderArm: ErrorType {
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Writes the current joint positions (radians) into `q`.
    ///
    /// NOTE: a real arm reports what its encoders measured a moment ago; the reading may lag
    /// and may be noisy.
    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Self::Error>;
}

/// The 1-DoF clutch on the leader side.
pub trait Clutch: ErrorType {
    /// The current reading, in the device's units (mapped to progress by the clutch executor).
    ///
    /// NOTE: analogue clutches jitter; the executor's deadband absorbs small changes.
    fn read(&mut self) -> Result<ClutchReading, Self::Error>;
}

/// The follower arm: joint-position commands, measured positions and efforts.
pub trait FollowerArm: ErrorType {
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Sends a joint-position command (already through the guards).
    ///
    /// NOTE: the arm moves towards the command through its own servo; it does not arrive at
    /// once, and it may stop short when blocked.
    fn command(&mut self, q: &[f64]) -> Result<(), Self::Error>;
    /// Reads the measured positions and efforts.
    fn read_state(&mut self, state: &mut JointState) -> Result<(), Self::Error>;
}

/// The dexterous hand: joint-position commands, measured positions and efforts, limits.
pub trait DexterousHand: ErrorType {
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Joint limits (lower, upper) in command order.
    fn limits(&self) -> &[(f64, f64)];
    /// Sends a joint-position command (already through the guards).
    ///
    /// NOTE: fingers blocked by an object stop short of the command and the effort rises.
    fn command(&mut self, q: &[f64]) -> Result<(), Self::Error>;
    /// Reads the measured positions and efforts (effort in the driver's units).
    fn read_state(&mut self, state: &mut JointState) -> Result<(), Self::Error>;
}

/// One RGB frame with the time it was taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` bytes, row-major RGB.
    pub rgb: Vec<u8>,
    /// Capture time in seconds (the device's clock).
    pub timestamp: f64,
}

/// A camera (the wrist camera of a follower).
pub trait Camera: ErrorType {
    /// (width, height) of its frames.
    fn size(&self) -> (usize, usize);
    /// Writes the latest frame into `frame` (reusing its buffer).
    ///
    /// NOTE: cameras run at their own rate; the latest frame may be older than the control step.
    fn read_frame(&mut self, frame: &mut Frame) -> Result<(), Self::Error>;
}

impl<T: LeaderArm + ?Sized> LeaderArm for &mut T {
    fn dof(&self) -> usize {
        (**self).dof()
    }
    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Self::Error> {
        (**self).read_positions(q)
    }
}

impl<T: Clutch + ?Sized> Clutch for &mut T {
    fn read(&mut self) -> Result<ClutchReading, Self::Error> {
        (**self).read()
    }
}

impl<T: FollowerArm + ?Sized> FollowerArm for &mut T {
    fn dof(&self) -> usize {
        (**self).dof()
    }
    fn command(&mut self, q: &[f64]) -> Result<(), Self::Error> {
        (**self).command(q)
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), Self::Error> {
        (**self).read_state(state)
    }
}

impl<T: DexterousHand + ?Sized> DexterousHand for &mut T {
    fn dof(&self) -> usize {
        (**self).dof()
    }
    fn limits(&self) -> &[(f64, f64)] {
        (**self).limits()
    }
    fn command(&mut self, q: &[f64]) -> Result<(), Self::Error> {
        (**self).command(q)
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), Self::Error> {
        (**self).read_state(state)
    }
}

impl<T: Camera + ?Sized> Camera for &mut T {
    fn size(&self) -> (usize, usize) {
        (**self).size()
    }
    fn read_frame(&mut self, frame: &mut Frame) -> Result<(), Self::Error> {
        (**self).read_frame(frame)
    }
}
