//! Savitzky–Golay smoothing and derivatives, matching
//! `scipy.signal.savgol_filter(x, window_length, polyorder, deriv=d, delta=dt, mode='interp')`.
//!
//! For every output sample the filter fits, by least squares, a polynomial of order `order` to
//! `window` consecutive samples and evaluates its `deriv`-th derivative (per unit of time, with
//! `delta` seconds between samples):
//!
//! * interior samples (at least `window / 2` from both ends) use the window centred on them;
//! * the first and last `window / 2` samples use the first and last `window` samples, with the
//!   fitted polynomial evaluated at their off-centre positions — scipy's mode `'interp'`.
//!
//! Every weight is computed once in [`SavGol::new`]: a thin QR factorisation (modified
//! Gram–Schmidt, applied twice) of the Vandermonde matrix on the centred abscissa scaled to
//! `[-1, 1]`, which keeps the fit well conditioned. [`SavGol::apply`] is then one dot product
//! per output sample, so filtering many joints reuses the weights.
//!
//! When `deriv > order` the fitted polynomial's derivative is identically zero and so is the
//! output, as in scipy.
//!
//! ```
//! use nestdex_eval::savgol::{SavGol, window_samples};
//! let window = window_samples(0.21, 100.0)?; // 21 samples
//! let dt = 0.01;
//! let x: Vec<f64> = (0..50).map(|i| (i as f64 * dt).powi(3)).collect();
//! let third = SavGol::new(window, 3, 3, dt)?;
//! let mut out = vec![0.0; x.len()];
//! third.apply(&x, &mut out)?;
//! assert!(out.iter().all(|v| (v - 6.0).abs() < 1e-6)); // d³(t³)/dt³ = 6, edges included
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use crate::error::{Error, Result, check_finite, check_positive};

/// The highest derivative order supported.
pub const MAX_DERIV: usize = 3;

/// The longest window [`window_samples`] gives (100 001 samples).
pub const MAX_WINDOW: usize = 100_001;

/// Converts a window length in seconds at `rate_hz` into an odd number of samples.
///
/// The rule: `n = round(seconds · rate_hz)` (to the nearest integer, halves away from zero); if
/// `n` is even, `n + 1`. So 0.21 s, 0.11 s and 0.31 s at 100 Hz give 21, 11 and 31 samples, and
/// 0.2 s gives 21. Both arguments must be finite and positive.
pub fn window_samples(seconds: f64, rate_hz: f64) -> Result<usize> {
    check_positive("window seconds", seconds)?;
    check_positive("rate_hz", rate_hz)?;
    let n = (seconds * rate_hz).round();
    if n >= usize::MAX as f64 / 2.0 {
        return Err(Error::InvalidParameter {
            name: "window seconds",
            value: seconds,
            reason: "window is too long to count in samples",
        });
    }
    let n = n as usize;
    if n > MAX_WINDOW {
        return Err(Error::InvalidParameter {
            name: "window seconds",
            value: seconds,
            reason: "the window would exceed 100 001 samples at this rate",
        });
    }
    Ok(if n.is_multiple_of(2) { n + 1 } else { n })
}

/// A Savitzky–Golay filter with precomputed weights (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct SavGol {
    window: usize,
    order: usize,
    deriv: usize,
    delta: f64,
    /// `weights[e * window + j]`: the weight of window sample `j` for the output at window
    /// position `e`. Row `window / 2` is the interior filter.
    weights: Vec<f64>,
}

impl SavGol {
    /// Precomputes the filter for an odd `window`, `order < window`, `deriv` in `0..=3` and
    /// sample spacing `delta` (finite, > 0).
    ///
    /// Memory is `window²` weights (the off-centre rows serve the edges).
    pub fn new(window: usize, order: usize, deriv: usize, delta: f64) -> Result<Self> {
        if window.is_multiple_of(2) {
            return Err(Error::WindowNotOdd(window));
        }
        if order >= window {
            return Err(Error::OrderTooHigh { order, window });
        }
        if deriv > MAX_DERIV {
            return Err(Error::UnsupportedDerivative(deriv));
        }
        check_positive("delta", delta)?;
        let weights = if deriv > order {
            vec![0.0; window * window]
        } else {
            compute_weights(window, order, deriv, delta)
        };
        Ok(SavGol {
            window,
            order,
            deriv,
            delta,
            weights,
        })
    }

