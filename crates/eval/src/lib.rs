//! # nestdex-eval
//!
//! The NestDex paper's evaluation measurements as a library, numerically matched to the
//! scipy/numpy calls the paper's numbers come from:
//!
//! * [`resample`](mod@resample): put a timestamped trajectory on a uniform grid by linear interpolation;
//! * [`savgol`]: Savitzky–Golay smoothing and derivatives, equal to
//!   `scipy.signal.savgol_filter(..., mode='interp')`, with weights precomputed once;
//! * [`jerk`]: per-joint jerk (third derivative) and the P95 of `|jerk|` pooled over joints;
//! * [`closing`]: the closing progress λ, the active closing phase (λ from 0.05 to 0.95) and
//!   its P95 jerk, filtering the whole trial first and cutting afterwards;
//! * [`effort`]: whole-hand effort RMS, alignment at full closure, the post-closure median and
//!   the median ratio of two groups;
//! * [`success`]: success rate, its Wilson score confidence interval ([`wilson_interval`], as
//!   statsmodels' `proportion_confint(..., method='wilson')`) and time per successful
//!   demonstration;
//! * [`stats`]: two-sided Fisher exact and Mann–Whitney U tests as scipy computes them;
//! * [`quantile`]: `np.percentile` / `np.median` by selection.
//!
//! Trajectories are joint-major: one column (`&[f64]`, `Vec<f64>`, …) per joint. Every error is
//! an [`Error`] that names the problem; it converts into [`nestdex_core::Error`].
//!
//! ```
//! use nestdex_eval::{JerkConfig, fisher_exact, p95_jerk};
//!
//! // A 3 s, 2-joint trajectory logged at 100 Hz: q = t³ and q = −t³ have |jerk| = 6.
//! let times: Vec<f64> = (0..=300).map(|i| i as f64 / 100.0).collect();
//! let up: Vec<f64> = times.iter().map(|t| t * t * t).collect();
//! let down: Vec<f64> = up.iter().map(|q| -q).collect();
//! let report = p95_jerk(&times, &[up, down], &JerkConfig::default())?;
//! assert!((report.p95 - 6.0).abs() < 1e-6);
//!
//! // Did the assisted condition succeed significantly more often (9/10 vs 3/10)?
//! let p = fisher_exact(9, 10, 3, 10)?;
//! assert!(p < 0.05);
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

pub mod closing;
pub mod effort;
pub mod error;
pub mod jerk;
pub mod online;
pub mod quantile;
pub mod resample;
pub mod savgol;
pub mod stats;
pub mod success;

pub use closing::{
    ClosedPose, ClosingJerk, ClosingPhase, ClosingThresholds, ClosureAt, closing_p95_jerk,
    closing_phase, closing_progress, closure_step,
};
pub use effort::{
    PostClosureWindow, effort_rms, effort_rms_series, median_ratio, post_closure_median,
    trial_effort,
};
pub use error::{Error, Result};
pub use jerk::{JerkConfig, JerkReport, jerk_series, p95_jerk, pooled_abs_percentile};
pub use quantile::{median, percentile};
pub use resample::{UniformTrajectory, resample};
pub use savgol::{SavGol, savgol_filter, window_samples};
pub use stats::{MannWhitney, MwuMethod, fisher_exact, mann_whitney_u, mann_whitney_u_with};
pub use success::{
    Attempt, SuccessInterval, SuccessSummary, success_interval, success_rate, summarize,
    time_per_success, wilson_interval,
};
