//! The direct-teleoperation baseline of the paper's Q1: the operator's own hand drives the robot
//! hand through vector retargeting (as AnyTeleop does), with no learned skill in between.
//!
//! [`RetargetedOperator`] is a [`ChunkPolicy`], so the baseline runs through the same clutch
//! executor, guards, recorder and success checks as the copilot and differs from it only in
//! where the hand command comes from. The simulated operator shapes their hand like the
//! skill's human demonstrator ([`HumanSkill::pose`]) and closes it as far as their intent says:
//! closure `k / (T − 1)` at execution index k (the operator's clutch sets the intent, as it sets
//! the skill's progress in the copilot). Two things make it a baseline rather than a copy of a
//! demonstration:
//!
//! * **no contact feedback**: the operator feels nothing through the robot, so their fingers
//!   keep closing past first contact (the skill demonstrator of [`crate::demos`] stops at
//!   contact plus a squeeze margin);
//! * **an unsteady hand**: each finger's closure wanders by an Ornstein–Uhlenbeck process with a
//!   stationary standard deviation of [`OperatorStyle::hand_noise`](crate::operator::OperatorStyle)
//!   (a fraction of the closure range) and a 0.5 s correlation time.
//!
//! Each call retargets the noisy pose (warm-started from the previous solution) and fills the
//! chunk with that one posture: the operator's hand is where it is now, there is no look-ahead.
//!
//! ```
//! use nestdex_core::{ActionChunk, ChunkPolicy, ExecIndex, Observation, ProprioHistory};
//! use nestdex_sim::human::HumanSkill;
//! use nestdex_sim::teleop::RetargetedOperator;
//!
//! let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, 0.0, 0, 100, 5).unwrap();
//! let history = ProprioHistory::new(2, 20).unwrap();
//! let mut chunk = ActionChunk::zeros(5, 20);
//! op.predict(&Observation::proprio(&history).at(ExecIndex(0)), &mut chunk).unwrap();
//! let open: Vec<f64> = chunk.row(0).to_vec();
//! op.predict(&Observation::proprio(&history).at(ExecIndex(99)), &mut chunk).unwrap();
//! let closed_more = chunk.row(0).iter().zip(&open).filter(|(c, o)| **c > **o + 0.1).count();
//! assert!(closed_more >= 8, "{closed_more} joints closed");
//! ```

use nestdex_core::{ActionChunk, ChunkPolicy, Error, Observation, Result, check_finite};
use nestdex_retarget::landmarks::key_vectors;
use nestdex_retarget::{RetargetConfig, VectorRetargeter, Workspace};

use crate::demos::HAND_DOF;
use crate::human::{HumanHand, HumanSkill};
use crate::rng::Rng;
use crate::scene::open_hand;

/// Correlation time of the operator's finger wander (s).
pub const NOISE_CORRELATION_S: f64 = 0.5;
/// The control period the wander is stepped at (s).
const DT: f64 = 0.01;
/// The retargeting scaling factor α of a size-1 operator.
const NOMINAL_ALPHA: f64 = 1.05;

