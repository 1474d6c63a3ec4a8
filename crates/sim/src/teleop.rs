//! The direct-teleoperation baseline of the paper's Q1: the operator's own hand drives the robot
//! hand through vector retargeting (as AnyTeleop does), with no learned skill in between.
//!
//! [`RetargetedOperator`] is a [`ChunkPolicy`], so the baseline runs through the same clutch
//! executor, guards, recorder and success checks as the copilot and differs from it only in
//! where the hand command comes from. The operator is the project's one model of a person's
//! hand ([`crate::hand_model`]), the same the skill demonstrator of [`crate::demos`] is: their
//! fingers close as far as their intent says — closure `k / (T − 1)` at execution index k (the
//! clutch sets the intent, as it sets the skill's progress in the copilot) — until they see a
//! finger touch the object (with the model's contact cue and reaction time, through a
//! [`ContactView`] of the simulated world), then no further than the closure at the touch plus
//! the object's squeeze margin; every finger wanders by the model's hand noise, and the
//! physiological tremor of [`Tremor`] is added in joint space.
//!
//! The operator is a [live](ChunkPolicy::live) command source: the clutch executor queries it
//! every cycle, so the hand keeps wandering, trembling and reacting while the clutch holds
//! (during holds and transport) or reverses. Each call retargets the pose (warm-started from the
//! previous solution) and fills the chunk with that one posture: the operator's hand is where it
//! is now, there is no look-ahead.
//!
//! ```
//! use nestdex_core::{ActionChunk, ChunkPolicy, ExecIndex, Observation, ProprioHistory};
//! use nestdex_sim::hand_model::HumanModel;
//! use nestdex_sim::human::HumanSkill;
//! use nestdex_sim::teleop::RetargetedOperator;
//!
//! let steady = HumanModel { hand_noise: 0.0, ..HumanModel::default() };
//! let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, &steady, 0, 100, 5).unwrap();
//! assert!(op.live());
//! let history = ProprioHistory::new(2, 20).unwrap();
//! let mut chunk = ActionChunk::zeros(5, 20);
//! op.predict(&Observation::proprio(&history).at(ExecIndex(0)), &mut chunk).unwrap();
//! let open: Vec<f64> = chunk.row(0).to_vec();
//! op.predict(&Observation::proprio(&history).at(ExecIndex(99)), &mut chunk).unwrap();
//! let closed_more = chunk.row(0).iter().zip(&open).filter(|(c, o)| **c > **o + 0.1).count();
//! assert!(closed_more >= 8, "{closed_more} joints closed");
//! ```

use std::sync::{Arc, Mutex};

use nestdex_core::{ActionChunk, ChunkPolicy, Error, Observation, Result, check_finite};
use nestdex_retarget::landmarks::key_vectors;
use nestdex_retarget::{RetargetConfig, VectorRetargeter, Workspace};

use crate::demos::{HAND_DOF, Squeeze};
use crate::devices::SharedWorld;
use crate::hand_model::{HandController, HumanModel};
use crate::human::{HumanHand, HumanSkill, Tremor};
use crate::rng::Rng;
use crate::scene::{GraspTechnique, open_hand};

/// The retargeting scaling factor α of a size-1 operator.
const NOMINAL_ALPHA: f64 = 1.05;
/// The control rate the operator's hand is stepped at (Hz).
const RATE_HZ: f64 = 100.0;

/// The world an episode runs in, as the platform sets it when it draws the episode; shared
/// with the operators' [`ContactView`]s made before it.
pub type CurrentWorld = Arc<Mutex<Option<SharedWorld>>>;

/// What the operator sees of one pair's robot hand in the simulated world: which fingers touch
/// an object, and which object is nearest the palm (to pick its squeeze margin).
#[derive(Clone)]
pub struct ContactView {
    world: CurrentWorld,
    pair: usize,
    threshold_n: f64,
}

impl ContactView {
    /// Pair `pair`'s hand in whatever world `world` holds; a finger touches above
    /// `threshold_n` of normal force.
    pub fn new(world: CurrentWorld, pair: usize, threshold_n: f64) -> Self {
        ContactView {
            world,
            pair,
            threshold_n,
        }
    }

    /// Which fingers (thumb … little) touch now, and the kind of the object nearest the palm;
    /// nothing touches when no world is set or the pair does not exist.
    pub fn look(&self) -> ([bool; 5], Option<crate::objects::ObjectKind>) {
        let mut touching = [false; 5];
        let Some(world) = self.world.lock().ok().and_then(|w| w.clone()) else {
            return (touching, None);
        };
        let Ok(w) = world.lock() else {
            return (touching, None);
        };
        if self.pair >= w.pairs().len() {
            return (touching, None);
        }
        for (f, t) in touching.iter_mut().enumerate() {
            *t = w.finger_force(self.pair, f) > self.threshold_n;
        }
        let palm = w.pairs()[self.pair].palm().pos;
        let nearest = w
            .objects()
            .iter()
            .min_by(|a, b| {
                (a.pose.pos - palm)
                    .norm()
                    .total_cmp(&(b.pose.pos - palm).norm())
            })
            .map(|o| o.spec.kind);
        (touching, nearest)
    }
}

