//! The paper's online-execution comparison (Q4): closed-loop inner-policy execution with and
//! without temporal ensembling against fixed-command replay, on the same grasp.
//!
//! Each adjudicated trial is measured once ([`measure_trial`]: closing-phase P95 jerk of the
//! executed and the pre-limit commands at three Savitzky–Golay windows, the closing duration,
//! the post-closure effort and its curve around full closure); [`compare`] then sets the
//! [`Condition`]s side by side as a typed [`Comparison`]: successes with Fisher's exact test,
//! per-condition medians, and no-ensemble / ensemble median ratios with Mann–Whitney p.
//!
//! ```
//! use nestdex_eval::online::{Condition, Trial, compare};
//!
//! let trial = |success, jerk: f64| Trial {
//!     success,
//!     jerk_executed: vec![Some(jerk); 3],
//!     jerk_raw: vec![Some(jerk); 3],
//!     closing_s: Some(1.0),
//!     effort: Some(0.2),
//!     effort_curve: vec![],
//! };
//! let replay: Vec<Trial> = (0..10).map(|i| trial(i < 3, 5.0)).collect();
//! let temporal: Vec<Trial> = (0..10).map(|i| trial(i < 9, 1.0)).collect();
//! let c = compare(&[(Condition::Replay, replay), (Condition::Temporal, temporal)]);
//! assert_eq!(c.conditions[&Condition::Temporal].successes, 9);
//! // scipy.stats.fisher_exact([[3, 7], [9, 1]]): p = 0.0198
//! assert!((c.fisher_p.replay_vs_temporal.unwrap() - 0.019_766_611).abs() < 1e-8);
//! assert!(c.first_vs_temporal_jerk.is_none(), "no no-ensemble condition");
//! ```

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::closing::{ClosedPose, ClosingThresholds, ClosureAt, closing_p95_jerk, closure_step};
use crate::effort::{PostClosureWindow, effort_rms_series, trial_effort};
use crate::jerk::JerkConfig;
use crate::quantile::median;
use crate::stats::{fisher_exact, mann_whitney_u};

/// Savitzky–Golay windows (s) the closing-phase jerk is measured at; the paper's is 0.21 s.
pub const JERK_WINDOWS: [f64; 3] = [0.11, 0.21, 0.31];

/// The conditions of the comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    /// Fixed-command replay of a successful closed-loop trial's hand commands.
    Replay,
    /// Closed-loop execution, the first action of each chunk (no ensemble).
    First,
    /// Closed-loop execution with temporal ensembling (Eq. 2).
    Temporal,
}

impl Condition {
    /// Every condition, in the order of the paper's table.
    pub const ALL: [Condition; 3] = [Condition::Replay, Condition::First, Condition::Temporal];

    /// Short name (directory and JSON key).
    pub fn key(self) -> &'static str {
        match self {
            Condition::Replay => "replay",
            Condition::First => "first",
            Condition::Temporal => "temporal",
        }
    }

    /// The row label of the table.
    pub fn label(self) -> &'static str {
        match self {
            Condition::Replay => "Fixed-command replay",
            Condition::First => "Closed-loop, no ensemble",
            Condition::Temporal => "Closed-loop, temporal ensemble",
        }
    }
}

/// What one trial measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// The adjudicated outcome.
    pub success: bool,
    /// Closing-phase P95 jerk of the executed commands, per window of [`JERK_WINDOWS`]
    /// (`None`: the trial never reached full closure).
    pub jerk_executed: Vec<Option<f64>>,
    /// The same before the per-step command limit.
    pub jerk_raw: Vec<Option<f64>>,
    /// Duration of the closing phase (λ 5 → 95 %), s.
    pub closing_s: Option<f64>,
    /// Median whole-hand effort RMS 0.5–5.5 s after full closure.
    pub effort: Option<f64>,
    /// Effort RMS against time from full closure (s), −1 … 6 s.
    pub effort_curve: Vec<(f64, f64)>,
}

/// The recorded signals of one trial's hand, joint-major (one column per joint).
#[derive(Clone, Copy, Debug)]
pub struct TrialSignals<'a> {
    /// Time stamps (s).
    pub time: &'a [f64],
    /// The execution index at every step.
    pub exec: &'a [usize],
    /// The executed (guarded) hand commands.
    pub executed: &'a [Vec<f64>],
    /// The hand commands before the guard, where recorded.
    pub raw: Option<&'a [Vec<f64>]>,
    /// The hand's joint efforts.
    pub efforts: &'a [Vec<f64>],
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// The skill's last execution index (T_max − 1): full closure.
    pub last: usize,
    /// The adjudicated outcome.
    pub success: bool,
}

