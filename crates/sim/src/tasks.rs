//! The simulated tasks (after the paper's Table I), their scenes, operator scripts and success
//! checks.
//!
//! | task | pairs | skills | success |
//! |---|---|---|---|
//! | `bottle-grasp` | 1 | grasp | the bottle picked up, lifted ≥ 3 cm and held 5.5 s after closure without slip (< 5 mm), crush or drop |
//! | `pick-place` | 1 | grasp | the radish lifted ≥ 3 cm, carried and released to rest inside the target disc |
//! | `two-stage` | 1 | grasp, pinch | the radish (grasp) and then the scallion (pinch) each placed in its target disc |
//! | `bimanual-lift` | 2 | grasp (each) | both bottles lifted ≥ 3 cm and held together for 3 s |
//! | `three-stage` | 1 | grasp, pinch, grasp | the two-stage task, then a second radish (grasp again) placed in a third target |
//!
//! The three-stage task returns to an earlier skill (A → B → A): it tests skill reuse and
//! selection ([`TaskKind::SELECTION`]) and is not one of the paper's Table I tasks
//! ([`TaskKind::ALL`]).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::objects::{ObjectKind, ObjectSpec};
use crate::operator::{OperatorScript, OperatorStyle, Segment, script};
use crate::rng::Rng;
use crate::scene::{ARM_SEED, GraspTechnique, arm_base, arm_for, grasp_pose_with, palm_ik};
use crate::world::{PairInit, Target, World, WorldConfig};

/// The tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TaskKind {
    /// Grasp the water bottle, lift it and hold it (the paper's Q4 task).
    BottleGrasp,
    /// Single-arm grasp and transfer of the radish toy into a target region.
    PickPlace,
    /// Two stages with two different skills: radish (grasp) then scallion (pinch), each into
    /// its target.
    TwoStage,
    /// Two arm–hand pairs each lift a bottle and hold it.
    BimanualLift,
    /// Three stages that return to the first skill: radish (grasp), scallion (pinch), then a
    /// second radish (grasp again), each into its own target.
    ThreeStage,
}

impl TaskKind {
    /// Every task.
    pub const ALL: [TaskKind; 4] = [
        TaskKind::BottleGrasp,
        TaskKind::PickPlace,
        TaskKind::TwoStage,
        TaskKind::BimanualLift,
    ];

    /// Tasks beyond Table I's that test skill selection and reuse: a task whose stages return
    /// to an earlier skill.
    pub const SELECTION: [TaskKind; 1] = [TaskKind::ThreeStage];

    /// The task's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::BottleGrasp => "bottle-grasp",
            TaskKind::PickPlace => "pick-place",
            TaskKind::TwoStage => "two-stage",
            TaskKind::BimanualLift => "bimanual-lift",
            TaskKind::ThreeStage => "three-stage",
        }
    }

    /// The task called `name` (one of [`TaskKind::ALL`] or [`TaskKind::SELECTION`]).
    pub fn named(name: &str) -> Option<TaskKind> {
        TaskKind::ALL
            .into_iter()
            .chain(TaskKind::SELECTION)
            .find(|t| t.name() == name)
    }

    /// Arm–hand pairs.
    pub fn pairs(self) -> usize {
        if self == TaskKind::BimanualLift { 2 } else { 1 }
    }

    /// The skills the task uses, in stage order (per pair the same list).
    pub fn skills(self) -> &'static [&'static str] {
        match self {
            TaskKind::TwoStage => &["grasp", "pinch"],
            TaskKind::ThreeStage => &["grasp", "pinch", "grasp"],
            _ => &["grasp"],
        }
    }

    /// Step limit of one attempt at 100 Hz.
    pub fn max_steps(self) -> usize {
        match self {
            TaskKind::BottleGrasp => 1800,
            TaskKind::PickPlace => 2200,
            TaskKind::TwoStage => 4200,
            TaskKind::BimanualLift => 1700,
            TaskKind::ThreeStage => 6000,
        }
    }
}

/// One object of a task with its target (if it has one) and the pair that handles it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stage {
    /// Object index in the world.
    pub object: usize,
    /// The pair that handles it.
    pub pair: usize,
    /// The skill (index into [`TaskKind::skills`]).
    pub skill: usize,
    /// Target index in the world, for placing tasks.
    pub target: Option<usize>,
}

