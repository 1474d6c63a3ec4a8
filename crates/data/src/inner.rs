//! Inner-policy training windows (Eq. 4): h past states in, the next H_in measured positions
//! out.

use std::ops::Range;

use crate::episode::Episode;
use crate::error::{Error, Result, check_buffer};
use crate::signal::{Element, Signal, copy_into};

/// One hand trajectory: measured joint positions and efforts, `[T, dof]` each.
#[derive(Clone, Copy, Debug)]
pub struct Trajectory<'a> {
    q: &'a Signal,
    effort: &'a Signal,
}

impl<'a> Trajectory<'a> {
    /// A trajectory from positions and efforts of the same shape, every value finite.
    pub fn new(q: &'a Signal, effort: &'a Signal) -> Result<Self> {
        if effort.rows() != q.rows() {
            return Err(Error::length(
                "trajectory effort rows",
                q.rows(),
                effort.rows(),
            ));
        }
        if effort.cols() != q.cols() {
            return Err(Error::length(
                "trajectory effort columns",
                q.cols(),
                effort.cols(),
            ));
        }
        for (what, s) in [("trajectory q", q), ("trajectory effort", effort)] {
            if let Some(index) = s.as_slice().iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFiniteValue {
                    what: what.into(),
                    index,
                    value: s.as_slice()[index],
                });
            }
        }
        Ok(Trajectory { q, effort })
    }

    /// The hand trajectory of pair `pair` of `episode`.
    pub fn from_episode(episode: &'a Episode, pair: usize) -> Result<Self> {
        let rec = episode.pairs.get(pair).ok_or(Error::OutOfRange {
            what: "pair",
            index: pair,
            len: episode.pairs.len(),
        })?;
        Trajectory::new(&rec.hand_q, &rec.hand_effort)
    }

    /// Number of steps T.
    pub fn len(&self) -> usize {
        self.q.rows()
    }

    /// True when the trajectory has no steps.
    pub fn is_empty(&self) -> bool {
        self.q.rows() == 0
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.q.cols()
    }

    /// Measured positions.
    pub fn q(&self) -> &'a Signal {
        self.q
    }

    /// Measured efforts.
    pub fn effort(&self) -> &'a Signal {
        self.effort
    }
}

/// Every Eq. 4 training window of a set of hand trajectories.
///
/// Sample (trajectory n, step t) has the observation o_t = [x_{t−h+1}, …, x_t] with
/// x_s = [q_s, effort_s] — an `h × 2·dof` block, oldest row first, each row positions then
/// efforts (the layout of [`nestdex_core::ProprioHistory::push_parts`]) — and the target
/// q_{t+1}, …, q_{t+H_in}: the next H_in **measured** positions (`H_in × dof`). Every t with a
/// full window is used: t ∈ {h − 1, …, T − H_in − 1}, so a trajectory of T steps yields
/// max(0, T − h − H_in + 1) samples. Samples are numbered trajectory by trajectory, t ascending.
///
/// Only an O(trajectories) index is stored; [`fill`](Self::fill) copies one sample into caller
/// buffers and never allocates.
///
/// ```
/// use nestdex_data::{InnerWindows, Signal, Trajectory};
/// // T = 5 steps of one joint: q_t = t, effort_t = −t.
/// let q = Signal::from_fn(5, 1, |t, _| t as f64);
/// let e = Signal::from_fn(5, 1, |t, _| -(t as f64));
/// let w = InnerWindows::new(vec![Trajectory::new(&q, &e)?], 2, 2)?; // h = 2, H_in = 2
/// assert_eq!(w.len(), 2); // t ∈ {1, 2}
/// let (mut obs, mut target) = (vec![0.0f32; w.obs_len()], vec![0.0f32; w.target_len()]);
/// w.fill(1, &mut obs, &mut target)?; // t = 2
/// assert_eq!(obs, [1.0, -1.0, 2.0, -2.0]);
/// assert_eq!(target, [3.0, 4.0]);
/// # Ok::<(), nestdex_data::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct InnerWindows<'a> {
    trajectories: Vec<Trajectory<'a>>,
    /// starts[n] = first sample of trajectory n; starts[len] = total.
    starts: Vec<usize>,
    history: usize,
    horizon: usize,
    dof: usize,
}

