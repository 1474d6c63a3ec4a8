//! Significance tests: Fisher's exact test on two success counts and the Mann–Whitney U test.
//!
//! Both mirror scipy (checked against scipy 1.17.1 in `tests/integration/scipy_reference.rs`):
//!
//! * [`fisher_exact`] is `scipy.stats.fisher_exact(table)` two-sided on the table
//!   `[[a_succ, a_fail], [b_succ, b_fail]]`: the sum of the hypergeometric probabilities of all
//!   tables with the same margins that are no more likely than the observed one. "No more
//!   likely" is `pmf ≤ pmf_observed · (1 + 1e-7)`, compared in log space with every
//!   probability computed from `lgamma`; the relative tolerance absorbs rounding between tables
//!   that are exactly equally likely. (scipy 1.17 uses `1 + 1e-14` on its own probabilities;
//!   the two agree unless two distinct probabilities lie within a relative 1e-7 of each other.)
//! * [`mann_whitney_u`] is `scipy.stats.mannwhitneyu(x, y)` with its defaults
//!   (`use_continuity=True`, `alternative='two-sided'`, `method='auto'`); see
//!   [`MwuMethod::Auto`] for the rule that picks the exact or the asymptotic p-value.
//!
//! ```
//! use nestdex_eval::stats::{fisher_exact, mann_whitney_u};
//! let p = fisher_exact(3, 10, 9, 10)?; // the paper's 3/10 vs 9/10
//! assert!((p - 0.019766611097880).abs() < 1e-12);
//! let r = mann_whitney_u(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0])?;
//! assert_eq!(r.u1, 0.0);
//! assert!((r.p - 0.1).abs() < 1e-12); // exact: 2 · 1 / C(6, 3)
//! # Ok::<(), nestdex_eval::Error>(())
//! ```

use std::ops::{AddAssign, SubAssign};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The relative tolerance of "no more likely than the observed table" in [`fisher_exact`].
pub const FISHER_REL_TOL: f64 = 1e-7;

fn ln_choose(n: u64, k: u64) -> f64 {
    libm::lgamma(n as f64 + 1.0) - libm::lgamma(k as f64 + 1.0) - libm::lgamma((n - k) as f64 + 1.0)
}

/// Two-sided Fisher exact test p-value comparing `a_succ / a_trials` with `b_succ / b_trials`.
///
/// Errors when a group has no trials or more successes than trials. A table whose successes or
/// failures are all zero has p = 1.
pub fn fisher_exact(a_succ: u64, a_trials: u64, b_succ: u64, b_trials: u64) -> Result<f64> {
    for (successes, trials) in [(a_succ, a_trials), (b_succ, b_trials)] {
        if successes > trials {
            return Err(Error::SuccessesExceedTrials { successes, trials });
        }
    }
    if a_trials == 0 {
        return Err(Error::Empty("group a (no trials)"));
    }
    if b_trials == 0 {
        return Err(Error::Empty("group b (no trials)"));
    }
    let (n1, n2) = (a_trials, b_trials);
    let n = a_succ + b_succ;
    let total = n1 + n2;
    let ln_denominator = ln_choose(total, n);
    let ln_pmf = |k: u64| ln_choose(n1, k) + ln_choose(n2, n - k) - ln_denominator;
    let threshold = ln_pmf(a_succ) + FISHER_REL_TOL.ln_1p();
    let (lo, hi) = (n.saturating_sub(n2), n.min(n1));
    // The hypergeometric pmf falls monotonically on both sides of its mode, and a term with
    // ln p < −745.2 is 0 in f64: walking out from the mode and stopping there sums exactly the
    // terms a walk over every table would, at a cost that grows with the spread of the
    // distribution (√counts), not with the counts.
    const LN_UNDERFLOW: f64 = -745.2;
    let mode =
        (((n + 1) as f64 * (n1 + 1) as f64 / (total + 2) as f64).floor() as u64).clamp(lo, hi);
    let mut p = 0.0;
    for k in (lo..=mode).rev() {
        let lp = ln_pmf(k);
        if lp <= threshold {
            p += lp.exp();
        }
        if lp < LN_UNDERFLOW {
            break;
        }
    }
    for k in mode + 1..=hi {
        let lp = ln_pmf(k);
        if lp <= threshold {
            p += lp.exp();
        }
        if lp < LN_UNDERFLOW {
            break;
        }
    }
    Ok(p.min(1.0))
}

