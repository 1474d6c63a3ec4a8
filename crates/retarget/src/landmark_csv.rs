//! Landmark sequences in CSV: a header `frame,x0,y0,z0,…,x20,y20,z20` (other columns are
//! ignored, in any order) and one row per frame of 21 landmarks in metres.
//!
//! An empty cell or `nan` is a missing value: the frame is kept, and
//! [`LandmarkSequence::landmarks`] returns `None` for it, so a sequence retargeter skips it.
//! Everything else is checked and refused by a [`LandmarkCsvError`] naming the line and the
//! column: a cell that is not a number or is infinite, a row with another cell count than the
//! header, a frame number that is missing, negative, fractional or repeated, a header without
//! one of the columns, and a file separated by semicolons, tabs or spaces.
//!
//! ```
//! use nestdex_retarget::landmark_csv::LandmarkSequence;
//!
//! let mut header = String::from("frame");
//! let mut row = String::from("7");
//! for i in 0..21 {
//!     header += &format!(",x{i},y{i},z{i}");
//!     row += &format!(",{},0,{}", 0.01 * i as f64, 0.002 * i as f64);
//! }
//! let text = format!("{header}\n{row}\n8{}\n", ",".repeat(63));
//! let seq = LandmarkSequence::parse(text.as_bytes(), "hand.csv").unwrap();
//! assert_eq!(seq.frames(), &[7, 8]);
//! assert_eq!(seq.landmarks(0).unwrap()[20].x, 0.2);
//! assert!(seq.landmarks(1).is_none()); // every value missing
//! ```

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use crate::landmarks::{LANDMARK_COUNT, Landmarks, landmarks_from_flat};

/// What is wrong with a landmark CSV file; every variant names the file (`source`) and, where
/// there is one, the line (1-based, the header is line 1) and the column.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LandmarkCsvError {
    /// The file could not be opened or read.
    #[error("{source_name}: cannot read: {message}")]
    Io {
        /// The file.
        source_name: String,
        /// The operating system's message.
        message: String,
    },
    /// The file holds no header (or only empty names).
    #[error("{source_name}: the header is empty")]
    EmptyHeader {
        /// The file.
        source_name: String,
    },
    /// The header is one column holding another separator.
    #[error(
        "{source_name}: the header is a single column separated by {separator}; write the file comma-separated"
    )]
    Separator {
        /// The file.
        source_name: String,
        /// `semicolons`, `tabs` or `spaces`.
        separator: &'static str,
    },
    /// A column the sequence needs is not in the header.
    #[error(
        "{source_name}: missing column '{column}' (the header needs frame,x0,y0,z0,…,x20,y20,z20)"
    )]
    MissingColumn {
        /// The file.
        source_name: String,
        /// The column.
        column: String,
    },
    /// A column the sequence needs appears twice in the header.
    #[error("{source_name}: column '{column}' appears twice in the header")]
    DuplicateColumn {
        /// The file.
        source_name: String,
        /// The column.
        column: String,
    },
    /// A row has another number of cells than the header.
    #[error("{source_name}: line {line} has {cells} cells, the header {header}")]
    CellCount {
        /// The file.
        source_name: String,
        /// The line.
        line: usize,
        /// Cells on that line.
        cells: usize,
        /// Cells in the header.
        header: usize,
    },
    /// A cell is not a number.
    #[error("{source_name}: line {line}, column '{column}': '{cell}' is not a number")]
    NotANumber {
        /// The file.
        source_name: String,
        /// The line.
        line: usize,
        /// The column.
        column: String,
        /// The cell as written.
        cell: String,
    },
    /// A cell is infinite (a missing value is written empty or `nan`).
    #[error("{source_name}: line {line}, column '{column}': value {cell} is not finite")]
    Infinite {
        /// The file.
        source_name: String,
        /// The line.
        line: usize,
        /// The column.
        column: String,
        /// The cell as written.
        cell: String,
    },
    /// A row has no frame number.
    #[error("{source_name}: line {line}: the frame number is missing")]
    FrameMissing {
        /// The file.
        source_name: String,
        /// The line.
        line: usize,
    },
    /// A frame number is negative, fractional or beyond 2⁵³.
    #[error("{source_name}: line {line}: frame number {value} is not a whole number ≥ 0")]
    FrameNotWhole {
        /// The file.
        source_name: String,
        /// The line.
        line: usize,
        /// The number read.
        value: f64,
    },
    /// A frame number appears on two rows.
    #[error("{source_name}: line {line}: frame {frame} appears again (first on line {first})")]
    FrameRepeated {
        /// The file.
        source_name: String,
        /// The line of the repetition.
        line: usize,
        /// The frame number.
        frame: u64,
        /// The line it first appeared on.
        first: usize,
    },
}

