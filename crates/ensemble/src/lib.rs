//! # nestdex-ensemble
//!
//! ACT temporal ensembling (NestDex Eq. 2) and the "first action of each chunk" baseline, both
//! implementing [`nestdex_core::Ensembler`].
//!
//! ## The rule
//!
//! The policy is queried every control step, so several chunks predict the same execution index
//! t. Let 𝒫_t hold those predictions ordered **oldest first**. The executed action is
//!
//! ```text
//!            Σ_i w_i · 𝒫_t[i]
//! a_t^exec = ----------------,     w_i = exp(−m · i),   i = 0 the oldest prediction.
//!               Σ_i w_i
//! ```
//!
//! With m > 0 the oldest prediction weighs most; a smaller m gives relatively more weight to
//! predictions made from recent observations; m < 0 favours the newest. ACT's default, and the
//! default here ([`DEFAULT_M`]), is m = 0.01.
//!
//! ## Index convention
//!
//! A chunk made at index k predicts k + 1 … k + H (Eq. 1). After [`Ensembler::add`] of the chunk
//! made at k, [`Ensembler::next`] writes the command for k + 1. Worked example, H = 3, chunks C0,
//! C1, C2 made at k = 0, 1, 2: the command for index 3 is
//! (w0·C0\[2\] + w1·C1\[1\] + w2·C2\[0\]) / (w0 + w1 + w2).
//!
//! ## Online == offline
//!
//! [`TemporalEnsembler`] keeps, for each of the next H indices, the running weighted mean and the
//! number of predictions so far, and folds a new prediction in with
//! `mean ← mean + w_n · (x − mean) / (w_0 + … + w_n)`. That equals the literal Eq. 2 mean:
//!
//! ```
//! use nestdex_core::{ActionChunk, Ensembler};
//! use nestdex_ensemble::TemporalEnsembler;
//!
//! let (h, m) = (3, 0.5);
//! let chunks = [[1.0, 2.0, 3.0], [10.0, 20.0, 30.0], [100.0, 200.0, 300.0]];
//! let mut ens = TemporalEnsembler::new(h, 1, m)?;
//! let mut cmd = [0.0];
//! for c in &chunks {
//!     ens.add(&ActionChunk::from_rows(h, 1, c.to_vec())?)?;
//!     ens.next(&mut cmd)?;
//! }
//! // Index 3 has three predictions: C0[2] (oldest), C1[1], C2[0].
//! let w = |i: f64| (-m * i).exp();
//! let offline = (w(0.0) * 3.0 + w(1.0) * 20.0 + w(2.0) * 100.0) / (w(0.0) + w(1.0) + w(2.0));
//! assert!((cmd[0] - offline).abs() < 1e-12);
//! # Ok::<(), nestdex_core::Error>(())
//! ```
//!
//! Both ensemblers preallocate their buffers in `new`; `add`, `next` and `clear` never allocate.

use nestdex_core::{ActionChunk, Ensembler, Error, Result, check_finite, check_len};
use serde::{Deserialize, Serialize};

/// ACT's default ensembling coefficient m.
pub const DEFAULT_M: f64 = 0.01;

/// ACT temporal ensembling (Eq. 2), online over a ring buffer of the next H indices.
#[derive(Clone, Debug)]
pub struct TemporalEnsembler {
    horizon: usize,
    dim: usize,
    m: f64,
    /// w_n = exp(−m·n), n = 0 … H − 1.
    weights: Vec<f64>,
    /// w_n / (w_0 + … + w_n): the gain that folds the n-th prediction into the running mean.
    gains: Vec<f64>,
    /// Running weighted means, H rows of `dim`, ring-indexed from `head`.
    means: Vec<f64>,
    /// Where `add` writes the folded means (swapped with `means` once the chunk is known good,
    /// so a refused chunk leaves the state as it was without a separate checking pass).
    scratch: Vec<f64>,
    /// Number of predictions folded into each row.
    counts: Vec<usize>,
    /// Ring slot of the next index to execute.
    head: usize,
    /// Number of rows from `head` that hold at least one prediction.
    covered: usize,
    /// Whether this CPU has AVX2 and FMA (the folding loop then uses them).
    fma: bool,
}

