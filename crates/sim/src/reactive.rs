//! The scripted operator reacting within an attempt, as a person at the leader would: after
//! each lift of its plan it looks (one reaction time later) whether the object came up with the
//! hand, and if it did not — never picked up, or slipped out — and the attempt still has the time,
//! it re-grasps: a full release of the clutch (for the copilot, the paper's reselection path),
//! then approach, reach, close, settle and lift on the object where it now lies, then the rest of
//! its plan. The same operator drives both collection methods, so a re-grasp costs each the same
//! time and the time per successful demonstration can differ between them.
//!
//! Time: the operator re-grasps only when the nominal duration of the release, the new pick and
//! the rest of its plan fits in the attempt's step limit — on the bottle grasp (18 s, a 7 s hold
//! planned after the lift) it never does. Only single-skill tasks re-grasp: the scripted
//! selector's choices are the stages in order, so on the two-stage task a re-grasp's extra full
//! release would be answered with the next stage's skill.
//!
//! [`ReactiveLeader`] and [`ReactiveClutch`] are the two leader-side devices of one pair over
//! one shared [`ReactiveScript`]; the control cycle is the simulated world's step count, so both
//! read the same row of a cycle whichever is read first.

use std::sync::{Arc, Mutex, MutexGuard};

use nestdex_core::ClutchReading;
use nestdex_hardware::{Clutch, ErrorKind, ErrorType, LeaderArm};

use crate::devices::{SharedWorld, SimError, lock_shared};
use crate::geometry::Pose;
use crate::ik::Ik;
use crate::objects::ObjectSpec;
use crate::operator::{OperatorScript, OperatorStyle, Segment, script_from};
use crate::rng::Rng;
use crate::scene::palm_ik;
use crate::tasks::{OperatorPlan, pick};

/// How long after a lift ends the operator judges it (s).
pub const LOOK_AFTER_LIFT_S: f64 = 0.3;
/// The object counts as lifted with the hand when it is held and at least this far up (m).
pub const LIFTED_M: f64 = 0.01;
/// Duration of the re-grasp's full release (s).
pub const RELEASE_S: f64 = 1.0;

/// A check of one pick: at `step`, is the object of the plan's pick `pick` up in the hand?
#[derive(Clone, Copy, Debug)]
struct Watch {
    step: usize,
    pick: usize,
}

/// One pair's operator: its leader rows and clutch values per cycle, rewritten by re-grasps.
pub struct ReactiveScript {
    world: SharedWorld,
    pair: usize,
    base: Pose,
    style: OperatorStyle,
    rng: Rng,
    ik: Ik,
    rate_hz: f64,
    max_steps: usize,
    plan: OperatorPlan,
    leader: Vec<Vec<f64>>,
    clutch: Vec<f64>,
    watches: Vec<Watch>,
    regrasps: usize,
}