/// Measures one trial. A trial that never reached full closure has no closing measures.
pub fn measure_trial(s: &TrialSignals<'_>) -> Trial {
    let reached = closure_step(s.exec, s.last).is_ok();
    let closed = ClosedPose::ExecIndex {
        series: s.exec,
        last: s.last,
    };
    let thresholds = ClosingThresholds::default();
    let mut closing_s = None;
    let mut jerk = |cmds: &[Vec<f64>], w: f64, record: bool| -> Option<f64> {
        if !reached {
            return None;
        }
        let cfg = JerkConfig {
            window_s: w,
            ..JerkConfig::default()
        };
        let r = closing_p95_jerk(s.time, cmds, closed, &cfg, &thresholds).ok()?;
        if record {
            closing_s = Some((r.phase.end - r.phase.start) as f64 / cfg.rate_hz);
        }
        Some(r.p95)
    };
    let jerk_executed = JERK_WINDOWS
        .iter()
        .map(|&w| jerk(s.executed, w, w == 0.21))
        .collect();
    let jerk_raw = JERK_WINDOWS
        .iter()
        .map(|&w| s.raw.and_then(|r| jerk(r, w, false)))
        .collect();
    let at = ClosureAt::ExecIndex {
        series: s.exec,
        last: s.last,
    };
    let effort = if reached {
        trial_effort(s.efforts, at, &PostClosureWindow::paper(s.rate_hz)).ok()
    } else {
        None
    };
    let mut effort_curve = Vec::new();
    if let (Ok(c), Ok(rms)) = (closure_step(s.exec, s.last), effort_rms_series(s.efforts)) {
        for (i, v) in rms.iter().enumerate() {
            let t = (i as f64 - c as f64) / s.rate_hz;
            if (-1.0..=6.0).contains(&t) {
                effort_curve.push((t, *v));
            }
        }
    }
    Trial {
        success: s.success,
        jerk_executed,
        jerk_raw,
        closing_s,
        effort,
        effort_curve,
    }
}

/// One condition's trials in numbers (medians over its trials; `None` where none had it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionSummary {
    /// Trials.
    pub trials: usize,
    /// Successful trials.
    pub successes: u64,
    /// Median executed-command P95 jerk per window of [`JERK_WINDOWS`].
    pub median_jerk_executed: Vec<Option<f64>>,
    /// Median pre-limit P95 jerk per window.
    pub median_jerk_raw: Vec<Option<f64>>,
    /// Median closing duration (s).
    pub median_closing_s: Option<f64>,
    /// Median post-closure effort of the successful trials.
    pub median_effort_successful: Option<f64>,
    /// Median post-closure effort of the failed trials.
    pub median_effort_failed: Option<f64>,
}

/// Two conditions' values compared: Mann–Whitney p and the ratio of their medians.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Contrast {
    /// Two-sided Mann–Whitney U p (scipy's method 'auto').
    pub mann_whitney_p: Option<f64>,
    /// Median of the first condition over the median of the second.
    pub median_ratio: Option<f64>,
}

/// The jerk contrast at one window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowContrast {
    /// The Savitzky–Golay window (s).
    pub window_s: f64,
    /// Executed commands.
    pub executed: Contrast,
    /// Commands before the per-step limit.
    pub raw: Contrast,
}

/// Fisher's exact p of the success counts, for each pair of conditions that both ran.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FisherP {
    /// Replay against the temporal ensemble.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay_vs_temporal: Option<f64>,
    /// Replay against no ensemble.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay_vs_first: Option<f64>,
    /// No ensemble against the temporal ensemble.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_vs_temporal: Option<f64>,
}

/// The conditions side by side.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Each condition that ran.
    pub conditions: BTreeMap<Condition, ConditionSummary>,
    /// Success counts compared.
    pub fisher_p: FisherP,
    /// No ensemble / temporal ensemble closing-phase jerk, per window (both must have run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_vs_temporal_jerk: Option<Vec<WindowContrast>>,
    /// No ensemble / temporal ensemble closing duration.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_vs_temporal_closing: Option<Contrast>,
    /// No ensemble / temporal ensemble post-closure effort of the successful trials.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_vs_temporal_effort_successful: Option<Contrast>,
}

