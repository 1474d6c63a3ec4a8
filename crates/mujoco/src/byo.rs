//! Bring your own hand: a user's MJCF hand with a small mapping file — which joints are the
//! hand's, in command order, how to servo them, which body carries the wrist camera, and
//! capsules standing in for meshes whose files are not there.
//!
//! [`prepare`] edits the document before MuJoCo sees it: every `mesh` geom whose file is missing
//! is replaced by its body's substitute capsules (they collide as the first replaced colliding
//! geom did; a body whose replaced geoms were all visual gets visual capsules), the missing
//! meshes leave the assets, the mapped joints are driven by the document's own actuators or, when
//! the mapping gives a `servo`, by one added `position` actuator each (replacing the document's;
//! its force range the joint's `actuatorfrcrange` unless the servo gives one), and the physics
//! step is set to the mapping's. A missing mesh with no substitute is refused, naming the mesh, its file and
//! its body.
//!
//! ```yaml
//! joints: [right_finger1_joint1, right_finger1_joint2]   # command order
//! servo: { kp: 4.0, kv: 0.02 }
//! camera_body: right_palm_link
//! substitutes:
//!   right_finger1_link2:
//!     - { from: [0, 0, 0], to: [0, 0.0047, 0.0436], radius: 0.009 }
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::xml::{self, Element};

/// One substitute capsule in its body's frame.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapsuleGeom {
    /// Segment start (m).
    pub from: [f64; 3],
    /// Segment end (m).
    pub to: [f64; 3],
    /// Radius (m).
    pub radius: f64,
}

/// The position servo added on every mapped joint.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Servo {
    /// Position gain (N·m/rad).
    pub kp: f64,
    /// Velocity gain (N·m·s/rad).
    pub kv: f64,
    /// Torque limit (N·m); absent: each joint's `actuatorfrcrange`.
    #[serde(default)]
    pub force_limit: Option<f64>,
}

fn default_timestep() -> f64 {
    5e-4
}

/// The mapping file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandMapping {
    /// The hand's MJCF, relative to the mapping file (or given to [`prepare_file`]).
    #[serde(default)]
    pub mjcf: Option<PathBuf>,
    /// The hand's joints in command order.
    pub joints: Vec<String>,
    /// The servo on each joint, replacing the document's actuators on the mapped joints;
    /// absent: the document's own actuator on each mapped joint drives it.
    #[serde(default)]
    pub servo: Option<Servo>,
    /// The body the wrist camera rides on.
    pub camera_body: String,
    /// Capsules replacing the meshes of each body (by body name).
    #[serde(default)]
    pub substitutes: BTreeMap<String, Vec<CapsuleGeom>>,
    /// Physics time step (s); 0.5 ms (2 kHz) unless given.
    #[serde(default = "default_timestep")]
    pub timestep: f64,
}

impl HandMapping {
    /// Reads a mapping from YAML; unknown keys are refused by name.
    pub fn from_yaml_str(text: &str, source: &str) -> Result<Self> {
        let m: HandMapping = serde_saphyr::from_str(text)
            .map_err(|e| Error::Scene(format!("hand mapping {source}: {e}")))?;
        m.check(source)?;
        Ok(m)
    }

