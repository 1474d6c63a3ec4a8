//! Percentiles and medians with numpy's default rules, by selection rather than a full sort.
//!
//! [`percentile`] is `np.percentile(x, q)` (method `'linear'`): with the values sorted
//! ascending as `a`, the virtual index is `g = (n − 1) · (q / 100)`, `i = ⌊g⌋`, `γ = g − i`,
//! and the result is numpy's `_lerp(a[i], a[i+1], γ)` — `a[i] + (a[i+1] − a[i]) γ` for
//! `γ < 0.5`, `a[i+1] − (a[i+1] − a[i]) (1 − γ)` otherwise — with `a[n−1]` when `g ≥ n − 1`.
//! [`median`] is `np.median`: the middle value, or the mean `(a + b) / 2` of the two middle ones.
//!
//! ```
//! use nestdex_eval::quantile::{median, percentile};
//! let x = [4.0, 1.0, 3.0, 2.0, 5.0];
//! assert_eq!(percentile(&x, 95.0)?, 4.8);
//! assert_eq!(median(&x)?, 3.0);
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use crate::error::{Error, Result};

fn check_sample(what: &'static str, values: &[f64]) -> Result<()> {
    if values.is_empty() {
        return Err(Error::Empty(what));
    }
    match values.iter().position(|v| v.is_nan()) {
        None => Ok(()),
        Some(index) => Err(Error::NonFinite {
            what,
            index,
            value: values[index],
        }),
    }
}

/// The `k`-th smallest value of `values`, and the smallest value above it when `k + 1 < len`,
/// reordering `values`. `values` holds no NaN.
fn select_pair(values: &mut [f64], k: usize) -> (f64, Option<f64>) {
    let (_, kth, above) = values.select_nth_unstable_by(k, f64::total_cmp);
    let kth = *kth;
    let next = above.iter().copied().min_by(f64::total_cmp);
    (kth, next)
}

/// `np.percentile(values, q)` with the default linear method, reordering `values` in place
/// (O(n) selection). `q` must lie in `[0, 100]`; `values` must be non-empty and free of NaN.
pub fn percentile_in_place(values: &mut [f64], q: f64) -> Result<f64> {
    check_sample("percentile sample", values)?;
    if !(0.0..=100.0).contains(&q) {
        return Err(Error::InvalidParameter {
            name: "percentile q",
            value: q,
            reason: "must lie in [0, 100]",
        });
    }
    let n = values.len();
    let virtual_index = (n - 1) as f64 * (q / 100.0);
    if virtual_index >= (n - 1) as f64 {
        return Ok(select_pair(values, n - 1).0);
    }
    let i = virtual_index.floor();
    let gamma = virtual_index - i;
    let (a, b) = select_pair(values, i as usize);
    let b = b.unwrap_or(a);
    let diff = b - a;
    Ok(if gamma >= 0.5 {
        b - diff * (1.0 - gamma)
    } else {
        a + diff * gamma
    })
}

/// `np.percentile(values, q)` on a copy of `values` (see [`percentile_in_place`]).
pub fn percentile(values: &[f64], q: f64) -> Result<f64> {
    percentile_in_place(&mut values.to_vec(), q)
}

/// `np.median(values)`, reordering `values` in place. `values` must be non-empty, free of NaN.
pub fn median_in_place(values: &mut [f64]) -> Result<f64> {
    check_sample("median sample", values)?;
    let n = values.len();
    let (a, b) = select_pair(values, (n - 1) / 2);
    Ok(if n % 2 == 1 {
        a
    } else {
        (a + b.unwrap_or(a)) / 2.0
    })
}

/// `np.median(values)` on a copy of `values`.
pub fn median(values: &[f64]) -> Result<f64> {
    median_in_place(&mut values.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_linear_rule() {
        let x = [10.0, 0.0, 30.0, 20.0];
        assert_eq!(percentile(&x, 0.0).unwrap(), 0.0);
        assert_eq!(percentile(&x, 100.0).unwrap(), 30.0);
        assert_eq!(percentile(&x, 50.0).unwrap(), 15.0);
        assert!((percentile(&x, 95.0).unwrap() - 28.5).abs() < 1e-12);
        assert_eq!(percentile(&[7.0], 95.0).unwrap(), 7.0);
        assert_eq!(median(&x).unwrap(), 15.0);
        assert_eq!(median(&[3.0, 1.0, 2.0]).unwrap(), 2.0);
    }

    #[test]
    fn bad_samples_are_rejected() {
        assert_eq!(
            percentile(&[], 50.0).unwrap_err(),
            Error::Empty("percentile sample")
        );
        assert!(matches!(
            percentile(&[1.0, f64::NAN], 50.0).unwrap_err(),
            Error::NonFinite { index: 1, .. }
        ));
        assert!(percentile(&[1.0], 101.0).is_err());
        assert!(percentile(&[1.0], f64::NAN).is_err());
        assert_eq!(median(&[]).unwrap_err(), Error::Empty("median sample"));
    }
}