impl TemporalEnsembler {
    /// An ensembler for chunks of `horizon` × `dim` with coefficient `m` (any finite value).
    pub fn new(horizon: usize, dim: usize, m: f64) -> Result<Self> {
        if horizon == 0 || dim == 0 {
            return Err(Error::Config(format!(
                "temporal ensembler needs horizon ≥ 1 and dim ≥ 1 (got {horizon} and {dim})"
            )));
        }
        if !m.is_finite() {
            return Err(Error::Config(format!(
                "temporal ensembling coefficient m must be finite (got {m})"
            )));
        }
        let weights: Vec<f64> = (0..horizon).map(|n| (-m * n as f64).exp()).collect();
        if weights.iter().any(|w| !w.is_finite() || *w == 0.0) {
            return Err(Error::Config(format!(
                "temporal ensembling coefficient m = {m} over-/underflows the weights for horizon {horizon}"
            )));
        }
        let mut gains = Vec::with_capacity(horizon);
        let mut sum = 0.0;
        for w in &weights {
            sum += w;
            gains.push(w / sum);
        }
        Ok(TemporalEnsembler {
            horizon,
            dim,
            m,
            weights,
            gains,
            means: vec![0.0; horizon * dim],
            scratch: vec![0.0; horizon * dim],
            counts: vec![0; horizon],
            head: 0,
            covered: 0,
            fma: has_fma(),
        })
    }

    /// Chunk horizon H.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The coefficient m.
    pub fn m(&self) -> f64 {
        self.m
    }

    /// The weight w_i = exp(−m·i) of the i-th oldest prediction (i < H).
    pub fn weight(&self, i: usize) -> f64 {
        self.weights[i]
    }

    /// Number of predictions stored for the next index.
    pub fn predictions_for_next(&self) -> usize {
        if self.covered == 0 {
            0
        } else {
            self.counts[self.head]
        }
    }
}

impl Ensembler for TemporalEnsembler {
    fn dim(&self) -> usize {
        self.dim
    }

    fn add(&mut self, chunk: &ActionChunk) -> Result<()> {
        if chunk.horizon() != self.horizon || chunk.dim() != self.dim {
            // The shape error `validate` words.
            return chunk.validate(self.horizon, self.dim);
        }
        // Every stored row gets one more prediction; reject before changing anything if a row
        // already holds H (only possible when `add` is called repeatedly without `next`).
        if self.counts[self.head] >= self.horizon {
            return Err(Error::State(format!(
                "temporal ensembler: more than H = {} predictions for one index (add() called without next())",
                self.horizon
            )));
        }
        let d = self.dim;
        // Chunk row j goes to ring slot (head + j) mod H: two contiguous runs, no modulo inside.
        // The fold reads the means and writes `scratch`, checking every value on the way.
        let split = self.horizon - self.head;
        let (rows_tail, rows_wrap) = chunk.as_slice().split_at(split * d);
        let mut bad = 0u64;
        for (slot0, rows) in [(self.head, rows_tail), (0, rows_wrap)] {
            let span = slot0 * d..slot0 * d + rows.len();
            let n_rows = rows.len() / d;
            bad |= fold_rows(
                Fold {
                    means: &self.means[span.clone()],
                    out: &mut self.scratch[span],
                    counts: &self.counts[slot0..slot0 + n_rows],
                    rows,
                    gains: &self.gains,
                    d,
                },
                self.fma,
            );
        }
        if bad != 0 {
            // A value of the chunk (or a mean it would give) is not finite: name it; the
            // state is untouched.
            check_finite("action chunk", chunk.as_slice())?;
            check_finite("temporally ensembled mean", &self.scratch)?;
        }
        std::mem::swap(&mut self.means, &mut self.scratch);
        self.counts.iter_mut().for_each(|c| *c += 1);
        self.covered = self.horizon;
        Ok(())
    }

    fn next(&mut self, out: &mut [f64]) -> Result<()> {
        check_len("ensembled command output", out, self.dim)?;
        if self.covered == 0 {
            return Err(Error::State(
                "temporal ensembler: no prediction covers the next index".into(),
            ));
        }
        let d = self.dim;
        out.copy_from_slice(&self.means[self.head * d..(self.head + 1) * d]);
        self.counts[self.head] = 0;
        self.head = (self.head + 1) % self.horizon;
        self.covered -= 1;
        Ok(())
    }

    fn clear(&mut self) {
        self.counts.iter_mut().for_each(|c| *c = 0);
        self.head = 0;
        self.covered = 0;
    }

    fn is_empty(&self) -> bool {
        self.covered == 0
    }
}