impl From<LandmarkCsvError> for nestdex_core::Error {
    fn from(e: LandmarkCsvError) -> Self {
        nestdex_core::Error::backend("landmark CSV", e)
    }
}

/// A recorded landmark sequence: frame numbers and, per frame, 63 values
/// (`x0, y0, z0, …, x20, y20, z20`, metres; NaN where the file left a value out).
#[derive(Clone, Debug, PartialEq)]
pub struct LandmarkSequence {
    frames: Vec<u64>,
    values: Vec<f64>,
}

/// The largest frame number read exactly (2⁵³).
const MAX_FRAME: f64 = 9_007_199_254_740_992.0;

impl LandmarkSequence {
    /// Reads the CSV file at `path`.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, LandmarkCsvError> {
        let path = path.as_ref();
        let source = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|e| LandmarkCsvError::Io {
            source_name: source.clone(),
            message: e.to_string(),
        })?;
        Self::parse(file, &source)
    }

    /// Reads CSV from `reader`; `source` names it in errors.
    pub fn parse(mut reader: impl Read, source: &str) -> Result<Self, LandmarkCsvError> {
        let mut bytes = Vec::new();
        reader
            .read_to_end(&mut bytes)
            .map_err(|e| LandmarkCsvError::Io {
                source_name: source.to_string(),
                message: e.to_string(),
            })?;
        let text = String::from_utf8_lossy(&bytes);
        let src = || source.to_string();
        let mut lines = text
            .split('\n')
            .map(|l| l.strip_suffix('\r').unwrap_or(l))
            .enumerate()
            .map(|(i, l)| (i + 1, l))
            .filter(|(_, l)| !l.trim().is_empty());
        let Some((_, header)) = lines.next() else {
            return Err(LandmarkCsvError::EmptyHeader { source_name: src() });
        };
        let names: Vec<&str> = header.split(',').map(cell).collect();
        if names.iter().all(|n| n.is_empty()) {
            return Err(LandmarkCsvError::EmptyHeader { source_name: src() });
        }
        if let [only] = names.as_slice()
            && let Some(sep) = [';', '\t', ' '].into_iter().find(|c| only.contains(*c))
        {
            return Err(LandmarkCsvError::Separator {
                source_name: src(),
                separator: match sep {
                    ';' => "semicolons",
                    '\t' => "tabs",
                    _ => "spaces",
                },
            });
        }
        // Column of the frame number, then of x0, y0, z0, …, z20.
        let mut wanted = vec!["frame".to_string()];
        for i in 0..LANDMARK_COUNT {
            wanted.extend(["x", "y", "z"].map(|a| format!("{a}{i}")));
        }
        let mut at = Vec::with_capacity(wanted.len());
        for w in &wanted {
            let mut found = names.iter().enumerate().filter(|(_, n)| **n == w.as_str());
            let Some((c, _)) = found.next() else {
                return Err(LandmarkCsvError::MissingColumn {
                    source_name: src(),
                    column: w.clone(),
                });
            };
            if found.next().is_some() {
                return Err(LandmarkCsvError::DuplicateColumn {
                    source_name: src(),
                    column: w.clone(),
                });
            }
            at.push(c);
        }
        let mut frames = Vec::new();
        let mut values = Vec::new();
        let mut seen: HashMap<u64, usize> = HashMap::new();
        let mut cells: Vec<&str> = Vec::with_capacity(names.len());
        for (line, row) in lines {
            cells.clear();
            cells.extend(row.split(',').map(cell));
            if cells.len() != names.len() {
                return Err(LandmarkCsvError::CellCount {
                    source_name: src(),
                    line,
                    cells: cells.len(),
                    header: names.len(),
                });
            }
            for (k, &c) in at.iter().enumerate() {
                let text = cells[c];
                let v = if text.is_empty() || text.eq_ignore_ascii_case("nan") {
                    f64::NAN
                } else {
                    let v: f64 = text.parse().map_err(|_| LandmarkCsvError::NotANumber {
                        source_name: src(),
                        line,
                        column: wanted[k].clone(),
                        cell: text.to_string(),
                    })?;
                    if v.is_infinite() {
                        return Err(LandmarkCsvError::Infinite {
                            source_name: src(),
                            line,
                            column: wanted[k].clone(),
                            cell: text.to_string(),
                        });
                    }
                    v
                };
                if k == 0 {
                    if v.is_nan() {
                        return Err(LandmarkCsvError::FrameMissing {
                            source_name: src(),
                            line,
                        });
                    }
                    if v < 0.0 || v.fract() != 0.0 || v > MAX_FRAME {
                        return Err(LandmarkCsvError::FrameNotWhole {
                            source_name: src(),
                            line,
                            value: v,
                        });
                    }
                    let frame = v as u64;
                    if let Some(first) = seen.insert(frame, line) {
                        return Err(LandmarkCsvError::FrameRepeated {
                            source_name: src(),
                            line,
                            frame,
                            first,
                        });
                    }
                    frames.push(frame);
                } else {
                    values.push(v);
                }
            }
        }
        Ok(LandmarkSequence { frames, values })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when the file held no frame.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The frame numbers, in file order.
    pub fn frames(&self) -> &[u64] {
        &self.frames
    }

    /// Row `i`'s 63 values (NaN where missing). Panics if `i ≥ len()`.
    pub fn values(&self, i: usize) -> &[f64] {
        &self.values[i * 3 * LANDMARK_COUNT..(i + 1) * 3 * LANDMARK_COUNT]
    }

    /// Row `i`'s landmarks, `None` when a value is missing (or `i ≥ len()`).
    pub fn landmarks(&self, i: usize) -> Option<Landmarks> {
        (i < self.len())
            .then(|| landmarks_from_flat(self.values(i)))
            .flatten()
    }
}

