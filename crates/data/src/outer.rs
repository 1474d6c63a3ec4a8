//! Outer-policy training samples: camera frames and arm–hand states at step t, the H commands
//! sent at t + 1 … t + H as labels.

use std::path::PathBuf;

use crate::description::DatasetDescription;
use crate::episode::{CameraFrames, Episode};
use crate::error::{Error, Result, check_buffer};
use crate::format::names;
use crate::signal::{Element, Signal, copy_into};

/// Borrowed signals of one pair, resolved once at construction.
#[derive(Clone, Debug)]
struct PairRefs<'a> {
    arm_q: Option<&'a Signal>,
    arm_effort: Option<&'a Signal>,
    arm_command: Option<&'a Signal>,
    hand_q: &'a Signal,
    hand_effort: &'a Signal,
    hand_command: &'a Signal,
}

#[derive(Clone, Debug)]
struct EpisodeRefs<'a> {
    len: usize,
    first: usize,
    pairs: Vec<PairRefs<'a>>,
    cameras: Vec<&'a CameraFrames>,
}

/// Every outer-policy sample of a set of complete-task episodes.
///
/// Sample (episode e, step t):
/// * **images**: for each selected camera, the latest frame whose frame step is ≤ t (never a
///   future frame);
/// * **state** (`state_dim` values): for each pair in order, `[arm_q, arm_effort, hand_q,
///   hand_effort]` at step t — 7 + 7 + 20 + 20 = 54 per pair for the paper's robots (the arm
///   parts are absent for a pair without an arm);
/// * **actions** (`H × action_dim`): row k holds, for each pair in order, `[arm_command,
///   hand_command]` at step t + 1 + k — the commands that were **sent** (after the safety
///   guards; `hand_command_raw` is never used). Rows past the episode end repeat the last
///   command (step T − 1) and have mask 0; valid rows have mask 1 (the valid rows are always a
///   prefix).
///
/// Steps t run from t₀ to T − 2, where t₀ is the latest first-frame step over the selected
/// cameras (0 without cameras), so every sample has a frame from each camera and at least one
/// valid action row. An episode with T < 2 contributes nothing.
///
/// For an outer policy that predicts a latent of the hand commands (an H-VAE), use
/// [`fill_hand_actions`](Self::fill_hand_actions) to get one pair's `H × hand_dof` command
/// window, encode it, and [`fill_arm_actions`](Self::fill_arm_actions) for the arm part; the
/// mask applies to both.
///
/// Only borrowed references and an O(episodes) index are stored; the `fill_*` methods copy one
/// sample into caller buffers and never allocate.
#[derive(Clone, Debug)]
pub struct OuterSamples<'a> {
    episodes: Vec<EpisodeRefs<'a>>,
    /// starts[e] = first sample of episode e; starts[len] = total.
    starts: Vec<usize>,
    dims: Vec<(usize, usize)>,
    camera_names: Vec<String>,
    camera_frame_len: Vec<usize>,
    horizon: usize,
    state_dim: usize,
    action_dim: usize,
}

impl<'a> OuterSamples<'a> {
    /// Samples with horizon H = `horizon` (≥ 1) and every camera of the description.
    pub fn new(
        episodes: &'a [Episode],
        description: &DatasetDescription,
        horizon: usize,
    ) -> Result<Self> {
        let cams: Vec<&str> = description
            .cameras
            .iter()
            .map(|c| c.name.as_str())
            .collect();
        Self::with_cameras(episodes, description, horizon, &cams)
    }

