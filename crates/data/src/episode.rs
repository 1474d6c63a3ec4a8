//! [`Episode`]: one recorded demonstration, its per-pair signals, events and camera frames, and
//! the checks it must pass before it is written.

use std::collections::BTreeMap;
use std::path::Path;

use crate::description::DatasetDescription;
use crate::error::{Error, Result};
use crate::format::names;
use crate::signal::Signal;

/// Conventional metadata key: the task the episode demonstrates.
pub const META_TASK: &str = "task";
/// Conventional metadata key: why the episode ended in a fault.
pub const META_FAULT_REASON: &str = "fault_reason";
/// Conventional metadata key: who teleoperated.
pub const META_OPERATOR: &str = "operator";
/// Conventional metadata key: privileged numbers about the episode's scene as it began (a
/// simulator's object placements; what an oracle policy may read), a JSON array of finite
/// numbers. Read it with [`Episode::scene_state`].
pub const META_SCENE_STATE: &str = "scene_state";

/// What happened at an [`Event`]. Built-in kinds have fixed codes (see [`EventKind::code`]);
/// anything else is [`EventKind::Other`], stored with a code ≥ [`EventKind::OTHER_BASE`] and a
/// string table in the episode metadata.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// The clutch drove the execution index forward (code 0).
    Forward,
    /// The clutch drove the execution index backward (code 1).
    Backward,
    /// The clutch held the execution index (code 2).
    Hold,
    /// The execution index reached the start of the skill (code 3).
    AtStart,
    /// The execution index reached the end of the skill (code 4).
    AtEnd,
    /// The operator or the selector chose another skill (code 5).
    Reselect,
    /// The copilot waited (for a selection, for the hand to reach the start posture) (code 6).
    Waiting,
    /// A safety guard clamped the hand command (code 7).
    GuardClamp,
    /// A watchdog fired (code 8).
    Watchdog,
    /// A fault stopped the episode (code 9).
    Fault,
    /// The operator stopped the episode (code 10).
    OperatorStop,
    /// The operator labelled the outcome; `value` 1 success, 0 failure (code 11).
    SuccessLabel,
    /// Any other kind, by name (non-empty, not a built-in name).
    Other(String),
}

impl EventKind {
    /// Codes of [`EventKind::Other`] kinds start here: code `OTHER_BASE + k` is entry k of the
    /// `nestdex.event_kinds` metadata table.
    pub const OTHER_BASE: i64 = 1000;

    /// The built-in kinds, in code order (code = position).
    pub const BUILTIN: [EventKind; 12] = [
        EventKind::Forward,
        EventKind::Backward,
        EventKind::Hold,
        EventKind::AtStart,
        EventKind::AtEnd,
        EventKind::Reselect,
        EventKind::Waiting,
        EventKind::GuardClamp,
        EventKind::Watchdog,
        EventKind::Fault,
        EventKind::OperatorStop,
        EventKind::SuccessLabel,
    ];

    /// The code of a built-in kind (0 … 11), `None` for [`EventKind::Other`].
    pub fn code(&self) -> Option<i64> {
        Self::BUILTIN
            .iter()
            .position(|k| k == self)
            .map(|p| p as i64)
    }

    /// The built-in kind with `code`, if any.
    pub fn from_code(code: i64) -> Option<EventKind> {
        usize::try_from(code)
            .ok()
            .and_then(|c| Self::BUILTIN.get(c).cloned())
    }

    /// The kind's name: `forward`, `backward`, `hold`, `at_start`, `at_end`, `reselect`,
    /// `waiting`, `guard_clamp`, `watchdog`, `fault`, `operator_stop`, `success_label`, or the
    /// name of an [`EventKind::Other`].
    pub fn name(&self) -> &str {
        match self {
            EventKind::Forward => "forward",
            EventKind::Backward => "backward",
            EventKind::Hold => "hold",
            EventKind::AtStart => "at_start",
            EventKind::AtEnd => "at_end",
            EventKind::Reselect => "reselect",
            EventKind::Waiting => "waiting",
            EventKind::GuardClamp => "guard_clamp",
            EventKind::Watchdog => "watchdog",
            EventKind::Fault => "fault",
            EventKind::OperatorStop => "operator_stop",
            EventKind::SuccessLabel => "success_label",
            EventKind::Other(name) => name,
        }
    }