/// How [`mann_whitney_u_with`] computes the p-value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum MwuMethod {
    /// scipy's `method='auto'` (scipy 1.17 `_mwu_choose_method`): [`MwuMethod::Asymptotic`]
    /// when both samples have more than 8 values (`n1 > 8 and n2 > 8`); otherwise
    /// [`MwuMethod::Asymptotic`] if the pooled sample has any tie; otherwise
    /// [`MwuMethod::Exact`].
    Auto,
    /// The exact null distribution of U (no tie correction): `p = 2 · SF(max(U1, U2))`, where
    /// the SF is taken as scipy does (via the CDF at `n1 n2 − U` by symmetry), clipped to 1.
    Exact,
    /// The normal approximation with tie correction and continuity correction:
    /// `z = (max(U1, U2) − n1 n2 / 2 − 0.5) / σ`,
    /// `σ = sqrt(n1 n2 / 12 · ((n + 1) − Σ(t³ − t) / (n (n − 1))))`, `p = 2 · Φ(−z)`,
    /// clipped to 1.
    Asymptotic,
}

/// The result of a Mann–Whitney U test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MannWhitney {
    /// U1, the statistic of the first sample: `R1 − n1 (n1 + 1) / 2` with average ranks.
    pub u1: f64,
    /// U2 = n1 n2 − U1.
    pub u2: f64,
    /// The two-sided p-value.
    pub p: f64,
    /// The method that produced `p` ([`MwuMethod::Exact`] or [`MwuMethod::Asymptotic`]).
    pub method: MwuMethod,
    /// Whether the pooled sample had ties.
    pub ties: bool,
}

/// `scipy.stats.mannwhitneyu(x, y)` with the default two-sided test, continuity correction and
/// `method='auto'`. Errors when a sample is empty or holds a NaN (infinities are ranked).
pub fn mann_whitney_u(x: &[f64], y: &[f64]) -> Result<MannWhitney> {
    mann_whitney_u_with(x, y, MwuMethod::Auto)
}

/// [`mann_whitney_u`] with an explicit [`MwuMethod`].
pub fn mann_whitney_u_with(x: &[f64], y: &[f64], method: MwuMethod) -> Result<MannWhitney> {
    for (what, s) in [("Mann-Whitney x", x), ("Mann-Whitney y", y)] {
        if s.is_empty() {
            return Err(Error::Empty(what));
        }
        if let Some(index) = s.iter().position(|v| v.is_nan()) {
            return Err(Error::NonFinite {
                what,
                index,
                value: s[index],
            });
        }
    }
    let (n1, n2) = (x.len(), y.len());
    let n = n1 + n2;

    // Average ranks (1-based) of the pooled sample; tie group sizes feed the tie term.
    let mut pooled: Vec<(f64, bool)> = x
        .iter()
        .map(|&v| (v + 0.0, true))
        .chain(y.iter().map(|&v| (v + 0.0, false)))
        .collect();
    pooled.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let mut r1 = 0.0;
    let mut tie_term = 0.0;
    let mut ties = false;
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && pooled[j].0 == pooled[i].0 {
            j += 1;
        }
        let t = (j - i) as f64;
        if j - i > 1 {
            ties = true;
            tie_term += t * t * t - t;
        }
        let rank = (i + j + 1) as f64 / 2.0;
        r1 += rank * pooled[i..j].iter().filter(|p| p.1).count() as f64;
        i = j;
    }
    let u1 = r1 - (n1 * (n1 + 1)) as f64 / 2.0;
    let u2 = (n1 * n2) as f64 - u1;
    let u = u1.max(u2);

    let method = match method {
        MwuMethod::Auto if (n1 > 8 && n2 > 8) || ties => MwuMethod::Asymptotic,
        MwuMethod::Auto => MwuMethod::Exact,
        m => m,
    };
    let p = match method {
        MwuMethod::Exact => 2.0 * mwu_exact_sf(u as u64, n1.min(n2), n1.max(n2)),
        _ => {
            let mu = (n1 * n2) as f64 / 2.0;
            let nf = n as f64;
            let s = ((n1 * n2) as f64 / 12.0 * ((nf + 1.0) - tie_term / (nf * (nf - 1.0)))).sqrt();
            let z = (u - mu - 0.5) / s;
            2.0 * ndtr(-z)
        }
    };
    Ok(MannWhitney {
        u1,
        u2,
        p: p.clamp(0.0, 1.0),
        method,
        ties,
    })
}

