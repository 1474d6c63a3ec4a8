//! Interior pauses of a recorded episode: stretches where neither the commands sent nor the
//! measured positions move, followed by motion, and a copy of the episode without them.
//!
//! A policy that maps what it observes to the next commands cannot learn from a pause whose
//! end nothing observable announces: every step of it looks the same, yet the demonstration
//! stays still at some of them and moves on at others. [`PauseRule`] finds such stretches and
//! [`Episode::without_pauses`] removes them (their first step kept), so the step before and
//! the step after a pause become neighbours. A pause at the end of an episode (holding still
//! until the recording stops) is not interior and is kept.
//!
//! ```
//! use nestdex_data::{Episode, PauseRule, Signal};
//! // One joint that moves, rests for 30 steps, then moves again.
//! let q: Vec<f64> = (0..60)
//!     .map(|t| match t { 0..=9 => t as f64 * 0.1, 10..=39 => 1.0, _ => 1.0 + (t - 39) as f64 * 0.1 })
//!     .collect();
//! let time = (0..60).map(|t| t as f64 * 0.01).collect();
//! let ep = Episode::skill_demo(time, Signal::new(60, 1, q)?, Signal::zeros(60, 1));
//! let rule = PauseRule::default();
//! assert_eq!(rule.find(&ep)?, vec![11..40]);
//! let (trimmed, removed) = ep.without_pauses(&rule)?;
//! assert_eq!((trimmed.len(), removed), (31, 29));
//! # Ok::<(), nestdex_data::Error>(())
//! ```

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::episode::{CameraFrames, Episode, PairRecord};
use crate::error::{Error, Result};
use crate::signal::Signal;

/// What counts as a pause: at least `min_steps` consecutive steps over which every command
/// sent stays within `command_tol` and every measured position within `position_tol` of its
/// value at the pause's first step (radians, or metres for prismatic joints).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PauseRule {
    /// Largest change of any command (arm and hand, every pair) within a pause.
    pub command_tol: f64,
    /// Largest change of any measured position (arm and hand, every pair) within a pause.
    pub position_tol: f64,
    /// Fewest steps a pause lasts (shorter still stretches are kept).
    pub min_steps: usize,
}

impl Default for PauseRule {
    /// 0.01 rad of command, 0.005 rad of position, 20 steps (0.2 s at 100 Hz).
    fn default() -> Self {
        PauseRule {
            command_tol: 0.01,
            position_tol: 0.005,
            min_steps: 20,
        }
    }
}

impl PauseRule {
    /// Checks the rule: finite non-negative tolerances and `min_steps` ≥ 2.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("command_tol", self.command_tol),
            ("position_tol", self.position_tol),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!(
                    "pause rule: {name} = {v}: must be finite and ≥ 0"
                )));
            }
        }
        if self.min_steps < 2 {
            return Err(Error::Config(format!(
                "pause rule: min_steps = {}: must be ≥ 2",
                self.min_steps
            )));
        }
        Ok(())
    }

    /// The steps to remove from `episode`: for each interior pause `[s, e)` (found by
    /// scanning forward, each pause anchored at its first step `s` and ending at the first
    /// step `e` that leaves the tolerances; `e < T`), the range `s + 1 .. e`. Ranges are
    /// disjoint and increasing. Signals compared: every pair's sent arm and hand commands
    /// where recorded and its measured arm and hand positions.
    pub fn find(&self, episode: &Episode) -> Result<Vec<Range<usize>>> {
        self.validate()?;
        let t_len = episode.len();
        let watched: Vec<(&Signal, f64)> = episode
            .pairs
            .iter()
            .flat_map(|p| {
                [
                    (p.arm_command.as_ref(), self.command_tol),
                    (p.hand_command.as_ref(), self.command_tol),
                    (p.arm_q.as_ref(), self.position_tol),
                    (Some(&p.hand_q), self.position_tol),
                ]
            })
            .filter_map(|(s, tol)| s.map(|s| (s, tol)))
            .collect();
        if let Some((s, _)) = watched.iter().find(|(s, _)| s.rows() != t_len) {
            return Err(Error::length("episode signal rows", t_len, s.rows()));
        }
        let within = |s: usize, e: usize| {
            watched.iter().all(|(sig, tol)| {
                sig.row(s)
                    .iter()
                    .zip(sig.row(e))
                    .all(|(a, b)| (a - b).abs() <= *tol)
            })
        };
        let mut out = Vec::new();
        let mut s = 0;
        while s < t_len {
            let mut e = s + 1;
            while e < t_len && within(s, e) {
                e += 1;
            }
            if e - s >= self.min_steps && e < t_len {
                out.push(s + 1..e);
                s = e;
            } else {
                s += 1;
            }
        }
        Ok(out)
    }
}

