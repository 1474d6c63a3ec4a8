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
//! planned after the lift) it never does. Every task re-grasps, the multi-skill ones too: the
//! scripted selector answers the skill the operator means ([`ReactiveScript::intended`]), which
//! a re-grasp's extra full release leaves at the repeated stage's.
//!
//! Selection: the operator means to use each pick's skill from the full release before that
//! pick on ([`ReactiveScript::intended`]; a re-grasp repeats the stage, so the skill too). When
//! it is shown a selection ([`ReactiveScript::shown`]) other than the skill it means, it
//! reacts one look later with a squeeze (held 1 s, so the new skill's index advances) and a
//! full release of the clutch (the paper's reselection path) while its arm waits, up to
//! [`MAX_RESELECTS`] times per pick; the rest of its script is delayed by that much.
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

/// Segments of one pick (approach, reach, close, settle, lift: [`pick`]).
const PICK_SEGMENTS: usize = 5;

/// How long after a lift ends the operator judges it (s).
pub const LOOK_AFTER_LIFT_S: f64 = 0.3;
/// The object counts as lifted with the hand when it is held and at least this far up (m).
pub const LIFTED_M: f64 = 0.01;
/// Duration of the re-grasp's full release (s).
pub const RELEASE_S: f64 = 1.0;
/// How long after a wrong selection is shown the operator starts reselecting (s).
pub const RESELECT_LOOK_S: f64 = 0.3;
/// The reselecting squeeze: the clutch rises to this, then fully releases.
pub const RESELECT_SQUEEZE: f64 = 0.3;
/// The squeeze's rise and its release each last this long (s).
pub const RESELECT_RAMP_S: f64 = 0.5;
/// The squeeze is held this long between its rise and its release (s): long enough for the
/// new skill's start posture to be reached and its index to advance (the copilot holds forward
/// execution until then).
pub const RESELECT_HOLD_S: f64 = 1.0;
/// Reselections the operator asks for at most per pick.
pub const MAX_RESELECTS: usize = 3;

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
    /// From which cycle on the operator means each pick's skill: (cycle, pick), in order.
    intents: Vec<(usize, usize)>,
    /// Reselections asked for, per pick.
    reselects: Vec<usize>,
}