    /// The kind called `name`: a built-in kind when the name is one, else [`EventKind::Other`].
    pub fn from_name(name: &str) -> EventKind {
        Self::BUILTIN
            .iter()
            .find(|k| k.name() == name)
            .cloned()
            .unwrap_or_else(|| EventKind::Other(name.to_string()))
    }
}

/// One event: at control `step`, for `pair` (`None`: the whole episode), of `kind`, with a
/// kind-dependent `value` (0 when the kind has none).
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    /// Control step (row index) the event belongs to.
    pub step: usize,
    /// Pair index, or `None` for an event about the whole episode (stored as −1).
    pub pair: Option<usize>,
    /// What happened.
    pub kind: EventKind,
    /// A kind-dependent value (finite).
    pub value: f64,
}

/// RGB frames from one camera: `len()` frames of `height × width × 3` bytes, each tagged with
/// the control step at which it was taken.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraFrames {
    height: usize,
    width: usize,
    steps: Vec<usize>,
    images: Vec<u8>,
}

impl CameraFrames {
    /// No frames yet, of `height × width`.
    pub fn new(height: usize, width: usize) -> Self {
        CameraFrames {
            height,
            width,
            steps: Vec::new(),
            images: Vec::new(),
        }
    }

    /// Frames from their steps and the images, `[N, height, width, 3]` row-major.
    pub fn from_parts(
        height: usize,
        width: usize,
        steps: Vec<usize>,
        images: Vec<u8>,
    ) -> Result<Self> {
        let expected = steps.len() * height * width * 3;
        if images.len() != expected {
            return Err(Error::length(
                format!(
                    "camera images for {} frames of {height}×{width}×3",
                    steps.len()
                ),
                expected,
                images.len(),
            ));
        }
        Ok(CameraFrames {
            height,
            width,
            steps,
            images,
        })
    }

    /// Reserves room for `frames` more frames, so pushing that many does not allocate.
    pub fn reserve(&mut self, frames: usize) {
        self.steps.reserve(frames);
        self.images.reserve(frames.saturating_mul(self.frame_len()));
    }

    /// Appends the frame taken at control `step` (`height · width · 3` bytes, row-major RGB).
    pub fn push(&mut self, step: usize, image: &[u8]) -> Result<()> {
        if image.len() != self.frame_len() {
            return Err(Error::length("camera frame", self.frame_len(), image.len()));
        }
        self.steps.push(step);
        self.images.extend_from_slice(image);
        Ok(())
    }

    /// Image height.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Image width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Bytes of one frame.
    pub fn frame_len(&self) -> usize {
        self.height * self.width * 3
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// True when there are no frames.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The control step of every frame.
    pub fn steps(&self) -> &[usize] {
        &self.steps
    }

    /// All frames, `[N, height, width, 3]` row-major.
    pub fn images(&self) -> &[u8] {
        &self.images
    }

    /// Frame `i`, or `None` past the end.
    pub fn frame(&self, i: usize) -> Option<&[u8]> {
        let n = self.frame_len();
        (i < self.len()).then(|| &self.images[i * n..(i + 1) * n])
    }

    /// Index of the latest frame taken at or before control `step` (steps are strictly
    /// increasing in a valid episode), `None` when the first frame is later.
    pub fn latest_at(&self, step: usize) -> Option<usize> {
        self.steps.partition_point(|&s| s <= step).checked_sub(1)
    }
}

/// The signals of one arm–hand pair, one row per control step.
///
/// `hand_q` and `hand_effort` are always present; everything else is optional (absent in skill
/// demonstrations). Arm signals are allowed only when the pair has arm joints.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRecord {
    /// Measured hand joint positions `[T, hand_dof]`.
    pub hand_q: Signal,
    /// Measured hand joint efforts `[T, hand_dof]`.
    pub hand_effort: Signal,
    /// Hand command before the safety guards `[T, hand_dof]`.
    pub hand_command_raw: Option<Signal>,
    /// Hand command sent to the hand, after the safety guards `[T, hand_dof]`.
    pub hand_command: Option<Signal>,
    /// Measured arm joint positions `[T, arm_dof]`.
    pub arm_q: Option<Signal>,
    /// Measured arm joint efforts `[T, arm_dof]`.
    pub arm_effort: Option<Signal>,
    /// Arm command before the safety guards (the mapped leader joints, or the policy's
    /// output) `[T, arm_dof]`.
    pub arm_command_raw: Option<Signal>,
    /// Arm command sent to the arm, after the safety guards `[T, arm_dof]`.
    pub arm_command: Option<Signal>,
    /// The 1-DoF clutch reading `[T]`.
    pub clutch: Option<Vec<f64>>,
    /// The active skill index `[T]` (position in `dataset.json` skills; −1: none).
    pub skill: Option<Vec<i64>>,
    /// The execution index r `[T]` (−1: no skill executing).
    pub exec: Option<Vec<i64>>,
}

