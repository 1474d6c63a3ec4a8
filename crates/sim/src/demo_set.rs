//! The hand-skill demonstrations D_in of one skill (paper Section 4.1.1) written as a
//! `nestdex-data` dataset (`nestdex skill-demos`), the one `train-inner` reads: each
//! [`skill_demo`] an episode with the hand's measured positions and efforts, its skill, object
//! and demonstrator in the metadata.

use std::path::PathBuf;

use nestdex_data::{Dataset, DatasetDescription, Episode, META_TASK, Signal};
use nestdex_kinematics::robots;
use serde::Serialize;

use crate::demos::{DemoError, HAND_DOF, SkillDemo, SkillDemoConfig, Squeeze, skill_demo};
use crate::hand_model::HumanModel;
use crate::human::HumanSkill;
use crate::objects::ObjectKind;
use crate::scene::GraspTechnique;

/// What `nestdex skill-demos` is asked for.
#[derive(Clone, Debug)]
pub struct SkillDemosSpec {
    /// The skill the human demonstrates: grasp or pinch.
    pub skill: String,
    /// Objects used in turn (demo i uses object i mod count): scallion, bottle, radish, cup.
    pub objects: Vec<String>,
    /// Number of demonstrations (the paper records 10 per skill).
    pub demos: usize,
    /// Seed of the demonstrators, their pace, the object placement and the read-out noise.
    pub seed: u64,
    /// The dataset directory to create (it must not hold a dataset yet).
    pub out: PathBuf,
    /// The demonstrator's hand (contact cue, reaction time, finger wander).
    pub human: HumanModel,
    /// The physics the demonstrations are recorded on.
    pub engine: DemoEngine,
}

/// The physics skill demonstrations are recorded on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DemoEngine {
    /// The embedded simulator, the hand placed with [`GraspTechnique::Wrap`].
    #[default]
    Embedded,
    /// MuJoCo (nestdex-sim's `mujoco` feature; [`crate::mujoco::MujocoDemo`]), the hand placed
    /// with [`GraspTechnique::ThumbPost`], the technique the MuJoCo platform's operator uses.
    Mujoco,
}

impl DemoEngine {
    /// The engine of `--platform NAME`: `sim` or `mujoco`.
    pub fn named(name: &str) -> Result<Self, DemoSetError> {
        match name {
            "sim" => Ok(DemoEngine::Embedded),
            "mujoco" => Ok(DemoEngine::Mujoco),
            other => Err(DemoSetError::UnknownPlatform(other.to_string())),
        }
    }

    /// The simulator's name in the dataset's metadata.
    pub fn name(self) -> &'static str {
        match self {
            DemoEngine::Embedded => "nestdex-sim",
            DemoEngine::Mujoco => "mujoco",
        }
    }

    /// The technique its demonstrations place the hand with.
    pub fn technique(self) -> GraspTechnique {
        match self {
            DemoEngine::Embedded => GraspTechnique::Wrap,
            DemoEngine::Mujoco => GraspTechnique::ThumbPost,
        }
    }

    /// The demonstrator's squeeze margins on this engine: [`Squeeze::default`] on the embedded
    /// simulator; on MuJoCo the bottle's is 0.20 instead of 0.10 (measured,
    /// `tests/integration/mujoco.rs`: two MuJoCo demonstrations' recorded positions replayed
    /// through the clutch, two episodes each, let the bottle slip 5 mm in 4 of 4 at 0.10 and
    /// held it in 4 of 4 at 0.20).
    pub fn squeeze(self) -> Squeeze {
        match self {
            DemoEngine::Embedded => Squeeze::default(),
            DemoEngine::Mujoco => Squeeze {
                bottle: 0.20,
                ..Squeeze::default()
            },
        }
    }

    /// Records demo `index` of `config`.
    fn record(self, config: &SkillDemoConfig, index: usize) -> Result<SkillDemo, DemoSetError> {
        match self {
            DemoEngine::Embedded => Ok(skill_demo(config, index)?),
            #[cfg(feature = "mujoco")]
            DemoEngine::Mujoco => Ok(crate::mujoco::mujoco_skill_demo(config, index)?.0),
            #[cfg(not(feature = "mujoco"))]
            DemoEngine::Mujoco => Err(DemoSetError::NoMujoco),
        }
    }
}