/// The median of the values that are there.
fn median_of(values: impl IntoIterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values.into_iter().flatten().collect();
    median(&v).ok()
}

/// Compares the conditions' trials: successes, Fisher p, jerk medians, Mann–Whitney p and the
/// no-ensemble / ensemble median ratio, closing durations, effort by outcome.
pub fn compare(conditions: &[(Condition, Vec<Trial>)]) -> Comparison {
    let get = |c: Condition| conditions.iter().find(|(k, _)| *k == c).map(|(_, t)| t);
    let succ = |t: &[Trial]| t.iter().filter(|x| x.success).count() as u64;
    let per_window = |trials: &[Trial], f: &dyn Fn(&Trial, usize) -> Option<f64>| {
        (0..JERK_WINDOWS.len())
            .map(|w| median_of(trials.iter().map(|t| f(t, w))))
            .collect::<Vec<_>>()
    };
    let summaries = conditions
        .iter()
        .map(|(c, trials)| {
            let summary = ConditionSummary {
                trials: trials.len(),
                successes: succ(trials),
                median_jerk_executed: per_window(trials, &|t, w| t.jerk_executed[w]),
                median_jerk_raw: per_window(trials, &|t, w| t.jerk_raw[w]),
                median_closing_s: median_of(trials.iter().map(|t| t.closing_s)),
                median_effort_successful: median_of(
                    trials.iter().filter(|t| t.success).map(|t| t.effort),
                ),
                median_effort_failed: median_of(
                    trials.iter().filter(|t| !t.success).map(|t| t.effort),
                ),
            };
            (*c, summary)
        })
        .collect();
    let fisher = |a: Condition, b: Condition| -> Option<f64> {
        let (x, y) = (get(a)?, get(b)?);
        fisher_exact(succ(x), x.len() as u64, succ(y), y.len() as u64).ok()
    };
    let fisher_p = FisherP {
        replay_vs_temporal: fisher(Condition::Replay, Condition::Temporal),
        replay_vs_first: fisher(Condition::Replay, Condition::First),
        first_vs_temporal: fisher(Condition::First, Condition::Temporal),
    };
    let mut cmp = Comparison {
        conditions: summaries,
        fisher_p,
        first_vs_temporal_jerk: None,
        first_vs_temporal_closing: None,
        first_vs_temporal_effort_successful: None,
    };
    if let (Some(first), Some(temporal)) = (get(Condition::First), get(Condition::Temporal)) {
        let contrast = |f: &dyn Fn(&Trial) -> Option<f64>| -> Contrast {
            let x: Vec<f64> = first.iter().filter_map(f).collect();
            let y: Vec<f64> = temporal.iter().filter_map(f).collect();
            let median_ratio = match (median(&x), median(&y)) {
                (Ok(a), Ok(b)) if b > 0.0 => Some(a / b),
                _ => None,
            };
            Contrast {
                mann_whitney_p: mann_whitney_u(&x, &y).ok().map(|r| r.p),
                median_ratio,
            }
        };
        cmp.first_vs_temporal_jerk = Some(
            JERK_WINDOWS
                .iter()
                .enumerate()
                .map(|(w, &window_s)| WindowContrast {
                    window_s,
                    executed: contrast(&|t| t.jerk_executed[w]),
                    raw: contrast(&|t| t.jerk_raw[w]),
                })
                .collect(),
        );
        cmp.first_vs_temporal_closing = Some(contrast(&|t| t.closing_s));
        cmp.first_vs_temporal_effort_successful =
            Some(contrast(&|t| if t.success { t.effort } else { None }));
    }
    cmp
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(success: bool, jerk: f64) -> Trial {
        Trial {
            success,
            jerk_executed: vec![Some(jerk); 3],
            jerk_raw: vec![Some(2.0 * jerk); 3],
            closing_s: Some(1.0),
            effort: Some(jerk / 10.0),
            effort_curve: vec![],
        }
    }

    #[test]
    fn conditions_compare_with_known_p_values() {
        // Successes 3/10, 7/10, 9/10 (the paper's Q4 counts); no-ensemble jerks 11…20 against
        // temporal 1…10: every pair ordered; scipy.stats.mannwhitneyu (method 'auto', so the
        // asymptotic p with continuity correction at n = 10) gives 1.8267179110955e-4 — the
        // paper's p for its jerk comparison has this shape. Median ratio 15.5 / 5.5.
        let replay: Vec<Trial> = (0..10).map(|i| trial(i < 3, 50.0)).collect();
        let first: Vec<Trial> = (0..10).map(|i| trial(i < 7, 11.0 + i as f64)).collect();
        let temporal: Vec<Trial> = (0..10).map(|i| trial(i < 9, 1.0 + i as f64)).collect();
        let c = compare(&[
            (Condition::Replay, replay),
            (Condition::First, first),
            (Condition::Temporal, temporal),
        ]);
        let p = c.fisher_p.replay_vs_temporal.unwrap();
        assert!((p - 0.019_766_611_097_880_443).abs() < 1e-12, "{p}");
        let p = c.fisher_p.first_vs_temporal.unwrap();
        assert!((p - 0.582_043_343_653_250_8).abs() < 1e-12, "{p}");
        let w = &c.first_vs_temporal_jerk.as_ref().unwrap()[1];
        assert_eq!(w.window_s, 0.21);
        let p = w.executed.mann_whitney_p.unwrap();
        assert!((p - 1.826_717_911_095_500_2e-4).abs() < 1e-12, "{p}");
        let r = w.executed.median_ratio.unwrap();
        assert!((r - 15.5 / 5.5).abs() < 1e-12, "{r}");
        assert_eq!(c.conditions[&Condition::First].successes, 7);
        let m = c.conditions[&Condition::Temporal].median_jerk_raw[1].unwrap();
        assert!((m - 11.0).abs() < 1e-12, "{m}");
        // Effort of the successful trials only: temporal 1…9 → median 0.5; the failed one 1.0.
        let t = &c.conditions[&Condition::Temporal];
        assert!((t.median_effort_successful.unwrap() - 0.5).abs() < 1e-12);
        assert!((t.median_effort_failed.unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_cubic_closing_has_its_known_jerk_duration_and_effort() {
        // q = (t/3)³ on every joint for 10 s at 100 Hz, closure (index 299) at step 299; the
        // pre-limit command is twice it; effort 0.3 on every joint.
        let n = 1000;
        let time: Vec<f64> = (0..n).map(|i| i as f64 / 100.0).collect();
        let q: Vec<f64> = time.iter().map(|&t| (t.min(2.99) / 3.0).powi(3)).collect();
        let executed = vec![q.clone(); 2];
        let raw = vec![q.iter().map(|v| 2.0 * v).collect::<Vec<_>>(); 2];
        let efforts = vec![vec![0.3; n]; 2];
        let exec: Vec<usize> = (0..n).map(|i| i.min(299)).collect();
        let t = measure_trial(&TrialSignals {
            time: &time,
            exec: &exec,
            executed: &executed,
            raw: Some(&raw),
            efforts: &efforts,
            rate_hz: 100.0,
            last: 299,
            success: true,
        });
        assert!(t.success);
        assert!(
            t.effort.is_some_and(|e| (e - 0.3).abs() < 1e-12),
            "{:?}",
            t.effort
        );
        let (t0, t1) = (t.effort_curve[0].0, t.effort_curve.last().unwrap().0);
        assert!(
            (t0 + 1.0).abs() < 1e-9 && (t1 - 6.0).abs() < 1e-9,
            "{t0} {t1}"
        );
        assert!(t.jerk_executed.iter().all(Option::is_some));
        assert!(t.closing_s.is_some_and(|c| c > 1.0 && c < 2.99));
        // Never reaching full closure: no closing measures, no curve.
        let short: Vec<usize> = vec![10; n];
        let t = measure_trial(&TrialSignals {
            exec: &short,
            time: &time,
            executed: &executed,
            raw: None,
            efforts: &efforts,
            rate_hz: 100.0,
            last: 299,
            success: false,
        });
        assert!(
            t.jerk_executed
                .iter()
                .chain(&t.jerk_raw)
                .all(Option::is_none)
        );
        assert_eq!((t.closing_s, t.effort), (None, None));
        assert!(t.effort_curve.is_empty());
    }

    #[test]
    fn the_comparison_serialises_with_the_reports_keys() {
        let c = compare(&[(Condition::Temporal, vec![trial(true, 1.0)])]);
        let v = serde_json::to_value(&c).unwrap();
        assert_eq!(v["conditions"]["temporal"]["successes"], 1);
        assert!(v.get("first_vs_temporal_jerk").is_none());
        assert_eq!(v["fisher_p"], serde_json::json!({}));
        let back: Comparison = serde_json::from_value(v).unwrap();
        assert_eq!(back, c);
    }
}
