//! Where a pipeline run keeps everything ([`Layout`]), the sizes it was started with
//! ([`Plan`]), the policy variants of Table III ([`Variant`]) and the scene-seed offsets that
//! keep collection, held-out and rollout scenes disjoint.

use std::path::{Path, PathBuf};

use nestdex_copilot::{Platform, Tasks};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::drive::OperatorModel;
use crate::{Error, Result, fail};

/// Sizes of one pipeline run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// quick, default or full.
    pub mode: String,
    /// Seed.
    pub seed: u64,
    /// Tasks, by name.
    pub tasks: Vec<String>,
    /// Skills the tasks need, in first-use order.
    pub skills: Vec<String>,
    /// Skill demonstrations per skill (paper: 10).
    pub demos: usize,
    /// Inner policy preset, steps, history h and horizon H_in.
    pub inner: (String, usize, usize, usize),
    /// Successful demonstrations wanted per task, and the attempt cap.
    pub successes: usize,
    /// Attempt cap of one collection.
    pub attempts: usize,
    /// H-VAE epochs.
    pub hvae_epochs: usize,
    /// Outer policy preset, step cap, batch and horizon H.
    pub outer: (String, usize, usize, usize),
    /// Successful held-out copilot demonstrations per task (collected on their own scenes,
    /// never trained on): their loss is measured during outer training and decides when it
    /// has converged.
    pub held_out: usize,
    /// Outer training stops once converged (mean held-out loss over the last 20 % of the
    /// steps within 2 % of its minimum), never before this many steps; the cap is `outer.1`.
    pub outer_min_steps: usize,
    /// Held-out loss measured every this many outer steps.
    pub eval_every: usize,
    /// Rollouts per policy and task.
    pub rollouts: usize,
    /// Adjudicated trials per Q4 condition.
    pub q4_trials: usize,
    /// The simulated person of both collection methods: the skill demonstrator and the
    /// direct-retargeting operator (finger wander, contact cue). (Plans written before it
    /// existed read the default and are refused as other settings.)
    #[serde(default)]
    pub human: OperatorModel,
    /// Q1's sweep over the simulated person: for each model but [`Plan::human`] (whose cell is
    /// the main run) the skill demonstrations and inner policies are made again with it and
    /// both methods collect every task.
    #[serde(default)]
    pub q1_sweep: Vec<OperatorModel>,
    /// Q6's tasks, tested leave-one-task-out: every task of the catalogue and its selection
    /// tasks ([`Tasks::selection_tasks`]; empty when there are fewer than two: Q6 is not run).
    #[serde(default)]
    pub q6_tasks: Vec<String>,
    /// Skills Q6's tasks use beyond [`Plan::skills`]: trained with the plan's skills into
    /// Q6's manifest ([`Layout::q6_skills`]), never used by the other stages.
    #[serde(default)]
    pub q6_skills: Vec<String>,
    /// Q6's episodes per task and selector.
    #[serde(default)]
    pub q6_episodes: usize,
    /// The platform every stage runs on: `sim` (the embedded simulator) or `mujoco` (its tasks
    /// on MuJoCo physics). Plans written before it existed read `sim`.
    #[serde(default = "sim_platform")]
    pub platform: String,
}

fn sim_platform() -> String {
    "sim".into()
}

impl Plan {
    /// Whether the stages run on MuJoCo.
    pub fn on_mujoco(&self) -> bool {
        self.platform == "mujoco"
    }

    /// The `--platform` arguments of a stage that plays episodes or records demonstrations
    /// (none on the embedded simulator, the commands' default).
    pub fn platform_args(&self) -> Vec<String> {
        if self.platform == "sim" {
            Vec::new()
        } else {
            vec!["--platform".into(), self.platform.clone()]
        }
    }
}

/// Hand noise levels of Q1's sweep (default and `--full` plans), each with the contact cue on
/// and off.
pub const Q1_SWEEP_NOISE: [f64; 4] = [0.0, 0.02, 0.05, 0.1];

/// The models of Q1's sweep: every noise level of `noise` with the contact cue on, then off.
pub fn q1_sweep(noise: &[f64]) -> Vec<OperatorModel> {
    [true, false]
        .iter()
        .flat_map(|&contact_cue| {
            noise.iter().map(move |&hand_noise| OperatorModel {
                hand_noise,
                contact_cue,
            })
        })
        .collect()
}