/// Metadata key of an episode's skill (what `train-inner --skill` selects on).
pub const META_SKILL: &str = "skill";
/// Metadata key of an episode's object.
pub const META_OBJECT: &str = "object";

/// Why a demonstration dataset was not written. [`DemoSetError::is_setting`] tells a refused
/// setting (a skill or object the simulator lacks, no demos asked for) from a failure while
/// making or writing them.
#[derive(Debug, thiserror::Error)]
pub enum DemoSetError {
    /// A skill the simulator has no human motion for.
    #[error("--skill: unknown skill '{name}' (known: {known})")]
    UnknownSkill {
        /// The name asked for.
        name: String,
        /// The skills there are.
        known: String,
    },
    /// An object the simulator does not have.
    #[error("--objects: unknown object '{name}' (known: {known})")]
    UnknownObject {
        /// The name asked for.
        name: String,
        /// The objects there are.
        known: String,
    },
    /// No objects given.
    #[error("--objects: no objects given")]
    NoObjects,
    /// A platform without hand physics to record on.
    #[error("--platform {0}: skill demonstrations are recorded on `sim` or `mujoco`")]
    UnknownPlatform(String),
    /// MuJoCo asked for in a build without it.
    #[error(
        "--platform mujoco: built without MuJoCo (nestdex-sim's `mujoco` feature; `nestdex` built with --features mujoco; docs/simulator.md)"
    )]
    NoMujoco,
    /// Zero demonstrations asked for.
    #[error("--demos must be at least 1")]
    NoDemos,
    /// A demonstration could not be made.
    #[error(transparent)]
    Demo(#[from] DemoError),
    /// The dataset could not be created or written.
    #[error("{context} {dir}: {source}")]
    Data {
        /// Creating or writing.
        context: &'static str,
        /// The dataset directory.
        dir: String,
        /// The dataset's error.
        source: Box<nestdex_data::Error>,
    },
}

impl DemoSetError {
    /// Whether this is a refused setting rather than a failure while running.
    pub fn is_setting(&self) -> bool {
        matches!(
            self,
            DemoSetError::UnknownSkill { .. }
                | DemoSetError::UnknownObject { .. }
                | DemoSetError::NoObjects
                | DemoSetError::NoDemos
                | DemoSetError::NoMujoco
                | DemoSetError::UnknownPlatform(_)
        )
    }
}

fn parse_skill(name: &str) -> Result<HumanSkill, DemoSetError> {
    HumanSkill::ALL
        .into_iter()
        .find(|s| s.name() == name)
        .ok_or_else(|| DemoSetError::UnknownSkill {
            name: name.to_string(),
            known: HumanSkill::ALL.map(|s| s.name()).join(", "),
        })
}

fn parse_objects(names: &[String]) -> Result<Vec<ObjectKind>, DemoSetError> {
    if names.is_empty() {
        return Err(DemoSetError::NoObjects);
    }
    names
        .iter()
        .map(|n| {
            ObjectKind::named(n.trim()).ok_or_else(|| DemoSetError::UnknownObject {
                name: n.to_string(),
                known: ObjectKind::ALL.map(|k| k.name()).join(", "),
            })
        })
        .collect()
}

/// The demo as a dataset episode: time, measured q and effort, skill and object metadata.
fn episode(demo: &SkillDemo) -> Result<Episode, DemoSetError> {
    let mut q = Signal::with_cols(HAND_DOF);
    let mut effort = Signal::with_cols(HAND_DOF);
    for (row_q, row_e) in demo.q.iter().zip(&demo.effort) {
        q.push_row(row_q)
            .and_then(|()| effort.push_row(row_e))
            .map_err(|e| DemoError::Setup {
                index: demo.index,
                message: e.to_string(),
            })?;
    }
    let mut ep = Episode::skill_demo(demo.time.clone(), q, effort);
    let skill = demo.skill.name().to_string();
    ep.metadata.insert(META_TASK.into(), skill.clone());
    ep.metadata.insert(META_SKILL.into(), skill);
    ep.metadata
        .insert(META_OBJECT.into(), demo.object.name().into());
    ep.metadata.insert(
        "demonstrator_size".into(),
        format!("{:.4}", demo.human_size),
    );
    ep.metadata
        .insert("crushed".into(), demo.crushed.to_string());
    Ok(ep)
}