/// The operator's hand, retargeted onto the robot hand every cycle (see the module docs).
pub struct RetargetedOperator {
    skill: HumanSkill,
    human: HumanHand,
    model: HumanModel,
    length: usize,
    horizon: usize,
    seed: u64,
    hand: HandController,
    tremor: Tremor,
    contacts: Option<ContactView>,
    squeeze: Squeeze,
    technique: GraspTechnique,
    cycle: usize,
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
    /// `skill` with the hand `model`, drawn from `seed` (reaction time, wander, tremor); full
    /// closure at execution index `length − 1`; chunks of `horizon` rows of the built-in
    /// 20-joint hand. It sees no contact until [`with_contacts`](Self::with_contacts) gives it
    /// a view of the world.
    pub fn new(
        skill: HumanSkill,
        size: f64,
        model: &HumanModel,
        seed: u64,
        length: usize,
        horizon: usize,
    ) -> Result<Self> {
        let human = HumanHand::new(size)
            .ok_or_else(|| Error::Config(format!("operator hand size {size} out of range")))?;
        if length < 2 || horizon == 0 {
            return Err(Error::Config(format!(
                "retargeted operator needs a length ≥ 2 and a horizon ≥ 1 (got {length}, {horizon})"
            )));
        }
        let squeeze = Squeeze::default();
        let hand = HandController::new(model, squeeze.bottle, RATE_HZ, seed)
            .map_err(|e| Error::Config(format!("operator hand: {e}")))?;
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
            model: *model,
            length,
            horizon,
            seed,
            hand,
            tremor: Tremor::sample(&mut Rng::stream(seed, 0x7E1E)),
            contacts: None,
            squeeze,
            technique: GraspTechnique::Wrap,
            cycle: 0,
            solver,
            ws,
            key,
            solution: last.clone(),
            last,
            lower,
            upper,
        })
    }

    /// The operator sees the robot hand's contacts through `view`.
    pub fn with_contacts(mut self, view: ContactView) -> Self {
        self.contacts = Some(view);
        self
    }

    /// The operator squeezes by `squeeze` and grasps as `technique` does: with
    /// [`GraspTechnique::ThumbPost`] the thumb is held at the post while the object nearest the
    /// palm stands upright (the fingers stay retargeted), as the MuJoCo platform's
    /// demonstrator does.
    pub fn with_technique(mut self, technique: GraspTechnique, squeeze: Squeeze) -> Self {
        self.technique = technique;
        self.squeeze = squeeze;
        self
    }

    /// Each finger's current wander (closure units).
    pub fn wander(&self) -> [f64; 5] {
        self.hand.wander()
    }

    /// Each finger's closure cap once the operator has seen it touch.
    pub fn caps(&self) -> [Option<f64>; 5] {
        self.hand.caps()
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
        let intent = (obs.index.0 as f64 / (self.length - 1) as f64).clamp(0.0, 1.0);
        let (touching, nearest) = match &self.contacts {
            Some(view) => view.look(),
            None => ([false; 5], None),
        };
        if let Some(kind) = nearest {
            self.hand.set_margin(self.squeeze.margin(kind));
        }
        let closure = self.hand.step([intent; 5], touching);
        let t = self.cycle as f64 / RATE_HZ;
        self.cycle += 1;
        let pose = self.tremor.apply(&self.skill.pose(closure), t);
        let landmarks = self.human.landmarks(&pose);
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
        if let Some(t) = nearest.and_then(|k| self.technique.thumb(&k.spec())) {
            self.solution[..4].copy_from_slice(&t);
        }
        for r in 0..self.horizon {
            out.row_mut(r).copy_from_slice(&self.solution);
        }
        Ok(())
    }

    fn live(&self) -> bool {
        true
    }

    fn reset(&mut self) {
        if let Ok(hand) = HandController::new(&self.model, self.hand.margin(), RATE_HZ, self.seed) {
            self.hand = hand;
        }
        self.cycle = 0;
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

    fn steady(cue: bool) -> HumanModel {
        HumanModel {
            hand_noise: 0.0,
            contact_cue: cue,
            ..HumanModel::default()
        }
    }

    #[test]
    fn a_steady_operator_closes_with_the_index() {
        let mut op =
            RetargetedOperator::new(HumanSkill::Grasp, 1.0, &steady(true), 3, 50, 4).unwrap();
        let mut prev = run(&mut op, 0);
        let mut total = 0.0;
        for k in (5..50).step_by(5) {
            let now = run(&mut op, k);
            let sum: f64 = now.iter().zip(&prev).map(|(a, b)| a - b).sum();
            // Only the tremor (≤ 0.012 rad per joint) can open a joint between two calls.
            assert!(sum > -0.24, "index {k}: the hand opened by {sum}");
            total += sum;
            prev = now;
        }
        assert!(total > 3.0, "total closure {total} rad");
    }

    #[test]
    fn the_hand_moves_while_the_index_holds_and_reset_repeats_it() {
        let model = HumanModel {
            hand_noise: 0.1,
            ..HumanModel::default()
        };
        let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, &model, 7, 100, 1).unwrap();
        let held: Vec<Vec<f64>> = (0..50).map(|_| run(&mut op, 30)).collect();
        let moved = held.windows(2).filter(|w| w[0] != w[1]).count();
        assert_eq!(moved, 49, "a held index still moves the operator's hand");
        let spread: f64 = (0..HAND_DOF)
            .map(|j| {
                let col = held.iter().map(|r| r[j]);
                col.clone().fold(f64::MIN, f64::max) - col.fold(f64::MAX, f64::min)
            })
            .sum();
        assert!(
            spread > 0.1,
            "wander over 0.5 s moved the joints by {spread} rad in all"
        );
        op.reset();
        let mut again = RetargetedOperator::new(HumanSkill::Grasp, 1.0, &model, 7, 100, 1).unwrap();
        assert_eq!(run(&mut op, 30), run(&mut again, 30));
        assert_eq!(run(&mut op, 30), held[1]);
    }

    #[test]
    fn the_operator_stops_closing_once_it_sees_the_contact() {
        use crate::objects::ObjectKind;
        use crate::scene::GraspScene;
        use crate::world::WorldConfig;
        let close = |cue: bool| {
            let scene = GraspScene::new(ObjectKind::Bottle, 5, 0.0, 0.0);
            let world: SharedWorld = Arc::new(Mutex::new(scene.world(WorldConfig::default(), 5)));
            let current = CurrentWorld::default();
            *current.lock().unwrap() = Some(world.clone());
            let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, &steady(cue), 1, 200, 1)
                .unwrap()
                .with_contacts(ContactView::new(current, 0, 0.2));
            for k in 0..300 {
                let command = run(&mut op, k.min(199));
                let mut w = world.lock().unwrap();
                w.pair_mut(0).hand.command.copy_from_slice(&command);
                w.step();
            }
            let force = world.lock().unwrap().objects()[0].normal_force;
            (op.caps(), force)
        };
        let (seen, gentle) = close(true);
        let (unseen, blind) = close(false);
        assert!(seen.iter().filter(|c| c.is_some()).count() >= 4, "{seen:?}");
        assert_eq!(unseen, [None; 5]);
        // The bottle's margin (0.1) past the seen contact: firm, far below a full closure.
        for c in seen.iter().flatten() {
            assert!(*c < 0.9, "{seen:?}");
        }
        assert!(
            blind > gentle + 5.0,
            "normal force blind {blind} N, seeing {gentle} N"
        );
    }

    #[test]
    fn bad_settings_are_named() {
        let noisy = HumanModel {
            hand_noise: f64::NAN,
            ..HumanModel::default()
        };
        let e = RetargetedOperator::new(HumanSkill::Grasp, 1.0, &noisy, 0, 10, 1)
            .err()
            .unwrap();
        assert!(e.to_string().contains("noise"), "{e}");
        let d = HumanModel::default();
        let e = RetargetedOperator::new(HumanSkill::Grasp, 1.0, &d, 0, 1, 1)
            .err()
            .unwrap();
        assert!(e.to_string().contains("length"), "{e}");
        let mut op = RetargetedOperator::new(HumanSkill::Grasp, 1.0, &d, 0, 10, 3).unwrap();
        let history = ProprioHistory::new(2, HAND_DOF).unwrap();
        let mut wrong = ActionChunk::zeros(2, HAND_DOF);
        assert!(
            op.predict(&Observation::proprio(&history), &mut wrong)
                .is_err()
        );
    }
}