/// Whether the CPU has AVX2 and FMA.
fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One run of rows to fold: the means before, where the folded means go, each row's count of
/// predictions so far, the chunk's rows, the gains and the row width.
struct Fold<'a> {
    means: &'a [f64],
    out: &'a mut [f64],
    counts: &'a [usize],
    rows: &'a [f64],
    gains: &'a [f64],
    d: usize,
}

/// Folds chunk rows into the running means (`out` = the new means): a row's first prediction
/// is copied, the n-th moves the mean by `gains[n]` of its difference. Returns 0 when every
/// new mean is finite ([`nonfinite_bits`] OR-ed: one pass checks and folds; a non-finite chunk
/// value always gives a non-finite mean, as the means before are finite). With `fma` (the CPU
/// has AVX2 and FMA, checked by the caller) [`fold_rows_fma`] does it four values per
/// instruction, the fold as one fused multiply-add (one rounding instead of two); otherwise
/// the portable loop.
fn fold_rows(f: Fold<'_>, fma: bool) -> u64 {
    #[cfg(target_arch = "x86_64")]
    if fma {
        #[allow(unsafe_code)]
        // SAFETY: `fma` is true only when `has_fma` detected AVX2 and FMA on this CPU, the
        // target features `fold_rows_fma` is compiled for.
        return unsafe { fold_rows_fma(f) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = fma;
    fold_rows_portable(f)
}

/// The portable loop of [`fold_rows`].
fn fold_rows_portable(f: Fold<'_>) -> u64 {
    let d = f.d;
    let mut bad = 0u64;
    for (((out, mean), x), &n) in f
        .out
        .chunks_exact_mut(d)
        .zip(f.means.chunks_exact(d))
        .zip(f.rows.chunks_exact(d))
        .zip(f.counts)
    {
        if n == 0 {
            for (o, &v) in out.iter_mut().zip(x) {
                *o = v;
                bad |= nonfinite_bits(v);
            }
        } else {
            let g = f.gains[n];
            for ((o, &m), &v) in out.iter_mut().zip(mean).zip(x) {
                let r = m + g * (v - m);
                *o = r;
                bad |= nonfinite_bits(r);
            }
        }
    }
    bad
}

/// 0 (the bits of +0.0) for a finite `x`, a NaN's bits otherwise: OR-ed over many values, 0
/// says every one is finite.
#[inline(always)]
#[allow(clippy::eq_op)] // x − x is the point: +0 for a finite x, NaN for ±∞ and NaN
fn nonfinite_bits(x: f64) -> u64 {
    (x - x).to_bits()
}

/// [`fold_rows`] with AVX2 and FMA: four values per instruction, the check in a vector
/// register (LLVM does not keep an OR-reduction of float bits in one by itself).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fold_rows_fma(f: Fold<'_>) -> u64 {
    use std::arch::x86_64::{
        _mm256_castpd_si256, _mm256_fmadd_pd, _mm256_or_pd, _mm256_set1_pd, _mm256_setzero_pd,
        _mm256_sub_pd, _mm256_testz_si256,
    };
    let d = f.d;
    let mut acc = _mm256_setzero_pd();
    let mut bad = 0u64;
    for (((out, mean), x), &n) in f
        .out
        .chunks_exact_mut(d)
        .zip(f.means.chunks_exact(d))
        .zip(f.rows.chunks_exact(d))
        .zip(f.counts)
    {
        let (o4, o_rest) = out.as_chunks_mut::<4>();
        let (m4, m_rest) = mean.as_chunks::<4>();
        let (x4, x_rest) = x.as_chunks::<4>();
        if n == 0 {
            for (o, v) in o4.iter_mut().zip(x4) {
                let v = load(v);
                store(o, v);
                acc = _mm256_or_pd(acc, _mm256_sub_pd(v, v));
            }
            for (o, &v) in o_rest.iter_mut().zip(x_rest) {
                *o = v;
                bad |= nonfinite_bits(v);
            }
        } else {
            let g = f.gains[n];
            let gv = _mm256_set1_pd(g);
            for ((o, m), v) in o4.iter_mut().zip(m4).zip(x4) {
                let (m, v) = (load(m), load(v));
                let r = _mm256_fmadd_pd(gv, _mm256_sub_pd(v, m), m);
                store(o, r);
                acc = _mm256_or_pd(acc, _mm256_sub_pd(r, r));
            }
            for ((o, &m), &v) in o_rest.iter_mut().zip(m_rest).zip(x_rest) {
                let r = g.mul_add(v - m, m);
                *o = r;
                bad |= nonfinite_bits(r);
            }
        }
    }
    let acc = _mm256_castpd_si256(acc);
    bad | u64::from(_mm256_testz_si256(acc, acc) == 0)
}

/// Four values from an array (an unaligned AVX load).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn load(a: &[f64; 4]) -> std::arch::x86_64::__m256d {
    #[allow(unsafe_code)]
    // SAFETY: `a` is four readable f64; the load has no alignment requirement.
    unsafe {
        std::arch::x86_64::_mm256_loadu_pd(a.as_ptr())
    }
}