/// Where a pair's plan picks an object up: the operator checks after this lift that the object
/// came up with the hand ([`crate::reactive`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pick {
    /// Index of the plan's "lift" segment of this pick.
    pub lift_segment: usize,
    /// The object picked (index in the world).
    pub object: usize,
    /// How far the lift raises the palm (m).
    pub lift_m: f64,
    /// The skill this stage uses (one of [`TaskKind::skills`]): what the operator means to use
    /// from the release before this pick on.
    pub skill: &'static str,
}

/// One pair's plan: the segments its script was made from and where it picks objects up.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorPlan {
    /// The segments, in order.
    pub segments: Vec<Segment>,
    /// The picks, in order.
    pub picks: Vec<Pick>,
}

/// A drawn task: the world, the operator's scripts, the stages.
pub struct TaskInstance {
    /// Which task.
    pub kind: TaskKind,
    /// The scene.
    pub world: World,
    /// One script per pair.
    pub scripts: Vec<OperatorScript>,
    /// One plan per pair (what each script was made from).
    pub plans: Vec<OperatorPlan>,
    /// The stages, in order.
    pub stages: Vec<Stage>,
}

fn object_at(kind: ObjectKind, rng: &mut Rng, x: f64, y: f64, jitter: f64) -> (ObjectSpec, Pose) {
    let spec = kind.spec().varied(rng, 0.05);
    let pose = spec.resting_pose(
        x + rng.range(-jitter, jitter),
        y + rng.range(-jitter, jitter),
        0.0,
    );
    (spec, pose)
}

/// Segments that pick `spec` at `pose` (the hand placed as `technique` places it): approach,
/// reach, close, settle, lift.
pub(crate) fn pick(
    spec: &ObjectSpec,
    pose: &Pose,
    lift: f64,
    technique: GraspTechnique,
) -> Vec<Segment> {
    let reach = grasp_pose_with(spec, pose, 0.0, technique);
    let approach = grasp_pose_with(spec, pose, 0.06, technique);
    let mut up = reach;
    up.pos.z += lift;
    vec![
        Segment::new("approach", Some(approach), 0.0, 1.0),
        Segment::new("reach", Some(reach), 0.0, 1.0),
        // The operator squeezes the clutch over 2 s and waits for the hand to finish closing
        // (the skill advances one index per step: a 3–3.5 s demonstration needs that long).
        Segment::new("close", None, 1.0, 2.0),
        Segment::new("settle", None, 1.0, 1.5),
        Segment::new("lift", Some(up), 1.0, 1.0),
    ]
}

/// Segments that carry what the hand holds from above `from` to above `to`, lower it, open the
/// hand and retreat.
fn place(
    spec: &ObjectSpec,
    from: &Pose,
    to: [f64; 2],
    lift: f64,
    technique: GraspTechnique,
) -> Vec<Segment> {
    let mut over = grasp_pose_with(spec, from, 0.0, technique);
    over.pos.x += to[0] - from.pos.x;
    over.pos.y += to[1] - from.pos.y;
    over.pos.z += lift;
    let mut down = over;
    down.pos.z -= lift - 0.005;
    let mut away = down;
    away.pos -= over.rot.column(0) * 0.06;
    away.pos.z += 0.08;
    vec![
        Segment::new("carry", Some(over), 1.0, 1.5),
        Segment::new("lower", Some(down), 1.0, 1.0),
        Segment::new("release", None, 0.0, 1.5),
        Segment::new("retreat", Some(away), 0.0, 1.0),
    ]
}

/// The pair's home: above the first approach pose.
fn home(first: &Segment) -> Pose {
    let mut p = first.palm.unwrap_or_else(Pose::identity);
    p.pos.z += 0.12;
    p
}

/// A perturbation of the drawn scene that the operator does not see: every object sits
/// `offset_m` further along +x (away from the robot) and is `scale` times its drawn size (mass
/// ∝ scale³) while the operator's approach, grasp pose and timing are planned for the object as
/// drawn. Its default (0, 1) is no perturbation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenePerturbation {
    /// Displacement of every object along +x (m).
    pub offset_m: f64,
    /// Size factor of every object.
    pub scale: f64,
}