/// The simulated operator's hands for every skill of a manifest
/// ([`nestdex_copilot::OperatorHands`]): skill slot i of pair k is a [`RetargetedOperator`]
/// performing the human skill of that name (the power grasp for a name the simulator has no
/// human motion for), hand size drawn from the episode's seed per slot (0.9–1.1), with the hand
/// `model`, seeing pair k's contacts in the world `world` holds when the episode runs.
#[derive(Clone)]
pub struct RetargetedOperators {
    /// How the operator's hand behaves.
    pub model: HumanModel,
    /// The episode's world (set by the platform when it draws the episode).
    pub world: CurrentWorld,
    /// How the operator grasps upright objects ([`RetargetedOperator::with_technique`]).
    pub technique: GraspTechnique,
    /// The operator's squeeze margins.
    pub squeeze: Squeeze,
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
        let mut rng = Rng::stream(
            slot.seed,
            0x512E + 64 * slot.pair as u64 + slot.index as u64,
        );
        let size = rng.range(0.9, 1.1);
        let op = RetargetedOperator::new(
            skill,
            size,
            &self.model,
            rng.next_u64(),
            slot.t_max,
            slot.horizon,
        )?
        .with_contacts(ContactView::new(
            self.world.clone(),
            slot.pair,
            self.model.contact_threshold_n,
        ))
        .with_technique(self.technique, self.squeeze);
        Ok(Box::new(op))
    }
}
