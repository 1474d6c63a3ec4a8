//! Per-feature normalisation statistics, saved as JSON beside a model.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::error::{Error, Result};

/// The default lower bound on a feature's standard deviation, so a (near-)constant feature is
/// not blown up by normalisation.
pub const DEFAULT_STD_FLOOR: f64 = 1e-2;

/// Per-feature mean and standard deviation: `normalize` maps x to (x − mean) / std.
///
/// The std is the population standard deviation (divisor n) over the fitted rows, raised to
/// the floor. On disk: `{"mean": [...], "std": [...]}`.
///
/// ```
/// use nestdex_data::NormStats;
/// // Two features over three rows; the second is constant, so its std is the floor.
/// let rows = [1.0, 5.0, 2.0, 5.0, 3.0, 5.0];
/// let stats = NormStats::fit(&rows, 2)?;
/// assert_eq!(stats.mean, vec![2.0, 5.0]);
/// assert_eq!(stats.std[1], nestdex_data::DEFAULT_STD_FLOOR);
/// let mut x = [3.0f32, 5.0];
/// stats.normalize_f32(&mut x)?;
/// stats.denormalize_f32(&mut x)?;
/// assert!((x[0] - 3.0).abs() < 1e-6 && x[1] == 5.0);
/// # Ok::<(), nestdex_data::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormStats {
    /// Per-feature mean.
    pub mean: Vec<f64>,
    /// Per-feature standard deviation (> 0, at least the floor used when fitting).
    pub std: Vec<f64>,
}

/// Accumulates per-feature statistics row by row (Welford's algorithm), so a trainer can fit
/// [`NormStats`] over samples as it extracts them, skipping padded rows.
#[derive(Clone, Debug)]
pub struct NormAccumulator {
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl NormAccumulator {
    /// An accumulator for rows of `dim` (≥ 1) features.
    pub fn new(dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(Error::Config(
                "normalisation statistics need at least one feature".into(),
            ));
        }
        Ok(NormAccumulator {
            count: 0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        })
    }

    /// Number of features.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Rows added so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Adds one row of `dim` finite values (rejected whole, leaving the statistics unchanged).
    pub fn push(&mut self, row: &[f64]) -> Result<()> {
        self.check(row.len(), row.iter().copied())?;
        self.fold(row.iter().copied());
        Ok(())
    }

    /// [`push`](Self::push) for an f32 row.
    pub fn push_f32(&mut self, row: &[f32]) -> Result<()> {
        self.check(row.len(), row.iter().map(|&v| f64::from(v)))?;
        self.fold(row.iter().map(|&v| f64::from(v)));
        Ok(())
    }

    /// Adds every row of row-major `rows` (a multiple of `dim` values).
    pub fn push_rows(&mut self, rows: &[f64]) -> Result<()> {
        check_rows("statistics rows", rows.len(), self.dim())?;
        for row in rows.chunks_exact(self.dim()) {
            self.push(row)?;
        }
        Ok(())
    }

    fn check(&self, len: usize, values: impl Iterator<Item = f64>) -> Result<()> {
        if len != self.dim() {
            return Err(Error::length("statistics row", self.dim(), len));
        }
        for (index, value) in values.enumerate() {
            if !value.is_finite() {
                return Err(Error::NonFiniteValue {
                    what: "statistics row".into(),
                    index,
                    value,
                });
            }
        }
        Ok(())
    }

    fn fold(&mut self, values: impl Iterator<Item = f64>) {
        self.count += 1;
        let n = self.count as f64;
        for ((m, m2), x) in self.mean.iter_mut().zip(&mut self.m2).zip(values) {
            let delta = x - *m;
            *m += delta / n;
            *m2 += delta * (x - *m);
        }
    }

    /// The statistics, each std raised to `std_floor` (finite, > 0). Needs at least one row.
    pub fn finish(&self, std_floor: f64) -> Result<NormStats> {
        check_floor(std_floor)?;
        if self.count == 0 {
            return Err(Error::Insufficient(
                "normalisation statistics over zero rows".into(),
            ));
        }
        let n = self.count as f64;
        Ok(NormStats {
            mean: self.mean.clone(),
            std: self
                .m2
                .iter()
                .map(|&m2| (m2.max(0.0) / n).sqrt().max(std_floor))
                .collect(),
        })
    }
}

