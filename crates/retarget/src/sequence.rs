//! Sequence state: warm start, low-pass filter and statistics around the stateless solver.

use std::time::Instant;

use nalgebra::Vector3;

use crate::error::Result;
use crate::landmark_csv::LandmarkSequence;
use crate::landmarks::{Landmarks, key_vectors};
use crate::vector::{SolveReport, VectorRetargeter, Workspace};

/// Solve-time histogram bins per decade.
pub const SOLVE_BINS_PER_DECADE: usize = 16;
/// Solve-time histogram bins: 100 ns to 10 s (8 decades); shorter solves count in the first
/// bin, longer ones in the last.
pub const SOLVE_BINS: usize = 8 * SOLVE_BINS_PER_DECADE;
/// The lower edge of the first solve-time bin (s).
pub const SOLVE_HISTOGRAM_START_S: f64 = 1e-7;

/// Counters and timings of a sequence, of a fixed size however long it runs: counts, sums,
/// extremes and a log-spaced histogram of the solve times.
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceStats {
    /// Frames offered.
    pub frames: usize,
    /// Frames solved.
    pub solved: usize,
    /// Frames skipped because landmarks were missing or not finite (the last solution was kept).
    pub skipped: usize,
    /// Sum of the solved frames' solve times (s).
    pub solve_seconds_sum: f64,
    /// The longest solve (s; 0 before the first).
    pub solve_seconds_max: f64,
    /// Solves per log-spaced time bin: bin k holds solve times in
    /// [start · 10^(k / 16), start · 10^((k + 1) / 16)) with start = 100 ns
    /// ([`SequenceStats::bin_edges`]).
    pub solve_histogram: [u64; SOLVE_BINS],
    /// Sum of the solved frames' mean key-vector errors (m).
    pub error_sum: f64,
    /// The largest mean key-vector error of a solved frame (m; 0 before the first).
    pub error_max: f64,
    /// Sum of the solved frames' accepted solver iterations.
    pub iterations_sum: u64,
    /// Solved frames that stopped at the iteration limit rather than a tolerance.
    pub unconverged: usize,
}

impl Default for SequenceStats {
    fn default() -> Self {
        SequenceStats {
            frames: 0,
            solved: 0,
            skipped: 0,
            solve_seconds_sum: 0.0,
            solve_seconds_max: 0.0,
            solve_histogram: [0; SOLVE_BINS],
            error_sum: 0.0,
            error_max: 0.0,
            iterations_sum: 0,
            unconverged: 0,
        }
    }
}

impl SequenceStats {
    /// The lower and upper edge (s) of solve-time bin `k`.
    pub fn bin_edges(k: usize) -> (f64, f64) {
        let at = |i: usize| {
            SOLVE_HISTOGRAM_START_S * 10f64.powf(i as f64 / SOLVE_BINS_PER_DECADE as f64)
        };
        (at(k), at(k + 1))
    }

    /// The bin a solve time of `seconds` counts in.
    fn bin(seconds: f64) -> usize {
        let k =
            ((seconds / SOLVE_HISTOGRAM_START_S).log10() * SOLVE_BINS_PER_DECADE as f64).floor();
        if k.is_nan() || k < 0.0 {
            0
        } else {
            (k as usize).min(SOLVE_BINS - 1)
        }
    }

    /// Counts one solved frame's solver report.
    fn record_report(&mut self, seconds: f64, report: &SolveReport) {
        self.record(seconds, report.mean_error);
        self.iterations_sum += report.iterations as u64;
        self.unconverged += usize::from(!report.converged);
    }

    /// Counts one solved frame.
    fn record(&mut self, seconds: f64, error: f64) {
        self.solved += 1;
        self.solve_seconds_sum += seconds;
        self.solve_seconds_max = self.solve_seconds_max.max(seconds);
        self.solve_histogram[Self::bin(seconds)] += 1;
        self.error_sum += error;
        self.error_max = self.error_max.max(error);
    }

    /// The `p`-th percentile (0–100, nearest rank) of the solve times, in seconds, read off the
    /// histogram: the geometric centre of the bin that holds it (within ±7.5 % of the exact
    /// value between 100 ns and 10 s), and never above the longest solve.
    pub fn solve_time_percentile(&self, p: f64) -> Option<f64> {
        let n: u64 = self.solve_histogram.iter().sum();
        if n == 0 {
            return None;
        }
        let rank = ((p.clamp(0.0, 100.0) / 100.0) * (n - 1) as f64).round() as u64;
        let mut seen = 0;
        for (k, &c) in self.solve_histogram.iter().enumerate() {
            seen += c;
            if seen > rank {
                let (lo, hi) = Self::bin_edges(k);
                return Some((lo * hi).sqrt().min(self.solve_seconds_max));
            }
        }
        Some(self.solve_seconds_max)
    }