/// The cycle at which the lift in segment `lift` of a script ending at `len` has been judged:
/// one look after the next segment starts.
fn judged_at(phases: &[(usize, &'static str)], len: usize, lift: usize, rate_hz: f64) -> usize {
    let end = phases.get(lift + 1).map_or(len, |(s, _)| *s);
    end + (LOOK_AFTER_LIFT_S * rate_hz).round() as usize
}

impl ReactiveScript {
    /// Pair `pair`'s operator playing `script` (made from `plan` for an arm based at `base`)
    /// in `world`, re-grasping while the attempt (`max_steps` cycles at `rate_hz`) has time;
    /// re-grasp timing varies with `style`, drawn from `seed`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        world: SharedWorld,
        pair: usize,
        base: Pose,
        script: OperatorScript,
        plan: &OperatorPlan,
        style: OperatorStyle,
        seed: u64,
        rate_hz: f64,
        max_steps: usize,
    ) -> Self {
        let watches = plan
            .picks
            .iter()
            .enumerate()
            .map(|(pick, p)| Watch {
                step: judged_at(&script.phases, script.len(), p.lift_segment, rate_hz),
                pick,
            })
            .collect();
        ReactiveScript {
            world,
            pair,
            base,
            style,
            rng: Rng::stream(seed, 0x4E6A),
            ik: palm_ik(),
            rate_hz,
            max_steps,
            plan: plan.clone(),
            leader: script.leader,
            clutch: script.clutch,
            watches,
            regrasps: 0,
        }
    }

    /// Re-grasps made so far.
    pub fn regrasps(&self) -> usize {
        self.regrasps
    }

    /// The leader row and clutch value of the current cycle, after judging any pick due now.
    fn at_cycle(&mut self) -> Result<(usize, usize), SimError> {
        let (cycle, judged) = {
            let w = self.lock()?;
            let cycle = w.steps() as usize;
            let due = self.watches.iter().position(|x| x.step <= cycle);
            let judged = due.map(|i| {
                let o = &w.objects()[self.plan.picks[self.watches[i].pick].object];
                (i, o.is_held() && o.lift() >= LIFTED_M, o.spec, o.pose)
            });
            (cycle, judged)
        };
        if let Some((i, lifted, spec, pose)) = judged {
            let watch = self.watches.remove(i);
            if !lifted {
                self.regrasp(cycle, watch.pick, &spec, &pose);
            }
        }
        let last = self.leader.len().saturating_sub(1);
        Ok((
            cycle.min(last),
            cycle.min(self.clutch.len().saturating_sub(1)),
        ))
    }

    /// Replaces the script from `cycle` on with a release, a pick of the object of pick `k`
    /// where it lies and the rest of the plan after that pick — when the attempt has the
    /// nominal time for all of it (otherwise the operator plays on as planned).
    fn regrasp(&mut self, cycle: usize, k: usize, spec: &ObjectSpec, pose: &Pose) {
        let Some(q) = self
            .leader
            .get(cycle.min(self.leader.len().saturating_sub(1)))
        else {
            return;
        };
        let q = q.clone();
        let clutch = self.clutch.get(cycle).copied().unwrap_or(0.0);
        let lift = self.plan.picks[k].lift_segment;
        let mut segments = vec![Segment::new("release", None, 0.0, RELEASE_S)];
        segments.extend(pick(spec, pose, self.plan.picks[k].lift_m));
        // Original segment j > lift is new segment j + offset.
        let offset = segments.len() - (lift + 1);
        segments.extend(self.plan.segments[lift + 1..].iter().cloned());
        let nominal: f64 = segments.iter().map(|s| s.duration_s).sum();
        if cycle as f64 + nominal * self.rate_hz > self.max_steps as f64 {
            return;
        }
        let new = script_from(
            &mut self.ik,
            &self.base,
            &q,
            clutch,
            &segments,
            &self.style,
            &mut self.rng,
            self.rate_hz,
        );
        // This pick is judged again after its new lift, the later ones after theirs.
        self.watches.clear();
        for (i, p) in self.plan.picks.iter().enumerate().skip(k) {
            let at = judged_at(
                &new.phases,
                new.len(),
                p.lift_segment + offset,
                self.rate_hz,
            );
            self.watches.push(Watch {
                step: cycle + at,
                pick: i,
            });
        }
        self.leader.truncate(cycle);
        self.leader.extend(new.leader);
        self.clutch.truncate(cycle);
        self.clutch.extend(new.clutch);
        self.regrasps += 1;
    }

    fn lock(&self) -> Result<MutexGuard<'_, crate::world::World>, SimError> {
        lock_shared(
            &self.world,
            "leader",
            self.pair,
            "the simulated world is poisoned",
        )
    }
}

/// A shared handle on a pair's [`ReactiveScript`].
pub type SharedScript = Arc<Mutex<ReactiveScript>>;

fn locked(script: &SharedScript, pair: usize) -> Result<MutexGuard<'_, ReactiveScript>, SimError> {
    lock_shared(script, "leader", pair, "the operator's script is poisoned")
}

/// The leader arm of a [`ReactiveScript`].
pub struct ReactiveLeader {
    script: SharedScript,
    pair: usize,
    dof: usize,
}

impl ReactiveLeader {
    /// The leader of `script` (pair `pair`, `dof` joints).
    pub fn new(script: SharedScript, pair: usize, dof: usize) -> Self {
        ReactiveLeader { script, pair, dof }
    }

    /// Re-grasps the operator has made in this episode.
    pub fn regrasps(&self) -> usize {
        locked(&self.script, self.pair).map_or(0, |s| s.regrasps())
    }
}

impl ErrorType for ReactiveLeader {
    type Error = SimError;
}