/// The operator's hand, retargeted onto the robot hand every cycle (see the module docs).
pub struct RetargetedOperator {
    skill: HumanSkill,
    human: HumanHand,
    noise: f64,
    length: usize,
    horizon: usize,
    rng: Rng,
    seed: u64,
    wander: [f64; 5],
    solver: VectorRetargeter,
    ws: Workspace,
    key: Vec<nalgebra::Vector3<f64>>,
    last: Vec<f64>,
    solution: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl RetargetedOperator {
    /// An operator of hand size `size` (relative to an 18.5 cm hand, 0.8–1.2) performing
    /// `skill`, finger wander `noise` (standard deviation as a fraction of the closure range,
    /// ≥ 0), drawn from `seed`; full closure at execution index `length − 1`; chunks of
    /// `horizon` rows of the built-in 20-joint hand.
    pub fn new(
        skill: HumanSkill,
        size: f64,
        noise: f64,
        seed: u64,
        length: usize,
        horizon: usize,
    ) -> Result<Self> {
        let human = HumanHand::new(size)
            .ok_or_else(|| Error::Config(format!("operator hand size {size} out of range")))?;
        if !(noise.is_finite() && noise >= 0.0) {
            return Err(Error::Config(format!(
                "operator hand noise must be finite and ≥ 0, got {noise}"
            )));
        }
        if length < 2 || horizon == 0 {
            return Err(Error::Config(format!(
                "retargeted operator needs a length ≥ 2 and a horizon ≥ 1 (got {length}, {horizon})"
            )));
        }
        let mut cfg = RetargetConfig::builtin_hand();
        cfg.scaling_factor = NOMINAL_ALPHA / size;
        let tree = nestdex_kinematics::robots::hand();
        let lower = tree.lower_limits();
        let upper = tree.upper_limits();
        let solver = cfg
            .build(tree)
            .map_err(|e| Error::Config(format!("retargeter: {e}")))?;
        if solver.tree().dof() != HAND_DOF {
            return Err(Error::Config(format!(
                "retargeter drives {} joints, the hand has {HAND_DOF}",
                solver.tree().dof()
            )));
        }
        let ws = solver.workspace();
        let key = vec![nalgebra::Vector3::zeros(); solver.vector_count()];
        let last = open_hand();
        Ok(RetargetedOperator {
            skill,
            human,
            noise,
            length,
            horizon,
            rng: Rng::stream(seed, 0x7E1E),
            seed,
            wander: [0.0; 5],
            solver,
            ws,
            key,
            solution: last.clone(),
            last,
            lower,
            upper,
        })
    }

    /// Each finger's current wander (closure units).
    pub fn wander(&self) -> [f64; 5] {
        self.wander
    }

    /// One Ornstein–Uhlenbeck step of the wander with stationary deviation `noise`.
    fn step_wander(&mut self) {
        let a = (-DT / NOISE_CORRELATION_S).exp();
        let b = self.noise * (1.0 - a * a).sqrt();
        for w in &mut self.wander {
            *w = a * *w + b * self.rng.normal();
        }
    }
}

impl ChunkPolicy for RetargetedOperator {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn action_dim(&self) -> usize {
        HAND_DOF
    }

    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        if out.horizon() != self.horizon || out.dim() != HAND_DOF {
            return Err(Error::Shape {
                what: "retargeted operator chunk".into(),
                expected: format!("{}×{HAND_DOF}", self.horizon),
                got: format!("{}×{}", out.horizon(), out.dim()),
            });
        }
        self.step_wander();
        let intent = (obs.index.0 as f64 / (self.length - 1) as f64).clamp(0.0, 1.0);
        let mut closure = [0.0; 5];
        for (c, w) in closure.iter_mut().zip(&self.wander) {
            *c = (intent + w).clamp(0.0, 1.0);
        }
        let landmarks = self.human.landmarks(&self.skill.pose(closure));
        key_vectors(&landmarks, self.solver.human_pairs(), &mut self.key);
        self.solver
            .solve(
                &self.key,
                &self.last,
                &self.last,
                &mut self.ws,
                &mut self.solution,
            )
            .map_err(|e| Error::Config(format!("retargeting the operator's hand: {e}")))?;
        check_finite("retargeted operator command", &self.solution)?;
        for (j, v) in self.solution.iter_mut().enumerate() {
            *v = v.clamp(self.lower[j], self.upper[j]);
        }
        self.last.copy_from_slice(&self.solution);
        for r in 0..self.horizon {
            out.row_mut(r).copy_from_slice(&self.solution);
        }
        Ok(())
    }