    /// Mean accepted solver iterations per solved frame.
    pub fn mean_iterations(&self) -> Option<f64> {
        (self.solved > 0).then(|| self.iterations_sum as f64 / self.solved as f64)
    }

    /// Mean solve time of the solved frames (s).
    pub fn mean_solve_seconds(&self) -> Option<f64> {
        (self.solved > 0).then(|| self.solve_seconds_sum / self.solved as f64)
    }

    /// Mean of the per-frame mean key-vector errors (m).
    pub fn mean_error(&self) -> Option<f64> {
        (self.solved > 0).then(|| self.error_sum / self.solved as f64)
    }
}

/// One retargeter per hand: it owns the previous solution (the warm start and the smoothness
/// reference of Eq. 3), the optional first-order low-pass filter y ← α·x + (1 − α)·y on the
/// output, the solver workspace and the statistics. Run one per hand, each in its own thread.
#[derive(Debug)]
pub struct SequenceRetargeter {
    solver: VectorRetargeter,
    ws: Workspace,
    human: Vec<Vector3<f64>>,
    last: Vec<f64>,
    solution: Vec<f64>,
    output: Vec<f64>,
    alpha: Option<f64>,
    started: bool,
    stats: SequenceStats,
    /// Every joint's mid-range: where a sequence starts.
    neutral: Vec<f64>,
}

impl SequenceRetargeter {
    /// A sequence over `solver`, filtering with coefficient `alpha` (None: no filter). The first
    /// frame starts from the middle of every joint's range.
    pub fn new(solver: VectorRetargeter, alpha: Option<f64>) -> Self {
        let ws = solver.workspace();
        let neutral = solver.neutral();
        SequenceRetargeter {
            human: vec![Vector3::zeros(); solver.vector_count()],
            ws,
            solution: neutral.clone(),
            output: neutral.clone(),
            last: neutral.clone(),
            neutral,
            alpha,
            started: false,
            stats: SequenceStats::default(),
            solver,
        }
    }

    /// Starts a new sequence: the next frame starts from the middle of every joint's range
    /// again, the filter restarts and the statistics are zeroed (nothing is allocated).
    pub fn reset(&mut self) {
        self.solution.copy_from_slice(&self.neutral);
        self.output.copy_from_slice(&self.neutral);
        self.last.copy_from_slice(&self.neutral);
        self.started = false;
        self.stats = SequenceStats::default();
        self.ws.reset();
    }

    /// The solver.
    pub fn solver(&self) -> &VectorRetargeter {
        &self.solver
    }

    /// Statistics so far.
    pub fn stats(&self) -> &SequenceStats {
        &self.stats
    }

    /// The current output (filtered) joint vector.
    pub fn output(&self) -> &[f64] {
        &self.output
    }

    /// The last frame's solution (before the low-pass filter).
    pub fn solution(&self) -> &[f64] {
        &self.solution
    }

    /// The solver's workspace: [`Workspace::targets`] holds the last solved frame's targets.
    pub fn workspace(&self) -> &Workspace {
        &self.ws
    }

    /// Retargets one frame of landmarks (in the hand frame). `None` — missing or non-finite
    /// landmarks — keeps the last output, counts the frame as skipped and returns `Ok(None)`;
    /// nothing is passed to the solver.
    pub fn step(&mut self, landmarks: Option<&Landmarks>) -> Result<Option<SolveReport>> {
        self.stats.frames += 1;
        let Some(lm) = landmarks.filter(|lm| lm.iter().all(|p| p.iter().all(|v| v.is_finite())))
        else {
            self.stats.skipped += 1;
            return Ok(None);
        };
        key_vectors(lm, self.solver.human_pairs(), &mut self.human);
        let t0 = Instant::now();
        let report = self.solver.solve(
            &self.human,
            &self.last,
            &self.last,
            &mut self.ws,
            &mut self.solution,
        )?;
        if !(report.mean_error.is_finite() && self.solution.iter().all(|v| v.is_finite())) {
            // Landmarks far outside any hand (1e308 overflows the key vectors): not a solve.
            // The output keeps the last solution, as for a frame with missing landmarks.
            self.stats.skipped += 1;
            return Ok(None);
        }
        self.stats
            .record_report(t0.elapsed().as_secs_f64(), &report);
        self.last.copy_from_slice(&self.solution);
        match self.alpha {
            Some(a) if self.started => {
                for (y, x) in self.output.iter_mut().zip(&self.solution) {
                    *y = a * x + (1.0 - a) * *y;
                }
            }
            _ => self.output.copy_from_slice(&self.solution),
        }
        self.started = true;
        Ok(Some(report))
    }