    /// Reads a mapping file; returns it and the directory relative paths start from.
    pub fn from_yaml_file(path: &Path) -> Result<(Self, PathBuf)> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Scene(format!("hand mapping {}: {e}", path.display())))?;
        let m = Self::from_yaml_str(&text, &path.display().to_string())?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok((m, dir))
    }

    fn check(&self, source: &str) -> Result<()> {
        let bad = |m: String| Err(Error::Scene(format!("hand mapping {source}: {m}")));
        if self.joints.is_empty() {
            return bad("it names no joints".into());
        }
        let mut seen = BTreeSet::new();
        if let Some(j) = self.joints.iter().find(|j| !seen.insert(j.as_str())) {
            return bad(format!("joint '{j}' is listed twice"));
        }
        if let Some(s) = self.servo {
            let limit_ok = s.force_limit.is_none_or(|f| f.is_finite() && f > 0.0);
            if !(s.kp.is_finite() && s.kp > 0.0 && s.kv.is_finite() && s.kv >= 0.0 && limit_ok) {
                return bad("the servo needs kp > 0, kv ≥ 0 and a positive force limit".into());
            }
        }
        if !(self.timestep.is_finite() && self.timestep > 0.0 && self.timestep <= 0.01) {
            return bad(format!("timestep {} s is not in (0, 0.01]", self.timestep));
        }
        for (body, caps) in &self.substitutes {
            for (i, c) in caps.iter().enumerate() {
                let finite = c.from.iter().chain(&c.to).all(|v| v.is_finite());
                if !(finite && c.radius.is_finite() && c.radius > 0.0) {
                    return bad(format!(
                        "substitute {i} of body '{body}' needs finite ends and a positive radius"
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A hand document ready for MuJoCo.
#[derive(Clone, Debug, PartialEq)]
pub struct PreparedHand {
    /// The edited MJCF.
    pub mjcf: String,
    /// The hand's joints in command order.
    pub joints: Vec<String>,
    /// The actuator driving each joint, in the same order.
    pub actuators: Vec<String>,
    /// The camera's body.
    pub camera_body: String,
    /// The meshes replaced by substitutes (names).
    pub replaced_meshes: Vec<String>,
    /// Mesh geoms removed.
    pub removed_geoms: usize,
    /// Substitute capsules added.
    pub added_capsules: usize,
    /// The physics time step.
    pub timestep: f64,
}

/// The actuator name [`prepare`] gives joint `joint`'s servo.
pub fn actuator_name(joint: &str) -> String {
    format!("nestdex_{joint}")
}

fn fmt3(v: &[f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

struct Edit<'a> {
    mapping: &'a HandMapping,
    missing: BTreeMap<String, String>,
    replaced: BTreeSet<String>,
    removed: usize,
    added: usize,
    joints: BTreeMap<String, Element>,
    bodies: BTreeSet<String>,
}

impl Edit<'_> {
    fn body(&mut self, body: &mut Element) -> Result<()> {
        let name = body.get("name").unwrap_or("(unnamed)").to_string();
        self.bodies.insert(name.clone());
        let mut collide: Option<(String, String)> = None;
        let mut at: Option<usize> = None;
        let mut kept = Vec::new();
        for c in std::mem::take(&mut body.children) {
            let missing = (c.name == "geom" && c.get("type") == Some("mesh"))
                .then(|| {
                    c.get("mesh")
                        .and_then(|m| self.missing.get(m).map(|f| (m, f)))
                })
                .flatten();
            let Some((mesh, file)) = missing else {
                kept.push(c);
                continue;
            };
            if !self.mapping.substitutes.contains_key(&name) {
                return Err(Error::MissingMesh {
                    mesh: mesh.to_string(),
                    file: file.clone(),
                    body: name,
                });
            }
            self.replaced.insert(mesh.to_string());
            self.removed += 1;
            at.get_or_insert(kept.len());
            let (ct, ca) = (
                c.get("contype").unwrap_or("1").to_string(),
                c.get("conaffinity").unwrap_or("1").to_string(),
            );
            if collide.is_none() && (ct != "0" || ca != "0") {
                collide = Some((ct, ca));
            }
        }
        body.children = kept;
        if let Some(at) = at {
            // The capsules go where the first replaced geom was.
            let (ct, ca) = collide.unwrap_or(("0".into(), "0".into()));
            for (i, cap) in self.mapping.substitutes[&name].iter().enumerate() {
                body.children.insert(
                    at + i,
                    Element::new("geom")
                        .with("type", "capsule")
                        .with("fromto", format!("{} {}", fmt3(&cap.from), fmt3(&cap.to)))
                        .with("size", cap.radius.to_string())
                        .with("contype", ct.clone())
                        .with("conaffinity", ca.clone())
                        .with("rgba", "0.75 0.75 0.78 1"),
                );
                self.added += 1;
            }
        }
        for c in &mut body.children {
            if c.name == "joint"
                && let Some(j) = c.get("name")
            {
                self.joints.insert(j.to_string(), c.clone());
            }
        }
        for c in &mut body.children {
            match c.name.as_str() {
                "body" => self.body(c)?,
                // A <frame> groups bodies (and geoms) without being one.
                "frame" => {
                    for b in c.children.iter_mut().filter(|b| b.name == "body") {
                        self.body(b)?;
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }
}

fn pair(v: Option<&str>) -> Option<(f64, f64)> {
    let mut it = v?.split_whitespace().map(str::parse::<f64>);
    match (it.next(), it.next(), it.next()) {
        (Some(Ok(a)), Some(Ok(b)), None) => Some((a, b)),
        _ => None,
    }
}

/// Edits the hand document `root` (its meshes looked up under `mesh_dir`) by `mapping`.
pub fn prepare(root: &Element, mesh_dir: &Path, mapping: &HandMapping) -> Result<PreparedHand> {
    if root.name != "mujoco" {
        return Err(Error::Scene(format!(
            "the hand document's root is <{}>, not <mujoco>",
            root.name
        )));
    }
    let mut doc = root.clone();
    let mut missing = BTreeMap::new();
    if let Some(asset) = doc.children.iter_mut().find(|c| c.name == "asset") {
        asset.children.retain(|a| {
            if a.name != "mesh" {
                return true;
            }
            let (Some(name), Some(file)) = (a.get("name"), a.get("file")) else {
                return true;
            };
            if mesh_dir.join(file).is_file() {
                return true;
            }
            missing.insert(name.to_string(), file.to_string());
            false
        });
    }
    let mut edit = Edit {
        mapping,
        missing,
        replaced: BTreeSet::new(),
        removed: 0,
        added: 0,
        joints: BTreeMap::new(),
        bodies: BTreeSet::new(),
    };
    let world = doc
        .children
        .iter_mut()
        .find(|c| c.name == "worldbody")
        .ok_or_else(|| Error::Scene("the hand document has no <worldbody>".into()))?;
    for b in world.children.iter_mut().filter(|c| c.name == "body") {
        edit.body(b)?;
    }
    if let Some(unused) = mapping
        .substitutes
        .keys()
        .find(|b| !edit.bodies.contains(*b))
    {
        return Err(Error::Scene(format!(
            "the mapping has substitutes for body '{unused}', which the hand does not have"
        )));
    }
    if !edit.bodies.contains(&mapping.camera_body) {
        return Err(Error::Scene(format!(
            "the camera body '{}' is not in the hand",
            mapping.camera_body
        )));
    }
    let mut actuators = Vec::new();
    let mut added = Vec::new();
    let mapped: BTreeSet<&str> = mapping.joints.iter().map(String::as_str).collect();
    let section = doc.child_mut_or_insert("actuator");
    // The document's actuators by joint (any actuator kind that names a joint).
    let existing: BTreeMap<String, String> = section
        .children
        .iter()
        .filter_map(|a| Some((a.get("joint")?.to_string(), a.get("name")?.to_string())))
        .collect();
    if mapping.servo.is_some() {
        section
            .children
            .retain(|a| a.get("joint").is_none_or(|j| !mapped.contains(j)));
    }
    for j in &mapping.joints {
        let joint = edit.joints.get(j).ok_or_else(|| Error::Missing {
            kind: "joint",
            name: j.clone(),
        })?;
        let Some(servo) = mapping.servo else {
            let name = existing.get(j).ok_or_else(|| {
                Error::Scene(format!(
                    "joint '{j}' has no named actuator in the hand document; give the mapping a servo"
                ))
            })?;
            actuators.push(name.clone());
            continue;
        };
        let limit = match servo.force_limit {
            Some(f) => f,
            None => pair(joint.get("actuatorfrcrange"))
                .map(|(lo, hi)| lo.abs().max(hi.abs()))
                .ok_or_else(|| {
                    Error::Scene(format!(
                        "joint '{j}' has no actuatorfrcrange; give the servo a force_limit"
                    ))
                })?,
        };
        let name = actuator_name(j);
        added.push(
            Element::new("position")
                .with("name", name.clone())
                .with("joint", j.clone())
                .with("kp", servo.kp.to_string())
                .with("kv", servo.kv.to_string())
                // The joint's range, in whatever unit the document's compiler reads angles.
                .with("inheritrange", "1")
                .with("forcerange", format!("{} {}", -limit, limit)),
        );
        actuators.push(name);
    }
    doc.child_mut_or_insert("actuator").children.extend(added);
    let option = doc.child_mut_or_insert("option");
    option.set("timestep", mapping.timestep.to_string());
    // A diverging state is reported, not silently reset to the initial one.
    option
        .child_mut_or_insert("flag")
        .set("autoreset", "disable");
    Ok(PreparedHand {
        mjcf: doc.to_xml(),
        joints: mapping.joints.clone(),
        actuators,
        camera_body: mapping.camera_body.clone(),
        replaced_meshes: edit.replaced.into_iter().collect(),
        removed_geoms: edit.removed,
        added_capsules: edit.added,
        timestep: mapping.timestep,
    })
}

/// Reads the hand document at `mjcf` (its `<compiler meshdir>` resolved against its
/// directory) and [`prepare`]s it.
pub fn prepare_file(mjcf: &Path, mapping: &HandMapping) -> Result<PreparedHand> {
    let text = std::fs::read_to_string(mjcf)
        .map_err(|e| Error::Scene(format!("hand document {}: {e}", mjcf.display())))?;
    let root = xml::parse(&text, &mjcf.display().to_string())?;
    let dir = mjcf.parent().map(Path::to_path_buf).unwrap_or_default();
    let mesh_dir = match root.child("compiler").and_then(|c| c.get("meshdir")) {
        Some(m) => dir.join(m),
        None => dir,
    };
    prepare(&root, &mesh_dir, mapping)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HAND: &str = r#"<mujoco model="h">
      <compiler angle="radian" meshdir="meshes/"/>
      <asset><mesh name="palm" file="palm.stl"/><mesh name="f1" file="f1.stl"/></asset>
      <worldbody>
        <body name="palm"><geom type="mesh" mesh="palm" contype="1" conaffinity="1"/>
          <body name="f1" pos="0 0 0.05">
            <joint name="j1" axis="0 1 0" range="0 1.5" actuatorfrcrange="-0.3 0.3"/>
            <geom type="mesh" mesh="f1" contype="0" conaffinity="0" group="1"/>
            <geom type="mesh" mesh="f1" contype="2" conaffinity="2"/>
          </body>
        </body>
      </worldbody>
    </mujoco>"#;

    fn mapping(subs: &str) -> HandMapping {
        HandMapping::from_yaml_str(
            &format!(
                "joints: [j1]\nservo: {{ kp: 2.0, kv: 0.01 }}\ncamera_body: palm\nsubstitutes:\n{subs}"
            ),
            "test",
        )
        .unwrap()
    }

    #[test]
    fn missing_meshes_become_the_mappings_capsules_and_joints_get_servos() {
        let root = xml::parse(HAND, "hand").unwrap();
        let m = mapping(
            "  palm: [{ from: [0, -0.03, 0.02], to: [0, 0.03, 0.02], radius: 0.01 }]\n  f1: [{ from: [0, 0, 0], to: [0, 0, 0.04], radius: 0.008 }]\n",
        );
        let p = prepare(&root, Path::new("/nonexistent"), &m).unwrap();
        assert_eq!(p.replaced_meshes, ["f1", "palm"]);
        assert_eq!((p.removed_geoms, p.added_capsules), (3, 2));
        let doc = xml::parse(&p.mjcf, "prepared").unwrap();
        let mut geoms = Vec::new();
        doc.walk(&mut |e| {
            if e.name == "geom" {
                geoms.push(e.clone());
            }
        });
        assert!(geoms.iter().all(|g| g.get("type") == Some("capsule")));
        // In document order: the palm's capsule (where its mesh was), then f1's, which collides
        // as its colliding mesh did (2/2), not as the visual one.
        assert_eq!(geoms[0].get("fromto"), Some("0 -0.03 0.02 0 0.03 0.02"));
        assert_eq!(geoms[1].get("contype"), Some("2"));
        assert_eq!(geoms[1].get("fromto"), Some("0 0 0 0 0 0.04"));
        // No mesh assets left; the servo within the joint's range and force range.
        assert!(doc.child("asset").unwrap().children.is_empty());
        let act = &doc.child("actuator").unwrap().children[0];
        assert_eq!(act.get("joint"), Some("j1"));
        assert_eq!(act.get("inheritrange"), Some("1"));
        assert_eq!(act.get("forcerange"), Some("-0.3 0.3"));
        assert_eq!(doc.child("option").unwrap().get("timestep"), Some("0.0005"));
    }

    #[test]
    fn the_documents_own_actuators_drive_the_joints_unless_the_mapping_gives_a_servo() {
        let with_actuator = HAND.replace(
            "</mujoco>",
            r#"<actuator><position name="theirs" joint="j1" kp="0.4"/></actuator></mujoco>"#,
        );
        let root = xml::parse(&with_actuator, "hand").unwrap();
        let subs = "  palm: [{ from: [0, 0, 0], to: [0, 0, 0.01], radius: 0.01 }]\n  f1: [{ from: [0, 0, 0], to: [0, 0, 0.01], radius: 0.01 }]\n";
        let mut own = mapping(subs);
        own.servo = None;
        let p = prepare(&root, Path::new("/x"), &own).unwrap();
        assert_eq!(p.actuators, ["theirs"]);
        let doc = xml::parse(&p.mjcf, "p").unwrap();
        assert_eq!(doc.child("actuator").unwrap().children.len(), 1);
        // With a servo, the mapping's actuator replaces theirs.
        let p = prepare(&root, Path::new("/x"), &mapping(subs)).unwrap();
        assert_eq!(p.actuators, ["nestdex_j1"]);
        let doc = xml::parse(&p.mjcf, "p").unwrap();
        let acts = &doc.child("actuator").unwrap().children;
        assert_eq!(acts.len(), 1);
        assert_eq!(acts[0].get("kp"), Some("2"));
        // No servo and no actuator of their own: refused.
        let bare = xml::parse(HAND, "hand").unwrap();
        let e = prepare(&bare, Path::new("/x"), &own).unwrap_err();
        assert!(e.to_string().contains("give the mapping a servo"), "{e}");
    }

    #[test]
    fn a_missing_mesh_without_a_substitute_is_refused_by_name() {
        let root = xml::parse(HAND, "hand").unwrap();
        let m = mapping("  palm: [{ from: [0, 0, 0], to: [0, 0, 0.01], radius: 0.01 }]\n");
        let e = prepare(&root, Path::new("/nonexistent"), &m).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("'f1'") && text.contains("f1.stl") && text.contains("body 'f1'"),
            "{text}"
        );
    }

    #[test]
    fn the_mapping_is_checked_against_the_hand() {
        let root = xml::parse(HAND, "hand").unwrap();
        let all = "  palm: [{ from: [0, 0, 0], to: [0, 0, 0.01], radius: 0.01 }]\n  f1: [{ from: [0, 0, 0], to: [0, 0, 0.01], radius: 0.01 }]\n";
        let mut m = mapping(all);
        m.joints = vec!["j9".into()];
        assert!(
            prepare(&root, Path::new("/x"), &m)
                .unwrap_err()
                .to_string()
                .contains("'j9'")
        );
        let mut m = mapping(all);
        m.camera_body = "wrist".into();
        assert!(
            prepare(&root, Path::new("/x"), &m)
                .unwrap_err()
                .to_string()
                .contains("'wrist'")
        );
        let m = mapping(&format!(
            "{all}  f7: [{{ from: [0, 0, 0], to: [0, 0, 0.01], radius: 0.01 }}]\n"
        ));
        assert!(
            prepare(&root, Path::new("/x"), &m)
                .unwrap_err()
                .to_string()
                .contains("'f7'")
        );
        // Unknown keys and bad values in the file itself.
        let e = HandMapping::from_yaml_str(
            "joints: [j1]\nservo: { kp: 1, kv: 0 }\ncamera_body: palm\nsubstitute: {}\n",
            "m.yaml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("substitute"), "{e}");
        let e = HandMapping::from_yaml_str(
            "joints: [j1, j1]\nservo: { kp: 1, kv: 0 }\ncamera_body: palm\n",
            "m.yaml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("twice"), "{e}");
    }
}