    fn reset(&mut self) {
        self.wander = [0.0; 5];
        self.rng = Rng::stream(self.seed, 0x7E1E);
        self.last = open_hand();
        self.solution.copy_from_slice(&self.last);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nestdex_core::{ExecIndex, ProprioHistory};

    fn run(op: &mut RetargetedOperator, index: usize) -> Vec<f64> {
        let history = ProprioHistory::new(2, HAND_DOF).unwrap();
        let mut chunk = ActionChunk::zeros(op.horizon(), HAND_DOF);
        op.predict(
            &Observation::proprio(&history).at(ExecIndex(index)),
            &mut chunk,
        )
        .unwrap();
        for r in 1..op.horizon() {
            assert_eq!(chunk.row(r), chunk.row(0));
        }
        chunk.row(0).to_vec()
    }

    #[test]
    fn noiseless_operator_closes_monotonically_with_the_index() {
        let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, 0.0, 3, 50, 4).unwrap();
        let mut prev = run(&mut op, 0);
        let mut total = 0.0;
        for k in (5..50).step_by(5) {
            let now = run(&mut op, k);
            let sum: f64 = now.iter().zip(&prev).map(|(a, b)| a - b).sum();
            assert!(sum > -1e-3, "index {k}: the hand opened by {sum}");
            total += sum;
            prev = now;
        }
        assert!(total > 3.0, "total closure {total} rad");
    }

    #[test]
    fn wander_has_the_configured_spread_and_reset_repeats_it() {
        let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, 0.1, 7, 100, 1).unwrap();
        let mut samples = Vec::new();
        for _ in 0..20_000 {
            op.step_wander();
            samples.push(op.wander()[2]);
        }
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        let sd =
            (samples.iter().map(|w| (w - mean).powi(2)).sum::<f64>() / samples.len() as f64).sqrt();
        // 20 000 steps are 400 correlation times: the spread is within ~10 % of 0.1.
        assert!((sd - 0.1).abs() < 0.015, "sd {sd}");
        let first = run(&mut op, 30);
        op.reset();
        let mut again = RetargetedOperator::new(HumanSkill::Grasp, 1.0, 0.1, 7, 100, 1).unwrap();
        assert_eq!(run(&mut op, 30), run(&mut again, 30));
        assert_ne!(first, run(&mut again, 30));
    }

    #[test]
    fn bad_settings_are_named() {
        let e = RetargetedOperator::new(HumanSkill::Grasp, 1.0, f64::NAN, 0, 10, 1)
            .err()
            .unwrap();
        assert!(e.to_string().contains("noise"), "{e}");
        let e = RetargetedOperator::new(HumanSkill::Grasp, 1.0, 0.1, 0, 1, 1)
            .err()
            .unwrap();
        assert!(e.to_string().contains("length"), "{e}");
        let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, 0.1, 0, 10, 3).unwrap();
        let history = ProprioHistory::new(2, HAND_DOF).unwrap();
        let mut wrong = ActionChunk::zeros(2, HAND_DOF);
        assert!(
            op.predict(&Observation::proprio(&history), &mut wrong)
                .is_err()
        );
    }
}

/// The simulated operator's hands for every skill of a manifest
/// ([`nestdex_copilot::OperatorHands`]): skill slot i is a [`RetargetedOperator`] performing
/// the human skill of that name (the power grasp for a name the simulator has no human motion
/// for), hand size drawn from the episode's seed per slot (0.9–1.1), finger wander `noise`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RetargetedOperators {
    /// Finger wander (standard deviation as a fraction of the closure range, ≥ 0).
    pub noise: f64,
}

impl nestdex_copilot::OperatorHands for RetargetedOperators {
    fn hand(
        &self,
        slot: &nestdex_copilot::OperatorHand<'_>,
    ) -> std::result::Result<Box<dyn ChunkPolicy>, nestdex_core::BoxError> {
        let skill = HumanSkill::ALL
            .into_iter()
            .find(|k| k.name() == slot.skill)
            .unwrap_or(HumanSkill::Grasp);
        let size = Rng::stream(slot.seed, 0x512E + slot.index as u64).range(0.9, 1.1);
        let op =
            RetargetedOperator::new(skill, size, self.noise, slot.seed, slot.t_max, slot.horizon)?;
        Ok(Box::new(op))
    }
}