/// The standard normal CDF, computed as cephes' `ndtr` (which scipy uses).
fn ndtr(a: f64) -> f64 {
    if a.is_nan() {
        return f64::NAN;
    }
    let x = a * std::f64::consts::FRAC_1_SQRT_2;
    let z = x.abs();
    if z < std::f64::consts::FRAC_1_SQRT_2 {
        0.5 + 0.5 * libm::erf(x)
    } else {
        let y = 0.5 * libm::erfc(z);
        if x > 0.0 { 1.0 - y } else { y }
    }
}

/// The standard normal quantile `Φ⁻¹(p)` for `p` in `(0, 1)` (NaN outside), as scipy's
/// `ndtri` to within a few ulp: at most 3.3 ulp (7.2e-16 relative) over 8500 points from 1e-300
/// to 1 − 1e-16, checked against scipy 1.17.1.
///
/// Acklam's rational approximation (relative error 1.15e-9) refined by one Halley step on
/// `Φ(x) − p`, computed from `erf` near the centre and `erfc` in the tail so that it keeps its
/// relative accuracy. `p > 0.5` goes through `−Φ⁻¹(1 − p)`, where `1 − p` is exact, so the
/// quantile is antisymmetric about `p = 0.5` (`Φ⁻¹(0.5) = 0` exactly).
pub(crate) fn ndtri(p: f64) -> f64 {
    if p.is_nan() || p <= 0.0 || p >= 1.0 {
        return f64::NAN;
    }
    if p > 0.5 {
        return -ndtri_lower(1.0 - p);
    }
    ndtri_lower(p)
}

