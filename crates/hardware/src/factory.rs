//! Devices for one episode at a time: the [`DeviceFactory`] seam between a platform (a robot
//! cell, the simulator, the kinematic stub) and whatever runs episodes on it (copilot
//! collection, autonomous rollouts, the paper's experiments).
//!
//! A factory hands out fresh devices for episode `e`: every pair's leader, clutch, arm, hand
//! and camera for an operated episode ([`DeviceFactory::operator_episode`]), or the robot's
//! side alone for an autonomous one ([`DeviceFactory::robot_episode`]). On a real cell the
//! devices are handles to drivers that stay connected; on a simulator each episode draws a
//! new scene.

use crate::{Camera, Clutch, DexterousHand, FollowerArm, LeaderArm};

/// The devices of one arm–hand pair under an operator.
pub struct PairDevices<L, C, A, H, K> {
    /// The operator's leader arm.
    pub leader: L,
    /// The leader's clutch.
    pub clutch: C,
    /// The follower arm.
    pub arm: A,
    /// The follower hand.
    pub hand: H,
    /// The wrist camera.
    pub camera: K,
}

/// The devices of one pair under autonomous control (no leader, no clutch).
pub struct RobotPair<A, H, K> {
    /// The follower arm.
    pub arm: A,
    /// The hand.
    pub hand: H,
    /// The wrist camera.
    pub camera: K,
}

/// The devices of every pair of an operated episode made by factory `F`.
pub type OperatorPairs<F> = Vec<
    PairDevices<
        <F as DeviceFactory>::Leader,
        <F as DeviceFactory>::Clutch,
        <F as DeviceFactory>::Arm,
        <F as DeviceFactory>::Hand,
        <F as DeviceFactory>::Camera,
    >,
>;

/// The devices of every pair of an autonomous episode made by factory `F`.
pub type RobotPairs<F> = Vec<
    RobotPair<<F as DeviceFactory>::Arm, <F as DeviceFactory>::Hand, <F as DeviceFactory>::Camera>,
>;

/// Makes the devices of one episode. Every episode of a factory has the same number of pairs.
pub trait DeviceFactory {
    /// Leader arm.
    type Leader: LeaderArm;
    /// Clutch.
    type Clutch: Clutch;
    /// Follower arm.
    type Arm: FollowerArm;
    /// Hand.
    type Hand: DexterousHand;
    /// Wrist camera.
    type Camera: Camera;
    /// Why devices could not be made (a driver that does not connect, a scene that cannot be
    /// drawn).
    type Error: std::error::Error + Send + Sync + 'static;

    /// The devices of operated episode `episode` (with the operator's leader and clutch).
    fn operator_episode(&mut self, episode: u64) -> Result<OperatorPairs<Self>, Self::Error>;
    /// The devices of autonomous episode `episode`.
    fn robot_episode(&mut self, episode: u64) -> Result<RobotPairs<Self>, Self::Error>;
    /// The arm joint limits of pair `pair` (the arm guard's bounds).
    fn arm_limits(&self, pair: usize) -> Vec<(f64, f64)>;
}

impl<F: DeviceFactory + ?Sized> DeviceFactory for &mut F {
    type Leader = F::Leader;
    type Clutch = F::Clutch;
    type Arm = F::Arm;
    type Hand = F::Hand;
    type Camera = F::Camera;
    type Error = F::Error;

    fn operator_episode(&mut self, episode: u64) -> Result<OperatorPairs<Self>, Self::Error> {
        (**self).operator_episode(episode)
    }
    fn robot_episode(&mut self, episode: u64) -> Result<RobotPairs<Self>, Self::Error> {
        (**self).robot_episode(episode)
    }
    fn arm_limits(&self, pair: usize) -> Vec<(f64, f64)> {
        (**self).arm_limits(pair)
    }
}

impl<F: DeviceFactory + ?Sized> DeviceFactory for Box<F> {
    type Leader = F::Leader;
    type Clutch = F::Clutch;
    type Arm = F::Arm;
    type Hand = F::Hand;
    type Camera = F::Camera;
    type Error = F::Error;

    fn operator_episode(&mut self, episode: u64) -> Result<OperatorPairs<Self>, Self::Error> {
        (**self).operator_episode(episode)
    }
    fn robot_episode(&mut self, episode: u64) -> Result<RobotPairs<Self>, Self::Error> {
        (**self).robot_episode(episode)
    }
    fn arm_limits(&self, pair: usize) -> Vec<(f64, f64)> {
        (**self).arm_limits(pair)
    }
}