    /// The window length in samples.
    pub fn window(&self) -> usize {
        self.window
    }

    /// The polynomial order.
    pub fn order(&self) -> usize {
        self.order
    }

    /// The derivative order.
    pub fn deriv(&self) -> usize {
        self.deriv
    }

    /// The sample spacing.
    pub fn delta(&self) -> f64 {
        self.delta
    }

    /// The interior weights in correlation order: output `i` is
    /// `Σ_j w[j] · x[i − window/2 + j]` (scipy's `savgol_coeffs(..., use='dot')`).
    pub fn interior_weights(&self) -> &[f64] {
        let h = self.window / 2;
        &self.weights[h * self.window..(h + 1) * self.window]
    }

    /// Filters `x` into `out` (same length). `x` must be finite and at least `window` long.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) -> Result<()> {
        let (w, n) = (self.window, x.len());
        if out.len() != n {
            return Err(Error::len_mismatch(
                "Savitzky-Golay output vs input",
                n,
                out.len(),
            ));
        }
        if n < w {
            return Err(Error::WindowTooLong { window: w, len: n });
        }
        check_finite("Savitzky-Golay input", x)?;
        let h = w / 2;
        let row = |e: usize| &self.weights[e * w..(e + 1) * w];

        let interior = row(h);
        for (o, win) in out[h..n - h].iter_mut().zip(x.windows(w)) {
            *o = dot(interior, win);
        }
        let (head, tail) = (&x[..w], &x[n - w..]);
        for e in 0..h {
            out[e] = dot(row(e), head);
            out[n - w + h + 1 + e] = dot(row(h + 1 + e), tail);
        }
        Ok(())
    }

    /// Filters `x` into a new vector (see [`SavGol::apply`]).
    pub fn apply_vec(&self, x: &[f64]) -> Result<Vec<f64>> {
        let mut out = vec![0.0; x.len()];
        self.apply(x, &mut out)?;
        Ok(out)
    }
}