/// [`ndtri`] for `p` in `(0, 0.5]`; the result is `≤ 0`.
fn ndtri_lower(p: f64) -> f64 {
    // Acklam's coefficients: central region and lower tail.
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.02425;
    if p == 0.5 {
        return 0.0;
    }
    let x = if p < P_LOW {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    // One Halley step: u = (Φ(x) − p) / φ(x). The residual keeps its relative accuracy: near
    // the centre as ½ erf(x/√2) − (p − ½), with p − ½ exact, and in the tail from erfc. In the
    // far tail (p ≲ 1e-306) exp(x²/2) overflows; keep Acklam's value there.
    let residual = if p >= 0.25 {
        0.5 * libm::erf(x * std::f64::consts::FRAC_1_SQRT_2) - (p - 0.5)
    } else {
        0.5 * libm::erfc(-x * std::f64::consts::FRAC_1_SQRT_2) - p
    };
    let u = residual * (2.0 * std::f64::consts::PI).sqrt() * (0.5 * x * x).exp();
    if u.is_finite() {
        x - u / (1.0 + 0.5 * x * u)
    } else {
        x
    }
}

/// `P(U ≥ k)` under the null for sample sizes `m ≤ n`, computed as scipy's `_MWU.sf`:
/// `CDF(m n − k)` when `k ≥ m n − k`, else `1 − CDF(k) + PMF(k)`.
fn mwu_exact_sf(k: u64, m: usize, n: usize) -> f64 {
    let mn = (m * n) as u64;
    let kc = mn.saturating_sub(k);
    if k < kc {
        let pmf = u_pmf(k as usize, m, n);
        let cdf: f64 = pmf.iter().sum();
        1.0 - cdf + pmf[k as usize]
    } else {
        u_pmf(kc as usize, m, n).iter().sum()
    }
}

/// The null PMF of U for sample sizes `m ≤ n`, for `U = 0..=maxu`.
///
/// The frequencies are the coefficients of the Gaussian binomial `[m + n choose m]_q =
/// Π_{i=1..m} (1 − q^{n+i}) / (1 − q^i)`, built factor by factor (multiply, then divide by
/// `1 − q^i` as a strided prefix sum) truncated at degree `maxu`. Every intermediate is bounded
/// by `C(m + n, m)`, so the counts are exact in `i128` whenever that binomial fits; otherwise
/// they are accumulated in `f64`.
fn u_pmf(maxu: usize, m: usize, n: usize) -> Vec<f64> {
    match binomial_u128(m + n, m).filter(|&t| t <= i128::MAX as u128) {
        Some(total) => {
            let total = total as f64;
            gauss_binomial::<i128>(maxu, m, n)
                .into_iter()
                .map(|c| c as f64 / total)
                .collect()
        }
        None => {
            let ln_total = libm::lgamma((m + n) as f64 + 1.0)
                - libm::lgamma(m as f64 + 1.0)
                - libm::lgamma(n as f64 + 1.0);
            let total = ln_total.exp();
            gauss_binomial::<f64>(maxu, m, n)
                .into_iter()
                .map(|c| c / total)
                .collect()
        }
    }
}

fn binomial_u128(n: usize, k: usize) -> Option<u128> {
    let mut c: u128 = 1;
    for i in 1..=k as u128 {
        c = c.checked_mul(n as u128 - k as u128 + i)? / i;
    }
    Some(c)
}

fn gauss_binomial<T>(maxu: usize, m: usize, n: usize) -> Vec<T>
where
    T: Copy + Default + AddAssign + SubAssign + From<u8>,
{
    let mut c = vec![T::default(); maxu + 1];
    c[0] = T::from(1);
    for i in 1..=m {
        let shift = n + i;
        for d in (shift..=maxu).rev() {
            let v = c[d - shift];
            c[d] -= v;
        }
        for d in i..=maxu {
            let v = c[d - i];
            c[d] += v;
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two-sided p as a sum over every table (the definition).
    fn fisher_every_table(a: u64, at: u64, b: u64, bt: u64) -> f64 {
        let n = a + b;
        let den = ln_choose(at + bt, n);
        let lp = |k: u64| ln_choose(at, k) + ln_choose(bt, n - k) - den;
        let thr = lp(a) + FISHER_REL_TOL.ln_1p();
        (n.saturating_sub(bt)..=n.min(at))
            .map(lp)
            .filter(|&l| l <= thr)
            .map(f64::exp)
            .sum::<f64>()
            .min(1.0)
    }

    #[test]
    fn fisher_from_the_mode_equals_the_sum_over_every_table() {
        let mut worst = 0f64;
        for (a, at, b, bt) in [
            (3, 10, 1, 10),
            (0, 20, 20, 20),
            (7, 20, 13, 20),
            (450, 1000, 520, 1000),
            (2, 5000, 30, 7000),
            (1, 1, 0, 1),
            (4000, 9000, 100, 9000),
        ] {
            let fast = fisher_exact(a, at, b, bt).unwrap();
            let slow = fisher_every_table(a, at, b, bt);
            worst = worst.max((fast - slow).abs() / slow.max(1e-300));
        }
        assert!(worst < 1e-12, "{worst}");
        // Counts of 10⁹ (cost ∝ √counts) finish at once. Equal rates give p ≈ 1 (to 10⁻³:
        // ln C(2·10⁹, k) through lgamma carries ~10⁻⁵ absolute error per term at this size).
        let t = std::time::Instant::now();
        let p = fisher_exact(1_000_000_000, 2_000_000_000, 1_000_000_000, 2_000_000_000).unwrap();
        assert!(t.elapsed().as_secs_f64() < 5.0);
        assert!(p > 0.999, "{p}");
        let p = fisher_exact(1_000_000_000, 2_000_000_000, 1_000_100_000, 2_000_000_000).unwrap();
        assert!(p > 0.0 && p < 0.01, "{p}");
    }

    #[test]
    fn ndtri_matches_scipy() {
        // scipy.special.ndtri (scipy 1.17.1).
        let reference = [
            (1e-300, -37.0470962993612),
            (1e-100, -21.273453560965322),
            (1e-20, -9.262340089798409),
            (5e-17, -8.304785425194112),
            (1e-10, -6.361340902404056),
            (0.0005, -3.2905267314918945),
            (0.005, -2.575829303548901),
            (0.02425, -1.972961051311885),
            (0.025, -1.9599639845400545),
            (0.05, -1.6448536269514729),
            (0.1, -1.2815515655446004),
            (0.3, -0.5244005127080409),
            (0.49, -0.02506890825871106),
            (0.75, 0.6744897501960817),
            (0.975, 1.959963984540054),
            (0.999, 3.090232306167813),
        ];
        for (p, want) in reference {
            let got = ndtri(p);
            assert!(
                (got - want).abs() <= 1e-15 * want.abs(),
                "ndtri({p}) = {got}, scipy {want}"
            );
        }
        assert_eq!(ndtri(0.5), 0.0);
        assert_eq!(ndtri(0.8), -ndtri(1.0 - 0.8));
        for p in [0.0, 1.0, -0.1, 1.5, f64::NAN] {
            assert!(ndtri(p).is_nan(), "ndtri({p})");
        }
        // Round trip through the CDF.
        for i in 1..1000 {
            let p = f64::from(i) / 1000.0;
            assert!((ndtr(ndtri(p)) - p).abs() <= 1e-14 * p, "p = {p}");
        }
    }

    #[test]
    fn fisher_paper_numbers() {
        let p = fisher_exact(3, 10, 9, 10).unwrap();
        assert!((p - 0.019766611097880443).abs() < 1e-13, "{p}");
        // Symmetric tables: the observed table is the most likely one.
        assert_eq!(fisher_exact(5, 10, 5, 10).unwrap(), 1.0);
        assert_eq!(fisher_exact(0, 10, 0, 10).unwrap(), 1.0);
        assert_eq!(fisher_exact(10, 10, 10, 10).unwrap(), 1.0);
    }

    #[test]
    fn fisher_errors() {
        assert_eq!(
            fisher_exact(11, 10, 0, 10).unwrap_err(),
            Error::SuccessesExceedTrials {
                successes: 11,
                trials: 10
            }
        );
        assert!(matches!(
            fisher_exact(0, 0, 1, 2).unwrap_err(),
            Error::Empty(_)
        ));
    }

    #[test]
    fn u_distribution_counts() {
        // m = 2, n = 2: U ∈ {0, 1, 2, 2, 3, 4} → counts 1, 1, 2, 1, 1 over C(4, 2) = 6.
        let c = gauss_binomial::<i128>(4, 2, 2);
        assert_eq!(c, vec![1, 1, 2, 1, 1]);
        let f = gauss_binomial::<f64>(4, 2, 2);
        assert_eq!(f, vec![1.0, 1.0, 2.0, 1.0, 1.0]);
        assert_eq!(binomial_u128(6, 3), Some(20));
    }

    #[test]
    fn mann_whitney_small_exact() {
        let r = mann_whitney_u(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]).unwrap();
        assert_eq!(
            (r.u1, r.u2, r.method, r.ties),
            (0.0, 9.0, MwuMethod::Exact, false)
        );
        assert!((r.p - 0.1).abs() < 1e-15);
        let r = mann_whitney_u(&[1.0, 2.0, 2.0], &[4.0, 5.0, 6.0]).unwrap();
        assert_eq!((r.method, r.ties), (MwuMethod::Asymptotic, true));
    }

    #[test]
    fn mann_whitney_errors() {
        assert!(matches!(
            mann_whitney_u(&[], &[1.0]).unwrap_err(),
            Error::Empty(_)
        ));
        assert!(matches!(
            mann_whitney_u(&[1.0], &[f64::NAN]).unwrap_err(),
            Error::NonFinite { index: 0, .. }
        ));
        // Everything tied: σ = 0, z = −∞, p clipped to 1.
        let r = mann_whitney_u(&[1.0, 1.0], &[1.0, 1.0]).unwrap();
        assert_eq!((r.u1, r.p), (2.0, 1.0));
    }
}
