//! Retargeting configuration: dex-retargeting's YAML vector configs, read as they are.
//!
//! A config file looks like
//!
//! ```yaml
//! retargeting:
//!   type: vector
//!   urdf_path: wuji_hand/right.urdf          # relative to the config file
//!   target_origin_link_names: [palm, palm]
//!   target_task_link_names: [index_tip, thumb_tip]
//!   target_link_human_indices: [[0, 0], [8, 4]] # [origin landmarks], [task landmarks]
//!   scaling_factor: 1.0                        # α in Eq. 3
//!   huber_delta: 0.02                          # δ (m)
//!   normal_delta: 0.004                        # dex-retargeting's smoothness weight
//!   low_pass_alpha: 0.2                        # output filter, y ← α·x + (1 − α)·y
//!   target_joint_names: null                   # optimise these joints only (default: all)
//!   ignore_mimic_joint: false
//! ```
//!
//! ## How dex-retargeting's loss maps onto Eq. 3
//!
//! dex-retargeting minimises, over M key vectors with residuals d_i = ‖α·v_i^h − v_i^r(q)‖,
//! the mean SmoothL1 loss with threshold δ, `(1/M)·Σ_i SmoothL1_δ(d_i) = (1/M)·Σ_i Huber_δ(d_i)/δ`,
//! and adds `normal_delta·‖q − q_prev‖²` to its gradient (not to the value it reports). Multiplied
//! by M·δ this is exactly Eq. 3, `Σ_i Huber_δ(d_i) + β‖q − q_prev‖²`, with β = M·δ·normal_delta.
//! This crate minimises Eq. 3 with that β, so a config means the same optimum in both, and it
//! reports the full Eq. 3 objective, smoothness term included. Huber_δ(r) = r²/2 for r ≤ δ and
//! δ·(r − δ/2) beyond.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::landmarks::LANDMARK_COUNT;

/// dex-retargeting's default Huber threshold δ (m).
pub const DEFAULT_HUBER_DELTA: f64 = 0.02;
/// dex-retargeting's default smoothness weight `normal_delta`.
pub const DEFAULT_NORMAL_DELTA: f64 = 4e-3;
/// dex-retargeting's default low-pass coefficient.
pub const DEFAULT_LOW_PASS_ALPHA: f64 = 0.1;

fn default_scaling() -> f64 {
    1.0
}
fn default_huber() -> f64 {
    DEFAULT_HUBER_DELTA
}
fn default_normal() -> f64 {
    DEFAULT_NORMAL_DELTA
}
fn default_alpha() -> f64 {
    DEFAULT_LOW_PASS_ALPHA
}

/// The `retargeting:` block of a dex-retargeting vector config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RetargetConfig {
    /// The retargeting type (dex-retargeting's `type`, matched case-insensitively); only
    /// [`RetargetKind::Vector`] is implemented here.
    #[serde(rename = "type")]
    pub kind: RetargetKind,
    /// The robot hand's URDF, relative to the config file (or absolute).
    #[serde(default)]
    pub urdf_path: Option<PathBuf>,
    /// Origin link of each key vector.
    pub target_origin_link_names: Vec<String>,
    /// Task link of each key vector.
    pub target_task_link_names: Vec<String>,
    /// `[[origin landmark per vector], [task landmark per vector]]`, MediaPipe indices.
    pub target_link_human_indices: [Vec<usize>; 2],
    /// α of Eq. 3 (human → robot hand size).
    #[serde(default = "default_scaling")]
    pub scaling_factor: f64,
    /// Huber threshold δ (m).
    #[serde(default = "default_huber")]
    pub huber_delta: f64,
    /// dex-retargeting's smoothness weight; β = M·δ·normal_delta.
    #[serde(default = "default_normal")]
    pub normal_delta: f64,
    /// First-order low-pass coefficient in (0, 1]; 1 (or a negative value) disables filtering.
    #[serde(default = "default_alpha")]
    pub low_pass_alpha: f64,
    /// Joints to optimise (default: every independent joint); the others stay at zero.
    #[serde(default)]
    pub target_joint_names: Option<Vec<String>>,
    /// Treat mimic joints as independent joints instead of folding them into their source.
    #[serde(default)]
    pub ignore_mimic_joint: bool,
    /// dex-retargeting's virtual floating base; not supported (must be false).
    #[serde(default)]
    pub add_dummy_free_joint: bool,
}

