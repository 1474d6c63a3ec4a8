//! `dataset.json`: the schema version and the [`DatasetDescription`] every episode is checked
//! against.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The schema version this crate writes and reads (in `dataset.json` and in every episode's
/// `__metadata__`).
pub const SCHEMA_VERSION: u32 = 1;

/// What a dataset holds: its name, control rate, arm–hand pairs, skills and cameras.
///
/// Tensor names refer to pairs by position (`pair0/…`, `pair1/…`) and to cameras by name
/// (`camera/wrist0/…`); the joint counts here fix the column counts of every episode's signals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetDescription {
    /// Dataset name ("pour-tea-demos").
    pub name: String,
    /// Control rate in Hz (100 in the paper); one episode row per control step.
    pub control_rate_hz: f64,
    /// The arm–hand pairs, in tensor order (`pair0` first). At least one.
    pub pairs: Vec<PairDescription>,
    /// Skill names; a skill index in an episode is a position in this list (−1: none).
    #[serde(default)]
    pub skills: Vec<String>,
    /// The cameras an episode may carry frames from.
    #[serde(default)]
    pub cameras: Vec<CameraDescription>,
    /// Free-form extra information (operator, robot serial numbers, notes).
    #[serde(default)]
    pub meta: BTreeMap<String, serde_json::Value>,
}

/// One arm–hand pair. `arm_joints` is empty for a hand without an arm (skill demonstrations).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairDescription {
    /// Pair name ("right").
    pub name: String,
    /// Hand joint names, in column order (20 for the paper's hands).
    pub hand_joints: Vec<String>,
    /// Arm joint names, in column order (7 for the paper's arms); empty when there is no arm.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub arm_joints: Vec<String>,
}

impl PairDescription {
    /// Number of hand joints (columns of the hand signals).
    pub fn hand_dof(&self) -> usize {
        self.hand_joints.len()
    }

    /// Number of arm joints (0 without an arm).
    pub fn arm_dof(&self) -> usize {
        self.arm_joints.len()
    }

    /// True when the pair has an arm.
    pub fn has_arm(&self) -> bool {
        !self.arm_joints.is_empty()
    }
}

/// One camera: its name (used in tensor names), image size and nominal frame rate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDescription {
    /// Camera name ("wrist0"): letters, digits, `_`, `-` and `.` only.
    pub name: String,
    /// Image height in pixels.
    pub height: usize,
    /// Image width in pixels.
    pub width: usize,
    /// Nominal frame rate in Hz (frames carry their control step, so this is informative).
    pub fps: f64,
}

impl CameraDescription {
    /// Bytes of one RGB frame: height · width · 3.
    pub fn frame_len(&self) -> usize {
        self.height * self.width * 3
    }
}

/// The on-disk form of `dataset.json`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct DatasetFile {
    pub(crate) schema_version: u32,
    pub(crate) description: DatasetDescription,
}

impl DatasetDescription {
    /// A description of skill demonstrations: one hand without an arm, no cameras.
    pub fn skill_demos(
        name: impl Into<String>,
        control_rate_hz: f64,
        hand: impl Into<String>,
        hand_joints: Vec<String>,
        skills: Vec<String>,
    ) -> Self {
        DatasetDescription {
            name: name.into(),
            control_rate_hz,
            pairs: vec![PairDescription {
                name: hand.into(),
                hand_joints,
                arm_joints: Vec::new(),
            }],
            skills,
            cameras: Vec::new(),
            meta: BTreeMap::new(),
        }
    }

    /// Checks the description as if it came from `dataset.json`.
    pub fn validate(&self) -> Result<()> {
        self.validate_at(Path::new("dataset.json"))
    }

    /// Checks the description; errors name `file` and the field (`pairs[1].hand_joints`).
    pub fn validate_at(&self, file: &Path) -> Result<()> {
        let bad = |field: String, reason: String| Error::invalid(file, field, reason);
        if self.name.trim().is_empty() {
            return Err(bad("name".into(), "is empty".into()));
        }
        if !(self.control_rate_hz.is_finite() && self.control_rate_hz > 0.0) {
            return Err(bad(
                "control_rate_hz".into(),
                format!("must be finite and > 0 (got {})", self.control_rate_hz),
            ));
        }
        if self.pairs.is_empty() {
            return Err(bad(
                "pairs".into(),
                "at least one arm–hand pair is needed".into(),
            ));
        }
        let mut pair_names = HashSet::new();
        for (k, p) in self.pairs.iter().enumerate() {
            if p.name.trim().is_empty() {
                return Err(bad(format!("pairs[{k}].name"), "is empty".into()));
            }
            if !pair_names.insert(p.name.as_str()) {
                return Err(bad(
                    format!("pairs[{k}].name"),
                    format!("duplicate pair name '{}'", p.name),
                ));
            }
            if p.hand_joints.is_empty() {
                return Err(bad(
                    format!("pairs[{k}].hand_joints"),
                    "at least one hand joint is needed".into(),
                ));
            }
            check_names(&p.hand_joints, &format!("pairs[{k}].hand_joints"), file)?;
            check_names(&p.arm_joints, &format!("pairs[{k}].arm_joints"), file)?;
        }
        check_names(&self.skills, "skills", file)?;
        let mut cam_names = HashSet::new();
        for (c, cam) in self.cameras.iter().enumerate() {
            let ok_char = |ch: char| ch.is_ascii_alphanumeric() || matches!(ch, '_' | '-' | '.');
            if cam.name.is_empty() || !cam.name.chars().all(ok_char) {
                return Err(bad(
                    format!("cameras[{c}].name"),
                    format!(
                        "'{}' must be non-empty and use only letters, digits, '_', '-', '.'",
                        cam.name
                    ),
                ));
            }
            if !cam_names.insert(cam.name.as_str()) {
                return Err(bad(
                    format!("cameras[{c}].name"),
                    format!("duplicate camera name '{}'", cam.name),
                ));
            }
            if cam.height == 0 || cam.width == 0 {
                return Err(bad(
                    format!("cameras[{c}]"),
                    format!(
                        "image size must be at least 1×1 (got {}×{})",
                        cam.height, cam.width
                    ),
                ));
            }
            if !(cam.fps.is_finite() && cam.fps > 0.0) {
                return Err(bad(
                    format!("cameras[{c}].fps"),
                    format!("must be finite and > 0 (got {})", cam.fps),
                ));
            }
        }
        Ok(())
    }