/// The directory and stage-name part of a Q1 sweep cell: `noise-0.05-cue-on`.
pub fn q1_cell_name(human: &OperatorModel) -> String {
    format!(
        "noise-{:.2}-cue-{}",
        human.hand_noise,
        if human.contact_cue { "on" } else { "off" }
    )
}

impl Plan {
    /// The plan of a `--quick` (tiny sizes), default or `--full` run with `seed` on the tasks
    /// of `catalog`: every task under `full`, else the first (the simulator's: the bottle
    /// grasp); the skills are those the tasks use, in order of first use.
    pub fn new<T: Tasks>(quick: bool, full: bool, seed: u64, catalog: &T) -> Result<Self> {
        Self::for_tasks(quick, full, seed, catalog, &[])
    }

    /// [`Plan::new`] on the tasks named in `only` (in the catalogue's order; empty: the
    /// plan's own), each known to `catalog` — an unknown name is a usage error listing the
    /// known ones.
    pub fn for_tasks<T: Tasks>(
        quick: bool,
        full: bool,
        seed: u64,
        catalog: &T,
        only: &[String],
    ) -> Result<Self> {
        let mut tasks = catalog.names();
        if tasks.is_empty() {
            return fail("the platform has no tasks to plan");
        }
        if let Some(unknown) = only.iter().find(|t| !tasks.contains(t)) {
            return Err(Error::Usage(format!(
                "--tasks: unknown task '{unknown}' (known: {})",
                tasks.join(", ")
            )));
        }
        if !only.is_empty() {
            tasks.retain(|t| only.contains(t));
        } else if !full {
            tasks.truncate(1);
        }
        let skills_of = |tasks: &[String], skills: &mut Vec<String>| -> Result<()> {
            for t in tasks {
                let platform = catalog
                    .platform(t, seed)
                    .map_err(|e| Error::Usage(e.to_string()))?;
                for s in platform.skill_order().unwrap_or_default() {
                    if !skills.contains(&s) {
                        skills.push(s);
                    }
                }
            }
            Ok(())
        };
        let mut skills: Vec<String> = Vec::new();
        skills_of(&tasks, &mut skills)?;
        let mut q6_tasks = catalog.names();
        q6_tasks.extend(catalog.selection_tasks());
        if q6_tasks.len() < 2 {
            q6_tasks.clear();
        }
        let mut q6_skills = skills.clone();
        skills_of(&q6_tasks, &mut q6_skills)?;
        q6_skills.drain(..skills.len());
        Ok(if quick {
            Plan {
                mode: if full { "quick-full" } else { "quick" }.into(),
                seed,
                tasks,
                skills,
                demos: 10,
                inner: ("tiny".into(), 400, 10, 10),
                successes: 3,
                attempts: 6,
                hvae_epochs: 10,
                outer: ("tiny".into(), 40, 4, 8),
                held_out: 1,
                outer_min_steps: 40,
                eval_every: 10,
                rollouts: 2,
                q4_trials: 3,
                human: OperatorModel::default(),
                // The main run's person and one other: the sweep's machinery at test cost.
                q1_sweep: vec![
                    OperatorModel::default(),
                    OperatorModel {
                        hand_noise: 0.1,
                        contact_cue: false,
                    },
                ],
                q6_tasks,
                q6_skills,
                q6_episodes: 1,
                platform: sim_platform(),
            }
        } else {
            Plan {
                mode: if full { "full" } else { "default" }.into(),
                seed,
                tasks,
                skills,
                demos: 10,
                // The paper's h = H_in = 30.
                inner: ("tiny".into(), 1500, 30, 30),
                successes: 20,
                attempts: 100,
                hvae_epochs: 100,
                outer: ("tiny".into(), OUTER_STEP_CAP, 16, 100),
                held_out: 5,
                outer_min_steps: OUTER_MIN_STEPS,
                eval_every: 50,
                rollouts: 20,
                q4_trials: 10,
                human: OperatorModel::default(),
                q1_sweep: q1_sweep(&Q1_SWEEP_NOISE),
                q6_tasks,
                q6_skills,
                q6_episodes: Q6_EPISODES,
                platform: sim_platform(),
            }
        })
    }
}

