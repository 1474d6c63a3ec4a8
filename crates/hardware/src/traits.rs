//! One small trait per device class, each with an error that maps onto [`ErrorKind`].

use nestdex_core::{ClutchReading, ImageView, JointState, RgbImage};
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
    /// The device answered with a reading that cannot be used (not finite).
    InvalidReading,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// A short lower-case name (`timeout`, `disconnected`, `limit_violation`,
    /// `invalid_command`, `invalid_reading`, `other`), used as the metadata and event names of recorded faults.
    pub fn name(self) -> &'static str {
        match self {
            ErrorKind::Timeout => "timeout",
            ErrorKind::Disconnected => "disconnected",
            ErrorKind::LimitViolation => "limit_violation",
            ErrorKind::InvalidCommand => "invalid_command",
            ErrorKind::InvalidReading => "invalid_reading",
            ErrorKind::Other => "other",
        }
    }

    /// Every kind, in declaration order.
    pub const ALL: [ErrorKind; 6] = [
        ErrorKind::Timeout,
        ErrorKind::Disconnected,
        ErrorKind::LimitViolation,
        ErrorKind::InvalidCommand,
        ErrorKind::InvalidReading,
        ErrorKind::Other,
    ];
}

impl std::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ErrorKind::Timeout => "the device did not answer in time",
            ErrorKind::Disconnected => "the device is disconnected",
            ErrorKind::LimitViolation => "the device refused a command outside its limits",
            ErrorKind::InvalidCommand => "the device refused a malformed command",
            ErrorKind::InvalidReading => "the device's reading is not usable",
            ErrorKind::Other => "device error",
        })
    }
}

impl std::error::Error for ErrorKind {}

/// The kind is itself an error, so a simple driver can use `ErrorKind` as its error type (as
/// embedded-hal's `ErrorKind` can be).
impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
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

impl<T: ErrorType + ?Sized> ErrorType for Box<T> {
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

/// One RGB frame (the workspace's one owned image type, [`RgbImage`]) with the time it was
/// taken.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// The image.
    pub image: RgbImage,
    /// Capture time in seconds (the device's clock).
    pub timestamp: f64,
}

impl Frame {
    /// A black `width × height` frame at time 0 (a buffer for [`Camera::read_frame`]).
    pub fn black(width: usize, height: usize) -> Self {
        Frame {
            image: RgbImage::black(width, height),
            timestamp: 0.0,
        }
    }

    /// The image, borrowed.
    pub fn view(&self) -> ImageView<'_> {
        self.image.view()
    }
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

/// Implements every device trait for a pointer type that derefs mutably to `T` (`&mut T`,
/// `Box<T>`), so a caller can lend a device or hold one boxed.
macro_rules! forward_devices {
    ($($ptr:ty),*) => {$(
        impl<T: LeaderArm + ?Sized> LeaderArm for $ptr {
            fn dof(&self) -> usize {
                (**self).dof()
            }
            fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Self::Error> {
                (**self).read_positions(q)
            }
        }

        impl<T: Clutch + ?Sized> Clutch for $ptr {
            fn read(&mut self) -> Result<ClutchReading, Self::Error> {
                (**self).read()
            }
        }

        impl<T: FollowerArm + ?Sized> FollowerArm for $ptr {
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

        impl<T: DexterousHand + ?Sized> DexterousHand for $ptr {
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

        impl<T: Camera + ?Sized> Camera for $ptr {
            fn size(&self) -> (usize, usize) {
                (**self).size()
            }
            fn read_frame(&mut self, frame: &mut Frame) -> Result<(), Self::Error> {
                (**self).read_frame(frame)
            }
        }
    )*};
}

forward_devices!(&mut T, Box<T>);
