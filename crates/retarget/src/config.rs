//! Retargeting configuration: dex-retargeting's YAML configs (vector, position and DexPilot),
//! read as they are.
//!
//! A vector config looks like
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
//! A position config names `target_link_names` and one landmark per link
//! (`target_link_human_indices: [4, 8, …]`); a DexPilot config names `wrist_link_name` and
//! `finger_tip_link_names` (2–5 fingers, thumb first) and optionally `project_dist` /
//! `escape_dist`.
//!
//! ## How dex-retargeting's losses map onto Eq. 3
//!
//! **Vector.** dex-retargeting minimises, over M key vectors with residuals
//! d_i = ‖α·v_i^h − v_i^r(q)‖, the mean SmoothL1 loss with threshold δ,
//! `(1/M)·Σ_i SmoothL1_δ(d_i) = (1/M)·Σ_i Huber_δ(d_i)/δ`, and adds `normal_delta·‖q − q_prev‖²`
//! to its gradient (not to the value it reports). Multiplied by M·δ this is exactly Eq. 3,
//! `Σ_i Huber_δ(d_i) + β‖q − q_prev‖²`, with β = M·δ·normal_delta. This crate minimises Eq. 3
//! with that β, so a config means the same optimum in both, and it reports the full Eq. 3
//! objective, smoothness term included. Huber_δ(r) = r²/2 for r ≤ δ and δ·(r − δ/2) beyond.
//!
//! **Position.** The mean SmoothL1 over the 3·n coordinates of the n links' positions (in the
//! hand's root frame) against the landmarks' (no scaling): the same with Huber on each
//! coordinate, multiplied by 3·n·δ (β = 3·n·δ·normal_delta).
//!
//! **DexPilot.** For f fingers, the f(f − 1)/2 fingertip-pair vectors and the f wrist → tip
//! vectors, each residual's SmoothL1 (δ = 0.03 by default) weighted and summed, divided by their
//! count M: a thumb pair whose human distance falls below `project_dist` switches to a target of
//! 0.1 mm along the human direction with weight 200 (and back above `escape_dist`), a pair of two
//! other fingers both pinched by the thumb and within 3 cm to 3 cm with weight 400, every other
//! pair has weight 1 and every wrist vector weight M. The switches persist from frame to frame
//! (in the [`Workspace`](crate::Workspace)). Multiplied by M·δ, as for vector retargeting.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::landmarks::LANDMARK_COUNT;

/// dex-retargeting's default Huber threshold δ (m) for vector and position retargeting.
pub const DEFAULT_HUBER_DELTA: f64 = 0.02;
/// dex-retargeting's Huber threshold δ (m) for DexPilot retargeting.
pub const DEXPILOT_HUBER_DELTA: f64 = 0.03;
/// dex-retargeting's default DexPilot projection distance (m).
pub const DEFAULT_PROJECT_DIST: f64 = 0.03;
/// dex-retargeting's default DexPilot escape distance (m).
pub const DEFAULT_ESCAPE_DIST: f64 = 0.05;
/// dex-retargeting's default smoothness weight `normal_delta`.
pub const DEFAULT_NORMAL_DELTA: f64 = 4e-3;
/// dex-retargeting's default low-pass coefficient.
pub const DEFAULT_LOW_PASS_ALPHA: f64 = 0.1;

fn default_scaling() -> f64 {
    1.0
}
fn default_project() -> f64 {
    DEFAULT_PROJECT_DIST
}
fn default_escape() -> f64 {
    DEFAULT_ESCAPE_DIST
}
fn default_true() -> bool {
    true
}
fn default_normal() -> f64 {
    DEFAULT_NORMAL_DELTA
}
fn default_alpha() -> f64 {
    DEFAULT_LOW_PASS_ALPHA
}