impl Default for ScenePerturbation {
    fn default() -> Self {
        ScenePerturbation {
            offset_m: 0.0,
            scale: 1.0,
        }
    }
}

impl ScenePerturbation {
    /// The object placed: `spec` scaled, resting at `pose`'s place moved by the offset.
    fn place(&self, spec: ObjectSpec, pose: Pose) -> (ObjectSpec, Pose) {
        if *self == ScenePerturbation::default() {
            return (spec, pose);
        }
        let s = spec.scaled(self.scale);
        let p = s.resting_pose(pose.pos.x + self.offset_m, pose.pos.y, 0.0);
        (s, p)
    }
}

impl TaskInstance {
    /// Draws task `kind` from `seed` (object placement ±1.5 cm, size ±5 %, stiffness ±20 %;
    /// the operator's timing and clutch shape from `style`).
    pub fn new(kind: TaskKind, seed: u64, style: &OperatorStyle, config: WorldConfig) -> Self {
        Self::perturbed(kind, seed, style, config, &ScenePerturbation::default())
    }

    /// [`TaskInstance::new`] with the objects moved and scaled by `perturb` after the
    /// operator's plan was made for them as drawn.
    pub fn perturbed(
        kind: TaskKind,
        seed: u64,
        style: &OperatorStyle,
        config: WorldConfig,
        perturb: &ScenePerturbation,
    ) -> Self {
        let mut rng = Rng::stream(seed, 0x7A5C);
        let jitter = 0.015;
        let g = style.grasp;
        let mut objects = Vec::new();
        let mut targets = Vec::new();
        let mut stages = Vec::new();
        let mut plans: Vec<Vec<Segment>> = vec![Vec::new(); kind.pairs()];
        let mut picks: Vec<Vec<Pick>> = vec![Vec::new(); kind.pairs()];
        // Picks `object` (its index in the world) for pair `k`: the plan's pick segments.
        // Picks `object` with the task's stage `stage` skill.
        let mut pick_into =
            |plan: &mut Vec<Segment>, k: usize, object: usize, stage: usize, segs: Vec<Segment>| {
                plan.extend(segs);
                picks[k].push(Pick {
                    lift_segment: plan.len() - 1,
                    object,
                    lift_m: 0.10,
                    skill: kind.skills()[stage],
                });
            };
        let green = [60, 200, 90];
        let yellow = [230, 200, 60];
        match kind {
            TaskKind::BottleGrasp => {
                let (spec, pose) = object_at(ObjectKind::Bottle, &mut rng, 0.40, 0.0, jitter);
                pick_into(&mut plans[0], 0, 0, 0, pick(&spec, &pose, 0.10, g));
                plans[0].push(Segment::new("hold", None, 1.0, 7.0));
                objects.push(perturb.place(spec, pose));
                stages.push(Stage {
                    object: 0,
                    pair: 0,
                    skill: 0,
                    target: None,
                });
            }
            TaskKind::PickPlace => {
                let (spec, pose) = object_at(ObjectKind::Radish, &mut rng, 0.43, -0.10, jitter);
                let target = [0.42, 0.12];
                pick_into(&mut plans[0], 0, 0, 0, pick(&spec, &pose, 0.10, g));
                plans[0].extend(place(&spec, &pose, target, 0.10, g));
                objects.push(perturb.place(spec, pose));
                targets.push(Target {
                    centre: target,
                    radius: 0.06,
                    colour: green,
                });
                stages.push(Stage {
                    object: 0,
                    pair: 0,
                    skill: 0,
                    target: Some(0),
                });
            }
            TaskKind::TwoStage | TaskKind::ThreeStage => {
                let (radish, rp) = object_at(ObjectKind::Radish, &mut rng, 0.45, -0.12, jitter);
                let (scallion, sp) = object_at(ObjectKind::Scallion, &mut rng, 0.47, 0.02, jitter);
                let (ta, tb) = ([0.34, 0.16], [0.48, 0.20]);
                let mut p = Vec::new();
                pick_into(&mut p, 0, 0, 0, pick(&radish, &rp, 0.10, g));
                p.extend(place(&radish, &rp, ta, 0.10, g));
                pick_into(&mut p, 0, 1, 1, pick(&scallion, &sp, 0.10, g));
                p.extend(place(&scallion, &sp, tb, 0.10, g));
                objects.push(perturb.place(radish, rp));
                objects.push(perturb.place(scallion, sp));
                let mut placed = vec![(ta, green), (tb, yellow)];
                if kind == TaskKind::ThreeStage {
                    // The second radish, beyond the first, into a target between the first
                    // two: the grasp skill again.
                    let (second, rp2) =
                        object_at(ObjectKind::Radish, &mut rng, 0.50, -0.22, jitter);
                    let tc = [0.42, 0.06];
                    pick_into(&mut p, 0, 2, 2, pick(&second, &rp2, 0.10, g));
                    p.extend(place(&second, &rp2, tc, 0.10, g));
                    objects.push(perturb.place(second, rp2));
                    placed.push((tc, [90, 140, 230]));
                }
                plans[0] = p;
                for (k, (centre, colour)) in placed.into_iter().enumerate() {
                    targets.push(Target {
                        centre,
                        radius: 0.06,
                        colour,
                    });
                    stages.push(Stage {
                        object: k,
                        pair: 0,
                        skill: k,
                        target: Some(k),
                    });
                }
            }
            TaskKind::BimanualLift => {
                for (k, plan) in plans.iter_mut().enumerate() {
                    let y = arm_base(k).pos.y;
                    let (spec, pose) = object_at(ObjectKind::Bottle, &mut rng, 0.40, y, jitter);
                    pick_into(plan, k, k, 0, pick(&spec, &pose, 0.10, g));
                    plan.push(Segment::new("hold", None, 1.0, 4.5));
                    objects.push(perturb.place(spec, pose));
                    stages.push(Stage {
                        object: k,
                        pair: k,
                        skill: 0,
                        target: None,
                    });
                }
            }
        }
        let plans_objects: Vec<Option<usize>> =
            picks.iter().map(|p| p.first().map(|p| p.object)).collect();
        let mut ik = palm_ik();
        let mut pairs = Vec::new();
        let mut scripts = Vec::new();
        for (k, plan) in plans.iter().enumerate() {
            let base = arm_base(k);
            let start = arm_for(&mut ik, &base, &home(&plan[0]), &ARM_SEED).q;
            let mut srng = Rng::stream(seed, 0x09E0 + k as u64);
            scripts.push(script(
                &mut ik,
                &base,
                &start,
                plan,
                style,
                &mut srng,
                config.rate_hz,
            ));
            // The hand starts open as the technique holds it for the pair's first object.
            let first = plans_objects[k].map(|o| objects[o].0);
            let hand_q = match first {
                Some(spec) => g.open_hand(&spec),
                None => crate::scene::open_hand(),
            };
            pairs.push(PairInit {
                base,
                arm_q: start,
                hand_q,
            });
        }
        let world = World::new(config, pairs, objects, targets, seed);
        let plans = plans
            .into_iter()
            .zip(picks)
            .map(|(segments, picks)| OperatorPlan { segments, picks })
            .collect();
        TaskInstance {
            kind,
            world,
            scripts,
            plans,
            stages,
        }
    }
}