/// Four values into an array (an unaligned AVX store).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn store(a: &mut [f64; 4], v: std::arch::x86_64::__m256d) {
    #[allow(unsafe_code)]
    // SAFETY: `a` is four writable f64; the store has no alignment requirement.
    unsafe {
        std::arch::x86_64::_mm256_storeu_pd(a.as_mut_ptr(), v)
    }
}

/// The "closed loop, no ensemble" baseline: each `next` after an `add` executes row 0 of the
/// newest chunk; further `next` calls without an `add` continue along that chunk (open loop).
#[derive(Clone, Debug)]
pub struct FirstAction {
    horizon: usize,
    dim: usize,
    chunk: Vec<f64>,
    /// Row of the stored chunk that `next` returns; `horizon` when exhausted or empty.
    pos: usize,
}

impl FirstAction {
    /// A first-action executor for chunks of `horizon` × `dim`.
    pub fn new(horizon: usize, dim: usize) -> Result<Self> {
        if horizon == 0 || dim == 0 {
            return Err(Error::Config(format!(
                "first-action executor needs horizon ≥ 1 and dim ≥ 1 (got {horizon} and {dim})"
            )));
        }
        Ok(FirstAction {
            horizon,
            dim,
            chunk: vec![0.0; horizon * dim],
            pos: horizon,
        })
    }
}

impl Ensembler for FirstAction {
    fn dim(&self) -> usize {
        self.dim
    }

    fn add(&mut self, chunk: &ActionChunk) -> Result<()> {
        chunk.validate(self.horizon, self.dim)?;
        self.chunk.copy_from_slice(chunk.as_slice());
        self.pos = 0;
        Ok(())
    }

    fn next(&mut self, out: &mut [f64]) -> Result<()> {
        check_len("first-action command output", out, self.dim)?;
        if self.pos >= self.horizon {
            return Err(Error::State(
                "first-action executor: no prediction covers the next index".into(),
            ));
        }
        let d = self.dim;
        out.copy_from_slice(&self.chunk[self.pos * d..(self.pos + 1) * d]);
        self.pos += 1;
        Ok(())
    }

    fn clear(&mut self) {
        self.pos = self.horizon;
    }

    fn is_empty(&self) -> bool {
        self.pos >= self.horizon
    }
}

/// How overlapping chunks become commands: a serde-friendly choice between the two ensemblers.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EnsembleMode {
    /// Temporal ensembling with coefficient `m` (Eq. 2).
    Temporal {
        /// The coefficient m.
        m: f64,
    },
    /// Execute the first action of each new chunk.
    FirstAction,
}

impl Default for EnsembleMode {
    fn default() -> Self {
        EnsembleMode::Temporal { m: DEFAULT_M }
    }
}

impl EnsembleMode {
    /// Builds the ensembler this mode names.
    pub fn build(self, horizon: usize, dim: usize) -> Result<AnyEnsembler> {
        Ok(match self {
            EnsembleMode::Temporal { m } => {
                AnyEnsembler::Temporal(TemporalEnsembler::new(horizon, dim, m)?)
            }
            EnsembleMode::FirstAction => AnyEnsembler::FirstAction(FirstAction::new(horizon, dim)?),
        })
    }
}

/// Either ensembler, chosen at run time without boxing.
#[derive(Clone, Debug)]
pub enum AnyEnsembler {
    /// Temporal ensembling.
    Temporal(TemporalEnsembler),
    /// First action of each chunk.
    FirstAction(FirstAction),
}