/// The `retargeting:` block of a dex-retargeting config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RetargetConfig {
    /// The retargeting type (dex-retargeting's `type`, matched case-insensitively).
    #[serde(rename = "type")]
    pub kind: RetargetKind,
    /// The robot hand's URDF, relative to the config file (or absolute).
    #[serde(default)]
    pub urdf_path: Option<PathBuf>,
    /// Vector: origin link of each key vector.
    #[serde(default)]
    pub target_origin_link_names: Vec<String>,
    /// Vector: task link of each key vector.
    #[serde(default)]
    pub target_task_link_names: Vec<String>,
    /// Position: the links whose positions follow the landmarks.
    #[serde(default)]
    pub target_link_names: Vec<String>,
    /// DexPilot: the wrist link.
    #[serde(default)]
    pub wrist_link_name: Option<String>,
    /// DexPilot: the fingertip links, thumb first.
    #[serde(default)]
    pub finger_tip_link_names: Vec<String>,
    /// The MediaPipe landmarks: `[[origin per vector], [task per vector]]` for vector (and
    /// DexPilot, where it is optional), one per link for position.
    #[serde(default)]
    pub target_link_human_indices: Option<HumanIndices>,
    /// α of Eq. 3 (human → robot hand size; vector and DexPilot).
    #[serde(default = "default_scaling")]
    pub scaling_factor: f64,
    /// Huber threshold δ (m); `None`: dex-retargeting's default for the type
    /// ([`RetargetConfig::huber`]).
    #[serde(default)]
    pub huber_delta: Option<f64>,
    /// dex-retargeting's smoothness weight; β = M·δ·normal_delta ([`RetargetConfig::beta`]).
    #[serde(default = "default_normal")]
    pub normal_delta: f64,
    /// DexPilot: a thumb pair closer than this (m) switches to its pinch target.
    #[serde(default = "default_project")]
    pub project_dist: f64,
    /// DexPilot: a switched thumb pair farther than this (m) switches back.
    #[serde(default = "default_escape")]
    pub escape_dist: f64,
    /// First-order low-pass coefficient in (0, 1]; 1 (or a negative value) disables filtering.
    #[serde(default = "default_alpha")]
    pub low_pass_alpha: f64,
    /// Joints to optimise (default: every independent joint); the others stay at zero.
    #[serde(default)]
    pub target_joint_names: Option<Vec<String>>,
    /// Keep the solution inside the URDF's joint limits (dex-retargeting's default, true);
    /// false leaves the joints unbounded (dex-retargeting's ±10⁴).
    #[serde(default = "default_true")]
    pub has_joint_limits: bool,
    /// Treat mimic joints as independent joints instead of folding them into their source.
    #[serde(default)]
    pub ignore_mimic_joint: bool,
    /// dex-retargeting's virtual floating base; not supported (must be false).
    #[serde(default)]
    pub add_dummy_free_joint: bool,
}

/// `target_link_human_indices`: landmark pairs per key vector, or one landmark per link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum HumanIndices {
    /// `[[origin landmarks], [task landmarks]]` (vector, DexPilot; a position config may also
    /// write its one row this way, as dex-retargeting squeezes it).
    Rows(Vec<Vec<usize>>),
    /// One landmark per link (position).
    Links(Vec<usize>),
}

/// The robot side of one retargeting term: the vector from `origin` to `task`, where `None`
/// is the hand's root (position retargeting).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LinkPair {
    /// The origin link; `None`: the root of the hand's kinematic tree.
    pub origin: Option<String>,
    /// The task link.
    pub task: String,
}

/// DexPilot's vector layout for `fingers` fingertips (dex-retargeting's
/// `generate_link_indices`): indices into `[wrist, tip_1, …, tip_f]` of each vector's origin
/// and task — first the fingertip pairs (thumb pairs first), then wrist → each tip.
pub fn dexpilot_layout(fingers: usize) -> (Vec<usize>, Vec<usize>) {
    let mut origin = Vec::new();
    let mut task = Vec::new();
    for i in 1..fingers {
        for j in i + 1..=fingers {
            origin.push(j);
            task.push(i);
        }
    }
    for i in 1..=fingers {
        origin.push(0);
        task.push(i);
    }
    (origin, task)
}