impl PairRecord {
    /// A record with only the measured hand signals.
    pub fn new(hand_q: Signal, hand_effort: Signal) -> Self {
        PairRecord {
            hand_q,
            hand_effort,
            hand_command_raw: None,
            hand_command: None,
            arm_q: None,
            arm_effort: None,
            arm_command_raw: None,
            arm_command: None,
            clutch: None,
            skill: None,
            exec: None,
        }
    }
}

/// One recorded episode: time stamps, per-pair signals, events, outcome, camera frames and
/// string metadata. The same type holds skill demonstrations (time + hand q/effort) and
/// complete-task demonstrations.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Time stamps in seconds `[T]`, finite and strictly increasing.
    pub time: Vec<f64>,
    /// One record per pair of the description, in order.
    pub pairs: Vec<PairRecord>,
    /// Events, in non-decreasing step order.
    pub events: Vec<Event>,
    /// Outcome: `Some(true)` success, `Some(false)` failure, `None` not labelled.
    pub success: Option<bool>,
    /// Frames per camera name (each name must be in the description).
    pub cameras: BTreeMap<String, CameraFrames>,
    /// Free string metadata ([`META_TASK`], [`META_FAULT_REASON`], …); keys starting with
    /// `nestdex.` are reserved.
    pub metadata: BTreeMap<String, String>,
}

impl Episode {
    /// A skill demonstration: time stamps and one hand's measured positions and efforts.
    pub fn skill_demo(time: Vec<f64>, hand_q: Signal, hand_effort: Signal) -> Self {
        Episode {
            time,
            pairs: vec![PairRecord::new(hand_q, hand_effort)],
            events: Vec::new(),
            success: None,
            cameras: BTreeMap::new(),
            metadata: BTreeMap::new(),
        }
    }