/// Success checks, fed one step at a time.
#[derive(Clone, Debug)]
pub struct Judge {
    kind: TaskKind,
    stages: Vec<Stage>,
    /// Per stage: the step its object was first held off the table.
    closure_step: Vec<Option<u64>>,
    together_since: Option<u64>,
    /// Steps the first stage's object was held at least 5 cm above its resting height.
    up_5cm_steps: u64,
}

impl Judge {
    /// A judge for `instance`.
    pub fn new(instance: &TaskInstance) -> Self {
        Judge {
            kind: instance.kind,
            stages: instance.stages.clone(),
            closure_step: vec![None; instance.stages.len()],
            together_since: None,
            up_5cm_steps: 0,
        }
    }

    /// After each step: `Some(true)` success, `Some(false)` failure, `None` undecided.
    pub fn judge(&mut self, world: &World) -> Option<bool> {
        let step = world.steps();
        let rate = world.config().rate_hz;
        let objects = world.objects();
        for (k, s) in self.stages.iter().enumerate() {
            if objects[s.object].is_held() && self.closure_step[k].is_none() {
                self.closure_step[k] = Some(step);
            }
        }
        if let Some(s) = self.stages.first() {
            let o = &objects[s.object];
            self.up_5cm_steps += u64::from(o.is_held() && o.lift() >= 0.05);
        }
        if self.stages.iter().any(|s| objects[s.object].crushed) {
            return Some(false);
        }
        match self.kind {
            TaskKind::BottleGrasp => {
                let o = &objects[0];
                if o.dropped || o.slip >= 0.005 {
                    return Some(false);
                }
                let since = self.closure_step[0]?;
                let held_s = (step - since) as f64 / rate;
                (held_s >= 5.5 && o.is_held() && o.lift() >= 0.03).then_some(true)
            }
            TaskKind::PickPlace | TaskKind::TwoStage | TaskKind::ThreeStage => {
                let mut all = true;
                for s in &self.stages {
                    let o = &objects[s.object];
                    let target = &world.targets()[s.target?];
                    let resting = !o.is_held() && o.lift().abs() < 2e-3 && o.table_force > 0.0;
                    let placed = o.max_lift >= 0.03 && resting && target.contains(&o.pose.pos);
                    if o.max_lift >= 0.03 && resting && !target.contains(&o.pose.pos) {
                        return Some(false);
                    }
                    all &= placed;
                }
                all.then_some(true)
            }
            TaskKind::BimanualLift => {
                let both = self
                    .stages
                    .iter()
                    .all(|s| objects[s.object].is_held() && objects[s.object].lift() >= 0.03);
                if self.stages.iter().any(|s| objects[s.object].dropped) {
                    return Some(false);
                }
                match (both, self.together_since) {
                    (true, None) => {
                        self.together_since = Some(step);
                        None
                    }
                    (true, Some(t)) => ((step - t) as f64 / rate >= 3.0).then_some(true),
                    (false, _) => {
                        self.together_since = None;
                        None
                    }
                }
            }
        }
    }
}