/// dex-retargeting's retargeting types.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RetargetKind {
    /// Key vectors between links (the paper's Huber vector retargeting).
    #[default]
    Vector,
    /// Link positions (dex-retargeting's `position`; not implemented here yet).
    Position,
    /// DexPilot's fingertip-pair and wrist vectors (not implemented here yet).
    DexPilot,
}

impl RetargetKind {
    /// Every type, in dex-retargeting's order.
    pub const ALL: [RetargetKind; 3] = [
        RetargetKind::Vector,
        RetargetKind::Position,
        RetargetKind::DexPilot,
    ];

    /// The name dex-retargeting's configs spell (`vector`, `position`, `DexPilot`).
    pub fn name(self) -> &'static str {
        match self {
            RetargetKind::Vector => "vector",
            RetargetKind::Position => "position",
            RetargetKind::DexPilot => "DexPilot",
        }
    }

    /// The type named `name`, in any letter case (dex-retargeting lower-cases it).
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(name))
    }
}

impl Serialize for RetargetKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for RetargetKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Self::parse(&name).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "unknown retargeting type '{name}' (dex-retargeting's: vector, position, DexPilot)"
            ))
        })
    }
}

#[derive(Deserialize)]
struct ConfigFile {
    retargeting: RetargetConfig,
}

/// The keys of the `retargeting:` block this crate implements.
pub const KNOWN_KEYS: &[&str] = &[
    "type",
    "urdf_path",
    "target_origin_link_names",
    "target_task_link_names",
    "target_link_human_indices",
    "scaling_factor",
    "huber_delta",
    "normal_delta",
    "low_pass_alpha",
    "target_joint_names",
    "ignore_mimic_joint",
    "add_dummy_free_joint",
];

/// Keys dex-retargeting 0.5.0 defines for features not implemented here yet.
pub const NOT_YET_SUPPORTED_KEYS: &[&str] = &[
    "wrist_link_name",
    "target_link_names",
    "finger_tip_link_names",
    "project_dist",
    "escape_dist",
    "has_joint_limits",
];

/// Checks the keys of a parsed config file: one `retargeting:` mapping whose keys are known.
fn check_keys(value: &serde_json::Value) -> std::result::Result<(), String> {
    let top = value
        .as_object()
        .ok_or("the file is not a mapping with a 'retargeting:' block")?;
    for k in top.keys() {
        if k != "retargeting" {
            return Err(match nestdex_core::nearest(k, &["retargeting"]) {
                Some(n) => format!("unknown top-level key '{k}' (did you mean '{n}'?)"),
                None => {
                    format!("unknown top-level key '{k}' (the file holds one 'retargeting:' block)")
                }
            });
        }
    }
    let block = top
        .get("retargeting")
        .ok_or("no 'retargeting:' block")?
        .as_object()
        .ok_or("'retargeting:' is not a mapping")?;
    // The type first, so that a position or DexPilot config is named as such rather than by
    // the first key vector retargeting does not know.
    if let Some(kind) = block.get("type").and_then(|t| t.as_str()) {
        match RetargetKind::parse(kind) {
            Some(RetargetKind::Vector) => {}
            Some(other) => {
                return Err(format!(
                    "type '{kind}' is not supported yet ({} retargeting; only 'vector' retargeting is implemented)",
                    other.name()
                ));
            }
            None => {
                return Err(format!(
                    "unknown retargeting type '{kind}' (dex-retargeting's: vector, position, DexPilot)"
                ));
            }
        }
    }
    for k in block.keys() {
        if KNOWN_KEYS.contains(&k.as_str()) {
            continue;
        }
        // Joint limits are always respected here: dex-retargeting's default.
        if k == "has_joint_limits" && block[k].as_bool() == Some(true) {
            continue;
        }
        if NOT_YET_SUPPORTED_KEYS.contains(&k.as_str()) {
            return Err(format!(
                "key '{k}' (dex-retargeting 0.5.0) is not supported yet by vector retargeting here"
            ));
        }
        let mut all: Vec<&str> = KNOWN_KEYS.to_vec();
        all.extend_from_slice(NOT_YET_SUPPORTED_KEYS);
        return Err(match nestdex_core::nearest(k, &all) {
            Some(n) => format!("unknown key '{k}' (did you mean '{n}'?)"),
            None => format!("unknown key '{k}' (known keys: {})", KNOWN_KEYS.join(", ")),
        });
    }
    Ok(())
}

