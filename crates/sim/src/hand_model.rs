//! One model of the simulated person's hand, shared by the skill demonstrator
//! ([`crate::demos`]) and the direct-retargeting operator ([`crate::teleop`]), so that the
//! paper's Q1 compares the two collection methods with the same human in both.
//!
//! Every control cycle a [`HandController`] turns the person's *intended* closure of each
//! finger (0 open … 1 the skill's fully closed pose: the demonstrator's pace, the operator's
//! clutch intent) and what the robot's fingers touch into the closure the person's hand shows:
//!
//! * **contact cue** ([`HumanModel::contact_cue`]): the person sees a robot finger touch the
//!   object (its normal force above [`HumanModel::contact_threshold_n`]) only after a reaction
//!   time drawn per episode from [`HumanModel::reaction_s`] (150–250 ms by default); from then on
//!   that finger closes no further than the closure it had when it touched plus the object's
//!   squeeze margin ([`crate::demos::Squeeze`]) — during the reaction time it keeps following
//!   the intent, so a fast closure overshoots and eases back. With the cue off the person sees
//!   no contact and closes as far as the intent says. Opening the hand (intent at or below
//!   [`RELEASED`]) forgets the contacts, so a re-grasp is judged afresh;
//! * **finger wander** ([`HumanModel::hand_noise`]): each finger's closure wanders by an
//!   Ornstein–Uhlenbeck process with that stationary standard deviation (a fraction of the
//!   closure range) and a [`WANDER_CORRELATION_S`] correlation time, advanced every cycle —
//!   during holds and transport too — and added after the contact cap.
//!
//! The demonstrator also keeps its physiological tremor ([`crate::human::Tremor`], in joint
//! space) on top; the operator has the same tremor model through [`crate::human::HumanTiming`].
//!
//! ```
//! use nestdex_sim::hand_model::{HandController, HumanModel};
//!
//! let model = HumanModel { hand_noise: 0.0, ..HumanModel::default() };
//! let mut hand = HandController::new(&model, 0.1, 100.0, 7).unwrap();
//! let reaction = hand.reaction_steps();
//! assert!((15..=25).contains(&reaction));
//! // The index finger touches at 0.4; the person keeps closing until they see it.
//! let mut closure = [0.0; 5];
//! for k in 0..100 {
//!     let intent = [k as f64 / 100.0; 5];
//!     let touching = [false, closure[1] >= 0.4, false, false, false];
//!     closure = hand.step(intent, touching);
//! }
//! // Capped at the closure it touched at plus the margin; the other fingers follow the intent.
//! assert!((closure[1] - 0.5).abs() < 0.011, "{}", closure[1]);
//! assert!((closure[0] - 0.99).abs() < 1e-12);
//! ```

use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// Correlation time of the finger wander (s).
pub const WANDER_CORRELATION_S: f64 = 0.5;

/// An intended closure at or below this is an open hand: the person forgets the contacts.
pub const RELEASED: f64 = 0.02;

/// The simulated person's hand (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HumanModel {
    /// Finger wander: stationary standard deviation of each finger's closure, as a fraction of
    /// the closure range (≥ 0).
    pub hand_noise: f64,
    /// Whether the person sees the robot's fingers touch the object.
    pub contact_cue: bool,
    /// Reaction time to the contact cue, drawn per episode uniformly in this range (s).
    pub reaction_s: [f64; 2],
    /// A finger visibly touches once its normal force exceeds this (N).
    pub contact_threshold_n: f64,
}

impl Default for HumanModel {
    /// Hand noise 0.02, contact cue on, reaction 0.15–0.25 s, contact at 0.2 N.
    fn default() -> Self {
        HumanModel {
            hand_noise: 0.02,
            contact_cue: true,
            reaction_s: [0.15, 0.25],
            contact_threshold_n: 0.2,
        }
    }
}

/// A [`HumanModel`] that cannot be used, naming the setting.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("human model: {0}")]
pub struct HumanModelError(pub String);

impl HumanModel {
    /// A steady, instantly reacting hand: no wander, the contact cue seen in the cycle it
    /// appears (the demonstrator the squeeze margins of [`crate::demos`] were measured with).
    pub fn immediate() -> Self {
        HumanModel {
            hand_noise: 0.0,
            contact_cue: true,
            reaction_s: [0.0, 0.0],
            ..HumanModel::default()
        }
    }