    /// The episode's [`META_SCENE_STATE`]: `None` when it has none; an
    /// [`Error::Invalid`] naming the entry when it is not a JSON array of finite numbers.
    ///
    /// ```
    /// use nestdex_data::{Episode, Signal};
    /// let mut ep = Episode::skill_demo(vec![0.0], Signal::zeros(1, 2), Signal::zeros(1, 2));
    /// assert_eq!(ep.scene_state()?, None);
    /// ep.set_scene_state(&[0.4, -0.01, 0.09, 1.02])?;
    /// assert_eq!(ep.scene_state()?, Some(vec![0.4, -0.01, 0.09, 1.02]));
    /// assert!(ep.set_scene_state(&[f64::NAN]).is_err());
    /// ep.metadata.insert("scene_state".into(), "[0.4, \"x\"]".into());
    /// assert!(ep.scene_state().unwrap_err().to_string().contains("scene_state"));
    /// # Ok::<(), nestdex_data::Error>(())
    /// ```
    pub fn scene_state(&self) -> Result<Option<Vec<f64>>> {
        let Some(text) = self.metadata.get(META_SCENE_STATE) else {
            return Ok(None);
        };
        let bad = |reason: String| {
            Error::invalid(
                "episode metadata",
                format!("__metadata__.{META_SCENE_STATE}"),
                reason,
            )
        };
        let values: Vec<f64> =
            serde_json::from_str(text).map_err(|e| bad(format!("'{text}': {e}")))?;
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(bad(format!("holds {v}")));
        }
        Ok(Some(values))
    }

    /// Records `state` as the episode's [`META_SCENE_STATE`] (what [`Episode::scene_state`]
    /// reads back); a non-finite value is an [`Error::Invalid`] and records nothing.
    pub fn set_scene_state(&mut self, state: &[f64]) -> Result<()> {
        if let Some(v) = state.iter().find(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "episode metadata",
                format!("__metadata__.{META_SCENE_STATE}"),
                format!("holds {v}"),
            ));
        }
        let text = serde_json::to_string(state).map_err(|e| {
            Error::invalid(
                "episode metadata",
                format!("__metadata__.{META_SCENE_STATE}"),
                e.to_string(),
            )
        })?;
        self.metadata.insert(META_SCENE_STATE.into(), text);
        Ok(())
    }

    /// Number of control steps T.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// True when the episode has no steps (never valid).
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// The task name ([`META_TASK`] metadata), if recorded.
    pub fn task(&self) -> Option<&str> {
        self.metadata.get(META_TASK).map(String::as_str)
    }

    /// Checks the episode against `description`; errors name `<episode>` and the tensor.
    pub fn validate(&self, description: &DatasetDescription) -> Result<()> {
        self.validate_as(description, Path::new("<episode>"))
    }

    /// Checks the episode against `description`, naming `file` in errors: every shape, every
    /// value finite (the first offending tensor, step and column are named), time strictly
    /// increasing, skill indices, event and frame steps in range, metadata keys not reserved.
    pub fn validate_as(&self, description: &DatasetDescription, file: &Path) -> Result<()> {
        let t_len = self.time.len();
        if t_len == 0 {
            return Err(Error::invalid(file, names::TIME, "episode has no steps"));
        }
        check_vector(file, names::TIME, &self.time, t_len)?;
        for (i, w) in self.time.windows(2).enumerate() {
            if w[1] <= w[0] {
                return Err(Error::NonIncreasingTime {
                    file: file.to_path_buf(),
                    step: i + 1,
                    prev: w[0],
                    next: w[1],
                });
            }
        }
        let n_pairs = description.pairs.len();
        if self.pairs.len() > n_pairs {
            return Err(Error::UnknownPair {
                file: file.to_path_buf(),
                pair: format!("{n_pairs} (the episode has {} pairs)", self.pairs.len()),
                known: n_pairs,
            });
        }
        if self.pairs.len() < n_pairs {
            return Err(Error::MissingTensor {
                file: file.to_path_buf(),
                tensor: names::pair(self.pairs.len(), names::HAND_Q),
            });
        }
        for (k, (rec, desc)) in self.pairs.iter().zip(&description.pairs).enumerate() {
            let hand = desc.hand_dof();
            check_matrix(
                file,
                &names::pair(k, names::HAND_Q),
                &rec.hand_q,
                t_len,
                hand,
            )?;
            let hand_signals = [
                (names::HAND_EFFORT, Some(&rec.hand_effort)),
                (names::HAND_COMMAND_RAW, rec.hand_command_raw.as_ref()),
                (names::HAND_COMMAND, rec.hand_command.as_ref()),
            ];
            for (field, sig) in hand_signals {
                if let Some(sig) = sig {
                    check_matrix(file, &names::pair(k, field), sig, t_len, hand)?;
                }
            }
            let arm_signals = [
                (names::ARM_Q, rec.arm_q.as_ref()),
                (names::ARM_EFFORT, rec.arm_effort.as_ref()),
                (names::ARM_COMMAND_RAW, rec.arm_command_raw.as_ref()),
                (names::ARM_COMMAND, rec.arm_command.as_ref()),
            ];
            for (field, sig) in arm_signals {
                let Some(sig) = sig else { continue };
                let name = names::pair(k, field);
                if !desc.has_arm() {
                    return Err(no_arm(file, &name, &desc.name));
                }
                check_matrix(file, &name, sig, t_len, desc.arm_dof())?;
            }
            if let Some(c) = &rec.clutch {
                check_vector(file, &names::pair(k, names::CLUTCH), c, t_len)?;
            }
            if let Some(s) = &rec.skill {
                let name = names::pair(k, names::SKILL);
                check_len(file, &name, s.len(), t_len)?;
                let n_skills = description.skills.len() as i64;
                if let Some(t) = s.iter().position(|&v| v < -1 || v >= n_skills) {
                    return Err(Error::invalid(
                        file,
                        name,
                        format!(
                            "step {t}: skill index {} is not −1 or one of the {n_skills} skills in dataset.json",
                            s[t]
                        ),
                    ));
                }
            }
            if let Some(r) = &rec.exec {
                let name = names::pair(k, names::EXEC);
                check_len(file, &name, r.len(), t_len)?;
                if let Some(t) = r.iter().position(|&v| v < -1) {
                    return Err(Error::invalid(
                        file,
                        name,
                        format!("step {t}: execution index {} is below −1", r[t]),
                    ));
                }
            }
        }
        let mut prev_step = 0;
        for (i, ev) in self.events.iter().enumerate() {
            if ev.step >= t_len {
                return Err(Error::invalid(
                    file,
                    names::EVENTS_STEP,
                    format!(
                        "event {i}: step {} is outside the episode ({t_len} steps)",
                        ev.step
                    ),
                ));
            }
            if ev.step < prev_step {
                return Err(Error::invalid(
                    file,
                    names::EVENTS_STEP,
                    format!(
                        "event {i}: step {} is before the previous event's step {prev_step} (events must be in step order)",
                        ev.step
                    ),
                ));
            }
            prev_step = ev.step;
            if let Some(p) = ev.pair
                && p >= n_pairs
            {
                return Err(Error::UnknownPair {
                    file: file.to_path_buf(),
                    pair: format!("{p} (event {i}, tensor '{}')", names::EVENTS_PAIR),
                    known: n_pairs,
                });
            }
            if let EventKind::Other(name) = &ev.kind
                && (name.is_empty() || EventKind::from_name(name) != ev.kind)
            {
                return Err(Error::invalid(
                    file,
                    names::EVENTS_KIND,
                    format!(
                        "event {i}: an 'other' kind needs a non-empty name that is not a built-in kind (got '{name}')"
                    ),
                ));
            }
            if !ev.value.is_finite() {
                return Err(Error::NonFinite {
                    file: file.to_path_buf(),
                    tensor: names::EVENTS_VALUE.into(),
                    step: ev.step,
                    column: 0,
                    value: ev.value,
                });
            }
        }
        for (name, frames) in &self.cameras {
            let c = description.camera_index_in(name, file)?;
            let cam = &description.cameras[c];
            let images = names::camera_images(name);
            if frames.height() != cam.height || frames.width() != cam.width {
                return Err(Error::Shape {
                    file: file.to_path_buf(),
                    tensor: images,
                    expected: format!("[{}, {}, {}, 3]", frames.len(), cam.height, cam.width),
                    got: format!(
                        "[{}, {}, {}, 3]",
                        frames.len(),
                        frames.height(),
                        frames.width()
                    ),
                });
            }
            let steps_name = names::camera_steps(name);
            for (i, &s) in frames.steps().iter().enumerate() {
                if s >= t_len {
                    return Err(Error::invalid(
                        file,
                        steps_name,
                        format!("frame {i}: step {s} is outside the episode ({t_len} steps)"),
                    ));
                }
                if i > 0 && s <= frames.steps()[i - 1] {
                    return Err(Error::invalid(
                        file,
                        steps_name,
                        format!(
                            "frame {i}: step {s} does not exceed the previous frame's step {} (frame steps must be strictly increasing)",
                            frames.steps()[i - 1]
                        ),
                    ));
                }
            }
        }
        for key in self.metadata.keys() {
            if key.starts_with(names::RESERVED_PREFIX) {
                return Err(Error::invalid(
                    file,
                    format!("__metadata__.{key}"),
                    format!(
                        "keys starting with '{}' are reserved for the format",
                        names::RESERVED_PREFIX
                    ),
                ));
            }
        }
        Ok(())
    }
}