    /// Samples with horizon H = `horizon` (≥ 1) and the cameras `cameras`, in that order.
    ///
    /// Every episode is validated against `description` and must hold, for each pair,
    /// `hand_command` and (with an arm) `arm_q`, `arm_effort`, `arm_command`, and at least one
    /// frame from each selected camera; errors name `<episode e>` and the tensor.
    pub fn with_cameras(
        episodes: &'a [Episode],
        description: &DatasetDescription,
        horizon: usize,
        cameras: &[&str],
    ) -> Result<Self> {
        if horizon == 0 {
            return Err(Error::Config("outer samples need H ≥ 1 (got 0)".into()));
        }
        let mut camera_frame_len = Vec::with_capacity(cameras.len());
        for name in cameras {
            let c = description.camera_index(name)?;
            camera_frame_len.push(description.cameras[c].frame_len());
        }
        let dims: Vec<(usize, usize)> = description
            .pairs
            .iter()
            .map(|p| (p.arm_dof(), p.hand_dof()))
            .collect();
        let state_dim = dims.iter().map(|(a, h)| 2 * a + 2 * h).sum();
        let action_dim = dims.iter().map(|(a, h)| a + h).sum();

        let mut refs = Vec::with_capacity(episodes.len());
        let mut starts = Vec::with_capacity(episodes.len() + 1);
        let mut total = 0usize;
        for (e, ep) in episodes.iter().enumerate() {
            let file = PathBuf::from(format!("<episode {e}>"));
            ep.validate_as(description, &file)?;
            let missing = |tensor: String| Error::MissingTensor {
                file: file.clone(),
                tensor,
            };
            let mut pairs = Vec::with_capacity(ep.pairs.len());
            for (k, (rec, desc)) in ep.pairs.iter().zip(&description.pairs).enumerate() {
                let need = |sig: Option<&'a Signal>, field: &str| {
                    sig.ok_or_else(|| missing(names::pair(k, field)))
                };
                let hand_command = need(rec.hand_command.as_ref(), names::HAND_COMMAND)?;
                let (arm_q, arm_effort, arm_command) = if desc.has_arm() {
                    (
                        Some(need(rec.arm_q.as_ref(), names::ARM_Q)?),
                        Some(need(rec.arm_effort.as_ref(), names::ARM_EFFORT)?),
                        Some(need(rec.arm_command.as_ref(), names::ARM_COMMAND)?),
                    )
                } else {
                    (None, None, None)
                };
                pairs.push(PairRefs {
                    arm_q,
                    arm_effort,
                    arm_command,
                    hand_q: &rec.hand_q,
                    hand_effort: &rec.hand_effort,
                    hand_command,
                });
            }
            let mut cams = Vec::with_capacity(cameras.len());
            let mut first = 0;
            for name in cameras {
                let frames = ep
                    .cameras
                    .get(*name)
                    .ok_or_else(|| missing(names::camera_images(name)))?;
                let Some(&s0) = frames.steps().first() else {
                    return Err(Error::invalid(
                        &file,
                        names::camera_steps(name),
                        "the camera has no frames; outer samples need at least one",
                    ));
                };
                first = first.max(s0);
                cams.push(frames);
            }
            let len = ep.len();
            starts.push(total);
            total += len.saturating_sub(1).saturating_sub(first);
            refs.push(EpisodeRefs {
                len,
                first,
                pairs,
                cameras: cams,
            });
        }
        starts.push(total);
        Ok(OuterSamples {
            episodes: refs,
            starts,
            dims,
            camera_names: cameras.iter().map(|c| c.to_string()).collect(),
            camera_frame_len,
            horizon,
            state_dim,
            action_dim,
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Horizon H.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Number of pairs.
    pub fn pairs(&self) -> usize {
        self.dims.len()
    }

    /// Arm joints of pair `pair` (0 without an arm).
    pub fn arm_dof(&self, pair: usize) -> Result<usize> {
        self.pair_dims(pair).map(|d| d.0)
    }

    /// Hand joints of pair `pair`.
    pub fn hand_dof(&self, pair: usize) -> Result<usize> {
        self.pair_dims(pair).map(|d| d.1)
    }

    fn pair_dims(&self, pair: usize) -> Result<(usize, usize)> {
        self.dims.get(pair).copied().ok_or(Error::OutOfRange {
            what: "pair",
            index: pair,
            len: self.dims.len(),
        })
    }

    /// Length of a state buffer: Σ_pairs 2 · (arm_dof + hand_dof).
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Values per action row: Σ_pairs (arm_dof + hand_dof).
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Length of an actions buffer: H · action_dim.
    pub fn actions_len(&self) -> usize {
        self.horizon * self.action_dim
    }

    /// The selected cameras, in image-index order.
    pub fn camera_names(&self) -> &[String] {
        &self.camera_names
    }

    /// Bytes of one frame of selected camera `camera` (height · width · 3).
    pub fn frame_len(&self, camera: usize) -> Result<usize> {
        self.camera_frame_len
            .get(camera)
            .copied()
            .ok_or(Error::OutOfRange {
                what: "camera",
                index: camera,
                len: self.camera_frame_len.len(),
            })
    }

    /// The sample numbers of episode `e`.
    pub fn sample_range(&self, e: usize) -> Result<std::ops::Range<usize>> {
        if e >= self.episodes.len() {
            return Err(Error::OutOfRange {
                what: "episode",
                index: e,
                len: self.episodes.len(),
            });
        }
        Ok(self.starts[e]..self.starts[e + 1])
    }

    /// The (episode, t) of sample `i`.
    pub fn sample(&self, i: usize) -> Result<(usize, usize)> {
        if i >= self.len() {
            return Err(Error::OutOfRange {
                what: "sample",
                index: i,
                len: self.len(),
            });
        }
        let e = self.starts.partition_point(|&s| s <= i) - 1;
        Ok((e, self.episodes[e].first + (i - self.starts[e])))
    }

    /// Number of valid (unpadded) action rows of sample `i`: min(H, T − 1 − t).
    pub fn valid_rows(&self, i: usize) -> Result<usize> {
        let (e, t) = self.sample(i)?;
        Ok(self.horizon.min(self.episodes[e].len - 1 - t))
    }

    /// Index of the frame of selected camera `camera` used by sample `i`.
    pub fn frame_index(&self, i: usize, camera: usize) -> Result<usize> {
        let (e, t) = self.sample(i)?;
        let frames = self.episodes[e]
            .cameras
            .get(camera)
            .ok_or(Error::OutOfRange {
                what: "camera",
                index: camera,
                len: self.camera_names.len(),
            })?;
        // t ≥ first ≥ the camera's first frame step, so a frame exists.
        frames.latest_at(t).ok_or(Error::OutOfRange {
            what: "frame",
            index: t,
            len: frames.len(),
        })
    }

    /// The frame of selected camera `camera` for sample `i`: `height × width × 3` bytes, RGB,
    /// row-major, borrowed from the episode.
    pub fn frame(&self, i: usize, camera: usize) -> Result<&'a [u8]> {
        let f = self.frame_index(i, camera)?;
        let (e, _) = self.sample(i)?;
        let frames: &'a CameraFrames = self.episodes[e].cameras[camera];
        frames.frame(f).ok_or(Error::OutOfRange {
            what: "frame",
            index: f,
            len: frames.len(),
        })
    }

    /// Writes the state of sample `i` (length [`state_dim`](Self::state_dim)) as f32.
    pub fn fill_state(&self, i: usize, state: &mut [f32]) -> Result<()> {
        self.state_impl(i, state)
    }

    /// [`fill_state`](Self::fill_state) in f64.
    pub fn fill_state_f64(&self, i: usize, state: &mut [f64]) -> Result<()> {
        self.state_impl(i, state)
    }

    /// Writes the action labels of sample `i` (`actions`: H × action_dim) and the mask (`mask`:
    /// H values, 1 valid, 0 padded) as f32.
    pub fn fill_actions(&self, i: usize, actions: &mut [f32], mask: &mut [f32]) -> Result<()> {
        self.actions_impl(i, actions)?;
        self.mask_impl(i, mask)
    }

    /// [`fill_actions`](Self::fill_actions) in f64.
    pub fn fill_actions_f64(&self, i: usize, actions: &mut [f64], mask: &mut [f64]) -> Result<()> {
        self.actions_impl(i, actions)?;
        self.mask_impl(i, mask)
    }

    /// Writes the mask of sample `i` (H values, 1 valid, 0 padded).
    pub fn fill_mask(&self, i: usize, mask: &mut [f32]) -> Result<()> {
        self.mask_impl(i, mask)
    }

    /// Writes the arm commands of pair `pair` for sample `i`: H × arm_dof, padded like the
    /// actions (empty for a pair without an arm).
    pub fn fill_arm_actions(&self, i: usize, pair: usize, out: &mut [f32]) -> Result<()> {
        self.part_impl(i, pair, out, |p| p.arm_command, 0)
    }

    /// Writes the hand commands (after the guards) of pair `pair` for sample `i`: H × hand_dof,
    /// padded like the actions — the window an H-VAE encodes.
    pub fn fill_hand_actions(&self, i: usize, pair: usize, out: &mut [f32]) -> Result<()> {
        self.part_impl(i, pair, out, |p| Some(p.hand_command), 1)
    }

    fn state_impl<E: Element>(&self, i: usize, state: &mut [E]) -> Result<()> {
        check_buffer("outer state buffer", state, self.state_dim)?;
        let (e, t) = self.sample(i)?;
        let mut o = 0;
        for p in &self.episodes[e].pairs {
            let parts = [p.arm_q, p.arm_effort, Some(p.hand_q), Some(p.hand_effort)];
            for s in parts.into_iter().flatten() {
                let row = s.row(t);
                copy_into(&mut state[o..o + row.len()], row);
                o += row.len();
            }
        }
        Ok(())
    }

    fn actions_impl<E: Element>(&self, i: usize, actions: &mut [E]) -> Result<()> {
        check_buffer("outer actions buffer", actions, self.actions_len())?;
        let (e, t) = self.sample(i)?;
        let ep = &self.episodes[e];
        for (k, row) in actions.chunks_exact_mut(self.action_dim).enumerate() {
            let s = (t + 1 + k).min(ep.len - 1);
            let mut o = 0;
            for p in &ep.pairs {
                for sig in [p.arm_command, Some(p.hand_command)].into_iter().flatten() {
                    let src = sig.row(s);
                    copy_into(&mut row[o..o + src.len()], src);
                    o += src.len();
                }
            }
        }
        Ok(())
    }

    fn mask_impl<E: Element>(&self, i: usize, mask: &mut [E]) -> Result<()> {
        check_buffer("outer mask buffer", mask, self.horizon)?;
        let valid = self.valid_rows(i)?;
        for (k, m) in mask.iter_mut().enumerate() {
            *m = if k < valid { E::ONE } else { E::ZERO };
        }
        Ok(())
    }

    fn part_impl(
        &self,
        i: usize,
        pair: usize,
        out: &mut [f32],
        pick: impl Fn(&PairRefs<'a>) -> Option<&'a Signal>,
        which: usize,
    ) -> Result<()> {
        let (arm, hand) = self.pair_dims(pair)?;
        let d = if which == 0 { arm } else { hand };
        check_buffer(
            if which == 0 {
                "outer arm actions buffer"
            } else {
                "outer hand actions buffer"
            },
            out,
            self.horizon * d,
        )?;
        let (e, t) = self.sample(i)?;
        let ep = &self.episodes[e];
        let Some(sig) = pick(&ep.pairs[pair]) else {
            return Ok(()); // a pair without an arm: the buffer is empty
        };
        if d == 0 {
            return Ok(());
        }
        for (k, row) in out.chunks_exact_mut(d).enumerate() {
            copy_into(row, sig.row((t + 1 + k).min(ep.len - 1)));
        }
        Ok(())
    }
}
