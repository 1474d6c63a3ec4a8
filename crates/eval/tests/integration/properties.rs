//! Property tests: invariants that hold for any input.

use nestdex_eval::closing::closing_progress;
use nestdex_eval::effort::effort_rms;
use nestdex_eval::quantile::percentile;
use nestdex_eval::resample::resample;
use nestdex_eval::savgol::SavGol;
use nestdex_eval::stats::{fisher_exact, mann_whitney_u};
use nestdex_eval::success::wilson_interval;
use proptest::prelude::*;

/// Evaluates the `d`-th derivative of `Σ c_k t^k` at `t`.
fn poly_deriv(c: &[f64], d: usize, t: f64) -> f64 {
    c.iter()
        .enumerate()
        .skip(d)
        .map(|(k, ck)| {
            let falling: f64 = (k - d + 1..=k).map(|v| v as f64).product();
            ck * falling * t.powi((k - d) as i32)
        })
        .sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// A polynomial of degree ≤ order is reproduced exactly (up to rounding), and so are its
    /// derivatives, at every sample including the edges.
    #[test]
    fn savgol_is_exact_on_polynomials(
        half in 0usize..12,
        order_frac in 0.0f64..1.0,
        extra in 0usize..30,
        deriv in 0usize..4,
        coeffs in prop::collection::vec(-1.0f64..1.0, 7),
        delta in prop::sample::select(vec![1.0, 0.1, 0.01]),
    ) {
        let window = 2 * half + 1;
        let order = ((order_frac * window as f64) as usize).min(window - 1).min(6);
        let degree = order; // polynomial of degree ≤ order
        let c = &coeffs[..=degree];
        let n = window + extra;
        // Abscissa centred on the signal so its values stay O(1).
        let tc = (n as f64 - 1.0) / 2.0 * delta;
        let span = tc.max(delta);
        let t = |i: usize| (i as f64 * delta - tc) / span;
        let x: Vec<f64> = (0..n).map(|i| poly_deriv(c, 0, t(i))).collect();
        let f = SavGol::new(window, order, deriv, delta).unwrap();
        let y = f.apply_vec(&x).unwrap();
        for (i, yi) in y.iter().enumerate() {
            // d/d(sample time) = (1 / span) d/dt
            let want = if deriv > order { 0.0 } else { poly_deriv(c, deriv, t(i)) / span.powi(deriv as i32) };
            let scale = 1.0 + want.abs() + (1.0 / span).powi(deriv as i32);
            prop_assert!((yi - want).abs() <= 1e-8 * scale,
                "window {window} order {order} deriv {deriv} i {i}: {yi} vs {want}");
        }
    }

    /// Resampled values stay within the range of the input (indeed between the bracketing
    /// samples), the grid starts at t0 and the first value is the first sample.
    #[test]
    fn resample_stays_within_input_range(
        steps in prop::collection::vec(0.001f64..0.05, 1..60),
        values in prop::collection::vec(-10.0f64..10.0, 61),
        rate in 10.0f64..500.0,
    ) {
        let mut times = vec![0.3];
        for s in &steps {
            times.push(times.last().unwrap() + s);
        }
        let q = &values[..times.len()];
        let uni = resample(&times, &[q], rate).unwrap();
        let (lo, hi) = q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
        prop_assert_eq!(uni.t0, times[0]);
        prop_assert_eq!(uni.joints[0][0], q[0]);
        prop_assert!(uni.time(uni.len() - 1) <= times[times.len() - 1] + 1e-9 / rate);
        for v in &uni.joints[0] {
            prop_assert!(*v >= lo && *v <= hi);
        }
    }

    /// Fisher p-values are probabilities and do not depend on which group is called "a", nor on
    /// whether successes or failures are counted.
    #[test]
    fn fisher_p_is_a_symmetric_probability(
        at in 1u64..40, bt in 1u64..40, af in 0.0f64..=1.0, bf in 0.0f64..=1.0,
    ) {
        let a = (af * at as f64).round() as u64;
        let b = (bf * bt as f64).round() as u64;
        let p = fisher_exact(a, at, b, bt).unwrap();
        prop_assert!((0.0..=1.0).contains(&p));
        let swapped = fisher_exact(b, bt, a, at).unwrap();
        prop_assert!((p - swapped).abs() <= 1e-12 * p, "{p} vs {swapped}");
        let failures = fisher_exact(at - a, at, bt - b, bt).unwrap();
        prop_assert!((p - failures).abs() <= 1e-12 * p, "{p} vs {failures}");
    }

    /// U1 + U2 = n1 n2, p is a probability, and swapping the samples swaps U1 and U2.
    #[test]
    fn mann_whitney_invariants(
        x in prop::collection::vec(-5i32..5, 1..25),
        y in prop::collection::vec(-5.0f64..5.0, 1..25),
        integer_y in any::<bool>(),
    ) {
        let x: Vec<f64> = x.into_iter().map(f64::from).collect();
        let y: Vec<f64> = if integer_y { y.iter().map(|v| v.round()).collect() } else { y };
        let r = mann_whitney_u(&x, &y).unwrap();
        let nn = (x.len() * y.len()) as f64;
        prop_assert_eq!(r.u1 + r.u2, nn);
        prop_assert!(r.u1 >= 0.0 && r.u1 <= nn);
        prop_assert!((0.0..=1.0).contains(&r.p));
        let s = mann_whitney_u(&y, &x).unwrap();
        prop_assert_eq!(s.u1, r.u2);
        prop_assert!((s.p - r.p).abs() <= 1e-12 * r.p.max(1e-300));
    }

    /// Percentiles are monotone in q and lie within the sample's range.
    #[test]
    fn percentile_is_monotone_and_bounded(
        x in prop::collection::vec(-100.0f64..100.0, 1..200),
        q1 in 0.0f64..=100.0, q2 in 0.0f64..=100.0,
    ) {
        let (lo, hi) = x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
        let (qa, qb) = (q1.min(q2), q1.max(q2));
        let pa = percentile(&x, qa).unwrap();
        let pb = percentile(&x, qb).unwrap();
        prop_assert!(pa >= lo && pb <= hi);
        prop_assert!(pa <= pb + 1e-12 * (1.0 + pb.abs()));
    }

    /// The effort RMS lies between the smallest and largest |e|, and scales with e.
    #[test]
    fn effort_rms_bounds(e in prop::collection::vec(-50.0f64..50.0, 1..30), k in 0.1f64..10.0) {
        let r = effort_rms(&e).unwrap();
        let lo = e.iter().fold(f64::INFINITY, |m, v| m.min(v.abs()));
        let hi = e.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        prop_assert!(r >= lo * (1.0 - 1e-12) && r <= hi * (1.0 + 1e-12));
        let scaled: Vec<f64> = e.iter().map(|v| v * k).collect();
        prop_assert!((effort_rms(&scaled).unwrap() - k * r).abs() <= 1e-12 * (1.0 + k * r));
    }

    /// λ of q_open + s (q_closed − q_open) + (anything orthogonal) is s.
    #[test]
    fn lambda_recovers_the_closing_fraction(
        open in prop::collection::vec(-1.0f64..1.0, 3),
        dir in prop::collection::vec(0.1f64..1.0, 3),
        s in prop::collection::vec(-0.5f64..1.5, 1..20),
        w in -1.0f64..1.0,
    ) {
        // An orthogonal direction to `dir`: (d1, -d0, 0).
        let ortho = [dir[1], -dir[0], 0.0];
        let closed: Vec<f64> = open.iter().zip(&dir).map(|(o, d)| o + d).collect();
        let cols: Vec<Vec<f64>> = (0..3)
            .map(|j| s.iter().map(|sk| open[j] + sk * dir[j] + w * ortho[j]).collect())
            .collect();
        let lambda = closing_progress(&cols, &open, &closed).unwrap();
        for (l, sk) in lambda.iter().zip(&s) {
            prop_assert!((l - sk).abs() <= 1e-12 * 100.0);
        }
    }

    /// The Wilson interval contains the observed rate and lies in [0, 1] (lower exactly 0 at
    /// k = 0, upper exactly 1 at k = n), mirrors under k ↔ n − k, and narrows as the confidence
    /// level decreases.
    #[test]
    fn wilson_interval_invariants(
        n in prop_oneof![1u64..50, 50u64..100_000, 100_000u64..10_000_000_000],
        kf in 0.0f64..=1.0,
        edge in 0u8..4,
        c1 in 0.001f64..0.999,
        c2 in 0.001f64..0.999,
    ) {
        let k = match edge {
            0 => 0,
            1 => n,
            _ => ((kf * n as f64).round() as u64).min(n),
        };
        let rate = k as f64 / n as f64;
        let (lo, hi) = wilson_interval(k, n, c1).unwrap();
        prop_assert!(0.0 <= lo && lo <= rate && rate <= hi && hi <= 1.0,
            "{k}/{n} at {c1}: [{lo}, {hi}]");
        prop_assert!(lo < hi);
        if k == 0 { prop_assert_eq!(lo, 0.0); } else { prop_assert!(lo > 0.0); }
        if k == n { prop_assert_eq!(hi, 1.0); } else { prop_assert!(hi < 1.0); }
        let (mlo, mhi) = wilson_interval(n - k, n, c1).unwrap();
        prop_assert!((lo - (1.0 - mhi)).abs() <= 1e-15 && (hi - (1.0 - mlo)).abs() <= 1e-15);
        // Narrower at the lower confidence level: nested bounds, strictly smaller width once the
        // two levels differ noticeably.
        let (small, large) = (c1.min(c2), c1.max(c2));
        let (slo, shi) = wilson_interval(k, n, small).unwrap();
        let (llo, lhi) = wilson_interval(k, n, large).unwrap();
        prop_assert!(llo <= slo && shi <= lhi,
            "{k}/{n}: [{slo}, {shi}] at {small} vs [{llo}, {lhi}] at {large}");
        if large - small > 1e-3 {
            prop_assert!(shi - slo < lhi - llo);
        }
    }
}
