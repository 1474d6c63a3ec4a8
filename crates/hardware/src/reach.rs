//! The kinematic stub's one task, `reach`, as a [`DeviceFactory`]: first-order-lag servos for
//! the arm and the hand, a scripted leader that carries the arm to a goal drawn per episode
//! while the scripted clutch closes the hand, and a camera that shows the goal as a bar.
//!
//! Success ([`StubReach::judge_step`]): the arm within 0.03 rad of the goal on every joint,
//! the hand moved at least 0.1 rad (mean) from its start and settled (no joint moving more
//! than 1 mrad per step) for 0.2 s.

use nestdex_core::rng::SplitMix64;

use crate::factory::{DeviceFactory, OperatorPairs, PairDevices, RobotPair, RobotPairs};
use crate::stub::{LagServo, ScriptedClutch, ScriptedLeader, StubCamera};

/// The stub's wrist camera size (pixels, square).
pub const STUB_CAMERA: usize = 64;
/// Steps the reach must hold its success condition (0.2 s at 100 Hz).
const SETTLE_STEPS: usize = 20;
/// Step limit of one reach episode.
pub const REACH_MAX_STEPS: usize = 500;

/// The robot the stub imitates: joint names, start postures and limits of its arm and hand.
#[derive(Clone, Debug, PartialEq)]
pub struct ReachSpec {
    /// Arm joint names.
    pub arm_joints: Vec<String>,
    /// The arm's start posture.
    pub arm_start: Vec<f64>,
    /// The arm's joint limits.
    pub arm_limits: Vec<(f64, f64)>,
    /// Hand joint names.
    pub hand_joints: Vec<String>,
    /// The hand's start posture.
    pub hand_start: Vec<f64>,
    /// The hand's joint limits.
    pub hand_limits: Vec<(f64, f64)>,
}

/// The `reach` task on the kinematic stub, one pair; episode `e` draws its goal from the seed.
#[derive(Clone, Debug)]
pub struct StubReach {
    spec: ReachSpec,
    seed: u64,
    goal: Vec<f64>,
    settled: usize,
    last_hand: Vec<f64>,
    camera_size: usize,
}

impl StubReach {
    /// The reach task on a stub of `spec`, goals drawn from `seed`.
    pub fn new(spec: ReachSpec, seed: u64) -> Self {
        let goal = spec.arm_start.clone();
        StubReach {
            spec,
            seed,
            goal,
            settled: 0,
            last_hand: Vec::new(),
            camera_size: STUB_CAMERA,
        }
    }

    /// The robot the stub imitates.
    pub fn spec(&self) -> &ReachSpec {
        &self.spec
    }

    /// The wrist camera's size (pixels, square).
    pub fn camera_size(&self) -> usize {
        self.camera_size
    }

    /// The seed of episode `episode`'s goal.
    pub fn scene_seed(&self, episode: u64) -> u64 {
        self.seed ^ episode.wrapping_mul(0x9E37_79B9)
    }

    /// The goal of the episode drawn last.
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    fn draw(&mut self, episode: u64) {
        let mut rng = SplitMix64::new(self.scene_seed(episode));
        // A scalar goal parameter u ∈ [0, 1] shapes every joint (so one image bar shows it).
        let u = rng.uniform();
        let s = &self.spec;
        self.goal = (0..s.arm_start.len())
            .map(|j| {
                let (lo, hi) = s.arm_limits[j];
                let g = s.arm_start[j] + (0.2 + 0.4 * u) * if j % 2 == 0 { 1.0 } else { -0.5 };
                g.clamp(lo + 0.05, hi - 0.05)
            })
            .collect();
        self.settled = 0;
        self.last_hand.clear();
    }

    fn camera(&self) -> StubCamera {
        let mut cam = StubCamera::new(self.camera_size, self.camera_size);
        // The bar marks the goal: u = (goal₀ − start₀ − 0.2) / 0.4.
        cam.bar = (self.goal[0] - self.spec.arm_start[0] - 0.2) / 0.4;
        cam
    }

    fn servos(&self) -> (LagServo, LagServo) {
        let s = &self.spec;
        (
            LagServo::new("arm", s.arm_start.clone(), s.arm_limits.clone(), 0.5),
            LagServo::new("hand", s.hand_start.clone(), s.hand_limits.clone(), 0.8),
        )
    }