impl LeaderArm for ReactiveLeader {
    fn dof(&self) -> usize {
        self.dof
    }

    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), SimError> {
        let mut s = locked(&self.script, self.pair)?;
        let (row, _) = s.at_cycle()?;
        let values = &s.leader[row];
        if q.len() != values.len() {
            return Err(SimError {
                device: "leader",
                pair: self.pair,
                message: format!("buffer of {} for {} joints", q.len(), values.len()),
                kind: ErrorKind::InvalidCommand,
            });
        }
        q.copy_from_slice(values);
        Ok(())
    }
}

/// The clutch of a [`ReactiveScript`].
pub struct ReactiveClutch {
    script: SharedScript,
    pair: usize,
}

impl ReactiveClutch {
    /// The clutch of `script` (pair `pair`).
    pub fn new(script: SharedScript, pair: usize) -> Self {
        ReactiveClutch { script, pair }
    }
}

impl ErrorType for ReactiveClutch {
    type Error = SimError;
}

impl Clutch for ReactiveClutch {
    fn read(&mut self) -> Result<ClutchReading, SimError> {
        let mut s = locked(&self.script, self.pair)?;
        let (_, k) = s.at_cycle()?;
        Ok(ClutchReading(s.clutch.get(k).copied().unwrap_or(0.0)))
    }
}

#[cfg(test)]
mod tests {
    use nestdex_hardware::{Clutch, DeviceFactory, DexterousHand, FollowerArm, LeaderArm};

    use crate::platform::SimPlatform;
    use crate::scene::{closing_command, open_hand};

    /// Plays the operator of pick-and-place episode 0 for the whole attempt with the hand
    /// `hand(clutch)`: the clutch readings and the number of re-grasps.
    fn play(hand: impl Fn(f64) -> Vec<f64>) -> (Vec<f64>, usize, Vec<Vec<f64>>) {
        let mut sim = SimPlatform::named("pick-place", 3).unwrap();
        let mut pairs = sim.operator_episode(0).unwrap();
        let d = &mut pairs[0];
        let mut q = vec![0.0; d.leader.dof()];
        let (mut clutch, mut leader) = (Vec::new(), Vec::new());
        for _ in 0..2200 {
            d.leader.read_positions(&mut q).unwrap();
            let c = d.clutch.read().unwrap().0;
            d.arm.command(&q).unwrap();
            d.hand.command(&hand(c)).unwrap();
            clutch.push(c);
            leader.push(q.clone());
        }
        let regrasps = d.leader.regrasps();
        (clutch, regrasps, leader)
    }

    #[test]
    fn an_object_left_on_the_table_is_grasped_again_after_a_full_release() {
        // A hand that never closes: the radish stays on the table at the first lift.
        let (clutch, regrasps, leader) = play(|_| open_hand());
        assert_eq!(
            regrasps, 1,
            "one re-grasp fits the 22 s attempt, a second does not"
        );
        let first_full = clutch.iter().position(|&c| c >= 1.0 - 1e-9).unwrap();
        let released = first_full
            + clutch[first_full..]
                .iter()
                .position(|&c| c <= 1e-9)
                .unwrap();
        let again = released
            + clutch[released..]
                .iter()
                .position(|&c| c >= 1.0 - 1e-9)
                .unwrap();
        // Closed at the planned close, fully released after the lift was judged, closed again.
        assert!(released > first_full + 300, "{first_full} {released}");
        assert!(again > released + 150, "{released} {again}");
        // The leader went back down to the object between the release and the new closure: at
        // the new closure the arm is within 0.05 rad per joint of where it first closed.
        let near = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 0.05);
        assert!(!near(&leader[released], &leader[first_full]));
        assert!(near(&leader[again], &leader[first_full]));
    }

    #[test]
    fn a_lifted_object_is_not_grasped_again_and_the_script_plays_as_planned() {
        // A hand that closes with the clutch holds the radish at the first lift.
        let (held, regrasps, leader) = play(|c| closing_command(c.clamp(0.0, 1.0)));
        assert_eq!(regrasps, 0);
        // Up to the judged cycle both runs read the same script.
        let (open, _, open_leader) = play(|_| open_hand());
        let judged = held
            .iter()
            .zip(&open)
            .position(|(a, b)| a != b)
            .unwrap_or(held.len());
        assert!(
            judged > 600,
            "the runs part at cycle {judged}, after the first lift"
        );
        assert_eq!(leader[..judged], open_leader[..judged]);
    }
}