    /// Retargets every frame of a recorded landmark sequence in order
    /// ([`LandmarkSequence`]): per joint, the output at each frame (held where a frame was
    /// skipped), and per frame whether it was solved. An error names the frame.
    pub fn retarget_all(&mut self, landmarks: &LandmarkSequence) -> Result<RetargetedSequence> {
        self.retarget_all_inspect(landmarks, |_, _| {})
    }

    /// [`SequenceRetargeter::retarget_all`], calling `inspect(row, self)` after each solved
    /// frame (to draw or log that frame's solution and targets).
    pub fn retarget_all_inspect(
        &mut self,
        landmarks: &LandmarkSequence,
        mut inspect: impl FnMut(usize, &SequenceRetargeter),
    ) -> Result<RetargetedSequence> {
        let dof = self.output.len();
        let mut joints = vec![Vec::with_capacity(landmarks.len()); dof];
        let mut solved = Vec::with_capacity(landmarks.len());
        for (row, frame) in landmarks.frames().iter().enumerate() {
            let lm = landmarks.landmarks(row);
            let report = self
                .step(lm.as_ref())
                .map_err(|e| crate::error::Error::Frame {
                    frame: *frame,
                    source: Box::new(e),
                })?;
            if report.is_some() {
                inspect(row, self);
            }
            solved.push(report.is_some());
            for (col, v) in joints.iter_mut().zip(&self.output) {
                col.push(*v);
            }
        }
        Ok(RetargetedSequence {
            frames: landmarks.frames().to_vec(),
            joints,
            solved,
        })
    }
}

/// A retargeted landmark sequence ([`SequenceRetargeter::retarget_all`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RetargetedSequence {
    /// The frame numbers, in order.
    pub frames: Vec<u64>,
    /// Per robot joint, its value at every frame.
    pub joints: Vec<Vec<f64>>,
    /// Per frame, whether it was solved (false: missing or non-finite landmarks, output held).
    pub solved: Vec<bool>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Percentiles read off the histogram are within 7.5 % of the exact nearest-rank ones.
    #[test]
    fn histogram_percentiles_are_close_to_exact() {
        let mut stats = SequenceStats::default();
        // Log-uniform solve times from 2 µs to 3 ms, in a scrambled order.
        let times: Vec<f64> = (0..5000)
            .map(|i| {
                let u = ((i * 7919) % 5000) as f64 / 4999.0;
                2e-6 * (1500f64).powf(u)
            })
            .collect();
        for &t in &times {
            stats.record(t, 1e-3);
        }
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        for p in [0.0, 10.0, 50.0, 90.0, 99.0, 100.0] {
            let exact = sorted[((p / 100.0) * 4999.0_f64).round() as usize];
            let got = stats.solve_time_percentile(p).unwrap();
            assert!((got / exact - 1.0).abs() < 0.075, "p{p}: {got} vs {exact}");
        }
        assert_eq!(stats.solved, 5000);
        let mean = times.iter().sum::<f64>() / 5000.0;
        assert!((stats.mean_solve_seconds().unwrap() - mean).abs() < 1e-15);
        assert_eq!(stats.solve_seconds_max, sorted[4999]);
        assert!((stats.mean_error().unwrap() - 1e-3).abs() < 1e-15);
        // Out-of-range times land in the end bins; an empty histogram has no percentile.
        stats.record(1e-9, 0.0);
        stats.record(100.0, 0.0);
        assert_eq!(stats.solve_histogram[0], 1);
        assert_eq!(stats.solve_histogram[SOLVE_BINS - 1], 1);
        assert_eq!(SequenceStats::default().solve_time_percentile(50.0), None);
        let (lo, hi) = SequenceStats::bin_edges(SOLVE_BINS - 1);
        assert!((hi / 10.0 - 1.0).abs() < 1e-9 && lo < hi);
    }
}
