//! Eq. 6 and 7: clutch reading → skill progress → target execution index.

use nestdex_core::{ClutchReading, Error, ExecIndex, Progress, Result};
use serde::{Deserialize, Serialize};

/// The clutch values of a skill's initial and terminal states (c_start, c_end).
///
/// Either direction of the clutch axis works: c_end may be below c_start.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClutchMap {
    c_start: f64,
    c_end: f64,
}

impl ClutchMap {
    /// A map from c_start to c_end; equal or non-finite values are a configuration error.
    pub fn new(c_start: f64, c_end: f64) -> Result<Self> {
        if !c_start.is_finite() || !c_end.is_finite() {
            return Err(Error::Config(format!(
                "clutch endpoints must be finite (c_start = {c_start}, c_end = {c_end})"
            )));
        }
        if c_start == c_end {
            return Err(Error::Config(format!(
                "clutch endpoints must differ (c_start = c_end = {c_start})"
            )));
        }
        Ok(ClutchMap { c_start, c_end })
    }

    /// c_start.
    pub fn c_start(&self) -> f64 {
        self.c_start
    }

    /// c_end.
    pub fn c_end(&self) -> f64 {
        self.c_end
    }

    /// p_t = clip((c_t − c_start) / (c_end − c_start), 0, 1) (Eq. 6). A non-finite reading is
    /// an error. Because x / x = 1 exactly in IEEE arithmetic, c_t = c_end gives p_t = 1 exactly.
    pub fn progress(&self, c: ClutchReading) -> Result<Progress> {
        if !c.0.is_finite() {
            return Err(Error::NonFinite {
                what: "clutch reading".into(),
                index: 0,
                value: c.0,
            });
        }
        let p = (c.0 - self.c_start) / (self.c_end - self.c_start);
        Progress::clipped(p).ok_or_else(|| Error::State("clutch progress is NaN".into()))
    }

    /// Whether Eq. 6 clipped this reading (it lies outside [c_start, c_end]).
    pub fn clips(&self, c: ClutchReading) -> bool {
        let p = (c.0 - self.c_start) / (self.c_end - self.c_start);
        !(0.0..=1.0).contains(&p)
    }
}

/// Tolerance, in index units, that absorbs float rounding in p·(T_max − 1) before the floor.
pub const INDEX_ROUNDING_TOLERANCE: f64 = 1e-9;

/// s_t = ⌊p_t · (T_max − 1)⌋ (Eq. 7), in {0, …, T_max − 1}.
///
/// The product is nudged up by [`INDEX_ROUNDING_TOLERANCE`] before the floor, so a progress that
/// is mathematically k/(T_max − 1) but rounds to just below it still gives index k; p = 1 gives
/// T_max − 1 exactly. `t_max` must be ≥ 1 (0 is treated as 1).
pub fn target_index(p: Progress, t_max: usize) -> ExecIndex {
    let last = t_max.max(1) - 1;
    let s = (p.get() * last as f64 + INDEX_ROUNDING_TOLERANCE).floor();
    ExecIndex((s.max(0.0) as usize).min(last))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_clips_and_works_both_ways() {
        let m = ClutchMap::new(0.2, 0.8).unwrap();
        assert!((m.progress(ClutchReading(0.5)).unwrap().get() - 0.5).abs() < 1e-15);
        assert_eq!(m.progress(ClutchReading(-1.0)).unwrap().get(), 0.0);
        assert_eq!(m.progress(ClutchReading(3.0)).unwrap().get(), 1.0);
        assert_eq!(m.progress(ClutchReading(0.8)).unwrap().get(), 1.0);
        assert!(m.clips(ClutchReading(0.9)) && !m.clips(ClutchReading(0.3)));
        let rev = ClutchMap::new(1.0, -1.0).unwrap();
        assert_eq!(rev.progress(ClutchReading(1.0)).unwrap().get(), 0.0);
        assert_eq!(rev.progress(ClutchReading(0.0)).unwrap().get(), 0.5);
        assert_eq!(rev.progress(ClutchReading(-1.0)).unwrap().get(), 1.0);
        assert!(m.progress(ClutchReading(f64::NAN)).is_err());
    }

    #[test]
    fn equal_endpoints_are_a_config_error() {
        let e = ClutchMap::new(0.3, 0.3).unwrap_err().to_string();
        assert!(e.contains("must differ"), "{e}");
        assert!(ClutchMap::new(f64::NAN, 1.0).is_err());
    }

    #[test]
    fn target_index_eq7() {
        let p = |v| Progress::clipped(v).unwrap();
        assert_eq!(target_index(p(0.0), 100), ExecIndex(0));
        assert_eq!(target_index(p(1.0), 100), ExecIndex(99));
        assert_eq!(target_index(p(0.5), 101), ExecIndex(50));
        assert_eq!(target_index(p(0.499), 101), ExecIndex(49));
        assert_eq!(target_index(p(1.0), 1), ExecIndex(0));
        // 0.7 · 10 = 7.000000000000001 and 0.3 · 10 = 3; (0.1 + 0.2) · 10 = 3.0000000000000004;
        // 3 / 10 · 10 must be 3 whatever the rounding.
        assert_eq!(target_index(p(3.0 / 10.0), 11), ExecIndex(3));
        assert_eq!(target_index(p(0.57), 101), ExecIndex(57)); // 0.57 · 100 = 56.99999999999999
    }

    #[test]
    fn clutch_at_end_gives_last_index_for_awkward_endpoints() {
        for (a, b) in [(0.1, 0.7), (0.3, -0.9), (1e-3, 123.456), (-7.77, 0.01)] {
            let m = ClutchMap::new(a, b).unwrap();
            for t_max in [1usize, 2, 3, 97, 1000, 4321] {
                let s = target_index(m.progress(ClutchReading(b)).unwrap(), t_max);
                assert_eq!(s, ExecIndex(t_max - 1));
                let s0 = target_index(m.progress(ClutchReading(a)).unwrap(), t_max);
                assert_eq!(s0, ExecIndex(0));
            }
        }
    }
}