    /// Position of the pair called `name`.
    pub fn pair_index(&self, name: &str) -> Result<usize> {
        self.pairs
            .iter()
            .position(|p| p.name == name)
            .ok_or_else(|| Error::UnknownPair {
                file: PathBuf::from("dataset.json"),
                pair: format!("'{name}'"),
                known: self.pairs.len(),
            })
    }

    /// Position of the camera called `name`.
    pub fn camera_index(&self, name: &str) -> Result<usize> {
        self.camera_index_in(name, Path::new("dataset.json"))
    }

    pub(crate) fn camera_index_in(&self, name: &str, file: &Path) -> Result<usize> {
        self.cameras
            .iter()
            .position(|c| c.name == name)
            .ok_or_else(|| Error::UnknownCamera {
                file: file.to_path_buf(),
                name: name.to_string(),
                known: self.camera_list(),
            })
    }

    /// The camera names, comma-separated, or "none".
    pub(crate) fn camera_list(&self) -> String {
        if self.cameras.is_empty() {
            "none".into()
        } else {
            self.cameras
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        }
    }

    /// Position of the skill called `name`, if described.
    pub fn skill_index(&self, name: &str) -> Option<usize> {
        self.skills.iter().position(|s| s == name)
    }

    /// Reads `dataset.json` (or any file in its format): checks the schema version, then parses
    /// and validates the description.
    pub fn load(file: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, "reading", e))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|source| Error::Json {
                file: file.to_path_buf(),
                source,
            })?;
        let found = match value.get("schema_version") {
            None => "missing".to_string(),
            Some(v) => v.to_string(),
        };
        if value.get("schema_version").and_then(|v| v.as_u64()) != Some(SCHEMA_VERSION as u64) {
            return Err(Error::Schema {
                file: file.to_path_buf(),
                expected: SCHEMA_VERSION,
                found,
            });
        }
        let parsed: DatasetFile = serde_json::from_value(value).map_err(|source| Error::Json {
            file: file.to_path_buf(),
            source,
        })?;
        parsed.description.validate_at(file)?;
        Ok(parsed.description)
    }

    /// The `dataset.json` text for this description (pretty-printed, schema version included).
    pub fn to_json(&self) -> Result<String> {
        let file = DatasetFile {
            schema_version: SCHEMA_VERSION,
            description: self.clone(),
        };
        serde_json::to_string_pretty(&file).map_err(|source| Error::Json {
            file: PathBuf::from("dataset.json"),
            source,
        })
    }
}

fn check_names(names: &[String], field: &str, file: &Path) -> Result<()> {
    let mut seen = HashSet::new();
    for (i, n) in names.iter().enumerate() {
        if n.trim().is_empty() {
            return Err(Error::invalid(file, format!("{field}[{i}]"), "is empty"));
        }
        if !seen.insert(n.as_str()) {
            return Err(Error::invalid(
                file,
                format!("{field}[{i}]"),
                format!("duplicate name '{n}'"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joints(prefix: &str, n: usize) -> Vec<String> {
        (0..n).map(|i| format!("{prefix}{i}")).collect()
    }

    #[test]
    fn validation_names_the_field() {
        let mut d = DatasetDescription::skill_demos("d", 100.0, "right", joints("j", 3), vec![]);
        assert!(d.validate().is_ok());
        d.pairs[0].hand_joints[2] = "j0".into();
        let e = d.validate().unwrap_err().to_string();
        assert_eq!(
            e,
            "dataset.json: pairs[0].hand_joints[2]: duplicate name 'j0'"
        );
        d.pairs[0].hand_joints[2] = "j2".into();
        d.cameras.push(CameraDescription {
            name: "wrist/0".into(),
            height: 4,
            width: 4,
            fps: 20.0,
        });
        let e = d.validate().unwrap_err().to_string();
        assert!(e.starts_with("dataset.json: cameras[0].name:"), "{e}");
        d.cameras[0].name = "wrist0".into();
        d.control_rate_hz = 0.0;
        let e = d.validate().unwrap_err().to_string();
        assert!(e.contains("control_rate_hz"), "{e}");
    }

    #[test]
    fn json_round_trip_and_lookups() {
        let mut d = DatasetDescription::skill_demos(
            "d",
            100.0,
            "right",
            joints("j", 2),
            vec!["grasp".into(), "pinch".into()],
        );
        d.meta.insert("operator".into(), serde_json::json!("A"));
        let text = d.to_json().unwrap();
        assert!(text.contains("\"schema_version\": 1"));
        let back: DatasetFile = serde_json::from_str(&text).unwrap();
        assert_eq!(back.description, d);
        assert_eq!(d.skill_index("pinch"), Some(1));
        assert_eq!(d.pair_index("right").unwrap(), 0);
        assert!(
            d.pair_index("left")
                .unwrap_err()
                .to_string()
                .contains("unknown pair 'left'")
        );
        assert!(
            d.camera_index("wrist0")
                .unwrap_err()
                .to_string()
                .contains("unknown camera 'wrist0' (dataset.json describes: none)")
        );
    }
}