impl Episode {
    /// A copy holding only the steps in `keep` (strictly increasing, each < T), in order, with
    /// every per-step record (time stamps, signals, clutch, skill and execution indices)
    /// subset alike; camera frames taken at a kept step are kept (their steps renumbered),
    /// the others dropped; an event at a dropped step moves to the next kept step (the last
    /// kept step when none follows). Metadata and the outcome are copied.
    pub fn select_steps(&self, keep: &[usize]) -> Result<Episode> {
        let t_len = self.len();
        if keep.is_empty() {
            return Err(Error::Config("select_steps: no step kept".into()));
        }
        if let Some(w) = keep.windows(2).find(|w| w[1] <= w[0]) {
            return Err(Error::Config(format!(
                "select_steps: steps not strictly increasing ({} then {})",
                w[0], w[1]
            )));
        }
        if let Some(&last) = keep.last()
            && last >= t_len
        {
            return Err(Error::Config(format!(
                "select_steps: step {last} is past the episode's {t_len} steps"
            )));
        }
        let signal = |s: &Signal| -> Result<Signal> {
            if s.rows() != t_len {
                return Err(Error::length("episode signal rows", t_len, s.rows()));
            }
            let mut out = Signal::with_cols(s.cols());
            out.reserve(keep.len());
            for &t in keep {
                out.push_row(s.row(t))?;
            }
            Ok(out)
        };
        let opt = |s: &Option<Signal>| s.as_ref().map(signal).transpose();
        fn pick<T: Copy>(v: &[T], keep: &[usize], t_len: usize) -> Result<Vec<T>> {
            if v.len() != t_len {
                return Err(Error::length("episode per-step record", t_len, v.len()));
            }
            Ok(keep.iter().map(|&t| v[t]).collect())
        }
        let mut pairs = Vec::with_capacity(self.pairs.len());
        for p in &self.pairs {
            pairs.push(PairRecord {
                hand_q: signal(&p.hand_q)?,
                hand_effort: signal(&p.hand_effort)?,
                hand_command_raw: opt(&p.hand_command_raw)?,
                hand_command: opt(&p.hand_command)?,
                arm_q: opt(&p.arm_q)?,
                arm_effort: opt(&p.arm_effort)?,
                arm_command_raw: opt(&p.arm_command_raw)?,
                arm_command: opt(&p.arm_command)?,
                clutch: p
                    .clutch
                    .as_deref()
                    .map(|v| pick(v, keep, t_len))
                    .transpose()?,
                skill: p
                    .skill
                    .as_deref()
                    .map(|v| pick(v, keep, t_len))
                    .transpose()?,
                exec: p
                    .exec
                    .as_deref()
                    .map(|v| pick(v, keep, t_len))
                    .transpose()?,
            });
        }
        // The new index of the first kept step at or after `step`.
        let next_kept = |step: usize| keep.partition_point(|&t| t < step).min(keep.len() - 1);
        let events = self
            .events
            .iter()
            .map(|ev| {
                let mut ev = ev.clone();
                ev.step = next_kept(ev.step);
                ev
            })
            .collect();
        let mut cameras = std::collections::BTreeMap::new();
        for (name, frames) in &self.cameras {
            let mut out = CameraFrames::new(frames.height(), frames.width());
            for (i, &step) in frames.steps().iter().enumerate() {
                if let Ok(k) = keep.binary_search(&step) {
                    let image = frames.frame(i).ok_or_else(|| {
                        Error::Config(format!("camera '{name}' frame {i} has no image"))
                    })?;
                    out.push(k, image)?;
                }
            }
            cameras.insert(name.clone(), out);
        }
        Ok(Episode {
            time: pick(&self.time, keep, t_len)?,
            pairs,
            events,
            success: self.success,
            cameras,
            metadata: self.metadata.clone(),
        })
    }

