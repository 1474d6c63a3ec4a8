//! Joint states, the proprioceptive history of Eq. 4 and action chunks of Eq. 1.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_finite, check_len};

/// Measured joint positions and efforts of one device (a hand or an arm) at one control step.
///
/// Units: radians (or metres for prismatic joints) for `q`; effort in the driver's own units.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Joint positions.
    pub q: Vec<f64>,
    /// Joint efforts (torques or currents, as the driver reports them).
    pub effort: Vec<f64>,
}

impl JointState {
    /// A state of `dof` zeros.
    pub fn zeros(dof: usize) -> Self {
        JointState {
            q: vec![0.0; dof],
            effort: vec![0.0; dof],
        }
    }

    /// A state from positions and efforts, which must have the same length and be finite.
    pub fn new(q: Vec<f64>, effort: Vec<f64>) -> Result<Self> {
        check_len("joint effort", &effort, q.len())?;
        check_finite("joint positions", &q)?;
        check_finite("joint efforts", &effort)?;
        Ok(JointState { q, effort })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.q.len()
    }
}

/// A fixed-capacity history of the last `h` state vectors (Eq. 4: o_t = [x_{t−h+1}, …, x_t]).
///
/// Each state vector has the same dimension (for a hand, `[q, effort]`, so 2·dof). Storage is a
/// ring buffer allocated once; [`push`](Self::push) never allocates.
#[derive(Clone, Debug)]
pub struct ProprioHistory {
    capacity: usize,
    dim: usize,
    data: Vec<f64>,
    /// Slot of the oldest state.
    head: usize,
    len: usize,
    total: u64,
}

impl ProprioHistory {
    /// An empty history of `capacity` (h ≥ 1) states of dimension `dim` (≥ 1).
    pub fn new(capacity: usize, dim: usize) -> Result<Self> {
        if capacity == 0 || dim == 0 {
            return Err(Error::Config(format!(
                "proprioceptive history needs h ≥ 1 and state dim ≥ 1 (got h = {capacity}, dim = {dim})"
            )));
        }
        Ok(ProprioHistory {
            capacity,
            dim,
            data: vec![0.0; capacity * dim],
            head: 0,
            len: 0,
            total: 0,
        })
    }

    /// History length h.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Dimension of one state vector.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of states held (≤ h).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no state has been pushed since creation or [`clear`](Self::clear).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True when h states are held.
    pub fn is_full(&self) -> bool {
        self.len == self.capacity
    }

    /// States pushed since creation or the last clear (may exceed h).
    pub fn total_pushed(&self) -> u64 {
        self.total
    }

    /// Forgets every state.
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
        self.total = 0;
    }

    fn slot(&mut self) -> &mut [f64] {
        let idx = if self.len < self.capacity {
            (self.head + self.len) % self.capacity
        } else {
            let s = self.head;
            self.head = (self.head + 1) % self.capacity;
            s
        };
        if self.len < self.capacity {
            self.len += 1;
        }
        self.total += 1;
        &mut self.data[idx * self.dim..(idx + 1) * self.dim]
    }

    /// Appends one state vector (dropping the oldest when full). Rejects a wrong length or a
    /// non-finite value, leaving the history unchanged.
    pub fn push(&mut self, state: &[f64]) -> Result<()> {
        check_len("proprioceptive state", state, self.dim)?;
        check_finite("proprioceptive state", state)?;
        self.slot().copy_from_slice(state);
        Ok(())
    }

    /// Appends the state `[q, effort]` (so `dim` must be `q.len() + effort.len()`).
    pub fn push_parts(&mut self, parts: &[&[f64]]) -> Result<()> {
        let n: usize = parts.iter().map(|p| p.len()).sum();
        if n != self.dim {
            return Err(Error::len_mismatch("proprioceptive state", self.dim, n));
        }
        for p in parts {
            check_finite("proprioceptive state", p)?;
        }
        let slot = self.slot();
        let mut o = 0;
        for p in parts {
            slot[o..o + p.len()].copy_from_slice(p);
            o += p.len();
        }
        Ok(())
    }

    /// The i-th held state, 0 the oldest.
    pub fn get(&self, i: usize) -> Option<&[f64]> {
        if i >= self.len {
            return None;
        }
        let idx = (self.head + i) % self.capacity;
        Some(&self.data[idx * self.dim..(idx + 1) * self.dim])
    }

    /// The newest state.
    pub fn latest(&self) -> Option<&[f64]> {
        self.len.checked_sub(1).and_then(|i| self.get(i))
    }

    /// Held states, oldest first.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = &[f64]> + '_ {
        (0..self.len).map(move |i| {
            let idx = (self.head + i) % self.capacity;
            &self.data[idx * self.dim..(idx + 1) * self.dim]
        })
    }

    /// Writes the held states oldest first into `out` (length `len() · dim()`), row-major.
    pub fn copy_to(&self, out: &mut [f64]) -> Result<()> {
        check_len("history output buffer", out, self.len * self.dim)?;
        for (row, s) in out.chunks_exact_mut(self.dim).zip(self.iter()) {
            row.copy_from_slice(s);
        }
        Ok(())
    }
}

