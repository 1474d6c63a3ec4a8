//! # nestdex-hardware
//!
//! The devices of a NestDex leader–follower platform as small synchronous traits, one per
//! device class, in the shape of embedded-hal: [`LeaderArm`], [`Clutch`], [`FollowerArm`],
//! [`DexterousHand`], [`Camera`]. Each names its error type through [`ErrorType`], and every
//! driver error maps onto [`ErrorKind`] (timeout, disconnected, limit violation, invalid
//! command, other), so the copilot reacts to the kind and never to a driver's type. `&mut T`
//! implements each trait, so a caller can lend a device.
//!
//! Every command passes a [`CommandGuard`] first (joint limits, the per-step change limit, NaN
//! rejection; every clamp is counted and reported), and a [`Watchdog`] declares a device that
//! stops answering unresponsive. [`stub`] is a kinematic stub platform (first-order-lag servos,
//! scripted leader and clutch, a drawing camera, fault injection) for tests and examples;
//! [`inject::Injected`] wraps any device to inject timeouts, disconnects, non-finite readings
//! and stale frames at given rates, from a seed.
//! `docs/hardware.md` shows how to wrap a real arm, hand, clutch and camera.
//!
//! ```
//! use nestdex_hardware::{CommandGuard, DexterousHand, GuardConfig};
//! use nestdex_hardware::stub::LagServo;
//! use nestdex_core::JointState;
//!
//! let limits = vec![(0.0, 1.5); 20];
//! let mut hand = LagServo::new("hand", vec![0.0; 20], limits.clone(), 0.3);
//! let mut guard = CommandGuard::new(GuardConfig::from_limits(&limits, 0.05), &[0.0; 20])?;
//! let mut safe = [0.0; 20];
//! // A policy asks for a jump to 1.0 rad: the guard lets the hand move 0.05 rad this step.
//! let report = guard.apply(&[1.0; 20], &mut safe)?;
//! assert_eq!(report.rate_clamps, 20);
//! hand.command(&safe).expect("inside the limits");
//! let mut state = JointState::zeros(20);
//! hand.read_state(&mut state).expect("stub answers");
//! assert!((state.q[0] - 0.015).abs() < 1e-12); // 30 % of the way to 0.05
//! # Ok::<(), nestdex_core::Error>(())
//! ```

pub mod bench;
pub mod factory;
mod guard;
pub mod inject;
pub mod reach;
pub mod stub;
mod traits;

pub use factory::{DeviceFactory, OperatorPairs, PairDevices, RobotPair, RobotPairs};
pub use guard::{CommandGuard, GuardConfig, GuardCounters, GuardReport, Watchdog};
pub use traits::{
    Camera, Clutch, DexterousHand, Error, ErrorKind, ErrorType, FollowerArm, Frame, LeaderArm,
};