impl RetargetConfig {
    /// Reads a YAML config file (the `retargeting:` block) and validates it.
    pub fn from_yaml_file(path: impl AsRef<Path>) -> Result<(Self, PathBuf)> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let cfg = Self::from_yaml_str(&text, &path.display().to_string())?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok((cfg, dir))
    }

    /// Parses YAML text; `source` names it in errors. Keys are checked first: a key this
    /// crate does not know is an error naming the nearest known one, and a key that
    /// dex-retargeting 0.5.0 defines for what is not implemented here yet (position and DexPilot
    /// retargeting, joint-limit switches) is refused as "not supported yet".
    pub fn from_yaml_str(text: &str, source: &str) -> Result<Self> {
        let bad = |message: String| Error::Config {
            source_name: source.to_string(),
            message,
        };
        let value: serde_json::Value =
            serde_saphyr::from_str(text).map_err(|e| bad(e.to_string().replace('\n', " ")))?;
        check_keys(&value).map_err(bad)?;
        let file: ConfigFile = serde_json::from_value(value).map_err(|e| bad(e.to_string()))?;
        file.retargeting.validate(source)?;
        Ok(file.retargeting)
    }

    /// Number of key vectors M.
    pub fn vector_count(&self) -> usize {
        self.target_task_link_names.len()
    }

    /// β of Eq. 3 equivalent to this config: M·δ·normal_delta.
    pub fn beta(&self) -> f64 {
        self.vector_count() as f64 * self.huber_delta * self.normal_delta
    }

    /// The URDF path resolved against the config file's directory.
    ///
    /// dex-retargeting resolves `urdf_path` against a URDF directory the caller sets; configs
    /// shipped beside a `robots/` tree usually name the path relative to that tree. So a relative
    /// path is tried against the config's directory and then against each of its parents (three
    /// levels up); the first that exists wins. When none exists, the path relative to the config
    /// directory is returned, so the error names where it was expected.
    pub fn resolved_urdf(&self, config_dir: &Path) -> Option<PathBuf> {
        self.urdf_path.as_ref().map(|p| {
            if p.is_absolute() {
                return p.clone();
            }
            config_dir
                .ancestors()
                .take(4)
                .map(|d| d.join(p))
                .find(|c| c.is_file())
                .unwrap_or_else(|| config_dir.join(p))
        })
    }

    /// The URDF path under a URDF directory, as dex-retargeting's `set_default_urdf_dir` sets
    /// it: a relative `urdf_path` joined to `urdf_dir` (an absolute one as it is); `None`
    /// without a `urdf_path`. For dex-retargeting's repository layout, `urdf_dir` is its
    /// `assets/robots/hands/`.
    pub fn urdf_in(&self, urdf_dir: &Path) -> Option<PathBuf> {
        self.urdf_path.as_ref().map(|p| {
            if p.is_absolute() {
                p.clone()
            } else {
                urdf_dir.join(p)
            }
        })
    }

    /// (origin landmark, task landmark) of each key vector.
    pub fn human_pairs(&self) -> Vec<(usize, usize)> {
        self.target_link_human_indices[0]
            .iter()
            .copied()
            .zip(self.target_link_human_indices[1].iter().copied())
            .collect()
    }

    /// Checks the fields; errors name the field.
    pub fn validate(&self, source: &str) -> Result<()> {
        let bad = |message: String| {
            Err(Error::Config {
                source_name: source.to_string(),
                message,
            })
        };
        if self.kind != RetargetKind::Vector {
            return bad(format!(
                "type '{}' is not supported (only 'vector' retargeting is)",
                self.kind.name()
            ));
        }
        let m = self.target_task_link_names.len();
        if m == 0 {
            return bad("target_task_link_names is empty".into());
        }
        if self.target_origin_link_names.len() != m {
            return bad(format!(
                "target_origin_link_names has {} entries, target_task_link_names {m}",
                self.target_origin_link_names.len()
            ));
        }
        for (k, row) in self.target_link_human_indices.iter().enumerate() {
            if row.len() != m {
                return bad(format!(
                    "target_link_human_indices[{k}] has {} entries for {m} key vectors",
                    row.len()
                ));
            }
            if let Some(i) = row.iter().find(|&&i| i >= LANDMARK_COUNT) {
                return bad(format!(
                    "target_link_human_indices[{k}] has landmark {i} (MediaPipe has 0…20)"
                ));
            }
        }
        let positive = [
            ("scaling_factor", self.scaling_factor),
            ("huber_delta", self.huber_delta),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be a positive number (got {v})"));
            }
        }
        if !(self.normal_delta.is_finite() && self.normal_delta >= 0.0) {
            return bad(format!(
                "normal_delta must be ≥ 0 (got {})",
                self.normal_delta
            ));
        }
        if !self.low_pass_alpha.is_finite()
            || self.low_pass_alpha == 0.0
            || self.low_pass_alpha > 1.0
        {
            return bad(format!(
                "low_pass_alpha must be in (0, 1] (or negative to disable; got {})",
                self.low_pass_alpha
            ));
        }
        if self.add_dummy_free_joint {
            return bad("add_dummy_free_joint: true is not supported".into());
        }
        // Degenerate key vectors: zero-length on either side, or the same vector twice.
        let mut seen = std::collections::HashSet::new();
        for k in 0..m {
            let (o, t) = (
                &self.target_origin_link_names[k],
                &self.target_task_link_names[k],
            );
            if o == t {
                return bad(format!(
                    "key vector {k}: origin and task link are both '{o}' (a zero-length vector)"
                ));
            }
            let (ho, ht) = (
                self.target_link_human_indices[0][k],
                self.target_link_human_indices[1][k],
            );
            if ho == ht {
                return bad(format!(
                    "key vector {k}: human landmarks ({ho}, {ht}) are the same (a zero-length vector)"
                ));
            }
            if !seen.insert((o, t, ho, ht)) {
                return bad(format!(
                    "key vector {k} ({o} → {t}, landmarks {ho} → {ht}) is listed twice"
                ));
            }
        }
        Ok(())
    }

    /// The low-pass coefficient to use, or `None` when filtering is off.
    pub fn filter_alpha(&self) -> Option<f64> {
        (self.low_pass_alpha > 0.0 && self.low_pass_alpha < 1.0).then_some(self.low_pass_alpha)
    }
}