pub(crate) fn no_arm(file: &Path, tensor: &str, pair: &str) -> Error {
    Error::invalid(
        file,
        tensor,
        format!("pair '{pair}' has no arm joints in dataset.json"),
    )
}

fn check_len(file: &Path, tensor: &str, got: usize, t_len: usize) -> Result<()> {
    if got == t_len {
        Ok(())
    } else {
        Err(Error::Shape {
            file: file.to_path_buf(),
            tensor: tensor.to_string(),
            expected: format!("[{t_len}]"),
            got: format!("[{got}]"),
        })
    }
}

fn check_vector(file: &Path, tensor: &str, v: &[f64], t_len: usize) -> Result<()> {
    check_len(file, tensor, v.len(), t_len)?;
    first_non_finite(file, tensor, v, 1)
}

fn check_matrix(file: &Path, tensor: &str, s: &Signal, rows: usize, cols: usize) -> Result<()> {
    if s.rows() != rows || s.cols() != cols {
        return Err(Error::Shape {
            file: file.to_path_buf(),
            tensor: tensor.to_string(),
            expected: format!("[{rows}, {cols}]"),
            got: format!("[{}, {}]", s.rows(), s.cols()),
        });
    }
    first_non_finite(file, tensor, s.as_slice(), cols)
}