/// dex-retargeting's retargeting types.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RetargetKind {
    /// Key vectors between links (the paper's Huber vector retargeting).
    #[default]
    Vector,
    /// Link positions against landmark positions (dex-retargeting's `position`).
    Position,
    /// DexPilot's fingertip-pair and wrist vectors with its pinch switching.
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

/// Every key of dex-retargeting 0.5.0's `retargeting:` block (all of them are implemented).
pub const KNOWN_KEYS: &[&str] = &[
    "type",
    "urdf_path",
    "target_origin_link_names",
    "target_task_link_names",
    "target_link_names",
    "wrist_link_name",
    "finger_tip_link_names",
    "target_link_human_indices",
    "scaling_factor",
    "huber_delta",
    "normal_delta",
    "project_dist",
    "escape_dist",
    "low_pass_alpha",
    "target_joint_names",
    "has_joint_limits",
    "ignore_mimic_joint",
    "add_dummy_free_joint",
];

/// Keys every type reads.
const SHARED_KEYS: &[&str] = &[
    "type",
    "urdf_path",
    "target_link_human_indices",
    "huber_delta",
    "normal_delta",
    "low_pass_alpha",
    "target_joint_names",
    "has_joint_limits",
    "ignore_mimic_joint",
    "add_dummy_free_joint",
];

impl RetargetKind {
    /// The keys this type reads beside the shared ones (the others are dex-retargeting keys
    /// another type uses, which it would ignore).
    pub fn own_keys(self) -> &'static [&'static str] {
        match self {
            RetargetKind::Vector => &[
                "target_origin_link_names",
                "target_task_link_names",
                "scaling_factor",
            ],
            RetargetKind::Position => &["target_link_names"],
            RetargetKind::DexPilot => &[
                "wrist_link_name",
                "finger_tip_link_names",
                "scaling_factor",
                "project_dist",
                "escape_dist",
            ],
        }
    }

    /// Whether this type reads `key`.
    pub fn reads(self, key: &str) -> bool {
        SHARED_KEYS.contains(&key) || self.own_keys().contains(&key)
    }
}