impl<'a> InnerWindows<'a> {
    /// Windows of history `h` (≥ 1) and horizon `h_in` (≥ 1) over `trajectories`, which must
    /// all have the same number of joints.
    pub fn new(trajectories: Vec<Trajectory<'a>>, h: usize, h_in: usize) -> Result<Self> {
        if h == 0 || h_in == 0 {
            return Err(Error::Config(format!(
                "inner windows need h ≥ 1 and H_in ≥ 1 (got h = {h}, H_in = {h_in})"
            )));
        }
        let dof = match trajectories.first() {
            Some(t) => t.dof(),
            None => {
                return Err(Error::Insufficient(
                    "inner windows need at least one trajectory".into(),
                ));
            }
        };
        if dof == 0 {
            return Err(Error::Config(
                "inner windows need trajectories with at least one joint".into(),
            ));
        }
        let mut starts = Vec::with_capacity(trajectories.len() + 1);
        let mut total = 0usize;
        for (n, tr) in trajectories.iter().enumerate() {
            if tr.dof() != dof {
                return Err(Error::length(
                    format!("trajectory {n} joint count"),
                    dof,
                    tr.dof(),
                ));
            }
            starts.push(total);
            total += tr.len().saturating_sub(h + h_in - 1);
        }
        starts.push(total);
        Ok(InnerWindows {
            trajectories,
            starts,
            history: h,
            horizon: h_in,
            dof,
        })
    }

    /// Windows over the hand of pair `pair` of every episode (trajectory n = episode n).
    pub fn from_episodes(
        episodes: &'a [Episode],
        pair: usize,
        h: usize,
        h_in: usize,
    ) -> Result<Self> {
        let trajectories = episodes
            .iter()
            .map(|e| Trajectory::from_episode(e, pair))
            .collect::<Result<Vec<_>>>()?;
        InnerWindows::new(trajectories, h, h_in)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    /// True when no trajectory is long enough for one window.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// History length h.
    pub fn history_len(&self) -> usize {
        self.history
    }

    /// Horizon H_in.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Dimension of one state x = [q, effort]: 2 · dof.
    pub fn state_dim(&self) -> usize {
        2 * self.dof
    }

    /// Length of an observation buffer: h · 2 · dof.
    pub fn obs_len(&self) -> usize {
        self.history * self.state_dim()
    }

    /// Length of a target buffer: H_in · dof.
    pub fn target_len(&self) -> usize {
        self.horizon * self.dof
    }

    /// Number of trajectories.
    pub fn trajectories(&self) -> usize {
        self.trajectories.len()
    }

    /// The sample numbers of trajectory `n` (empty when it is too short).
    pub fn sample_range(&self, n: usize) -> Result<Range<usize>> {
        if n >= self.trajectories.len() {
            return Err(Error::OutOfRange {
                what: "trajectory",
                index: n,
                len: self.trajectories.len(),
            });
        }
        Ok(self.starts[n]..self.starts[n + 1])
    }

    /// The (trajectory, t) of sample `i`.
    pub fn sample(&self, i: usize) -> Result<(usize, usize)> {
        if i >= self.len() {
            return Err(Error::OutOfRange {
                what: "sample",
                index: i,
                len: self.len(),
            });
        }
        // The last trajectory whose first sample is ≤ i (skipping too-short ones).
        let n = self.starts.partition_point(|&s| s <= i) - 1;
        Ok((n, self.history - 1 + (i - self.starts[n])))
    }

    /// Writes sample `i`: `obs` (length [`obs_len`](Self::obs_len)) and `target` (length
    /// [`target_len`](Self::target_len)), as f32.
    pub fn fill(&self, i: usize, obs: &mut [f32], target: &mut [f32]) -> Result<()> {
        self.fill_impl(i, obs, target)
    }

    /// [`fill`](Self::fill) in f64.
    pub fn fill_f64(&self, i: usize, obs: &mut [f64], target: &mut [f64]) -> Result<()> {
        self.fill_impl(i, obs, target)
    }

    fn fill_impl<E: Element>(&self, i: usize, obs: &mut [E], target: &mut [E]) -> Result<()> {
        check_buffer("inner observation buffer", obs, self.obs_len())?;
        check_buffer("inner target buffer", target, self.target_len())?;
        let (n, t) = self.sample(i)?;
        let tr = &self.trajectories[n];
        let d = self.dof;
        let first = t + 1 - self.history;
        for (r, row) in obs.chunks_exact_mut(2 * d).enumerate() {
            let (q, e) = row.split_at_mut(d);
            copy_into(q, tr.q.row(first + r));
            copy_into(e, tr.effort.row(first + r));
        }
        for (k, row) in target.chunks_exact_mut(d).enumerate() {
            copy_into(row, tr.q.row(t + 1 + k));
        }
        Ok(())
    }
}