/// One-shot `scipy.signal.savgol_filter(x, window, order, deriv, delta, mode='interp')`.
pub fn savgol_filter(
    x: &[f64],
    window: usize,
    order: usize,
    deriv: usize,
    delta: f64,
) -> Result<Vec<f64>> {
    SavGol::new(window, order, deriv, delta)?.apply_vec(x)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// All `window × window` weights; see [`SavGol::weights`].
fn compute_weights(window: usize, order: usize, deriv: usize, delta: f64) -> Vec<f64> {
    let w = window;
    let p = order + 1;
    let h = w / 2;
    let scale = h.max(1) as f64;
    let u: Vec<f64> = (0..w).map(|j| (j as f64 - h as f64) / scale).collect();

    // Thin QR of A[j][k] = u_j^k by modified Gram–Schmidt with one re-orthogonalisation pass.
    // q[k] is column k of Q; r is (p × p) upper triangular, row-major.
    let mut q: Vec<Vec<f64>> = Vec::with_capacity(p);
    let mut r = vec![0.0; p * p];
    for k in 0..p {
        let mut v: Vec<f64> = u.iter().map(|&x| x.powi(k as i32)).collect();
        for _ in 0..2 {
            for (l, ql) in q.iter().enumerate() {
                let c = dot(ql, &v);
                r[l * p + k] += c;
                for (vi, qi) in v.iter_mut().zip(ql) {
                    *vi -= c * qi;
                }
            }
        }
        let norm = dot(&v, &v).sqrt();
        r[k * p + k] = norm;
        for vi in &mut v {
            *vi /= norm;
        }
        q.push(v);
    }

    // R⁻¹ (upper triangular): column k of Q is the polynomial φ_k(u) = Σ_i rinv[i][k] u^i.
    let mut rinv = vec![0.0; p * p];
    for c in 0..p {
        rinv[c * p + c] = 1.0 / r[c * p + c];
        for i in (0..c).rev() {
            let s: f64 = (i + 1..=c).map(|l| r[i * p + l] * rinv[l * p + c]).sum();
            rinv[i * p + c] = -s / r[i * p + i];
        }
    }

    // d-th derivative with respect to time: d/dt = 1 / (scale · delta) · d/du.
    let factor = (scale * delta).powi(deriv as i32).recip();
    let falling = |i: usize| -> f64 { (i - deriv + 1..=i).map(|v| v as f64).product() };

    let mut weights = vec![0.0; w * w];
    let mut dphi = vec![0.0; p];
    for e in 0..w {
        let ue = u[e];
        for (k, d) in dphi.iter_mut().enumerate() {
            *d = factor
                * (deriv..=k)
                    .map(|i| rinv[i * p + k] * falling(i) * ue.powi((i - deriv) as i32))
                    .sum::<f64>();
        }
        // The least-squares fit is Q Qᵀ x, so the derivative at position e is Σ_k dφ_k(u_e) (Qᵀx)_k.
        for (j, wj) in weights[e * w..(e + 1) * w].iter_mut().enumerate() {
            *wj = (0..p).map(|k| dphi[k] * q[k][j]).sum();
        }
    }
    weights
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_rule() {
        assert_eq!(window_samples(0.21, 100.0).unwrap(), 21);
        assert_eq!(window_samples(0.11, 100.0).unwrap(), 11);
        assert_eq!(window_samples(0.31, 100.0).unwrap(), 31);
        assert_eq!(window_samples(0.2, 100.0).unwrap(), 21);
        assert_eq!(window_samples(0.004, 100.0).unwrap(), 1);
        assert!(window_samples(0.0, 100.0).is_err());
        assert!(window_samples(0.2, f64::NAN).is_err());
    }

    #[test]
    fn classic_five_point_smoother() {
        // The textbook quadratic 5-point weights (-3, 12, 17, 12, -3) / 35.
        let f = SavGol::new(5, 2, 0, 1.0).unwrap();
        let want = [-3.0, 12.0, 17.0, 12.0, -3.0].map(|v| v / 35.0);
        for (a, b) in f.interior_weights().iter().zip(want) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    #[test]
    fn cubic_third_derivative_is_exact_everywhere() {
        let dt = 0.01;
        let x: Vec<f64> = (0..40).map(|i| (i as f64 * dt).powi(3)).collect();
        for window in [5, 11, 21, 31] {
            let out = savgol_filter(&x, window, 3, 3, dt).unwrap();
            for (i, v) in out.iter().enumerate() {
                assert!((v - 6.0).abs() < 1e-6, "window {window}, i {i}: {v}");
            }
        }
    }

    #[test]
    fn derivative_above_order_is_zero() {
        let x: Vec<f64> = (0..9).map(|i| (i as f64).sin()).collect();
        let out = savgol_filter(&x, 5, 2, 3, 0.1).unwrap();
        assert!(out.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn window_one_is_identity() {
        let x = [1.0, -2.0, 3.5];
        assert_eq!(savgol_filter(&x, 1, 0, 0, 1.0).unwrap(), x);
    }

    #[test]
    fn bad_parameters_name_the_problem() {
        assert_eq!(
            SavGol::new(4, 2, 0, 1.0).unwrap_err(),
            Error::WindowNotOdd(4)
        );
        assert_eq!(
            SavGol::new(0, 0, 0, 1.0).unwrap_err(),
            Error::WindowNotOdd(0)
        );
        assert_eq!(
            SavGol::new(5, 5, 0, 1.0).unwrap_err(),
            Error::OrderTooHigh {
                order: 5,
                window: 5
            }
        );
        assert_eq!(
            SavGol::new(7, 5, 4, 1.0).unwrap_err(),
            Error::UnsupportedDerivative(4)
        );
        assert!(matches!(
            SavGol::new(7, 3, 1, 0.0).unwrap_err(),
            Error::InvalidParameter { name: "delta", .. }
        ));
        let f = SavGol::new(7, 3, 1, 1.0).unwrap();
        assert_eq!(
            f.apply_vec(&[0.0; 6]).unwrap_err(),
            Error::WindowTooLong { window: 7, len: 6 }
        );
        let mut out = [0.0; 3];
        assert!(matches!(
            f.apply(&[0.0; 7], &mut out).unwrap_err(),
            Error::LengthMismatch { .. }
        ));
        let mut x = [0.0; 7];
        x[2] = f64::NAN;
        assert!(matches!(
            f.apply_vec(&x).unwrap_err(),
            Error::NonFinite { index: 2, .. }
        ));
    }
}
