//! [`Signal`]: a row-major `[T, D]` matrix of f64, one row per control step.

use crate::error::{Error, Result};

/// A row-major `rows × cols` matrix of f64: row t is the value at control step t.
///
/// The invariant `data.len() == rows · cols` is kept by every constructor and method.
///
/// ```
/// use nestdex_data::Signal;
/// let mut s = Signal::with_cols(2);
/// s.push_row(&[1.0, 2.0])?;
/// s.push_row(&[3.0, 4.0])?;
/// assert_eq!((s.rows(), s.cols()), (2, 2));
/// assert_eq!(s.row(1), &[3.0, 4.0]);
/// assert_eq!(s.column(0).collect::<Vec<_>>(), vec![1.0, 3.0]);
/// # Ok::<(), nestdex_data::Error>(())
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Signal {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl Signal {
    /// A signal from row-major `data` of length `rows · cols`.
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Result<Self> {
        let expected = rows
            .checked_mul(cols)
            .ok_or_else(|| Error::Config(format!("signal of {rows}×{cols} overflows")))?;
        if data.len() != expected {
            return Err(Error::length(
                format!("signal data for {rows}×{cols}"),
                expected,
                data.len(),
            ));
        }
        Ok(Signal { rows, cols, data })
    }

    /// A `rows × cols` signal of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Signal {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// An empty signal (no rows) of `cols` columns, to be filled with [`push_row`](Self::push_row).
    pub fn with_cols(cols: usize) -> Self {
        Signal {
            rows: 0,
            cols,
            data: Vec::new(),
        }
    }

    /// A signal whose element (t, j) is `f(t, j)`.
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for t in 0..rows {
            for j in 0..cols {
                data.push(f(t, j));
            }
        }
        Signal { rows, cols, data }
    }

    /// Number of rows (control steps).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (joints).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The shape `[rows, cols]`.
    pub fn shape(&self) -> [usize; 2] {
        [self.rows, self.cols]
    }

    /// Row `t`. Panics if `t ≥ rows` (use [`get_row`](Self::get_row) for a checked lookup).
    pub fn row(&self, t: usize) -> &[f64] {
        &self.data[t * self.cols..(t + 1) * self.cols]
    }

    /// Row `t`, or `None` past the end.
    pub fn get_row(&self, t: usize) -> Option<&[f64]> {
        (t < self.rows).then(|| self.row(t))
    }

    /// Mutable row `t`. Panics if `t ≥ rows`.
    pub fn row_mut(&mut self, t: usize) -> &mut [f64] {
        &mut self.data[t * self.cols..(t + 1) * self.cols]
    }

    /// Reserves room for `rows` more rows, so pushing that many does not allocate.
    pub fn reserve(&mut self, rows: usize) {
        self.data.reserve(rows.saturating_mul(self.cols));
    }

    /// Appends one row, which must have `cols` values.
    pub fn push_row(&mut self, row: &[f64]) -> Result<()> {
        if row.len() != self.cols {
            return Err(Error::length("signal row", self.cols, row.len()));
        }
        self.data.extend_from_slice(row);
        self.rows += 1;
        Ok(())
    }

    /// The rows, first to last.
    pub fn iter_rows(&self) -> impl ExactSizeIterator<Item = &[f64]> + '_ {
        (0..self.rows).map(move |t| self.row(t))
    }

    /// Column `j`, first row to last. Panics if `j ≥ cols`.
    pub fn column(&self, j: usize) -> impl ExactSizeIterator<Item = f64> + '_ {
        assert!(j < self.cols, "column {j} of a {}-column signal", self.cols);
        (0..self.rows).map(move |t| self.data[t * self.cols + j])
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// All values, row-major, mutable (the shape cannot change).
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// The row-major values.
    pub fn into_vec(self) -> Vec<f64> {
        self.data
    }
}

/// The element types sample buffers can be filled with (f32 for trainers, f64 for checks).
pub(crate) trait Element: Copy {
    fn from_f64(v: f64) -> Self;
    const ONE: Self;
    const ZERO: Self;
}

impl Element for f32 {
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    const ONE: Self = 1.0;
    const ZERO: Self = 0.0;
}

impl Element for f64 {
    fn from_f64(v: f64) -> Self {
        v
    }
    const ONE: Self = 1.0;
    const ZERO: Self = 0.0;
}

/// Copies `src` into `dst` (same length), converting each value.
pub(crate) fn copy_into<E: Element>(dst: &mut [E], src: &[f64]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = E::from_f64(s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_is_checked() {
        assert!(Signal::new(2, 3, vec![0.0; 5]).is_err());
        let mut s = Signal::new(2, 3, (0..6).map(f64::from).collect()).unwrap();
        assert_eq!(s.row(1), &[3.0, 4.0, 5.0]);
        assert!(s.get_row(2).is_none());
        assert!(s.push_row(&[1.0]).is_err());
        s.push_row(&[6.0, 7.0, 8.0]).unwrap();
        assert_eq!(s.shape(), [3, 3]);
        assert_eq!(s.iter_rows().len(), 3);
        s.row_mut(0)[0] = -1.0;
        assert_eq!(s.as_slice()[0], -1.0);
        let f = Signal::from_fn(2, 2, |t, j| (10 * t + j) as f64);
        assert_eq!(f.into_vec(), vec![0.0, 1.0, 10.0, 11.0]);
        assert_eq!(Signal::zeros(2, 1).as_slice(), &[0.0, 0.0]);
    }
}