fn check_floor(std_floor: f64) -> Result<()> {
    if std_floor.is_finite() && std_floor > 0.0 {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "std floor must be finite and > 0 (got {std_floor})"
        )))
    }
}

fn check_rows(what: &str, len: usize, dim: usize) -> Result<()> {
    if len.is_multiple_of(dim) {
        Ok(())
    } else {
        Err(Error::length(
            format!("{what} (a multiple of {dim} features)"),
            len.div_ceil(dim) * dim,
            len,
        ))
    }
}

impl NormStats {
    /// Statistics over row-major `rows` of `dim` features with [`DEFAULT_STD_FLOOR`].
    pub fn fit(rows: &[f64], dim: usize) -> Result<Self> {
        Self::fit_with_floor(rows, dim, DEFAULT_STD_FLOOR)
    }

    /// Statistics over row-major `rows` of `dim` features, each std at least `std_floor`.
    pub fn fit_with_floor(rows: &[f64], dim: usize, std_floor: f64) -> Result<Self> {
        let mut acc = NormAccumulator::new(dim)?;
        acc.push_rows(rows)?;
        acc.finish(std_floor)
    }

    /// Mean 0, std 1: normalisation that changes nothing.
    pub fn identity(dim: usize) -> Self {
        NormStats {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Number of features.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Checks that mean and std have the same non-zero length, are finite and std > 0; errors
    /// name `file`.
    pub fn validate_at(&self, file: &Path) -> Result<()> {
        if self.mean.is_empty() {
            return Err(Error::invalid(file, "mean", "is empty"));
        }
        if self.std.len() != self.mean.len() {
            return Err(Error::invalid(
                file,
                "std",
                format!(
                    "has {} values but mean has {}",
                    self.std.len(),
                    self.mean.len()
                ),
            ));
        }
        if let Some(i) = self.mean.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                file,
                format!("mean[{i}]"),
                format!("is not finite ({})", self.mean[i]),
            ));
        }
        if let Some(i) = self.std.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(Error::invalid(
                file,
                format!("std[{i}]"),
                format!("must be finite and > 0 (got {})", self.std[i]),
            ));
        }
        Ok(())
    }

    /// [`validate_at`](Self::validate_at) naming `<norm stats>`.
    pub fn validate(&self) -> Result<()> {
        self.validate_at(Path::new("<norm stats>"))
    }

    fn check_batch(&self, len: usize) -> Result<()> {
        if self.dim() == 0 || self.std.len() != self.dim() {
            return self.validate();
        }
        check_rows("normalised values", len, self.dim())
    }

    /// Normalises `x` in place: one row or several rows of `dim` features, row-major.
    pub fn normalize(&self, x: &mut [f64]) -> Result<()> {
        self.check_batch(x.len())?;
        for row in x.chunks_exact_mut(self.dim()) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v - m) / s;
            }
        }
        Ok(())
    }

    /// Inverts [`normalize`](Self::normalize) in place.
    pub fn denormalize(&self, x: &mut [f64]) -> Result<()> {
        self.check_batch(x.len())?;
        for row in x.chunks_exact_mut(self.dim()) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = *v * s + m;
            }
        }
        Ok(())
    }

    /// [`normalize`](Self::normalize) for f32 values (statistics applied in f64, rounded once).
    pub fn normalize_f32(&self, x: &mut [f32]) -> Result<()> {
        self.check_batch(x.len())?;
        for row in x.chunks_exact_mut(self.dim()) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = ((f64::from(*v) - m) / s) as f32;
            }
        }
        Ok(())
    }

    /// [`denormalize`](Self::denormalize) for f32 values.
    pub fn denormalize_f32(&self, x: &mut [f32]) -> Result<()> {
        self.check_batch(x.len())?;
        for row in x.chunks_exact_mut(self.dim()) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (f64::from(*v) * s + m) as f32;
            }
        }
        Ok(())
    }

    /// Writes the statistics as JSON to `path`, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate_at(path)?;
        let text = serde_json::to_string_pretty(self).map_err(|source| Error::Json {
            file: path.to_path_buf(),
            source,
        })?;
        write_atomic(path, text.as_bytes())
    }

    /// Reads and validates statistics saved by [`save`](Self::save).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, "reading", e))?;
        let stats: NormStats = serde_json::from_str(&text).map_err(|source| Error::Json {
            file: path.to_path_buf(),
            source,
        })?;
        stats.validate_at(path)?;
        Ok(stats)
    }

    /// [`load`](Self::load), then checks that the statistics have `dim` features (a model's
    /// input size); a mismatch is an error naming the file.
    pub fn load_expecting(path: &Path, dim: usize) -> Result<Self> {
        let stats = Self::load(path)?;
        if stats.dim() != dim {
            return Err(Error::invalid(
                path,
                "mean",
                format!("has {} features, the model expects {dim}", stats.dim()),
            ));
        }
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_and_population_std() {
        // Feature 0: 0, 2 → mean 1, population std 1. Feature 1 constant → floor.
        let s = NormStats::fit(&[0.0, 7.0, 2.0, 7.0], 2).unwrap();
        assert_eq!(s.mean, vec![1.0, 7.0]);
        assert_eq!(s.std, vec![1.0, DEFAULT_STD_FLOOR]);
        let s = NormStats::fit_with_floor(&[0.0, 7.0, 2.0, 7.0], 2, 0.5).unwrap();
        assert_eq!(s.std, vec![1.0, 0.5]);
        // Tiny variance below the floor is floored too.
        let s = NormStats::fit(&[1.0, 1.001], 1).unwrap();
        assert_eq!(s.std, vec![DEFAULT_STD_FLOOR]);
        assert!(NormStats::fit_with_floor(&[1.0], 1, 0.0).is_err());
        assert!(NormStats::fit(&[], 2).is_err());
        assert!(NormStats::fit(&[1.0, 2.0, 3.0], 2).is_err());
        assert!(NormStats::fit(&[1.0, f64::NAN], 2).is_err());
    }

    #[test]
    fn normalize_round_trips_batches() {
        let s = NormStats {
            mean: vec![1.0, -2.0],
            std: vec![2.0, 0.5],
        };
        let mut x = [3.0, -1.0, 1.0, -2.0];
        s.normalize(&mut x).unwrap();
        assert_eq!(x, [1.0, 2.0, 0.0, 0.0]);
        s.denormalize(&mut x).unwrap();
        assert_eq!(x, [3.0, -1.0, 1.0, -2.0]);
        let mut y = [3.0f32, -1.0];
        s.normalize_f32(&mut y).unwrap();
        assert_eq!(y, [1.0, 2.0]);
        s.denormalize_f32(&mut y).unwrap();
        assert_eq!(y, [3.0, -1.0]);
        assert!(s.normalize(&mut [0.0; 3]).is_err());
        let bad = NormStats {
            mean: vec![0.0; 2],
            std: vec![1.0],
        };
        assert!(bad.normalize(&mut [0.0; 2]).is_err());
    }

    #[test]
    fn accumulator_matches_fit_and_skips_nothing() {
        let rows = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut acc = NormAccumulator::new(2).unwrap();
        acc.push(&rows[..2]).unwrap();
        acc.push_f32(&[3.0, 4.0]).unwrap();
        assert!(acc.push(&[1.0]).is_err());
        assert!(acc.push(&[1.0, f64::INFINITY]).is_err());
        acc.push(&rows[4..]).unwrap();
        assert_eq!(acc.count(), 3);
        let a = acc.finish(DEFAULT_STD_FLOOR).unwrap();
        let b = NormStats::fit(&rows, 2).unwrap();
        assert_eq!(a, b);
        let sd = (8.0f64 / 3.0).sqrt();
        assert!((a.std[0] - sd).abs() < 1e-12);
        assert!(NormAccumulator::new(0).is_err());
        assert!(NormAccumulator::new(1).unwrap().finish(0.01).is_err());
    }
}
