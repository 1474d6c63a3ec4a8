//! The hand-skill demonstrations D_in of one skill (paper Section 4.1.1), synthesised in the
//! simulator (`nestdex_sim::demos`: a contact-aware human demonstrator retargeted onto the
//! simulated hand) and written as a `nestdex-data` dataset that [`crate::train::train_inner`]
//! reads.

use std::path::PathBuf;

use nestdex_data::{Dataset, DatasetDescription, Episode, META_TASK, Signal};
use nestdex_kinematics::robots;
use nestdex_nn::CountProgress;
use nestdex_sim::demos::{HAND_DOF, SkillDemo, SkillDemoConfig, skill_demo};
use nestdex_sim::human::HumanSkill;
use nestdex_sim::objects::ObjectKind;
use serde::Serialize;

use crate::{Error, Result, usage};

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
    /// Hide the progress bar.
    pub quiet: bool,
}

/// Metadata key of an episode's skill (what `train-inner --skill` selects on).
pub const META_SKILL: &str = "skill";
/// Metadata key of an episode's object.
pub const META_OBJECT: &str = "object";

fn parse_skill(name: &str) -> Result<HumanSkill> {
    HumanSkill::ALL
        .into_iter()
        .find(|s| s.name() == name)
        .ok_or_else(|| {
            let known: Vec<&str> = HumanSkill::ALL.iter().map(|s| s.name()).collect();
            Error::Usage(format!(
                "--skill: unknown skill '{name}' (known: {})",
                known.join(", ")
            ))
        })
}

fn parse_objects(names: &[String]) -> Result<Vec<ObjectKind>> {
    if names.is_empty() {
        return usage("--objects: no objects given");
    }
    names
        .iter()
        .map(|n| {
            ObjectKind::named(n.trim()).ok_or_else(|| {
                let known: Vec<&str> = ObjectKind::ALL.iter().map(|k| k.name()).collect();
                Error::Usage(format!(
                    "--objects: unknown object '{n}' (known: {})",
                    known.join(", ")
                ))
            })
        })
        .collect()
}

/// The demo as a dataset episode: time, measured q and effort, skill and object metadata.
fn episode(demo: &SkillDemo) -> Result<Episode> {
    let mut q = Signal::with_cols(HAND_DOF);
    let mut effort = Signal::with_cols(HAND_DOF);
    for (row_q, row_e) in demo.q.iter().zip(&demo.effort) {
        q.push_row(row_q)
            .and_then(|()| effort.push_row(row_e))
            .map_err(|e| Error::Failed(format!("skill demo {}: {e}", demo.index)))?;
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
/// (`nestdex skill-demos`).
pub fn skill_demos(a: &SkillDemosSpec) -> Result<SkillDemosMade> {
    let skill = parse_skill(&a.skill)?;
    let objects = parse_objects(&a.objects)?;
    if a.demos == 0 {
        return usage("--demos must be at least 1");
    }
    let mut config = SkillDemoConfig::new(skill, objects.clone());
    config.demos = a.demos;
    config.seed = a.seed;
    config
        .validate()
        .map_err(|e| Error::Failed(e.to_string()))?;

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
            "simulator": "nestdex-sim",
            "seed": a.seed,
            "objects": objects.iter().map(|k| k.name()).collect::<Vec<_>>(),
            "jitter_m": config.jitter_m,
            "size_variation": config.size_variation,
            "hold_s": config.hold_s,
            "squeeze": config.squeeze,
            "contact_threshold_n": config.contact_threshold_n,
        }),
    );
    let dir = a.out.display().to_string();
    let mut ds = Dataset::create(&a.out, description)
        .map_err(|e| Error::Failed(format!("creating dataset {dir}: {e}")))?;

    let bar = CountProgress::new("skill-demos", a.demos as u64, !a.quiet);
    let (mut steps, mut crushed, mut seconds) = (0usize, 0usize, 0.0);
    let mut per_object: Vec<(ObjectKind, usize)> = Vec::new();
    for i in 0..a.demos {
        let demo = skill_demo(&config, i).map_err(|e| Error::Failed(e.to_string()))?;
        ds.append(&episode(&demo)?)
            .map_err(|e| Error::Failed(format!("writing dataset {dir}: {e}")))?;
        steps += demo.len();
        seconds += demo.duration_s;
        crushed += usize::from(demo.crushed);
        match per_object.iter_mut().find(|(k, _)| *k == demo.object) {
            Some((_, n)) => *n += 1,
            None => per_object.push((demo.object, 1)),
        }
        bar.inc(demo.object.name());
    }
    drop(bar);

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