/// How an episode ended for its objects: the first way the task failed (if it did) and what
/// the first stage's object went through, read after the episode ([`Judge::diagnose`]). It
/// tells failures apart (a policy that never closes from one that drops), so a report can name
/// what went wrong from a measurement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnosis {
    /// Why the task failed, `None` when it succeeded.
    pub failure: Option<FailureMode>,
    /// Seconds from the start to the first stage's object first held off the table.
    pub first_hold_s: Option<f64>,
    /// Highest lift the first stage's object reached while held (m).
    pub max_lift_m: f64,
    /// Largest contact normal force on the first stage's object (N).
    pub peak_force_n: f64,
    /// Seconds the first stage's object was held at least 5 cm above its resting height (the
    /// steps the judge saw, until it decided).
    #[serde(default)]
    pub up_5cm_s: f64,
}

/// The ways a simulated task fails, checked in this order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureMode {
    /// A fragile object was squeezed above its crush force.
    Crushed,
    /// An object was lifted and fell free.
    Dropped,
    /// An object slipped 5 mm or more in the hand.
    Slipped,
    /// An object was never picked up off the table.
    NeverHeld,
    /// An object was picked up but never lifted 3 cm.
    NotLifted,
    /// Picked up and lifted, but not kept up long enough (or not together, bimanual) before the
    /// step limit.
    NotKept,
    /// Put down outside its target.
    PlacedOutside,
    /// Lifted but never put down at rest (placing tasks).
    NotPlaced,
}

impl FailureMode {
    /// Every mode, in the order they are checked.
    pub const ALL: [FailureMode; 8] = [
        FailureMode::Crushed,
        FailureMode::Dropped,
        FailureMode::Slipped,
        FailureMode::NeverHeld,
        FailureMode::NotLifted,
        FailureMode::NotKept,
        FailureMode::PlacedOutside,
        FailureMode::NotPlaced,
    ];

    /// The snake-case name (as serialised): `"never_held"`, ….
    pub fn name(self) -> &'static str {
        match self {
            FailureMode::Crushed => "crushed",
            FailureMode::Dropped => "dropped",
            FailureMode::Slipped => "slipped",
            FailureMode::NeverHeld => "never_held",
            FailureMode::NotLifted => "not_lifted",
            FailureMode::NotKept => "not_kept",
            FailureMode::PlacedOutside => "placed_outside",
            FailureMode::NotPlaced => "not_placed",
        }
    }

    /// The mode named `name` (as [`name`](Self::name) writes it).
    pub fn named(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }
}

