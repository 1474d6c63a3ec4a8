//! Sequence state: warm start, low-pass filter and statistics around the stateless solver.

use std::time::Instant;

use nalgebra::Vector3;

use crate::error::Result;
use crate::landmark_csv::LandmarkSequence;
use crate::landmarks::{Landmarks, key_vectors};
use crate::vector::{SolveReport, VectorRetargeter, Workspace};

/// Counters and timings of a sequence.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SequenceStats {
    /// Frames offered.
    pub frames: usize,
    /// Frames solved.
    pub solved: usize,
    /// Frames skipped because landmarks were missing or not finite (the last solution was kept).
    pub skipped: usize,
    /// Solve time of every solved frame, in seconds.
    pub solve_seconds: Vec<f64>,
    /// Mean key-vector error of every solved frame (m).
    pub errors: Vec<f64>,
}

impl SequenceStats {
    /// The `p`-th percentile (0–100, nearest rank) of the solve times, in seconds.
    pub fn solve_time_percentile(&self, p: f64) -> Option<f64> {
        if self.solve_seconds.is_empty() {
            return None;
        }
        let mut v = self.solve_seconds.clone();
        v.sort_by(f64::total_cmp);
        let rank = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
        Some(v[rank.min(v.len() - 1)])
    }

    /// Mean of the per-frame mean key-vector errors (m).
    pub fn mean_error(&self) -> Option<f64> {
        (!self.errors.is_empty())
            .then(|| self.errors.iter().sum::<f64>() / self.errors.len() as f64)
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
            last: neutral,
            alpha,
            started: false,
            stats: SequenceStats::default(),
            solver,
        }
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
        self.stats.solve_seconds.push(t0.elapsed().as_secs_f64());
        self.stats.errors.push(report.mean_error);
        self.stats.solved += 1;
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