/// Synthesises `a.demos` demonstrations of one skill and writes them as a new dataset
/// (`nestdex skill-demos`), calling `progress` after each.
pub fn write_skill_demos(
    a: &SkillDemosSpec,
    progress: &mut dyn FnMut(&SkillDemo),
) -> Result<SkillDemosMade, DemoSetError> {
    let skill = parse_skill(&a.skill)?;
    let objects = parse_objects(&a.objects)?;
    if a.demos == 0 {
        return Err(DemoSetError::NoDemos);
    }
    if cfg!(not(feature = "mujoco")) && a.engine == DemoEngine::Mujoco {
        return Err(DemoSetError::NoMujoco);
    }
    let mut config = SkillDemoConfig::new(skill, objects.clone());
    config.demos = a.demos;
    config.seed = a.seed;
    config.human = a.human;
    config.technique = a.engine.technique();
    config.squeeze = a.engine.squeeze();
    config.validate()?;

    let hand_joints: Vec<String> = robots::hand().dof_names().map(str::to_string).collect();
    let mut description = DatasetDescription::skill_demos(
        format!("skill-demos-{}", skill.name()),
        config.world.rate_hz,
        "right",
        hand_joints,
        vec![skill.name().to_string()],
    );
    description.meta.insert(
        "generator".into(),
        serde_json::json!({
            "command": "nestdex skill-demos",
            "simulator": a.engine.name(),
            "technique": config.technique.name(),
            "seed": a.seed,
            "objects": objects.iter().map(|k| k.name()).collect::<Vec<_>>(),
            "jitter_m": config.jitter_m,
            "size_variation": config.size_variation,
            "hold_s": config.hold_s,
            "squeeze": config.squeeze,
            "human": config.human,
        }),
    );
    let dir = a.out.display().to_string();
    let mut ds = Dataset::create(&a.out, description).map_err(|source| DemoSetError::Data {
        context: "creating dataset",
        dir: dir.clone(),
        source: Box::new(source),
    })?;

    let (mut steps, mut crushed, mut seconds) = (0usize, 0usize, 0.0);
    let mut per_object: Vec<(ObjectKind, usize)> = Vec::new();
    for i in 0..a.demos {
        let demo = a.engine.record(&config, i)?;
        ds.append(&episode(&demo)?)
            .map_err(|source| DemoSetError::Data {
                context: "writing dataset",
                dir: dir.clone(),
                source: Box::new(source),
            })?;
        steps += demo.len();
        seconds += demo.duration_s;
        crushed += usize::from(demo.crushed);
        match per_object.iter_mut().find(|(k, _)| *k == demo.object) {
            Some((_, n)) => *n += 1,
            None => per_object.push((demo.object, 1)),
        }
        progress(&demo);
    }

    Ok(SkillDemosMade {
        demos: a.demos,
        skill: skill.name().to_string(),
        objects: per_object
            .iter()
            .map(|(k, n)| ObjectDemos {
                object: k.name().to_string(),
                demos: *n,
            })
            .collect(),
        mean_length: steps as f64 / a.demos as f64,
        mean_duration_s: seconds / a.demos as f64,
        steps,
        crushed,
        seed: a.seed,
        out: dir,
    })
}

/// Demonstrations of one object.
#[derive(Clone, Debug, Serialize)]
pub struct ObjectDemos {
    /// The object.
    pub object: String,
    /// Its demonstrations.
    pub demos: usize,
}

/// A skill-demonstration dataset written ([`skill_demos`]).
#[derive(Clone, Debug, Serialize)]
pub struct SkillDemosMade {
    /// Demonstrations.
    pub demos: usize,
    /// The skill.
    pub skill: String,
    /// Demonstrations per object.
    pub objects: Vec<ObjectDemos>,
    /// Mean length (steps).
    pub mean_length: f64,
    /// Mean duration (s).
    pub mean_duration_s: f64,
    /// Steps over every demonstration.
    pub steps: usize,
    /// Demonstrations whose object the hand crushed (kept, counted).
    pub crushed: usize,
    /// Seed.
    pub seed: u64,
    /// The dataset directory.
    pub out: String,
}

