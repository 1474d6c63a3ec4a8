//! `meta/stats.json`: per feature and dimension, min, max, mean, std, count and the quantiles
//! LeRobot 0.4 writes (q01, q10, q50, q90, q99), over every exported frame. Images: per
//! channel on [0, 1] (8-bit value / 255), shaped [3, 1, 1] as LeRobot stores them.

use std::collections::BTreeMap;

use serde_json::{Value, json};

use crate::{Column, Feature};

/// The quantiles written, as fractions.
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// One feature's statistics, one entry per dimension (per channel for images).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureStats {
    /// Minimum per dimension.
    pub min: Vec<f64>,
    /// Maximum per dimension.
    pub max: Vec<f64>,
    /// Mean per dimension.
    pub mean: Vec<f64>,
    /// Population standard deviation per dimension.
    pub std: Vec<f64>,
    /// Frames counted.
    pub count: u64,
    /// Quantiles per dimension, in the order of [`QUANTILES`] (linear interpolation between
    /// order statistics, numpy's default).
    pub quantiles: Vec<Vec<f64>>,
    /// Image statistics are written with shape [3, 1, 1].
    pub image: bool,
    /// Integer features write min and max as integers.
    pub integer: bool,
}

impl FeatureStats {
    /// No dimensions yet, over `count` frames.
    fn empty(count: u64, image: bool, integer: bool) -> Self {
        FeatureStats {
            min: Vec::new(),
            max: Vec::new(),
            mean: Vec::new(),
            std: Vec::new(),
            count,
            quantiles: vec![Vec::new(); QUANTILES.len()],
            image,
            integer,
        }
    }

    /// The `stats.json` entry.
    pub fn to_json(&self) -> Value {
        let wrap = |v: &[f64]| -> Value {
            if self.image {
                json!(v.iter().map(|x| json!([[x]])).collect::<Vec<_>>())
            } else {
                json!(v)
            }
        };
        let ints = |v: &[f64]| -> Value {
            if self.integer {
                json!(v.iter().map(|x| *x as i64).collect::<Vec<_>>())
            } else {
                wrap(v)
            }
        };
        let mut m = serde_json::Map::new();
        m.insert("min".into(), ints(&self.min));
        m.insert("max".into(), ints(&self.max));
        m.insert("mean".into(), wrap(&self.mean));
        m.insert("std".into(), wrap(&self.std));
        m.insert("count".into(), json!([self.count]));
        for ((name, _), q) in QUANTILES.iter().zip(&self.quantiles) {
            m.insert((*name).into(), wrap(q));
        }
        Value::Object(m)
    }
}

/// numpy's linear quantile of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

enum Acc {
    Values {
        columns: Vec<Vec<f64>>,
        integer: bool,
        frames: u64,
    },
    Image {
        hist: Box<[[u64; 256]; 3]>,
        frames: u64,
    },
}

/// Collects every episode's columns.
#[derive(Default)]
pub(crate) struct Accumulator {
    features: BTreeMap<String, Acc>,
}

impl Accumulator {
    pub fn add(&mut self, features: &[Feature]) {
        for f in features {
            let image = match &f.column {
                Column::Image { pngs, hist } => Some((hist, pngs.len())),
                Column::Video { frames, hist, .. } => Some((hist, *frames)),
                _ => None,
            };
            if let Some((hist, count)) = image {
                let acc = self.features.entry(f.name.clone()).or_insert(Acc::Image {
                    hist: Box::new([[0; 256]; 3]),
                    frames: 0,
                });
                if let Acc::Image { hist: h, frames } = acc {
                    for (hc, c) in h.iter_mut().zip(hist.iter()) {
                        for (a, b) in hc.iter_mut().zip(c) {
                            *a += b;
                        }
                    }
                    *frames += count as u64;
                }
                continue;
            }
            let (values, width, integer): (Vec<f64>, usize, bool) = match &f.column {
                Column::F32 { width, values } => {
                    (values.iter().map(|&v| v as f64).collect(), *width, false)
                }
                Column::F64(v) => (v.clone(), 1, false),
                Column::I64 { width, values } => {
                    (values.iter().map(|&v| v as f64).collect(), *width, true)
                }
                Column::Image { .. } | Column::Video { .. } => continue,
            };
            let acc = self.features.entry(f.name.clone()).or_insert(Acc::Values {
                columns: vec![Vec::new(); width],
                integer,
                frames: 0,
            });
            if let Acc::Values {
                columns, frames, ..
            } = acc
            {
                for row in values.chunks_exact(width.max(1)) {
                    for (c, v) in columns.iter_mut().zip(row) {
                        c.push(*v);
                    }
                }
                *frames += (values.len() / width.max(1)) as u64;
            }
        }
    }

    pub fn finish(self) -> BTreeMap<String, FeatureStats> {
        self.features
            .into_iter()
            .map(|(name, acc)| {
                let stats = match acc {
                    Acc::Values {
                        mut columns,
                        integer,
                        frames,
                    } => {
                        let mut s = FeatureStats::empty(frames, false, integer);
                        for c in &mut columns {
                            c.sort_by(f64::total_cmp);
                            let n = c.len().max(1) as f64;
                            let mean = c.iter().sum::<f64>() / n;
                            let var = c.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
                            s.min.push(c.first().copied().unwrap_or(0.0));
                            s.max.push(c.last().copied().unwrap_or(0.0));
                            s.mean.push(mean);
                            s.std.push(var.sqrt());
                            for (qv, (_, q)) in s.quantiles.iter_mut().zip(QUANTILES) {
                                qv.push(if c.is_empty() { 0.0 } else { quantile(c, q) });
                            }
                        }
                        s
                    }
                    Acc::Image { hist, frames } => {
                        let mut s = FeatureStats::empty(frames, true, false);
                        for h in hist.iter() {
                            let n: u64 = h.iter().sum();
                            let nf = n.max(1) as f64;
                            let x = |v: usize| v as f64 / 255.0;
                            let mean = h
                                .iter()
                                .enumerate()
                                .map(|(v, &c)| c as f64 * x(v))
                                .sum::<f64>()
                                / nf;
                            let var = h
                                .iter()
                                .enumerate()
                                .map(|(v, &c)| c as f64 * (x(v) - mean).powi(2))
                                .sum::<f64>()
                                / nf;
                            s.min.push(x(h.iter().position(|&c| c > 0).unwrap_or(0)));
                            s.max.push(x(h.iter().rposition(|&c| c > 0).unwrap_or(0)));
                            s.mean.push(mean);
                            s.std.push(var.sqrt());
                            // The value at fractional rank q·(n − 1), interpolated, read off the
                            // cumulative histogram.
                            let at = |rank: u64| -> f64 {
                                let mut seen = 0;
                                for (v, &c) in h.iter().enumerate() {
                                    seen += c;
                                    if seen > rank {
                                        return x(v);
                                    }
                                }
                                1.0
                            };
                            for (qv, (_, q)) in s.quantiles.iter_mut().zip(QUANTILES) {
                                let pos = q * (n.saturating_sub(1)) as f64;
                                let (lo, hi) = (at(pos.floor() as u64), at(pos.ceil() as u64));
                                qv.push(lo + (hi - lo) * (pos - pos.floor()));
                            }
                        }
                        s
                    }
                };
                (name, stats)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0, 10.0];
        // numpy.quantile(v, [0.1, 0.5, 0.9]) = [1.4, 3.0, 7.6]
        assert!((quantile(&v, 0.1) - 1.4).abs() < 1e-12);
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert!((quantile(&v, 0.9) - 7.6).abs() < 1e-12);
    }
}
