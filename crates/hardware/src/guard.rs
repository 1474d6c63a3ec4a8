//! Safety guards every command passes before it reaches a device, and a watchdog.

use nestdex_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// Limits of one device's commands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuardConfig {
    /// Per-joint lower limits.
    pub lower: Vec<f64>,
    /// Per-joint upper limits.
    pub upper: Vec<f64>,
    /// Per-joint largest change between consecutive commands (the paper's per-step command
    /// limit); infinite disables rate limiting for that joint.
    pub max_step: Vec<f64>,
}

impl GuardConfig {
    /// Limits from (lower, upper) pairs with one per-step limit for every joint.
    pub fn from_limits(limits: &[(f64, f64)], max_step: f64) -> Self {
        GuardConfig {
            lower: limits.iter().map(|l| l.0).collect(),
            upper: limits.iter().map(|l| l.1).collect(),
            max_step: vec![max_step; limits.len()],
        }
    }

    /// Checks lengths and values.
    pub fn validate(&self) -> Result<()> {
        let n = self.lower.len();
        if n == 0 || self.upper.len() != n || self.max_step.len() != n {
            return Err(Error::Config(format!(
                "guard: {} lower, {} upper and {} per-step limits (need the same non-zero count)",
                n,
                self.upper.len(),
                self.max_step.len()
            )));
        }
        for j in 0..n {
            let (lo, hi, step) = (self.lower[j], self.upper[j], self.max_step[j]);
            if lo.is_nan() || hi.is_nan() || lo > hi || step.is_nan() || step <= 0.0 {
                return Err(Error::Config(format!(
                    "guard, joint {j}: limits [{lo}, {hi}] and per-step limit {step} are invalid"
                )));
            }
            // An infinite per-step limit would switch the rate guard off without a word.
            if !step.is_finite() {
                return Err(Error::Config(format!(
                    "guard, joint {j}: the per-step limit must be finite (got {step}); the rate guard cannot be switched off"
                )));
            }
        }
        Ok(())
    }
}

/// What the guard did to one command.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GuardReport {
    /// Joints clamped into their limits.
    pub limit_clamps: u32,
    /// Joints slowed by the per-step limit.
    pub rate_clamps: u32,
    /// The command held non-finite values and was replaced by the last safe command.
    pub rejected_non_finite: bool,
}

impl GuardReport {
    /// True if the command left the guard unchanged.
    pub fn is_clean(&self) -> bool {
        self.limit_clamps == 0 && self.rate_clamps == 0 && !self.rejected_non_finite
    }
}

/// Running totals of a guard's interventions (recorded as events by the copilot).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GuardCounters {
    /// Commands guarded.
    pub commands: u64,
    /// Joint limit clamps.
    pub limit_clamps: u64,
    /// Per-step (rate) clamps.
    pub rate_clamps: u64,
    /// Non-finite commands rejected.
    pub rejected_non_finite: u64,
}

/// Joint limits, a per-step change limit and NaN rejection for one device. The first command
/// (or the one after [`CommandGuard::reset`]) is limited relative to the posture given there.
#[derive(Clone, Debug)]
pub struct CommandGuard {
    config: GuardConfig,
    last: Vec<f64>,
    counters: GuardCounters,
}