/// A cell without surrounding blanks and quotes.
fn cell(s: &str) -> &str {
    let t = s.trim();
    t.strip_prefix('"')
        .and_then(|t| t.strip_suffix('"'))
        .map_or(t, str::trim)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> String {
        let mut h = String::from("frame");
        for i in 0..LANDMARK_COUNT {
            h += &format!(",x{i},y{i},z{i}");
        }
        h
    }

    fn row(frame: &str, v: f64) -> String {
        let mut r = frame.to_string();
        for i in 0..3 * LANDMARK_COUNT {
            r += &format!(",{}", v + i as f64 * 1e-3);
        }
        r
    }

    fn parse(text: &str) -> Result<LandmarkSequence, LandmarkCsvError> {
        LandmarkSequence::parse(text.as_bytes(), "t.csv")
    }

    #[test]
    fn values_land_in_their_landmark_and_axis() {
        let text = format!(
            "{}\r\n{}\r\n{}\n",
            header(),
            row("3", 0.5),
            row("\"4\"", 1.0)
        );
        let s = parse(&text).unwrap();
        assert_eq!(s.frames(), &[3, 4]);
        let lm = s.landmarks(1).unwrap();
        // Landmark 5, axis y is value 3·5 + 1 = 16.
        assert!((lm[5].y - (1.0 + 16e-3)).abs() < 1e-12);
        assert!(s.landmarks(2).is_none());
    }

    #[test]
    fn columns_in_another_order_and_extra_columns_are_read_by_name() {
        let h = header();
        let names: Vec<&str> = h.split(',').collect();
        let r = row("9", 0.0);
        let cells: Vec<&str> = r.split(',').collect();
        let rev_h: Vec<&str> = names.iter().rev().copied().chain(["note"]).collect();
        let rev_r: Vec<&str> = cells.iter().rev().copied().chain(["hi"]).collect();
        let s = parse(&format!("{}\n{}\n", rev_h.join(","), rev_r.join(","))).unwrap();
        assert_eq!(s.frames(), &[9]);
        assert!((s.values(0)[62] - 62e-3).abs() < 1e-12);
    }

    #[test]
    fn missing_values_keep_the_frame_without_landmarks() {
        let mut r = row("0", 0.0);
        r = r.replacen(",0.001,", ",nan,", 1);
        let s = parse(&format!("{}\n{r}\n", header())).unwrap();
        assert_eq!(s.len(), 1);
        assert!(s.values(0)[1].is_nan());
        assert!(s.landmarks(0).is_none());
    }

    #[test]
    fn each_fault_is_named() {
        let h = header();
        let e = |t: String| parse(&t).unwrap_err();
        assert!(matches!(
            e(String::new()),
            LandmarkCsvError::EmptyHeader { .. }
        ));
        assert!(matches!(
            e(h.replace(',', ";")),
            LandmarkCsvError::Separator {
                separator: "semicolons",
                ..
            }
        ));
        assert!(matches!(
            e(h.replace(",z20", "")),
            LandmarkCsvError::MissingColumn { column, .. } if column == "z20"
        ));
        assert!(matches!(
            e(h.replace(",z20", ",x3")),
            LandmarkCsvError::DuplicateColumn { column, .. } if column == "x3"
        ));
        assert!(matches!(
            e(format!("{h},x0")),
            LandmarkCsvError::DuplicateColumn { column, .. } if column == "x0"
        ));
        assert!(matches!(
            e(format!("{h}\n{},1\n", row("0", 0.0))),
            LandmarkCsvError::CellCount {
                line: 2,
                cells: 65,
                header: 64,
                ..
            }
        ));
        assert!(matches!(
            e(format!("{h}\n{}\n", row("0", 0.0).replacen(",0.002,", ",abc,", 1))),
            LandmarkCsvError::NotANumber { line: 2, column, cell, .. } if column == "z0" && cell == "abc"
        ));
        assert!(matches!(
            e(format!("{h}\n{}\n", row("0", 0.0).replacen(",0.002,", ",-inf,", 1))),
            LandmarkCsvError::Infinite { column, .. } if column == "z0"
        ));
        assert!(matches!(
            e(format!("{h}\n{}\n", row("", 0.0))),
            LandmarkCsvError::FrameMissing { line: 2, .. }
        ));
        for bad in ["-1", "2.5", "1e300"] {
            assert!(matches!(
                e(format!("{h}\n{}\n", row(bad, 0.0))),
                LandmarkCsvError::FrameNotWhole { line: 2, .. }
            ));
        }
        let err = e(format!("{h}\n{}\n{}\n", row("4", 0.0), row("4", 0.0)));
        assert_eq!(
            err,
            LandmarkCsvError::FrameRepeated {
                source_name: "t.csv".into(),
                line: 3,
                frame: 4,
                first: 2
            }
        );
        assert_eq!(
            err.to_string(),
            "t.csv: line 3: frame 4 appears again (first on line 2)"
        );
    }
}