impl RetargetConfig {
    /// The vector config of the project's own hand (`nestdex_kinematics::robots::hand`): 15 key
    /// vectors from the palm to the PIP, DIP and tip links of each finger, against the human
    /// finger's (MCP, IP, tip) for the thumb and (PIP, DIP, tip) for the others; α = 1.05 (the
    /// robot's middle finger is about 5 % longer than an adult's), dex-retargeting's default δ
    /// and normal_delta, low-pass α = 0.2.
    pub fn builtin_hand() -> Self {
        let fingers = ["thumb", "index", "middle", "ring", "little"];
        let mut tasks = Vec::new();
        let mut human = Vec::new();
        for (f, name) in fingers.iter().enumerate() {
            for (k, suffix) in ["link3", "link4", "tip"].iter().enumerate() {
                tasks.push(format!("{name}_{suffix}"));
                human.push(2 + 4 * f + k);
            }
        }
        RetargetConfig {
            kind: RetargetKind::Vector,
            urdf_path: None,
            target_origin_link_names: vec!["palm".into(); tasks.len()],
            target_link_human_indices: [vec![0; tasks.len()], human],
            target_task_link_names: tasks,
            scaling_factor: 1.05,
            huber_delta: DEFAULT_HUBER_DELTA,
            normal_delta: DEFAULT_NORMAL_DELTA,
            low_pass_alpha: 0.2,
            target_joint_names: None,
            ignore_mimic_joint: false,
            add_dummy_free_joint: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "retargeting:\n  type: vector\n  urdf_path: hand.urdf\n  target_origin_link_names: [palm, palm]\n  target_task_link_names: [a, b]\n  target_link_human_indices: [[0, 0], [4, 8]]\n  scaling_factor: 1.2\n  low_pass_alpha: 0.2\n";

    #[test]
    fn reads_a_vector_config_with_defaults() {
        let c = RetargetConfig::from_yaml_str(YAML, "t.yml").unwrap();
        assert_eq!(c.vector_count(), 2);
        assert_eq!(c.huber_delta, 0.02);
        assert_eq!(c.normal_delta, 4e-3);
        assert!((c.beta() - 2.0 * 0.02 * 4e-3).abs() < 1e-18);
        assert_eq!(c.human_pairs(), vec![(0, 4), (0, 8)]);
        assert_eq!(c.filter_alpha(), Some(0.2));
        assert_eq!(
            c.resolved_urdf(Path::new("/cfg")).unwrap(),
            PathBuf::from("/cfg/hand.urdf")
        );
    }

    #[test]
    fn errors_name_the_field() {
        let e = |y: String| {
            RetargetConfig::from_yaml_str(&y, "t.yml")
                .unwrap_err()
                .to_string()
        };
        assert!(e(YAML.replace("vector", "position")).contains("'position' is not supported"));
        assert!(e(YAML.replace("[4, 8]", "[4, 21]")).contains("landmark 21"));
        assert!(e(YAML.replace("[4, 8]", "[4]")).contains("target_link_human_indices[1]"));
        assert!(e(YAML.replace("[palm, palm]", "[palm]")).contains("target_origin_link_names"));
        assert!(e(YAML.replace("1.2", "-1")).contains("scaling_factor"));
        assert!(e(YAML.replace("retargeting:", "retarget:")).contains("t.yml"));
        // Degenerate vectors.
        assert!(e(YAML.replace("[a, b]", "[palm, b]")).contains("both 'palm'"));
        assert!(
            e(YAML.replace("[[0, 0], [4, 8]]", "[[0, 0], [0, 8]]")).contains("landmarks (0, 0)")
        );
        assert!(
            e(YAML.replace("[a, b]", "[a, a]").replace("[4, 8]", "[4, 4]"))
                .contains("listed twice")
        );
    }

    #[test]
    fn unknown_keys_name_the_nearest_and_unimplemented_ones_say_so() {
        let e = |y: String| {
            RetargetConfig::from_yaml_str(&y, "t.yml")
                .unwrap_err()
                .to_string()
        };
        // A misspelt key would otherwise retarget silently with the default 1.0.
        let m = e(YAML.replace("scaling_factor", "scalling_factor"));
        assert!(
            m.contains("unknown key 'scalling_factor'")
                && m.contains("did you mean 'scaling_factor'"),
            "{m}"
        );
        let m = e(YAML.replace("retargeting:", "retargetting:"));
        assert!(m.contains("did you mean 'retargeting'"), "{m}");
        let m = e(format!("{YAML}  colour: red\n"));
        assert!(
            m.contains("unknown key 'colour'") && m.contains("known keys"),
            "{m}"
        );
        // dex-retargeting's keys for position / DexPilot retargeting: not supported yet.
        for key in [
            "wrist_link_name: base",
            "project_dist: 0.03",
            "has_joint_limits: false",
        ] {
            let m = e(format!("{YAML}  {key}\n"));
            assert!(m.contains("not supported yet"), "{key}: {m}");
        }
        let m = e(YAML.replace("type: vector", "type: DexPilot"));
        assert!(m.contains("'DexPilot' is not supported yet"), "{m}");
        // The type is matched in any letter case, and checked before the keys: a DexPilot
        // config is named as such, not by the first key vector retargeting lacks.
        for spelling in ["Vector", "VECTOR"] {
            let c = RetargetConfig::from_yaml_str(
                &YAML.replace("type: vector", &format!("type: {spelling}")),
                "t.yml",
            )
            .unwrap();
            assert_eq!(c.kind, RetargetKind::Vector);
        }
        let m = e(format!(
            "{}  finger_tip_link_names: [a]\n",
            YAML.replace("type: vector", "type: dexpilot")
        ));
        assert!(
            m.contains("type 'dexpilot' is not supported yet (DexPilot retargeting"),
            "{m}"
        );
        let m = e(YAML.replace("type: vector", "type: inverse"));
        assert!(m.contains("unknown retargeting type 'inverse'"), "{m}");
        // dex-retargeting's default for joint limits is what this crate does.
        RetargetConfig::from_yaml_str(&format!("{YAML}  has_joint_limits: true\n"), "t.yml")
            .unwrap();
    }
}