/// An action chunk Â_t = [â_{t+1|t}, …, â_{t+H|t}] (Eq. 1): `horizon` rows of `dim` values,
/// row-major, row 0 the action for the index right after the one the chunk was made at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionChunk {
    horizon: usize,
    dim: usize,
    data: Vec<f64>,
}

impl ActionChunk {
    /// A zero chunk of `horizon` × `dim`.
    pub fn zeros(horizon: usize, dim: usize) -> Self {
        ActionChunk {
            horizon,
            dim,
            data: vec![0.0; horizon * dim],
        }
    }

    /// A chunk from row-major data of length `horizon · dim`.
    pub fn from_rows(horizon: usize, dim: usize, data: Vec<f64>) -> Result<Self> {
        if data.len() != horizon * dim {
            return Err(Error::Shape {
                what: "action chunk".into(),
                expected: format!("{horizon}×{dim} = {} values", horizon * dim),
                got: data.len().to_string(),
            });
        }
        Ok(ActionChunk { horizon, dim, data })
    }

    /// Chunk horizon H.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Action dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Row `i` (the action for index k + 1 + i).
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// Mutable row `i`.
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// Rows, first to last.
    pub fn rows(&self) -> std::slice::ChunksExact<'_, f64> {
        self.data.chunks_exact(self.dim.max(1))
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// All values, row-major, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// Checks the chunk's shape and that every value is finite.
    pub fn validate(&self, horizon: usize, dim: usize) -> Result<()> {
        if self.horizon != horizon || self.dim != dim {
            return Err(Error::Shape {
                what: "action chunk".into(),
                expected: format!("{horizon}×{dim}"),
                got: format!("{}×{}", self.horizon, self.dim),
            });
        }
        check_finite("action chunk", &self.data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn history_keeps_the_last_h_oldest_first() {
        let mut h = ProprioHistory::new(3, 2).unwrap();
        assert!(h.is_empty());
        for t in 0..5 {
            h.push(&[t as f64, -(t as f64)]).unwrap();
        }
        assert!(h.is_full());
        assert_eq!(h.total_pushed(), 5);
        let got: Vec<Vec<f64>> = h.iter().map(|s| s.to_vec()).collect();
        assert_eq!(got, vec![vec![2.0, -2.0], vec![3.0, -3.0], vec![4.0, -4.0]]);
        assert_eq!(h.latest().unwrap(), &[4.0, -4.0]);
        let mut flat = vec![0.0; 6];
        h.copy_to(&mut flat).unwrap();
        assert_eq!(flat, vec![2.0, -2.0, 3.0, -3.0, 4.0, -4.0]);
    }

    #[test]
    fn history_rejects_bad_states_without_changing() {
        let mut h = ProprioHistory::new(2, 2).unwrap();
        h.push(&[1.0, 2.0]).unwrap();
        assert!(h.push(&[1.0]).is_err());
        assert!(h.push(&[1.0, f64::NAN]).is_err());
        assert!(h.push_parts(&[&[1.0], &[f64::INFINITY]]).is_err());
        assert_eq!(h.len(), 1);
        h.push_parts(&[&[5.0], &[6.0]]).unwrap();
        assert_eq!(h.latest().unwrap(), &[5.0, 6.0]);
        assert!(ProprioHistory::new(0, 2).is_err());
    }

    #[test]
    fn chunk_shapes_are_checked() {
        assert!(ActionChunk::from_rows(2, 3, vec![0.0; 5]).is_err());
        let c = ActionChunk::from_rows(2, 3, (0..6).map(f64::from).collect()).unwrap();
        assert_eq!(c.row(1), &[3.0, 4.0, 5.0]);
        assert!(c.validate(2, 3).is_ok());
        assert!(c.validate(3, 2).is_err());
        let mut bad = c.clone();
        bad.row_mut(0)[1] = f64::NAN;
        assert!(bad.validate(2, 3).is_err());
    }

    proptest! {
        #[test]
        fn history_matches_a_vec_of_the_last_h(cap in 1usize..8, n in 0usize..30) {
            let mut h = ProprioHistory::new(cap, 1).unwrap();
            let mut all = Vec::new();
            for t in 0..n {
                h.push(&[t as f64]).unwrap();
                all.push(t as f64);
            }
            let want: Vec<f64> = all[all.len().saturating_sub(cap)..].to_vec();
            let got: Vec<f64> = h.iter().map(|s| s[0]).collect();
            prop_assert_eq!(got, want);
        }
    }
}