/// Checks the keys of a parsed config file: one `retargeting:` mapping whose keys its type
/// reads.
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
    // The type first, so that the errors below can name it.
    let kind = match block.get("type") {
        None => return Err("no 'type' (dex-retargeting's: vector, position, DexPilot)".into()),
        Some(t) => {
            let name = t.as_str().ok_or("'type' is not a string")?;
            RetargetKind::parse(name).ok_or_else(|| {
                format!(
                    "unknown retargeting type '{name}' (dex-retargeting's: vector, position, DexPilot)"
                )
            })?
        }
    };
    for k in block.keys() {
        if kind.reads(k) {
            continue;
        }
        if KNOWN_KEYS.contains(&k.as_str()) {
            let users: Vec<&str> = RetargetKind::ALL
                .into_iter()
                .filter(|t| t.own_keys().contains(&k.as_str()))
                .map(RetargetKind::name)
                .collect();
            return Err(format!(
                "key '{k}' is not read by {} retargeting (it belongs to {} retargeting; \
                 dex-retargeting would ignore it here)",
                kind.name(),
                users.join(" and ")
            ));
        }
        let mut known: Vec<&str> = SHARED_KEYS.to_vec();
        known.extend_from_slice(kind.own_keys());
        return Err(match nestdex_core::nearest(k, KNOWN_KEYS) {
            Some(n) => format!("unknown key '{k}' (did you mean '{n}'?)"),
            None => format!(
                "unknown key '{k}' ({} retargeting reads: {})",
                kind.name(),
                known.join(", ")
            ),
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

    /// Parses YAML text; `source` names it in errors. The type is checked first, then the keys:
    /// a key dex-retargeting does not know is an error naming the nearest known one, and a
    /// dex-retargeting key the config's type does not read (which dex-retargeting would ignore)
    /// is an error naming the type that reads it.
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

    /// Number of retargeting terms M: key vectors (vector, DexPilot) or links (position).
    pub fn vector_count(&self) -> usize {
        match self.kind {
            RetargetKind::Vector => self.target_task_link_names.len(),
            RetargetKind::Position => self.target_link_names.len(),
            RetargetKind::DexPilot => {
                let f = self.finger_tip_link_names.len();
                f * (f - 1) / 2 + f
            }
        }
    }

    /// The Huber threshold δ in use: the config's, or dex-retargeting's default for the type
    /// (0.02 m; 0.03 m for DexPilot, which dex-retargeting 0.5.0 uses whatever the config says).
    pub fn huber(&self) -> f64 {
        self.huber_delta.unwrap_or(match self.kind {
            RetargetKind::DexPilot => DEXPILOT_HUBER_DELTA,
            _ => DEFAULT_HUBER_DELTA,
        })
    }

    /// The factor between Eq. 3's data term and the loss dex-retargeting reports for this
    /// config: M·δ (vector, DexPilot), 3·M·δ (position, Huber on each coordinate).
    pub fn loss_scale(&self) -> f64 {
        let m = self.vector_count() as f64;
        match self.kind {
            RetargetKind::Position => 3.0 * m * self.huber(),
            _ => m * self.huber(),
        }
    }

    /// β of Eq. 3 equivalent to this config: [`RetargetConfig::loss_scale`]·normal_delta
    /// (M·δ·normal_delta for vector retargeting).
    pub fn beta(&self) -> f64 {
        self.loss_scale() * self.normal_delta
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

    /// (origin landmark, task landmark) of each term: the human key vector is
    /// `landmark[task] − landmark[origin]`. Position retargeting's targets are landmark
    /// positions, written as vectors from the wrist (landmark 0), which is where the hand frame
    /// puts its origin ([`crate::landmarks::to_hand_frame`]). DexPilot without
    /// `target_link_human_indices` uses dex-retargeting's: the wrist and the fingertips 4, 8,
    /// 12, 16, 20 in its vector layout ([`dexpilot_layout`]).
    pub fn human_pairs(&self) -> Vec<(usize, usize)> {
        match (&self.target_link_human_indices, self.kind) {
            (Some(HumanIndices::Rows(rows)), RetargetKind::Position) if rows.len() == 1 => {
                rows[0].iter().map(|&i| (0, i)).collect()
            }
            (Some(HumanIndices::Links(links)), _) => links.iter().map(|&i| (0, i)).collect(),
            (Some(HumanIndices::Rows(rows)), _) if rows.len() == 2 => rows[0]
                .iter()
                .copied()
                .zip(rows[1].iter().copied())
                .collect(),
            _ => {
                let (o, t) = dexpilot_layout(self.finger_tip_link_names.len());
                o.iter().zip(&t).map(|(&o, &t)| (4 * o, 4 * t)).collect()
            }
        }
    }

    /// The robot side of each term, in the order of [`RetargetConfig::human_pairs`].
    pub fn link_pairs(&self) -> Vec<LinkPair> {
        match self.kind {
            RetargetKind::Vector => self
                .target_origin_link_names
                .iter()
                .zip(&self.target_task_link_names)
                .map(|(o, t)| LinkPair {
                    origin: Some(o.clone()),
                    task: t.clone(),
                })
                .collect(),
            RetargetKind::Position => self
                .target_link_names
                .iter()
                .map(|t| LinkPair {
                    origin: None,
                    task: t.clone(),
                })
                .collect(),
            RetargetKind::DexPilot => {
                let wrist = self.wrist_link_name.clone().unwrap_or_default();
                let names: Vec<&String> = std::iter::once(&wrist)
                    .chain(&self.finger_tip_link_names)
                    .collect();
                let (o, t) = dexpilot_layout(self.finger_tip_link_names.len());
                o.iter()
                    .zip(&t)
                    .map(|(&o, &t)| LinkPair {
                        origin: Some(names[o].clone()),
                        task: names[t].clone(),
                    })
                    .collect()
            }
        }
    }

    /// Checks the fields; errors name the field.
    pub fn validate(&self, source: &str) -> Result<()> {
        let bad = |message: String| {
            Err(Error::Config {
                source_name: source.to_string(),
                message,
            })
        };
        let landmark_ok = |i: usize| i < LANDMARK_COUNT;
        match self.kind {
            RetargetKind::Vector => {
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
                let rows = match &self.target_link_human_indices {
                    Some(HumanIndices::Rows(rows)) if rows.len() == 2 => rows,
                    None => return bad("target_link_human_indices is missing".into()),
                    Some(_) => {
                        return bad(
                            "target_link_human_indices must be two rows, [[origin landmarks], [task landmarks]]"
                                .into(),
                        );
                    }
                };
                for (k, row) in rows.iter().enumerate() {
                    if row.len() != m {
                        return bad(format!(
                            "target_link_human_indices[{k}] has {} entries for {m} key vectors",
                            row.len()
                        ));
                    }
                }
            }
            RetargetKind::Position => {
                let n = self.target_link_names.len();
                if n == 0 {
                    return bad("target_link_names is empty".into());
                }
                let count = match &self.target_link_human_indices {
                    Some(HumanIndices::Links(l)) => l.len(),
                    Some(HumanIndices::Rows(rows)) if rows.len() == 1 => rows[0].len(),
                    None => return bad("target_link_human_indices is missing".into()),
                    Some(_) => {
                        return bad(
                            "target_link_human_indices must be one landmark per link, [i, j, …]"
                                .into(),
                        );
                    }
                };
                if count != n {
                    return bad(format!(
                        "target_link_human_indices has {count} entries for {n} target_link_names"
                    ));
                }
            }
            RetargetKind::DexPilot => {
                let f = self.finger_tip_link_names.len();
                if !(2..=5).contains(&f) {
                    return bad(format!(
                        "finger_tip_link_names has {f} links; DexPilot needs 2 to 5 fingers"
                    ));
                }
                if self.wrist_link_name.is_none() {
                    return bad("wrist_link_name is missing".into());
                }
                let m = self.vector_count();
                match &self.target_link_human_indices {
                    None => {}
                    Some(HumanIndices::Rows(rows))
                        if rows.len() == 2 && rows.iter().all(|r| r.len() == m) => {}
                    Some(_) => {
                        return bad(format!(
                            "target_link_human_indices must be two rows of {m} landmarks for {f} fingers (or left out)"
                        ));
                    }
                }
                for (name, v) in [
                    ("project_dist", self.project_dist),
                    ("escape_dist", self.escape_dist),
                ] {
                    if !(v.is_finite() && v >= 0.0) {
                        return bad(format!("{name} must be ≥ 0 (got {v})"));
                    }
                }
            }
        }
        let human = self.human_pairs();
        for (k, &(o, t)) in human.iter().enumerate() {
            if let Some(i) = [o, t].into_iter().find(|&i| !landmark_ok(i)) {
                return bad(format!(
                    "target_link_human_indices (term {k}) has landmark {i} (MediaPipe has 0…20)"
                ));
            }
        }
        let positive = [
            ("scaling_factor", self.scaling_factor),
            ("huber_delta", self.huber()),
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
            return bad(
                "add_dummy_free_joint: true is not supported: it adds a virtual 6-DoF floating \
                 base that dex-retargeting uses to fit wrist poses in camera frames; here the \
                 landmarks are in the hand frame (landmarks::to_hand_frame), so set it to false"
                    .into(),
            );
        }
        // Degenerate terms: zero-length on either side, or the same term twice.
        let links = self.link_pairs();
        let mut seen = std::collections::HashSet::new();
        for (k, (l, &(ho, ht))) in links.iter().zip(&human).enumerate() {
            if l.origin.as_deref() == Some(l.task.as_str()) {
                return bad(format!(
                    "key vector {k}: origin and task link are both '{}' (a zero-length vector)",
                    l.task
                ));
            }
            if ho == ht && self.kind != RetargetKind::Position {
                return bad(format!(
                    "key vector {k}: human landmarks ({ho}, {ht}) are the same (a zero-length vector)"
                ));
            }
            if !seen.insert((l.origin.clone(), l.task.clone(), ho, ht)) {
                return bad(format!(
                    "key vector {k} ({} → {}, landmarks {ho} → {ht}) is listed twice",
                    l.origin.as_deref().unwrap_or("root"),
                    l.task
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
            target_link_human_indices: Some(HumanIndices::Rows(vec![vec![0; tasks.len()], human])),
            target_task_link_names: tasks,
            target_link_names: Vec::new(),
            wrist_link_name: None,
            finger_tip_link_names: Vec::new(),
            scaling_factor: 1.05,
            huber_delta: Some(DEFAULT_HUBER_DELTA),
            normal_delta: DEFAULT_NORMAL_DELTA,
            project_dist: DEFAULT_PROJECT_DIST,
            escape_dist: DEFAULT_ESCAPE_DIST,
            low_pass_alpha: 0.2,
            target_joint_names: None,
            has_joint_limits: true,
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
        assert_eq!(c.huber(), 0.02);
        assert_eq!(c.loss_scale(), 2.0 * 0.02);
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
        let m = e(YAML.replace("vector", "position"));
        assert!(m.contains("is not read by position retargeting"), "{m}");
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
            m.contains("unknown key 'colour'") && m.contains("vector retargeting reads: type"),
            "{m}"
        );
        // dex-retargeting's keys of another type: named with the type that reads them.
        for (key, owner) in [
            ("wrist_link_name: base", "DexPilot"),
            ("project_dist: 0.03", "DexPilot"),
            ("target_link_names: [a]", "position"),
        ] {
            let m = e(format!("{YAML}  {key}\n"));
            assert!(
                m.contains("is not read by vector retargeting")
                    && m.contains(&format!("belongs to {owner} retargeting")),
                "{key}: {m}"
            );
        }
        let m = e(YAML.replace("type: vector", "type: DexPilot"));
        assert!(
            m.contains("'target_origin_link_names' is not read by DexPilot retargeting"),
            "{m}"
        );
        // The type is matched in any letter case, and checked before the keys.
        for spelling in ["Vector", "VECTOR"] {
            let c = RetargetConfig::from_yaml_str(
                &YAML.replace("type: vector", &format!("type: {spelling}")),
                "t.yml",
            )
            .unwrap();
            assert_eq!(c.kind, RetargetKind::Vector);
        }
        let m = e(YAML.replace("type: vector", "type: inverse"));
        assert!(m.contains("unknown retargeting type 'inverse'"), "{m}");
        // Joint limits on is dex-retargeting's default; off leaves the joints free.
        for (v, want) in [("true", true), ("false", false)] {
            let c =
                RetargetConfig::from_yaml_str(&format!("{YAML}  has_joint_limits: {v}\n"), "t.yml")
                    .unwrap();
            assert_eq!(c.has_joint_limits, want);
        }
        assert!(
            RetargetConfig::from_yaml_str(YAML, "t.yml")
                .unwrap()
                .has_joint_limits
        );
        let m = e(format!("{YAML}  add_dummy_free_joint: true\n"));
        assert!(
            m.contains("add_dummy_free_joint: true is not supported") && m.contains("hand frame"),
            "{m}"
        );
        let m = e(YAML.replace("  type: vector\n", ""));
        assert!(m.contains("no 'type'"), "{m}");
    }

    const POSITION: &str = "retargeting:\n  type: position\n  urdf_path: hand.urdf\n  target_link_names: [a, b, c]\n  target_link_human_indices: [4, 8, 2]\n  add_dummy_free_joint: False\n  low_pass_alpha: 1\n";
    const DEXPILOT: &str = "retargeting:\n  type: DexPilot\n  urdf_path: hand.urdf\n  wrist_link_name: w\n  finger_tip_link_names: [t, i, m, r]\n  scaling_factor: 1.6\n  low_pass_alpha: 0.2\n";

    #[test]
    fn reads_position_configs() {
        let c = RetargetConfig::from_yaml_str(POSITION, "p.yml").unwrap();
        assert_eq!(c.kind, RetargetKind::Position);
        assert_eq!(c.vector_count(), 3);
        // Landmark positions as vectors from the wrist; links from the root.
        assert_eq!(c.human_pairs(), vec![(0, 4), (0, 8), (0, 2)]);
        assert!(c.link_pairs().iter().all(|p| p.origin.is_none()));
        assert_eq!(c.link_pairs()[2].task, "c");
        // Huber on each of the 3·n coordinates: dex-retargeting's mean × 3·n·δ.
        assert!((c.loss_scale() - 9.0 * 0.02).abs() < 1e-15);
        assert!((c.beta() - 9.0 * 0.02 * 4e-3).abs() < 1e-18);
        assert_eq!(c.filter_alpha(), None);
        // dex-retargeting squeezes a one-row [[…]] into the same thing.
        let squeezed = POSITION.replace("[4, 8, 2]", "[[4, 8, 2]]");
        let c2 = RetargetConfig::from_yaml_str(&squeezed, "p.yml").unwrap();
        assert_eq!(c2.human_pairs(), c.human_pairs());
        let e = |y: String| {
            RetargetConfig::from_yaml_str(&y, "p.yml")
                .unwrap_err()
                .to_string()
        };
        let m = e(POSITION.replace("[4, 8, 2]", "[4, 8]"));
        assert!(m.contains("2 entries for 3 target_link_names"), "{m}");
        let m = e(format!("{POSITION}  scaling_factor: 1.5\n"));
        assert!(
            m.contains("'scaling_factor' is not read by position retargeting"),
            "{m}"
        );
        let m = e(POSITION.replace("[4, 8, 2]", "[4, 8, 22]"));
        assert!(m.contains("landmark 22"), "{m}");
    }

    #[test]
    fn reads_dexpilot_configs_with_its_layout() {
        let c = RetargetConfig::from_yaml_str(DEXPILOT, "d.yml").unwrap();
        assert_eq!(c.kind, RetargetKind::DexPilot);
        // 4 fingers: 6 fingertip pairs (thumb pairs first) and 4 wrist vectors.
        assert_eq!(c.vector_count(), 10);
        assert_eq!(
            dexpilot_layout(4),
            (
                vec![2, 3, 4, 3, 4, 4, 0, 0, 0, 0],
                vec![1, 1, 1, 2, 2, 3, 1, 2, 3, 4]
            )
        );
        let links = c.link_pairs();
        assert_eq!(
            (links[0].origin.as_deref(), links[0].task.as_str()),
            (Some("i"), "t")
        );
        assert_eq!(
            (links[5].origin.as_deref(), links[5].task.as_str()),
            (Some("r"), "m")
        );
        assert_eq!(
            (links[9].origin.as_deref(), links[9].task.as_str()),
            (Some("w"), "r")
        );
        assert_eq!(c.human_pairs()[0], (8, 4));
        assert_eq!(c.human_pairs()[9], (0, 16));
        // dex-retargeting's DexPilot defaults: δ = 0.03, project 0.03, escape 0.05.
        assert_eq!(c.huber(), 0.03);
        assert_eq!((c.project_dist, c.escape_dist), (0.03, 0.05));
        assert!((c.loss_scale() - 10.0 * 0.03).abs() < 1e-15);
        let e = |y: String| {
            RetargetConfig::from_yaml_str(&y, "d.yml")
                .unwrap_err()
                .to_string()
        };
        let m = e(DEXPILOT.replace("[t, i, m, r]", "[t]"));
        assert!(m.contains("2 to 5 fingers"), "{m}");
        let m = e(DEXPILOT.replace("  wrist_link_name: w\n", ""));
        assert!(m.contains("wrist_link_name is missing"), "{m}");
        let m = e(format!("{DEXPILOT}  escape_dst: 0.05\n"));
        assert!(m.contains("did you mean 'escape_dist'"), "{m}");
    }
}