    /// The verdict after step `step` from the arm's and the hand's positions: `Some(true)` once
    /// the success condition held for 0.2 s, `Some(false)` at the step limit, else `None`.
    pub fn judge_step(&mut self, step: usize, arm_q: &[f64], hand_q: &[f64]) -> Option<bool> {
        let at_goal = arm_q
            .iter()
            .zip(&self.goal)
            .all(|(q, g)| (q - g).abs() < 0.03);
        let moved = hand_q
            .iter()
            .zip(&self.spec.hand_start)
            .map(|(q, s)| (q - s).abs())
            .sum::<f64>()
            / hand_q.len().max(1) as f64
            >= 0.1;
        let still = !self.last_hand.is_empty()
            && hand_q
                .iter()
                .zip(&self.last_hand)
                .all(|(a, b)| (a - b).abs() < 1e-3);
        self.last_hand.clear();
        self.last_hand.extend_from_slice(hand_q);
        if at_goal && moved && still {
            self.settled += 1;
        } else {
            self.settled = 0;
        }
        if self.settled >= SETTLE_STEPS {
            return Some(true);
        }
        (step + 1 >= REACH_MAX_STEPS).then_some(false)
    }
}

/// Minimum-jerk interpolation s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1].
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

impl DeviceFactory for StubReach {
    type Leader = ScriptedLeader;
    type Clutch = ScriptedClutch;
    type Arm = LagServo;
    type Hand = LagServo;
    type Camera = StubCamera;
    type Error = std::convert::Infallible;

    fn operator_episode(&mut self, episode: u64) -> Result<OperatorPairs<Self>, Self::Error> {
        self.draw(episode);
        // The leader reaches the goal in 2 s; the clutch waits 0.3 s, closes over 1.5 s, holds.
        let leader: Vec<Vec<f64>> = (0..REACH_MAX_STEPS)
            .map(|t| {
                let s = min_jerk(t as f64 / 200.0);
                self.goal
                    .iter()
                    .zip(&self.spec.arm_start)
                    .map(|(g, a)| a + (g - a) * s)
                    .collect()
            })
            .collect();
        let clutch: Vec<f64> = (0..REACH_MAX_STEPS)
            .map(|t| ((t as f64 - 30.0) / 150.0).clamp(0.0, 1.0))
            .collect();
        let (arm, hand) = self.servos();
        Ok(vec![PairDevices {
            leader: ScriptedLeader::new(leader),
            clutch: ScriptedClutch::new(clutch),
            arm,
            hand,
            camera: self.camera(),
        }])
    }

    fn robot_episode(&mut self, episode: u64) -> Result<RobotPairs<Self>, Self::Error> {
        self.draw(episode);
        let (arm, hand) = self.servos();
        Ok(vec![RobotPair {
            arm,
            hand,
            camera: self.camera(),
        }])
    }

    fn arm_limits(&self, _pair: usize) -> Vec<(f64, f64)> {
        self.spec.arm_limits.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DexterousHand, FollowerArm, LeaderArm};
    use nestdex_core::JointState;

    fn spec() -> ReachSpec {
        ReachSpec {
            arm_joints: (0..7).map(|j| format!("a{j}")).collect(),
            arm_start: vec![0.0; 7],
            arm_limits: vec![(-2.0, 2.0); 7],
            hand_joints: (0..4).map(|j| format!("h{j}")).collect(),
            hand_start: vec![0.0; 4],
            hand_limits: vec![(0.0, 1.5); 4],
        }
    }

    #[test]
    fn following_the_leader_succeeds_and_standing_still_does_not() {
        let mut reach = StubReach::new(spec(), 3);
        let mut pairs = reach.operator_episode(0).unwrap();
        let goal = reach.goal().to_vec();
        assert!(goal.iter().any(|g| g.abs() > 0.1), "{goal:?}");
        // Copy the leader to the arm and close the hand: success within the step limit.
        let p = &mut pairs[0];
        let (mut a, mut h) = (JointState::zeros(7), JointState::zeros(4));
        let mut q = vec![0.0; 7];
        let mut verdict = None;
        for t in 0..REACH_MAX_STEPS {
            p.leader.read_positions(&mut q).unwrap();
            FollowerArm::command(&mut p.arm, &q).unwrap();
            DexterousHand::command(&mut p.hand, &[0.5; 4]).unwrap();
            FollowerArm::read_state(&mut p.arm, &mut a).unwrap();
            DexterousHand::read_state(&mut p.hand, &mut h).unwrap();
            verdict = reach.judge_step(t, &a.q, &h.q);
            if verdict.is_some() {
                break;
            }
        }
        assert_eq!(verdict, Some(true));
        // A robot that never moves fails at the step limit, not before.
        let mut reach = StubReach::new(spec(), 3);
        let _ = reach.robot_episode(0).unwrap();
        let still = [0.0; 7];
        let open = [0.0; 4];
        assert_eq!(reach.judge_step(REACH_MAX_STEPS - 2, &still, &open), None);
        assert_eq!(
            reach.judge_step(REACH_MAX_STEPS - 1, &still, &open),
            Some(false)
        );
        // Another episode draws another goal; the same episode the same one.
        let mut other = StubReach::new(spec(), 3);
        let _ = other.robot_episode(1).unwrap();
        assert_ne!(other.goal(), goal.as_slice());
        let _ = other.robot_episode(0).unwrap();
        assert_eq!(other.goal(), goal.as_slice());
    }
}