/// Q6's episodes per task and selector in the default and `--full` plans.
pub const Q6_EPISODES: usize = 10;

/// The default plan's cap on outer-policy training steps (batch 16).
const OUTER_STEP_CAP: usize = 1200;
/// The default plan's least number of outer-policy training steps before convergence may stop
/// it.
const OUTER_MIN_STEPS: usize = 600;

/// The inner chunk horizon Q4 compares the plan's against (the pipeline trains the grasp
/// skill at h = H_in = this too when the plan's differs).
pub const Q4_SHORT_HORIZON: usize = 10;

/// Seed offsets of the scene sets a pipeline run draws: the collection on `seed`, the held-out
/// demonstrations on `seed + 250`, the rollouts on `seed + 500` (each episode `e` of a set
/// seeded `s` plays its platform's scene `scene_seed(e)`: the simulator's are disjoint across the offsets).
pub const HELD_OUT_SEED_OFFSET: u64 = 250;
/// See [`HELD_OUT_SEED_OFFSET`].
pub const ROLLOUT_SEED_OFFSET: u64 = 500;

/// What a policy variant of Table III is trained on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// Copilot demonstrations, hand commands.
    Copilot,
    /// Copilot demonstrations, H-VAE latents.
    CopilotHvae,
    /// Baseline (direct-retargeting) demonstrations, hand commands.
    Baseline,
}

impl Variant {
    /// The three rows of Table III, in order.
    pub const ALL: [Variant; 3] = [Variant::Copilot, Variant::CopilotHvae, Variant::Baseline];

    /// Directory and stage name.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Copilot => "copilot",
            Variant::CopilotHvae => "copilot-hvae",
            Variant::Baseline => "baseline",
        }
    }

    /// The row label of Table III.
    pub fn label(self) -> &'static str {
        match self {
            Variant::Copilot => "Copilot, w/o H-VAE",
            Variant::CopilotHvae => "Copilot, w/ H-VAE",
            Variant::Baseline => "Baseline, w/o H-VAE",
        }
    }
}

/// Where a pipeline run keeps everything (the experiments read the same layout).
#[derive(Clone, Debug)]
pub struct Layout {
    /// The run directory.
    pub root: PathBuf,
}

impl Layout {
    /// Skill demonstrations of `skill`.
    pub fn demos(&self, skill: &str) -> PathBuf {
        self.root.join("datasets").join("skill-demos").join(skill)
    }
    /// The inner policy of `skill`.
    pub fn inner(&self, skill: &str) -> PathBuf {
        self.root.join("policies").join("inner").join(skill)
    }
    /// The inner policy of `skill` trained at history h = horizon H_in = `h` (Q4's horizon
    /// comparison; the manifest's policy is [`Layout::inner`]).
    pub fn inner_at(&self, skill: &str, h: usize) -> PathBuf {
        self.root
            .join("policies")
            .join(format!("inner-h{h}"))
            .join(skill)
    }
    /// The skills manifest.
    pub fn skills(&self) -> PathBuf {
        self.root.join("skills.json")
    }
    /// Q6's skills manifest: the plan's skills and Q6's own ([`Plan::q6_skills`]).
    pub fn q6_skills(&self) -> PathBuf {
        self.root.join("skills-q6.json")
    }
    /// Copilot (`baseline` false) or baseline collection of `task`.
    pub fn collection(&self, task: &str, baseline: bool) -> PathBuf {
        let who = if baseline { "baseline" } else { "copilot" };
        self.root.join("datasets").join(task).join(who)
    }
    /// Held-out copilot demonstrations of `task` (outer-policy validation).
    pub fn held_out(&self, task: &str) -> PathBuf {
        self.root.join("datasets").join(task).join("held-out")
    }
    /// The H-VAE of `task`.
    pub fn hvae(&self, task: &str) -> PathBuf {
        self.root.join("policies").join("hvae").join(task)
    }
    /// Outer policy `variant` of `task`.
    pub fn outer(&self, task: &str, variant: Variant) -> PathBuf {
        self.root
            .join("policies")
            .join("outer")
            .join(task)
            .join(variant.name())
    }
    /// Rollouts of outer policy `variant` on `task`.
    pub fn rollouts(&self, task: &str, variant: Variant) -> PathBuf {
        self.root.join("rollouts").join(task).join(variant.name())
    }
    /// The record of stage `name`.
    pub fn stage(&self, name: &str) -> PathBuf {
        self.root.join("stages").join(format!("{name}.json"))
    }
    /// The run of Q1's sweep cell for the simulated person `human` (its skill demonstrations,
    /// inner policies, skills manifest and collections, laid out as a run's).
    pub fn q1_cell(&self, human: &OperatorModel) -> Layout {
        Layout {
            root: self.root.join("q1-sweep").join(q1_cell_name(human)),
        }
    }
    /// The directory of experiment `name`.
    pub fn experiment(&self, name: &str) -> PathBuf {
        self.root.join("experiments").join(name)
    }
    /// The plan.
    pub fn plan(&self) -> PathBuf {
        self.root.join("plan.json")
    }