impl Ensembler for AnyEnsembler {
    fn dim(&self) -> usize {
        match self {
            AnyEnsembler::Temporal(e) => e.dim(),
            AnyEnsembler::FirstAction(e) => e.dim(),
        }
    }
    fn add(&mut self, chunk: &ActionChunk) -> Result<()> {
        match self {
            AnyEnsembler::Temporal(e) => e.add(chunk),
            AnyEnsembler::FirstAction(e) => e.add(chunk),
        }
    }
    fn next(&mut self, out: &mut [f64]) -> Result<()> {
        match self {
            AnyEnsembler::Temporal(e) => e.next(out),
            AnyEnsembler::FirstAction(e) => e.next(out),
        }
    }
    fn clear(&mut self) {
        match self {
            AnyEnsembler::Temporal(e) => e.clear(),
            AnyEnsembler::FirstAction(e) => e.clear(),
        }
    }
    fn is_empty(&self) -> bool {
        match self {
            AnyEnsembler::Temporal(e) => e.is_empty(),
            AnyEnsembler::FirstAction(e) => e.is_empty(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(h: usize, d: usize, f: impl Fn(usize, usize) -> f64) -> ActionChunk {
        let mut c = ActionChunk::zeros(h, d);
        for i in 0..h {
            for j in 0..d {
                c.row_mut(i)[j] = f(i, j);
            }
        }
        c
    }

    /// The AVX2/FMA loop and the portable one fold the same values (to rounding), and both copy
    /// a row's first prediction exactly.
    #[test]
    fn both_folding_loops_agree() {
        let (h, d) = (7, 5);
        let gains: Vec<f64> = (0..h).map(|n| 1.0 / (n as f64 + 1.5)).collect();
        let rows: Vec<f64> = (0..h * d).map(|i| (i as f64 * 0.37).sin() * 3.0).collect();
        let start: Vec<f64> = (0..h * d).map(|i| (i as f64 * 0.11).cos()).collect();
        let counts0: Vec<usize> = (0..h).map(|r| r % 4).collect();
        let run = |fma: bool, rows: &[f64]| {
            let mut out = vec![0.0; h * d];
            let f = Fold {
                means: &start,
                out: &mut out,
                counts: &counts0,
                rows,
                gains: &gains,
                d,
            };
            let bad = fold_rows(f, fma);
            (out, bad)
        };
        let (a, bad_a) = run(false, &rows);
        let (b, bad_b) = run(has_fma(), &rows);
        assert_eq!((bad_a, bad_b), (0, 0));
        // One non-finite value anywhere, in a copied row or a folded one, is reported by both.
        for (i, x) in [
            (0, f64::NAN),
            (2 * d + 3, f64::INFINITY),
            (h * d - 1, f64::NEG_INFINITY),
        ] {
            let mut r = rows.clone();
            r[i] = x;
            assert_ne!(run(false, &r).1, 0, "{i}");
            assert_ne!(run(has_fma(), &r).1, 0, "{i}");
        }
        for (r, count) in counts0.iter().enumerate() {
            for j in 0..d {
                let i = r * d + j;
                let want = if *count == 0 {
                    rows[i]
                } else {
                    start[i] + gains[*count] * (rows[i] - start[i])
                };
                assert!((a[i] - want).abs() < 1e-12 && (b[i] - want).abs() < 1e-12);
                if *count == 0 {
                    assert_eq!(b[i], rows[i]);
                }
            }
        }
    }

    #[test]
    fn worked_example_h3() {
        let m = 0.3;
        let mut e = TemporalEnsembler::new(3, 2, m).unwrap();
        let c: Vec<ActionChunk> = (0..3)
            .map(|k| chunk(3, 2, |i, j| (10 * k + i) as f64 + 0.5 * j as f64))
            .collect();
        let mut out = [0.0; 2];
        e.add(&c[0]).unwrap();
        e.next(&mut out).unwrap();
        assert_eq!(out, [0.0, 0.5]); // index 1: only C0[0]
        e.add(&c[1]).unwrap();
        e.next(&mut out).unwrap();
        let w1 = (-m).exp();
        let want = (1.0 + w1 * 10.0) / (1.0 + w1);
        assert!((out[0] - want).abs() < 1e-12);
        e.add(&c[2]).unwrap();
        assert_eq!(e.predictions_for_next(), 3);
        e.next(&mut out).unwrap();
        let w2 = (-2.0 * m).exp();
        let want = (2.0 + w1 * 11.0 + w2 * 20.0) / (1.0 + w1 + w2);
        assert!((out[0] - want).abs() < 1e-12);
        assert!((out[1] - (want + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn runs_dry_after_h_steps_and_clear_drops_everything() {
        let mut e = TemporalEnsembler::new(2, 1, 0.01).unwrap();
        let mut out = [0.0];
        assert!(e.next(&mut out).is_err());
        e.add(&chunk(2, 1, |i, _| i as f64 + 1.0)).unwrap();
        e.next(&mut out).unwrap();
        assert_eq!(out, [1.0]);
        e.next(&mut out).unwrap();
        assert_eq!(out, [2.0]);
        assert!(e.is_empty());
        assert!(e.next(&mut out).is_err());
        e.add(&chunk(2, 1, |_, _| 5.0)).unwrap();
        e.clear();
        assert!(e.is_empty());
        e.add(&chunk(2, 1, |_, _| 7.0)).unwrap();
        e.next(&mut out).unwrap();
        assert_eq!(out, [7.0]);
    }

    #[test]
    fn bad_inputs_are_rejected_without_changing_state() {
        assert!(TemporalEnsembler::new(0, 1, 0.01).is_err());
        assert!(TemporalEnsembler::new(3, 1, f64::NAN).is_err());
        assert!(TemporalEnsembler::new(3, 1, -1e6).is_err());
        let mut e = TemporalEnsembler::new(2, 1, 0.01).unwrap();
        assert!(e.add(&chunk(3, 1, |_, _| 0.0)).is_err());
        let mut nan = chunk(2, 1, |_, _| 1.0);
        nan.row_mut(1)[0] = f64::NAN;
        assert!(e.add(&nan).is_err());
        assert!(e.is_empty());
        let mut out = [0.0; 2];
        e.add(&chunk(2, 1, |_, _| 1.0)).unwrap();
        assert!(e.next(&mut out).is_err());
        // Two adds at the same index are allowed up to H predictions per index.
        e.add(&chunk(2, 1, |_, _| 3.0)).unwrap();
        assert!(e.add(&chunk(2, 1, |_, _| 3.0)).is_err());
    }

    #[test]
    fn a_refused_chunk_leaves_the_window_as_it_was() {
        let (h, d) = (5, 3);
        let good = |k: usize| chunk(h, d, move |i, j| (k * 7 + i * 3 + j) as f64 * 0.1);
        let mut a = TemporalEnsembler::new(h, d, 0.3).unwrap();
        let mut b = a.clone();
        let (mut oa, mut ob) = ([0.0; 3], [0.0; 3]);
        for k in 0..12 {
            // A bad chunk at every ring position (the head moves each step): refused, named,
            // and `a` goes on exactly as `b`, which never saw it.
            let mut bad = good(k);
            bad.row_mut(k % h)[k % d] = if k % 2 == 0 { f64::NAN } else { f64::INFINITY };
            let e = a.add(&bad).unwrap_err().to_string();
            let index = (k % h) * d + k % d;
            assert!(
                e.contains("action chunk") && e.contains(&format!("element {index}")),
                "{e}"
            );
            a.add(&good(k)).unwrap();
            b.add(&good(k)).unwrap();
            a.next(&mut oa).unwrap();
            b.next(&mut ob).unwrap();
            assert_eq!(oa, ob, "k {k}");
        }
        // Finite values whose fold overflows are refused too, naming the mean.
        let mut big = TemporalEnsembler::new(2, 1, 0.0).unwrap();
        big.add(&chunk(2, 1, |_, _| 1.5e308)).unwrap();
        let e = big
            .add(&chunk(2, 1, |_, _| -1.7e308))
            .unwrap_err()
            .to_string();
        assert!(e.contains("ensembled mean"), "{e}");
        let mut out = [0.0];
        big.next(&mut out).unwrap();
        assert_eq!(out[0], 1.5e308);
    }

    #[test]
    fn first_action_executes_row_zero_of_each_new_chunk() {
        let mut e = FirstAction::new(3, 1).unwrap();
        let mut out = [0.0];
        assert!(e.next(&mut out).is_err());
        e.add(&chunk(3, 1, |i, _| i as f64)).unwrap();
        e.next(&mut out).unwrap();
        assert_eq!(out, [0.0]);
        e.add(&chunk(3, 1, |i, _| 10.0 + i as f64)).unwrap();
        e.next(&mut out).unwrap();
        assert_eq!(out, [10.0]);
        e.next(&mut out).unwrap();
        assert_eq!(out, [11.0]);
        e.clear();
        assert!(e.next(&mut out).is_err());
    }

    #[test]
    fn mode_builds_the_named_ensembler() {
        assert_eq!(EnsembleMode::default(), EnsembleMode::Temporal { m: 0.01 });
        let mut e = EnsembleMode::FirstAction.build(2, 1).unwrap();
        e.add(&chunk(2, 1, |i, _| i as f64 + 4.0)).unwrap();
        let mut out = [0.0];
        e.next(&mut out).unwrap();
        assert_eq!(out, [4.0]);
    }
}