impl std::fmt::Display for FailureMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Judge {
    /// What the episode in `world` went through, given whether the task succeeded: the first
    /// failure mode that applies over all stages' objects (crushed, dropped, slipped, never
    /// held, not lifted 3 cm; then, for placing tasks, placed outside or not placed; otherwise
    /// not kept up long enough), and the first stage's object's hold time, lift and peak force.
    pub fn diagnose(&self, world: &World, success: bool) -> Diagnosis {
        let objects = world.objects();
        let rate = world.config().rate_hz;
        let first = self.stages.first().map(|s| &objects[s.object]);
        let first_hold_s = self
            .closure_step
            .first()
            .copied()
            .flatten()
            .map(|s| s as f64 / rate);
        let failure = if success {
            None
        } else {
            let staged = || self.stages.iter().map(|s| &objects[s.object]);
            let placing = matches!(
                self.kind,
                TaskKind::PickPlace | TaskKind::TwoStage | TaskKind::ThreeStage
            );
            Some(if staged().any(|o| o.crushed) {
                FailureMode::Crushed
            } else if staged().any(|o| o.dropped) {
                FailureMode::Dropped
            } else if staged().any(|o| o.slip >= 0.005) {
                FailureMode::Slipped
            } else if self.closure_step.iter().any(Option::is_none) {
                FailureMode::NeverHeld
            } else if staged().any(|o| o.max_lift < 0.03) {
                FailureMode::NotLifted
            } else if placing {
                let outside = self.stages.iter().any(|s| {
                    let o = &objects[s.object];
                    let resting = !o.is_held() && o.lift().abs() < 2e-3;
                    resting
                        && s.target
                            .and_then(|t| world.targets().get(t))
                            .is_some_and(|t| !t.contains(&o.pose.pos))
                });
                if outside {
                    FailureMode::PlacedOutside
                } else {
                    FailureMode::NotPlaced
                }
            } else {
                FailureMode::NotKept
            })
        };
        Diagnosis {
            failure,
            first_hold_s,
            max_lift_m: first.map_or(0.0, |o| o.max_lift),
            peak_force_n: first.map_or(0.0, |o| o.peak_force),
            up_5cm_s: self.up_5cm_steps as f64 / rate,
        }
    }
}

/// The scene seed of episode `episode` of a run seeded `seed` (what `nestdex collect` and
/// `nestdex rollout` draw each episode's [`TaskInstance`] from): distinct run seeds give
/// disjoint scene sets for up to a million episodes each.
pub fn scene_seed(seed: u64, episode: u64) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(episode)
}

/// The world-frame position of object `o` (for plots and reports).
pub fn object_position(world: &World, o: usize) -> Vector3<f64> {
    world.objects()[o].pose.pos
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_perturbation_moves_and_scales_the_object_but_not_the_operators_plan() {
        let style = OperatorStyle::default();
        let base = TaskInstance::new(TaskKind::BottleGrasp, 11, &style, WorldConfig::default());
        let p = ScenePerturbation {
            offset_m: 0.02,
            scale: 1.2,
        };
        let moved = TaskInstance::perturbed(
            TaskKind::BottleGrasp,
            11,
            &style,
            WorldConfig::default(),
            &p,
        );
        let (a, b) = (&base.world.objects()[0], &moved.world.objects()[0]);
        assert!((b.pose.pos.x - a.pose.pos.x - 0.02).abs() < 1e-12);
        assert!((b.pose.pos.y - a.pose.pos.y).abs() < 1e-12);
        assert!((b.spec.mass / a.spec.mass - 1.2f64.powi(3)).abs() < 1e-9);
        // Still resting on the table: its centre rose by the growth of its half height.
        assert!(b.pose.pos.z > a.pose.pos.z);
        assert!((b.pose.pos.z / a.pose.pos.z - 1.2).abs() < 1e-9);
        // The operator's plan is the one made for the object as drawn.
        assert_eq!(base.scripts, moved.scripts);
        // No perturbation is the drawn scene exactly.
        let same = TaskInstance::perturbed(
            TaskKind::BottleGrasp,
            11,
            &style,
            WorldConfig::default(),
            &ScenePerturbation::default(),
        );
        assert_eq!(same.world.objects()[0].pose.pos, a.pose.pos);
    }
}