    /// This episode without its interior pauses ([`PauseRule::find`]), and how many steps
    /// were removed. An episode without pauses comes back unchanged (a copy).
    pub fn without_pauses(&self, rule: &PauseRule) -> Result<(Episode, usize)> {
        let pauses = rule.find(self)?;
        if pauses.is_empty() {
            return Ok((self.clone(), 0));
        }
        let removed: usize = pauses.iter().map(ExactSizeIterator::len).sum();
        let mut keep = Vec::with_capacity(self.len() - removed);
        let mut next = 0;
        for r in &pauses {
            keep.extend(next..r.start);
            next = r.end;
        }
        keep.extend(next..self.len());
        Ok((self.select_steps(&keep)?, removed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::{Event, EventKind};

    fn ramp_rest_ramp(rest: usize) -> Episode {
        let t_len = 10 + rest + 20;
        let q: Vec<f64> = (0..t_len)
            .map(|t| {
                if t < 10 {
                    t as f64 * 0.1
                } else if t < 10 + rest {
                    1.0
                } else {
                    1.0 + (t - 10 - rest + 1) as f64 * 0.1
                }
            })
            .collect();
        let time = (0..t_len).map(|t| t as f64 * 0.01).collect();
        let mut ep = Episode::skill_demo(
            time,
            Signal::new(t_len, 1, q.clone()).unwrap(),
            Signal::new(t_len, 1, q.iter().map(|v| -v).collect()).unwrap(),
        );
        ep.pairs[0].exec = Some((0..t_len as i64).collect());
        let mut cam = CameraFrames::new(1, 1);
        for step in (0..t_len).step_by(5) {
            cam.push(step, &[step as u8, 0, 0]).unwrap();
        }
        ep.cameras.insert("wrist".into(), cam);
        ep.events.push(Event {
            step: 15,
            pair: Some(0),
            kind: EventKind::from_name("mark"),
            value: 1.0,
        });
        ep
    }

    #[test]
    fn a_rest_followed_by_motion_is_removed_but_its_first_step_kept() {
        let ep = ramp_rest_ramp(30);
        // q[9] = 0.9 and q[10..40] = 1.0: the pause starts at step 10 and ends at the first
        // moving step, 40.
        assert_eq!(PauseRule::default().find(&ep).unwrap(), vec![11..40]);
        let (out, removed) = ep.without_pauses(&PauseRule::default()).unwrap();
        assert_eq!(removed, 29);
        assert_eq!(out.len(), ep.len() - 29);
        // The step after the kept first pause step is the first moving one.
        assert_eq!(out.pairs[0].hand_q.row(10), &[1.0]);
        assert!((out.pairs[0].hand_q.row(11)[0] - 1.1).abs() < 1e-12);
        assert!((out.pairs[0].hand_effort.row(11)[0] + 1.1).abs() < 1e-12);
        assert_eq!(out.pairs[0].exec.as_ref().unwrap()[11], 40);
        assert!((out.time[11] - 0.40).abs() < 1e-12);
        // Frames at kept steps survive, renumbered: steps 0, 5, 10, then 40 → 11, 45 → 16, ...
        let cam = &out.cameras["wrist"];
        assert_eq!(cam.steps(), &[0, 5, 10, 11, 16, 21, 26][..]);
        assert_eq!(cam.frame(3).unwrap()[0], 40);
        // The event at step 15 (inside the pause) moved to the first step after it.
        assert_eq!(out.events[0].step, 11);
    }

    #[test]
    fn short_rests_and_a_final_hold_are_kept() {
        let ep = ramp_rest_ramp(15);
        assert!(PauseRule::default().find(&ep).unwrap().is_empty());
        // A final rest: the ramp stops and holds to the end.
        let t_len = 60;
        let q: Vec<f64> = (0..t_len).map(|t| (t.min(20)) as f64 * 0.1).collect();
        let ep = Episode::skill_demo(
            (0..t_len).map(|t| t as f64).collect(),
            Signal::new(t_len, 1, q).unwrap(),
            Signal::zeros(t_len, 1),
        );
        assert!(PauseRule::default().find(&ep).unwrap().is_empty());
        let (same, removed) = ep.without_pauses(&PauseRule::default()).unwrap();
        assert_eq!((removed, &same), (0, &ep));
    }

    #[test]
    fn slow_drift_ends_a_pause_once_it_exceeds_the_tolerance() {
        // q drifts by 0.001 per step from step 10 to the end of the rest: 0.005 is reached
        // after 5 steps, so each pause lasts at most 6 steps and none reaches 20.
        let t_len = 80;
        let q: Vec<f64> = (0..t_len)
            .map(|t| {
                if t < 60 {
                    t as f64 * 0.001
                } else {
                    0.06 + (t - 59) as f64 * 0.1
                }
            })
            .collect();
        let ep = Episode::skill_demo(
            (0..t_len).map(|t| t as f64).collect(),
            Signal::new(t_len, 1, q).unwrap(),
            Signal::zeros(t_len, 1),
        );
        assert!(PauseRule::default().find(&ep).unwrap().is_empty());
        let loose = PauseRule {
            position_tol: 0.1,
            ..PauseRule::default()
        };
        assert_eq!(loose.find(&ep).unwrap(), vec![1..60]);
    }

    #[test]
    fn bad_rules_and_selections_are_refused() {
        let ep = ramp_rest_ramp(30);
        let bad = PauseRule {
            command_tol: f64::NAN,
            ..PauseRule::default()
        };
        assert!(
            bad.find(&ep)
                .unwrap_err()
                .to_string()
                .contains("command_tol")
        );
        let bad = PauseRule {
            min_steps: 1,
            ..PauseRule::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("min_steps")
        );
        assert!(ep.select_steps(&[]).is_err());
        assert!(
            ep.select_steps(&[3, 3])
                .unwrap_err()
                .to_string()
                .contains("increasing")
        );
        assert!(
            ep.select_steps(&[0, 999])
                .unwrap_err()
                .to_string()
                .contains("999")
        );
    }
}