impl std::fmt::Display for SkillDemosMade {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self.objects.iter().map(|o| o.object.as_str()).collect();
        write!(
            f,
            "{} {} demos on {} ({}), mean length {:.0} steps ({:.2} s)",
            self.demos,
            self.skill,
            names.len(),
            names.join(", "),
            self.mean_length,
            self.mean_duration_s
        )?;
        if self.crushed > 0 {
            write!(f, ", {} crushed", self.crushed)?;
        }
        write!(f, "; wrote {}", self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(skill: &str, objects: &[&str], demos: usize, out: PathBuf) -> SkillDemosSpec {
        SkillDemosSpec {
            skill: skill.into(),
            objects: objects.iter().map(|o| o.to_string()).collect(),
            demos,
            seed: 4,
            out,
            human: HumanModel::default(),
            engine: DemoEngine::Embedded,
        }
    }

    #[test]
    fn settings_are_refused_by_name_before_anything_is_written() {
        let out = std::env::temp_dir().join(format!("nestdex-demo-set-{}", std::process::id()));
        let refused = |s: SkillDemosSpec| {
            let e = write_skill_demos(&s, &mut |_| {}).unwrap_err();
            assert!(e.is_setting(), "{e}");
            e.to_string()
        };
        let e = refused(spec("juggle", &["bottle"], 1, out.clone()));
        assert_eq!(e, "--skill: unknown skill 'juggle' (known: grasp, pinch)");
        let e = refused(spec("grasp", &["bottle", "teapot"], 1, out.clone()));
        assert!(
            e.starts_with("--objects: unknown object 'teapot' (known: scallion"),
            "{e}"
        );
        refused(spec("grasp", &[], 1, out.clone()));
        refused(spec("grasp", &["bottle"], 0, out.clone()));
        assert!(!out.exists());
    }

    #[test]
    fn each_demo_is_an_episode_with_its_skill_and_object() {
        let out = std::env::temp_dir().join(format!("nestdex-demo-set-ok-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let mut seen = Vec::new();
        let made = write_skill_demos(
            &spec("pinch", &["radish", "cup"], 2, out.clone()),
            &mut |d| seen.push(d.object.name()),
        )
        .unwrap();
        assert_eq!(seen, ["radish", "cup"]);
        assert_eq!((made.demos, made.skill.as_str()), (2, "pinch"));
        let ds = Dataset::open(&out).unwrap();
        assert_eq!(ds.len(), 2);
        let ep = ds.episode(1).unwrap();
        assert_eq!(ep.metadata[META_SKILL], "pinch");
        assert_eq!(ep.metadata[META_OBJECT], "cup");
        assert_eq!(made.steps, ds.episode(0).unwrap().len() + ep.len());
        std::fs::remove_dir_all(&out).unwrap();
    }
}

#[cfg(test)]
mod engine_tests {
    use super::*;

    #[test]
    fn the_engines_are_named_and_a_platform_without_physics_is_refused() {
        assert_eq!(DemoEngine::named("sim").unwrap(), DemoEngine::Embedded);
        assert_eq!(DemoEngine::named("mujoco").unwrap(), DemoEngine::Mujoco);
        let e = DemoEngine::named("stub").unwrap_err();
        assert!(e.is_setting() && e.to_string().contains("stub"), "{e}");
        assert_eq!(DemoEngine::Embedded.technique(), GraspTechnique::Wrap);
        assert_eq!(DemoEngine::Mujoco.technique(), GraspTechnique::ThumbPost);
        assert_eq!(DemoEngine::Embedded.squeeze(), Squeeze::default());
        let mj = DemoEngine::Mujoco.squeeze();
        assert_eq!((mj.bottle, mj.cup), (0.20, Squeeze::default().cup));
    }

    #[cfg(not(feature = "mujoco"))]
    #[test]
    fn mujoco_demos_without_mujoco_are_refused_before_anything_is_written() {
        let out = std::env::temp_dir().join(format!("nestdex-demos-nomj-{}", std::process::id()));
        let a = SkillDemosSpec {
            skill: "grasp".into(),
            objects: vec!["bottle".into()],
            demos: 1,
            seed: 0,
            out: out.clone(),
            human: HumanModel::default(),
            engine: DemoEngine::Mujoco,
        };
        let e = write_skill_demos(&a, &mut |_| {}).unwrap_err();
        assert!(matches!(e, DemoSetError::NoMujoco) && e.is_setting(), "{e}");
        assert!(!out.exists());
    }
}