    /// The plan this run was started with.
    pub fn read_plan(&self) -> Result<Plan> {
        nestdex_nn::load_json(&self.plan()).map_err(|e| {
            Error::Failed(format!(
                "{e} (is {} a pipeline run directory?)",
                self.root.display()
            ))
        })
    }

    /// The platform of the run here: its plan's, or `sim` where no plan was written yet.
    pub fn platform(&self) -> Result<String> {
        Ok(if self.plan().exists() {
            self.read_plan()?.platform
        } else {
            sim_platform()
        })
    }

    /// The record of a finished stage, if there is one.
    pub fn stage_record(&self, name: &str) -> Result<Option<Value>> {
        let path = self.stage(name);
        if !path.exists() {
            return Ok(None);
        }
        nestdex_nn::load_json(&path)
            .map(Some)
            .map_err(|e| Error::Failed(e.to_string()))
    }
}

/// A path as text (for command lines and reports).
pub fn path_str(p: &Path) -> String {
    p.display().to_string()
}

/// Writes `value` as pretty JSON to `path` atomically, creating its directory.
pub fn write_json(path: &Path, value: &Value) -> Result<()> {
    nestdex_nn::save_json(path, value).map_err(|e| Error::Failed(format!("writing {e}")))
}

/// Writes `bytes` to `path` atomically, creating its directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    nestdex_nn::write_atomic(path, bytes).map_err(|e| Error::Failed(format!("writing {e}")))
}

/// The process's peak resident memory (MiB), where the OS reports it.
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_crosses_every_noise_level_with_the_cue_on_and_off() {
        let cells = q1_sweep(&Q1_SWEEP_NOISE);
        assert_eq!(cells.len(), 8);
        assert!(cells[..4].iter().all(|c| c.contact_cue));
        assert!(cells[4..].iter().all(|c| !c.contact_cue));
        let noise: Vec<f64> = cells[4..].iter().map(|c| c.hand_noise).collect();
        assert_eq!(noise, Q1_SWEEP_NOISE);
        // The plan's own person is one of the cells (its cell is the main run).
        assert!(cells.contains(&OperatorModel::default()));
        let names: std::collections::BTreeSet<String> = cells.iter().map(q1_cell_name).collect();
        assert_eq!(names.len(), 8);
        assert_eq!(q1_cell_name(&cells[6]), "noise-0.05-cue-off");
    }

    #[test]
    fn a_plan_written_before_the_sweep_reads_as_other_settings() {
        struct Reach;
        impl Tasks for Reach {
            type Platform = nestdex_hardware::reach::StubReach;
            type Error = std::convert::Infallible;
            fn names(&self) -> Vec<String> {
                vec!["reach".into()]
            }
            fn platform(
                &self,
                _: &str,
                seed: u64,
            ) -> std::result::Result<Self::Platform, Self::Error> {
                Ok(crate::platforms::stub("reach", seed).unwrap())
            }
        }
        let plan = Plan::new(false, false, 0, &Reach).unwrap();
        let mut old = serde_json::to_value(&plan).unwrap();
        let fields = old.as_object_mut().unwrap();
        fields.remove("human");
        fields.remove("q1_sweep");
        let read: Plan = serde_json::from_value(old).unwrap();
        assert!(read.q1_sweep.is_empty());
        assert_ne!(read, plan);
    }
}