    /// Checks the settings: noise and threshold finite and ≥ 0, the reaction range finite,
    /// ordered and within 0–2 s.
    pub fn validate(&self) -> Result<(), HumanModelError> {
        for (what, v) in [
            ("hand_noise", self.hand_noise),
            ("contact_threshold_n", self.contact_threshold_n),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(HumanModelError(format!(
                    "{what} must be finite and ≥ 0, got {v}"
                )));
            }
        }
        let [lo, hi] = self.reaction_s;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 2.0) {
            return Err(HumanModelError(format!(
                "reaction_s must be an ordered range within 0–2 s, got [{lo}, {hi}]"
            )));
        }
        Ok(())
    }
}

/// One person's hand through one episode (see the module documentation). Allocation-free.
#[derive(Clone, Debug)]
pub struct HandController {
    model: HumanModel,
    margin: f64,
    reaction_steps: usize,
    decay: f64,
    kick: f64,
    rng: Rng,
    wander: [f64; 5],
    touched_at: [Option<usize>; 5],
    touch_closure: [f64; 5],
    cap: [f64; 5],
    last: [f64; 5],
    step: usize,
}

impl HandController {
    /// A hand following `model` with squeeze margin `margin` (closure units, ≥ 0) at control
    /// rate `rate_hz`, its reaction time and wander drawn from `seed`.
    pub fn new(
        model: &HumanModel,
        margin: f64,
        rate_hz: f64,
        seed: u64,
    ) -> Result<Self, HumanModelError> {
        model.validate()?;
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(HumanModelError(format!(
                "squeeze margin must be finite and ≥ 0, got {margin}"
            )));
        }
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(HumanModelError(format!(
                "control rate must be finite and > 0, got {rate_hz}"
            )));
        }
        let mut rng = Rng::stream(seed, 0x4A4D);
        let [lo, hi] = model.reaction_s;
        let reaction_s = if hi > lo { rng.range(lo, hi) } else { lo };
        let decay = (-1.0 / (rate_hz * WANDER_CORRELATION_S)).exp();
        Ok(HandController {
            model: *model,
            margin,
            reaction_steps: (reaction_s * rate_hz).round() as usize,
            decay,
            kick: model.hand_noise * (1.0 - decay * decay).sqrt(),
            rng,
            wander: [0.0; 5],
            touched_at: [None; 5],
            touch_closure: [0.0; 5],
            cap: [f64::INFINITY; 5],
            last: [0.0; 5],
            step: 0,
        })
    }

    /// The reaction time drawn for this episode, in control cycles.
    pub fn reaction_steps(&self) -> usize {
        self.reaction_steps
    }

    /// Each finger's current wander (closure units).
    pub fn wander(&self) -> [f64; 5] {
        self.wander
    }

    /// Each finger's closure cap, once the person has seen it touch (`None` before).
    pub fn caps(&self) -> [Option<f64>; 5] {
        self.cap.map(|c| c.is_finite().then_some(c))
    }

    /// The squeeze margin.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// Sets the squeeze margin used for contacts seen from now on (the operator learns which
    /// object is in the hand when it touches it).
    pub fn set_margin(&mut self, margin: f64) {
        if margin.is_finite() && margin >= 0.0 {
            self.margin = margin;
        }
    }

    /// One control cycle: the intended closure of each finger (thumb … little) and which
    /// robot fingers touch the object now; returns the closure the hand shows, in [0, 1].
    pub fn step(&mut self, intent: [f64; 5], touching: [bool; 5]) -> [f64; 5] {
        for w in &mut self.wander {
            *w = self.decay * *w + self.kick * self.rng.normal();
        }
        let mut out = [0.0; 5];
        for f in 0..5 {
            let want = intent[f].clamp(0.0, 1.0);
            if want <= RELEASED {
                self.touched_at[f] = None;
                self.cap[f] = f64::INFINITY;
            }
            if self.model.contact_cue {
                if touching[f] && self.touched_at[f].is_none() {
                    self.touched_at[f] = Some(self.step);
                    self.touch_closure[f] = self.last[f];
                }
                if let Some(t0) = self.touched_at[f]
                    && self.step >= t0 + self.reaction_steps
                    && !self.cap[f].is_finite()
                {
                    self.cap[f] = (self.touch_closure[f] + self.margin).min(1.0);
                }
            }
            out[f] = (want.min(self.cap[f]) + self.wander[f]).clamp(0.0, 1.0);
        }
        self.last = out;
        self.step += 1;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet(cue: bool, reaction: f64) -> HumanModel {
        HumanModel {
            hand_noise: 0.0,
            contact_cue: cue,
            reaction_s: [reaction, reaction],
            ..HumanModel::default()
        }
    }

    #[test]
    fn the_cap_comes_one_reaction_time_after_the_touch() {
        let mut hand = HandController::new(&quiet(true, 0.2), 0.05, 100.0, 1).unwrap();
        assert_eq!(hand.reaction_steps(), 20);
        let mut out = Vec::new();
        for k in 0..60 {
            // Intent rises 0.01 per cycle; the middle finger touches from cycle 10 on.
            out.push(hand.step([0.01 * k as f64; 5], [false, false, k >= 10, false, false]));
        }
        // Touched at cycle 10 with closure 0.09 (the cycle before); seen at cycle 30.
        for (k, c) in out.iter().enumerate() {
            let expected = if k < 30 { 0.01 * k as f64 } else { 0.14 };
            assert!((c[2] - expected).abs() < 1e-12, "cycle {k}: {}", c[2]);
            assert!((c[0] - 0.01 * k as f64).abs() < 1e-12);
        }
        // Opening the hand forgets the contact; the next touch is judged afresh.
        hand.step([0.0; 5], [false; 5]);
        assert_eq!(hand.caps()[2], None);
    }

    #[test]
    fn without_the_cue_the_hand_follows_the_intent() {
        let mut hand = HandController::new(&quiet(false, 0.2), 0.05, 100.0, 1).unwrap();
        for k in 0..100 {
            let c = hand.step([0.01 * k as f64; 5], [true; 5]);
            assert!((c[3] - 0.01 * k as f64).abs() < 1e-12);
        }
        assert_eq!(hand.caps(), [None; 5]);
    }

    #[test]
    fn a_zero_reaction_time_caps_at_the_touching_cycle() {
        let mut hand = HandController::new(&quiet(true, 0.0), 0.05, 100.0, 1).unwrap();
        for k in 0..10 {
            hand.step([0.01 * k as f64; 5], [false; 5]);
        }
        // Touching at cycle 10: capped there at the previous closure (0.09) + 0.05.
        let c = hand.step([0.5; 5], [true; 5]);
        assert!((c[0] - 0.14).abs() < 1e-12, "{}", c[0]);
    }

    #[test]
    fn the_wander_has_the_model_spread_and_advances_every_cycle() {
        let model = HumanModel {
            hand_noise: 0.1,
            contact_cue: false,
            ..HumanModel::default()
        };
        let mut hand = HandController::new(&model, 0.05, 100.0, 3).unwrap();
        let mut samples = Vec::new();
        for _ in 0..20_000 {
            // A constant intent: the hand still moves (holds are not frozen).
            samples.push(hand.step([0.5; 5], [false; 5])[1]);
        }
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        let sd =
            (samples.iter().map(|w| (w - mean).powi(2)).sum::<f64>() / samples.len() as f64).sqrt();
        assert!((mean - 0.5).abs() < 0.02, "mean {mean}");
        assert!((sd - 0.1).abs() < 0.015, "sd {sd}");
        let moved = samples.windows(2).filter(|w| w[0] != w[1]).count();
        assert_eq!(moved, samples.len() - 1);
        // The same seed repeats it; another seed does not.
        let again = |seed| {
            let mut h = HandController::new(&model, 0.05, 100.0, seed).unwrap();
            (0..50)
                .map(|_| h.step([0.5; 5], [false; 5])[0])
                .collect::<Vec<_>>()
        };
        assert_eq!(again(3), again(3));
        assert_ne!(again(3), again(4));
    }

    #[test]
    fn bad_settings_are_named() {
        let bad = |m: HumanModel| HandController::new(&m, 0.05, 100.0, 0).unwrap_err().0;
        let d = HumanModel::default();
        assert!(
            bad(HumanModel {
                hand_noise: -0.1,
                ..d
            })
            .contains("hand_noise")
        );
        assert!(
            bad(HumanModel {
                reaction_s: [0.3, 0.1],
                ..d
            })
            .contains("reaction_s")
        );
        assert!(
            bad(HumanModel {
                contact_threshold_n: f64::NAN,
                ..d
            })
            .contains("threshold")
        );
        let e = HandController::new(&d, f64::INFINITY, 100.0, 0).unwrap_err();
        assert!(e.0.contains("margin"), "{e}");
    }
}
