//! Property tests of the online ensemblers against a naive reference that keeps every chunk and
//! applies Eq. 2 literally.

use nestdex_core::{ActionChunk, Ensembler};
use nestdex_ensemble::{FirstAction, TemporalEnsembler};
use proptest::prelude::*;

/// Eq. 2 written from the worked example: the command for index t is the exp(−m·i)-weighted mean
/// of C_k[t − k − 1] over every stored chunk made at k with k < t ≤ k + H, i = 0 the oldest.
struct Naive {
    h: usize,
    m: f64,
    chunks: Vec<(usize, Vec<Vec<f64>>)>, // (made at k, rows)
}

impl Naive {
    fn command(&self, t: usize) -> Vec<f64> {
        let mut preds: Vec<&Vec<f64>> = Vec::new();
        for (k, rows) in &self.chunks {
            if *k < t && t <= k + self.h {
                preds.push(&rows[t - k - 1]);
            }
        }
        // `chunks` is in creation order, so preds is oldest first.
        let d = preds[0].len();
        let mut num = vec![0.0; d];
        let mut den = 0.0;
        for (i, p) in preds.iter().enumerate() {
            let w = (-self.m * i as f64).exp();
            den += w;
            for j in 0..d {
                num[j] += w * p[j];
            }
        }
        num.iter().map(|v| v / den).collect()
    }
}

fn to_chunk(rows: &[Vec<f64>]) -> ActionChunk {
    let d = rows[0].len();
    ActionChunk::from_rows(rows.len(), d, rows.concat()).unwrap()
}

/// One step of a run: whether a clear (reversal) precedes it, and the chunk's rows.
type RunStep = (bool, Vec<Vec<f64>>);

/// A random run: H, D, m, and the steps.
fn run_strategy() -> impl Strategy<Value = (usize, usize, f64, Vec<RunStep>)> {
    (1usize..12, 1usize..6, -0.5f64..1.5).prop_flat_map(|(h, d, m)| {
        let step = (
            prop::bool::weighted(0.1),
            prop::collection::vec(prop::collection::vec(-10.0f64..10.0, d), h),
        );
        (
            Just(h),
            Just(d),
            Just(m),
            prop::collection::vec(step, 1..60),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn temporal_matches_literal_eq2((h, d, m, steps) in run_strategy()) {
        let mut online = TemporalEnsembler::new(h, d, m).unwrap();
        // The reference restarts its chunk list at every clear (a reversal), with index 0 at the
        // index where the clear happened.
        let mut naive = Naive { h, m, chunks: Vec::new() };
        let mut k = 0usize; // index the next chunk is made at, counted since the last clear
        let mut out = vec![0.0; d];
        for (clear, rows) in &steps {
            if *clear {
                online.clear();
                naive.chunks.clear();
                k = 0;
            }
            online.add(&to_chunk(rows)).unwrap();
            naive.chunks.push((k, rows.clone()));
            online.next(&mut out).unwrap();
            let want = naive.command(k + 1);
            for j in 0..d {
                prop_assert!((out[j] - want[j]).abs() <= 1e-12 * (1.0 + want[j].abs()),
                    "index {} joint {}: online {} vs literal {}", k + 1, j, out[j], want[j]);
            }
            k += 1;
        }
    }

    #[test]
    fn temporal_coasts_on_old_chunks_like_the_reference(
        (h, d, m, steps) in run_strategy(),
        skips in prop::collection::vec(0usize..3, 60),
    ) {
        // Between adds the executor may step several times without a new chunk (as long as a
        // prediction covers the index); the reference still applies Eq. 2 to what exists.
        let mut online = TemporalEnsembler::new(h, d, m).unwrap();
        let mut naive = Naive { h, m, chunks: Vec::new() };
        let mut t = 0usize; // last executed index
        let mut out = vec![0.0; d];
        for ((_, rows), extra) in steps.iter().zip(skips) {
            online.add(&to_chunk(rows)).unwrap();
            naive.chunks.push((t, rows.clone()));
            for _ in 0..=extra.min(h - 1) {
                online.next(&mut out).unwrap();
                t += 1;
                let want = naive.command(t);
                for j in 0..d {
                    prop_assert!((out[j] - want[j]).abs() <= 1e-12 * (1.0 + want[j].abs()));
                }
            }
        }
    }

    #[test]
    fn first_action_is_row_zero((h, d, _m, steps) in run_strategy()) {
        let mut e = FirstAction::new(h, d).unwrap();
        let mut out = vec![0.0; d];
        for (_, rows) in &steps {
            e.add(&to_chunk(rows)).unwrap();
            e.next(&mut out).unwrap();
            prop_assert_eq!(&out, &rows[0]);
        }
    }

    #[test]
    fn ensembled_command_lies_in_the_hull_of_predictions((h, d, m, steps) in run_strategy()) {
        // A weighted mean with positive weights stays within [min, max] of its inputs per joint.
        let mut online = TemporalEnsembler::new(h, d, m).unwrap();
        let mut naive = Naive { h, m, chunks: Vec::new() };
        let mut out = vec![0.0; d];
        for (k, (_, rows)) in steps.iter().enumerate() {
            online.add(&to_chunk(rows)).unwrap();
            naive.chunks.push((k, rows.clone()));
            online.next(&mut out).unwrap();
            for j in 0..d {
                let vals: Vec<f64> = naive.chunks.iter()
                    .filter(|(c, _)| *c <= k && k < c + h)
                    .map(|(c, r)| r[k - c][j]).collect();
                let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                prop_assert!(out[j] >= lo - 1e-9 && out[j] <= hi + 1e-9);
            }
        }
    }
}
