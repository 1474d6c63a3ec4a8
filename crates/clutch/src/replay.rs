//! Replay of a fixed command trajectory as a chunk policy (the paper's "fixed-command replay").

use nestdex_core::{ActionChunk, ChunkPolicy, Error, Observation, Result, check_finite};

/// Replays a saved command trajectory: the chunk made at execution index k is rows k + 1 … k + H
/// of the trajectory, the last row repeated past its end. It ignores the proprioceptive history,
/// so it cannot react to contact.
#[derive(Clone, Debug)]
pub struct ReplayPolicy {
    horizon: usize,
    dim: usize,
    rows: Vec<f64>,
}

impl ReplayPolicy {
    /// A replay of `trajectory` (rows of equal, non-zero length, all finite; row 0 is the command
    /// at index 0) with chunks of `horizon` rows.
    pub fn new(trajectory: &[Vec<f64>], horizon: usize) -> Result<Self> {
        let Some(first) = trajectory.first() else {
            return Err(Error::Insufficient("replay trajectory is empty".into()));
        };
        let dim = first.len();
        if dim == 0 || horizon == 0 {
            return Err(Error::Config(format!(
                "replay needs a horizon ≥ 1 and commands of ≥ 1 joint (got {horizon} and {dim})"
            )));
        }
        let mut rows = Vec::with_capacity(trajectory.len() * dim);
        for (i, r) in trajectory.iter().enumerate() {
            if r.len() != dim {
                return Err(Error::len_mismatch(
                    format!("replay trajectory row {i}"),
                    dim,
                    r.len(),
                ));
            }
            check_finite(&format!("replay trajectory row {i}"), r)?;
            rows.extend_from_slice(r);
        }
        Ok(ReplayPolicy { horizon, dim, rows })
    }

    /// Number of rows in the trajectory.
    pub fn len(&self) -> usize {
        self.rows.len() / self.dim
    }

    /// True if the trajectory has no rows (never, after `new`).
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Row `i`, clamped to the last row.
    pub fn row(&self, i: usize) -> &[f64] {
        let i = i.min(self.len() - 1);
        &self.rows[i * self.dim..(i + 1) * self.dim]
    }
}

impl ChunkPolicy for ReplayPolicy {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn action_dim(&self) -> usize {
        self.dim
    }

    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        out.validate(self.horizon, self.dim).or_else(|e| match e {
            // A chunk buffer of the right shape whose old contents are not finite is fine.
            Error::NonFinite { .. } => Ok(()),
            e => Err(e),
        })?;
        let k = obs.index.get();
        for j in 0..self.horizon {
            let src = k + 1 + j;
            let i = src.min(self.len() - 1);
            out.row_mut(j)
                .copy_from_slice(&self.rows[i * self.dim..(i + 1) * self.dim]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nestdex_core::{ExecIndex, ProprioHistory};

    #[test]
    fn chunks_are_the_following_rows_padded_with_the_last() {
        let traj: Vec<Vec<f64>> = (0..5).map(|i| vec![i as f64, -(i as f64)]).collect();
        let mut p = ReplayPolicy::new(&traj, 3).unwrap();
        let hist = ProprioHistory::new(1, 4).unwrap();
        let mut c = ActionChunk::zeros(3, 2);
        p.predict(&Observation::proprio(&hist).at(ExecIndex(0)), &mut c)
            .unwrap();
        assert_eq!(c.as_slice(), &[1.0, -1.0, 2.0, -2.0, 3.0, -3.0]);
        p.predict(&Observation::proprio(&hist).at(ExecIndex(3)), &mut c)
            .unwrap();
        assert_eq!(c.as_slice(), &[4.0, -4.0, 4.0, -4.0, 4.0, -4.0]);
    }

    #[test]
    fn bad_trajectories_are_rejected() {
        assert!(ReplayPolicy::new(&[], 3).is_err());
        assert!(ReplayPolicy::new(&[vec![1.0], vec![1.0, 2.0]], 3).is_err());
        let e = ReplayPolicy::new(&[vec![1.0], vec![f64::NAN]], 3).unwrap_err();
        assert!(e.to_string().contains("row 1"), "{e}");
    }
}