fn first_non_finite(file: &Path, tensor: &str, v: &[f64], cols: usize) -> Result<()> {
    if nestdex_core::all_finite(v) {
        return Ok(());
    }
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::NonFinite {
            file: file.to_path_buf(),
            tensor: tensor.to_string(),
            step: i / cols.max(1),
            column: i % cols.max(1),
            value: v[i],
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_codes_are_stable() {
        let names: Vec<&str> = EventKind::BUILTIN.iter().map(|k| k.name()).collect();
        assert_eq!(
            names,
            [
                "forward",
                "backward",
                "hold",
                "at_start",
                "at_end",
                "reselect",
                "waiting",
                "guard_clamp",
                "watchdog",
                "fault",
                "operator_stop",
                "success_label"
            ]
        );
        for (c, k) in EventKind::BUILTIN.iter().enumerate() {
            assert_eq!(k.code(), Some(c as i64));
            assert_eq!(EventKind::from_code(c as i64).as_ref(), Some(k));
            assert_eq!(&EventKind::from_name(k.name()), k);
        }
        assert_eq!(EventKind::from_code(12), None);
        assert_eq!(EventKind::from_code(-1), None);
        assert_eq!(EventKind::Other("x".into()).code(), None);
        assert_eq!(EventKind::from_name("x"), EventKind::Other("x".into()));
    }

    #[test]
    fn frames_latest_at() {
        let mut f = CameraFrames::new(1, 1);
        assert!(f.push(2, &[1, 2]).is_err());
        f.push(2, &[1, 2, 3]).unwrap();
        f.push(7, &[4, 5, 6]).unwrap();
        assert_eq!(f.latest_at(1), None);
        assert_eq!(f.latest_at(2), Some(0));
        assert_eq!(f.latest_at(6), Some(0));
        assert_eq!(f.latest_at(7), Some(1));
        assert_eq!(f.latest_at(100), Some(1));
        assert_eq!(f.frame(1), Some(&[4u8, 5, 6][..]));
        assert_eq!(f.frame(2), None);
        assert!(CameraFrames::from_parts(1, 1, vec![0], vec![0; 2]).is_err());
    }
}