/// The cycle (in a script with `phases`) from which the pick whose approach is segment
/// `approach` is intended: the start of the last full release ("release" segment) before that
/// approach, or the script's start when there is none.
fn intent_start(phases: &[(usize, &'static str)], approach: usize) -> usize {
    phases[..approach.min(phases.len())]
        .iter()
        .rev()
        .find(|(_, label)| *label == "release")
        .map_or(0, |(at, _)| *at)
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
        let intents = plan
            .picks
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let approach = p.lift_segment.saturating_sub(PICK_SEGMENTS - 1);
                (intent_start(&script.phases, approach), k)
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
            intents,
            reselects: vec![0; plan.picks.len()],
        }
    }

    /// The skill the operator means to use at cycle `cycle` (its current pick's), if its plan
    /// picks anything.
    fn intended_at(&self, cycle: usize) -> Option<(usize, &'static str)> {
        let k = self
            .intents
            .iter()
            .rev()
            .find(|(at, _)| *at <= cycle)
            .or(self.intents.first())
            .map(|(_, k)| *k)?;
        Some((k, self.plan.picks[k].skill))
    }

    /// The skill the operator means to use now (at the world's current cycle).
    pub fn intended(&self) -> Option<&'static str> {
        let cycle = self.lock().ok()?.steps() as usize;
        self.intended_at(cycle).map(|(_, s)| s)
    }

    /// Reselections the operator has asked for so far (all picks).
    pub fn reselects(&self) -> usize {
        self.reselects.iter().sum()
    }

    /// The selector activated `skill` now: when it is not the skill the operator means and the
    /// pick has reselections left, the operator squeezes and fully releases the clutch
    /// [`RESELECT_LOOK_S`] later, holding the arm meanwhile; the rest of the script (and its
    /// checks) moves later by as long. Returns whether it will.
    pub fn shown(&mut self, skill: &str) -> bool {
        let Ok(cycle) = self.lock().map(|w| w.steps() as usize) else {
            return false;
        };
        let Some((k, meant)) = self.intended_at(cycle) else {
            return false;
        };
        if meant == skill || self.reselects[k] >= MAX_RESELECTS {
            return false;
        }
        let at = cycle + (RESELECT_LOOK_S * self.rate_hz).round() as usize;
        let ramp = ((RESELECT_RAMP_S * self.rate_hz).round() as usize).max(1);
        let hold = (RESELECT_HOLD_S * self.rate_hz).round() as usize;
        let n = 2 * ramp + hold;
        if at >= self.leader.len().min(self.clutch.len()) || self.leader.len() + n > self.max_steps
        {
            return false;
        }
        let start = self.clutch[at];
        let peak = start.max(RESELECT_SQUEEZE);
        let squeeze = (1..=n).map(|i| {
            if i <= ramp {
                start + (peak - start) * i as f64 / ramp as f64
            } else if i <= ramp + hold {
                peak
            } else {
                peak * (n - i) as f64 / ramp as f64
            }
        });
        self.clutch.splice(at..at, squeeze);
        let row = self.leader[at].clone();
        self.leader.splice(at..at, std::iter::repeat_n(row, n));
        for w in &mut self.watches {
            if w.step >= at {
                w.step += n;
            }
        }
        for (c, _) in &mut self.intents {
            if *c >= at {
                *c += n;
            }
        }
        self.reselects[k] += 1;
        true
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
        segments.extend(pick(
            spec,
            pose,
            self.plan.picks[k].lift_m,
            self.style.grasp,
        ));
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
        // The operator means this pick's skill again from the release on, the later picks'
        // from the releases before them.
        self.intents.retain(|(at, _)| *at < cycle);
        self.intents.push((cycle, k));
        for (i, p) in self.plan.picks.iter().enumerate().skip(k + 1) {
            let approach = (p.lift_segment + offset).saturating_sub(PICK_SEGMENTS - 1);
            self.intents
                .push((cycle + intent_start(&new.phases, approach), i));
        }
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
    use nestdex_copilot::{OperatorIntent, Platform};
    use nestdex_hardware::{Clutch, DeviceFactory, DexterousHand, FollowerArm, LeaderArm};

    use super::{
        MAX_RESELECTS, RESELECT_HOLD_S, RESELECT_LOOK_S, RESELECT_RAMP_S, RESELECT_SQUEEZE,
    };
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

    /// Plays the operator of `task` episode 0 with a hand closing with the clutch, calling
    /// `at(cycle, intent)` before each cycle: the clutch readings and the intended skills.
    fn play_with(
        task: &str,
        cycles: usize,
        mut at: impl FnMut(usize, &dyn OperatorIntent),
    ) -> (Vec<f64>, Vec<String>) {
        let mut sim = SimPlatform::named(task, 3).unwrap();
        let intent = sim.operator_intent().unwrap();
        let mut pairs = sim.operator_episode(0).unwrap();
        let d = &mut pairs[0];
        let mut q = vec![0.0; d.leader.dof()];
        let (mut clutch, mut meant) = (Vec::new(), Vec::new());
        for cycle in 0..cycles {
            at(cycle, &*intent);
            meant.push(intent.intended(0).unwrap_or_default());
            d.leader.read_positions(&mut q).unwrap();
            let c = d.clutch.read().unwrap().0;
            d.arm.command(&q).unwrap();
            d.hand.command(&closing_command(c.clamp(0.0, 1.0))).unwrap();
            clutch.push(c);
        }
        (clutch, meant)
    }

    #[test]
    fn the_operator_means_each_stages_skill_from_the_release_before_it() {
        let (clutch, meant) = play_with("two-stage", 4200, |_, _| {});
        let switch = meant.iter().position(|m| m == "pinch").unwrap();
        assert!(meant[..switch].iter().all(|m| m == "grasp"));
        assert!(meant[switch..].iter().all(|m| m == "pinch"));
        // The switch is where the first placement's release begins: the clutch was closed
        // there and reaches 0 (the reselection) only after it.
        assert!(clutch[switch] > 0.9, "{}", clutch[switch]);
        let zero = switch + clutch[switch..].iter().position(|&c| c <= 1e-9).unwrap();
        assert!(zero > switch + 50, "{switch} {zero}");
    }

    #[test]
    fn a_wrong_selection_makes_the_operator_squeeze_and_release_then_play_on_later() {
        let (plain, _) = play_with("pick-place", 1500, |_, _| {});
        let mut answers = Vec::new();
        let (clutch, _) = play_with("pick-place", 1500, |cycle, intent| {
            if cycle == 5 {
                // The right skill changes nothing; the wrong one is reacted to.
                intent.shown(0, "grasp");
                intent.shown(0, "pinch");
            }
            if cycle == 200 {
                answers.push(intent.intended(0));
            }
        });
        assert_eq!(answers, [Some("grasp".to_string())]);
        let look = (RESELECT_LOOK_S * 100.0).round() as usize;
        let n = 2 * (RESELECT_RAMP_S * 100.0).round() as usize
            + (RESELECT_HOLD_S * 100.0).round() as usize;
        assert_eq!(clutch[..5 + look], plain[..5 + look]);
        let squeeze = &clutch[5 + look..5 + look + n];
        let peak = squeeze.iter().cloned().fold(0.0, f64::max);
        assert!((peak - RESELECT_SQUEEZE).abs() < 1e-9, "{peak}");
        assert!(squeeze.last().unwrap().abs() < 1e-9);
        // Then the plan, delayed by the squeeze.
        assert_eq!(clutch[5 + look + n..], plain[5 + look..1500 - n]);
    }

    #[test]
    fn the_operator_reselects_at_most_three_times_per_pick() {
        let mut sim = SimPlatform::named("pick-place", 3).unwrap();
        let intent = sim.operator_intent().unwrap();
        let _pairs = sim.operator_episode(0).unwrap();
        let made: Vec<bool> = (0..5)
            .map(|_| {
                let before = sim_reselects(&sim);
                intent.shown(0, "pinch");
                sim_reselects(&sim) > before
            })
            .collect();
        assert_eq!(made, [true, true, true, false, false]);
        assert_eq!(MAX_RESELECTS, 3);
    }

    fn sim_reselects(sim: &SimPlatform) -> usize {
        sim.intent().reselects().iter().sum()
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
