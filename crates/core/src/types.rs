//! Newtypes that keep Eq. 6–8 straight: an execution index, a skill id, a clutch reading and a
//! skill progress are different things.

use serde::{Deserialize, Serialize};

/// An execution index into a skill's generated hand trajectory (r_t or s_t in Eq. 7–8).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct ExecIndex(pub usize);

impl ExecIndex {
    /// The index as a `usize`.
    pub fn get(self) -> usize {
        self.0
    }
}

impl std::fmt::Display for ExecIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

/// The position of a skill in a skills manifest or a selector's numbered list.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct SkillId(pub usize);

impl std::fmt::Display for SkillId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

/// A raw 1-DoF clutch reading c_t, in the clutch driver's units.
#[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ClutchReading(pub f64);

/// Skill progress p_t ∈ [0, 1] (Eq. 6).
#[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Progress(f64);

impl Progress {
    /// Progress from a value, clipped to [0, 1]. NaN maps to `None`.
    pub fn clipped(p: f64) -> Option<Self> {
        if p.is_nan() {
            None
        } else {
            Some(Progress(p.clamp(0.0, 1.0)))
        }
    }

    /// The value in [0, 1].
    pub fn get(self) -> f64 {
        self.0
    }
}