impl CommandGuard {
    /// A guard starting from the measured posture `start` (clamped into the limits).
    pub fn new(config: GuardConfig, start: &[f64]) -> Result<Self> {
        config.validate()?;
        nestdex_core::check_len("guard start posture", start, config.lower.len())?;
        nestdex_core::check_finite("guard start posture", start)?;
        let last = start
            .iter()
            .zip(config.lower.iter().zip(&config.upper))
            .map(|(q, (lo, hi))| q.clamp(*lo, *hi))
            .collect();
        Ok(CommandGuard {
            config,
            last,
            counters: GuardCounters::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &GuardConfig {
        &self.config
    }

    /// The last command that left the guard (what a device holds when something fails).
    pub fn last_safe(&self) -> &[f64] {
        &self.last
    }

    /// Totals so far.
    pub fn counters(&self) -> GuardCounters {
        self.counters
    }

    /// Restarts rate limiting from the measured posture `q`.
    pub fn reset(&mut self, q: &[f64]) -> Result<()> {
        nestdex_core::check_len("guard reset posture", q, self.last.len())?;
        nestdex_core::check_finite("guard reset posture", q)?;
        for ((l, v), (lo, hi)) in self
            .last
            .iter_mut()
            .zip(q)
            .zip(self.config.lower.iter().zip(&self.config.upper))
        {
            *l = v.clamp(*lo, *hi);
        }
        Ok(())
    }

    /// Guards `raw` into `out`: a non-finite command is replaced by the last safe command;
    /// otherwise each joint is clamped into its limits and then moved at most `max_step` from
    /// the last safe command. `out` is always finite and inside the limits.
    pub fn apply(&mut self, raw: &[f64], out: &mut [f64]) -> Result<GuardReport> {
        nestdex_core::check_len("guarded command", raw, self.last.len())?;
        nestdex_core::check_len("guard output", out, self.last.len())?;
        let mut report = GuardReport::default();
        self.counters.commands += 1;
        if !nestdex_core::all_finite(raw) {
            out.copy_from_slice(&self.last);
            report.rejected_non_finite = true;
            self.counters.rejected_non_finite += 1;
            return Ok(report);
        }
        let c = &self.config;
        for j in 0..raw.len() {
            let mut v = raw[j];
            if v < c.lower[j] || v > c.upper[j] {
                v = v.clamp(c.lower[j], c.upper[j]);
                report.limit_clamps += 1;
            }
            let d = v - self.last[j];
            if d.abs() > c.max_step[j] {
                v = self.last[j] + c.max_step[j].copysign(d);
                report.rate_clamps += 1;
            }
            out[j] = v;
            self.last[j] = v;
        }
        self.counters.limit_clamps += u64::from(report.limit_clamps);
        self.counters.rate_clamps += u64::from(report.rate_clamps);
        Ok(report)
    }
}

/// Counts consecutive failed device exchanges; after `limit` of them the device is declared
/// unresponsive (the copilot then holds the last safe command and stops the episode).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Watchdog {
    limit: u32,
    misses: u32,
    tripped: bool,
}

impl Watchdog {
    /// A watchdog that trips after `limit` (≥ 1) consecutive misses.
    pub fn new(limit: u32) -> Self {
        Watchdog {
            limit: limit.max(1),
            misses: 0,
            tripped: false,
        }
    }

    /// Records a successful exchange (resets the miss count unless already tripped).
    pub fn ok(&mut self) {
        if !self.tripped {
            self.misses = 0;
        }
    }

    /// Records a failed exchange; returns true when this miss trips the watchdog.
    pub fn miss(&mut self) -> bool {
        self.misses += 1;
        if !self.tripped && self.misses >= self.limit {
            self.tripped = true;
            return true;
        }
        false
    }

    /// Whether the device has been declared unresponsive.
    pub fn tripped(&self) -> bool {
        self.tripped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn guard() -> CommandGuard {
        CommandGuard::new(
            GuardConfig::from_limits(&[(-1.0, 1.0), (0.0, 2.0)], 0.1),
            &[0.0, 0.5],
        )
        .unwrap()
    }

    #[test]
    fn clamps_limits_then_rate_and_counts() {
        let mut g = guard();
        let mut out = [0.0; 2];
        let r = g.apply(&[0.05, 0.55], &mut out).unwrap();
        assert!(r.is_clean() && out == [0.05, 0.55]);
        let r = g.apply(&[5.0, 0.5], &mut out).unwrap();
        // Joint 0: clamped to 1.0, then rate-limited to 0.05 + 0.1.
        assert_eq!((r.limit_clamps, r.rate_clamps), (1, 1));
        assert!((out[0] - 0.15).abs() < 1e-15 && out[1] == 0.5);
        let r = g.apply(&[f64::NAN, 0.5], &mut out).unwrap();
        assert!(r.rejected_non_finite);
        assert_eq!(&out, g.last_safe());
        let c = g.counters();
        assert_eq!(
            (
                c.commands,
                c.limit_clamps,
                c.rate_clamps,
                c.rejected_non_finite
            ),
            (3, 1, 1, 1)
        );
        assert!(g.apply(&[0.0], &mut out).is_err());
    }

    #[test]
    fn config_errors_name_the_joint() {
        let bad = GuardConfig {
            lower: vec![0.0, 1.0],
            upper: vec![1.0, 0.0],
            max_step: vec![0.1, 0.1],
        };
        assert!(bad.validate().unwrap_err().to_string().contains("joint 1"));
        let bad = GuardConfig {
            lower: vec![0.0],
            upper: vec![1.0],
            max_step: vec![0.0],
        };
        assert!(bad.validate().is_err());
        let off = GuardConfig::from_limits(&[(0.0, 1.0)], f64::INFINITY);
        let e = off.validate().unwrap_err().to_string();
        assert!(e.contains("per-step limit must be finite"), "{e}");
    }

    #[test]
    fn watchdog_trips_once_after_consecutive_misses() {
        let mut w = Watchdog::new(3);
        assert!(!w.miss() && !w.miss());
        w.ok();
        assert!(!w.miss() && !w.miss());
        assert!(w.miss());
        assert!(w.tripped() && !w.miss());
    }

    proptest! {
        #[test]
        fn output_is_always_finite_within_limits_and_rate(cmds in prop::collection::vec(prop::collection::vec(prop_oneof![-5.0f64..5.0, Just(f64::NAN), Just(f64::INFINITY)], 2), 1..50)) {
            let mut g = guard();
            let mut prev = g.last_safe().to_vec();
            let mut out = [0.0; 2];
            for c in &cmds {
                g.apply(c, &mut out).unwrap();
                prop_assert!(out.iter().all(|v| v.is_finite()));
                prop_assert!(out[0] >= -1.0 && out[0] <= 1.0 && out[1] >= 0.0 && out[1] <= 2.0);
                for j in 0..2 {
                    prop_assert!((out[j] - prev[j]).abs() <= 0.1 + 1e-12);
                }
                prev = out.to_vec();
            }
        }
    }
}
