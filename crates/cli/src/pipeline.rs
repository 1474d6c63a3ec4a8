//! `nestdex pipeline`: every stage of NestDex on the simulator, from one command.
//!
//! Each stage is one of the other subcommands, run in this process with the arguments it
//! prints (so any stage can be rerun alone by copying its line). A finished stage writes
//! `DIR/stages/NAME.json` (its command, wall time and output); a rerun skips finished stages
//! and reruns an interrupted one from scratch (its outputs are removed first), so an
//! interrupted pipeline resumes from the last finished stage. `DIR/plan.json` pins the sizes:
//! resuming with other settings is refused.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use nestdex_sim::tasks::TaskKind;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::{CliError, CliResult, Output, fail, run_args, usage};

/// Arguments of `nestdex pipeline`.
#[derive(Args, Debug)]
pub struct PipelineArgs {
    /// Output directory: datasets, checkpoints, plots, report.md, results.json. A run there
    /// with the same settings is resumed.
    #[arg(long, default_value = "nestdex-run")]
    out: PathBuf,
    /// Tiny sizes: a few minutes, for a first look and the tests.
    #[arg(long)]
    quick: bool,
    /// Every task (bottle grasp, pick and place, two-stage, bimanual lift) and Q6 (with
    /// --quick: every task at the tiny sizes).
    #[arg(long)]
    full: bool,
    /// Seed of the demonstrations, the scenes and the training.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Delete an earlier run in --out first instead of resuming it.
    #[arg(long)]
    fresh: bool,
    /// Hide the progress bars (stage lines are still printed).
    #[arg(long)]
    quiet: bool,
}

/// Sizes of one pipeline run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Plan {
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
    /// The baseline operator's finger wander.
    pub hand_noise: f64,
}

impl Plan {
    fn new(quick: bool, full: bool, seed: u64) -> Self {
        let tasks: Vec<TaskKind> = if full {
            TaskKind::ALL.to_vec()
        } else {
            vec![TaskKind::BottleGrasp]
        };
        let mut skills: Vec<String> = Vec::new();
        for t in &tasks {
            for s in t.skills() {
                if !skills.iter().any(|k| k == s) {
                    skills.push(s.to_string());
                }
            }
        }
        let tasks = tasks.iter().map(|t| t.name().to_string()).collect();
        if quick {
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
                hand_noise: 0.1,
            }
        } else {
            Plan {
                mode: if full { "full" } else { "default" }.into(),
                seed,
                tasks,
                skills,
                demos: 10,
                inner: ("tiny".into(), 1500, 10, 10),
                successes: 20,
                attempts: 100,
                hvae_epochs: 100,
                outer: ("tiny".into(), OUTER_STEP_CAP, 16, 100),
                held_out: 5,
                outer_min_steps: OUTER_MIN_STEPS,
                eval_every: 50,
                rollouts: 20,
                q4_trials: 10,
                hand_noise: 0.1,
            }
        }
    }
}

/// The default plan's cap on outer-policy training steps (batch 16).
const OUTER_STEP_CAP: usize = 1200;
/// The default plan's least number of outer-policy training steps before convergence may stop
/// it.
const OUTER_MIN_STEPS: usize = 600;

/// Seed offsets of the scene sets a pipeline run draws: the collection on `seed`, the held-out
/// demonstrations on `seed + 250`, the rollouts on `seed + 500` (each episode `e` of a set
/// seeded `s` plays scene `nestdex_sim::tasks::scene_seed(s, e)`, so the sets are disjoint).
pub(crate) const HELD_OUT_SEED_OFFSET: u64 = 250;
/// See [`HELD_OUT_SEED_OFFSET`].
pub(crate) const ROLLOUT_SEED_OFFSET: u64 = 500;

/// What a policy variant of Table III is trained on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Variant {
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
pub(crate) struct Layout {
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
    /// The skills manifest.
    pub fn skills(&self) -> PathBuf {
        self.root.join("skills.json")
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
    /// The directory of experiment `name`.
    pub fn experiment(&self, name: &str) -> PathBuf {
        self.root.join("experiments").join(name)
    }
    /// The plan.
    pub fn plan(&self) -> PathBuf {
        self.root.join("plan.json")
    }

    /// The plan this run was started with.
    pub fn read_plan(&self) -> CliResult<Plan> {
        nestdex_nn::load_json(&self.plan()).map_err(|e| {
            CliError::Failed(format!(
                "{e} (is {} a pipeline run directory?)",
                self.root.display()
            ))
        })
    }

    /// The record of a finished stage, if there is one.
    pub fn stage_record(&self, name: &str) -> CliResult<Option<Value>> {
        let path = self.stage(name);
        if !path.exists() {
            return Ok(None);
        }
        nestdex_nn::load_json(&path)
            .map(Some)
            .map_err(|e| CliError::Failed(e.to_string()))
    }
}

pub(crate) fn path_str(p: &Path) -> String {
    p.display().to_string()
}

/// Writes `value` as pretty JSON to `path` atomically, creating its directory.
pub(crate) fn write_json(path: &Path, value: &Value) -> CliResult<()> {
    nestdex_nn::save_json(path, value).map_err(|e| CliError::Failed(format!("writing {e}")))
}

/// Writes `bytes` to `path` atomically, creating its directory.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> CliResult<()> {
    nestdex_nn::write_atomic(path, bytes).map_err(|e| CliError::Failed(format!("writing {e}")))
}

/// The process's peak resident memory (MiB), where the OS reports it.
pub(crate) fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Runs the stages in order, skipping finished ones.
struct Runner {
    layout: Layout,
    quiet: bool,
    done: usize,
    ran: Vec<(String, f64, bool)>,
}

impl Runner {
    /// Runs stage `name` (`nestdex ARGS`) unless it finished earlier; `outputs` are removed
    /// before a (re)run. Returns the stage's output JSON.
    fn stage(&mut self, name: &str, args: Vec<String>, outputs: &[PathBuf]) -> CliResult<Value> {
        self.done += 1;
        let line = format!("nestdex {}", args.join(" "));
        if let Some(rec) = self.layout.stage_record(name)? {
            eprintln!("[{:>2}] {name}: done earlier", self.done);
            let seconds = rec["seconds"].as_f64().unwrap_or(0.0);
            self.ran.push((name.to_string(), seconds, false));
            return Ok(rec["output"].clone());
        }
        eprintln!("[{:>2}] {name}: {line}", self.done);
        for out in outputs {
            if out.is_dir() {
                std::fs::remove_dir_all(out)
                    .map_err(|e| CliError::Failed(format!("removing {}: {e}", out.display())))?;
            } else if out.exists() {
                std::fs::remove_file(out)
                    .map_err(|e| CliError::Failed(format!("removing {}: {e}", out.display())))?;
            }
        }
        let mut args = args;
        if self.quiet {
            args.push("--quiet".into());
        }
        let t0 = Instant::now();
        let out: Output =
            run_args(&args).map_err(|e| CliError::Failed(format!("stage {name}: {e}")))?;
        if crate::interrupt::requested() {
            // What the stage saved is complete, but the stage is not: no record, so the next
            // run redoes it.
            return Err(CliError::Failed(format!(
                "interrupted during stage {name}; run the same command again to resume from it"
            )));
        }
        let seconds = t0.elapsed().as_secs_f64();
        let lines: Vec<&str> = out.text.lines().collect();
        if lines.len() <= 4 {
            for l in lines {
                eprintln!("     {l}");
            }
        } else {
            // An experiment's section: its heading, the rest is in the report.
            eprintln!(
                "     {} (in the report)",
                lines[0].trim_start_matches('#').trim()
            );
        }
        write_json(
            &self.layout.stage(name),
            &json!({ "name": name, "command": line, "seconds": seconds, "output": out.json }),
        )?;
        self.ran.push((name.to_string(), seconds, true));
        Ok(out.json)
    }

    /// Records a stage that does not apply, with the reason.
    fn skip(&mut self, name: &str, reason: &str) -> CliResult<()> {
        self.done += 1;
        eprintln!("[{:>2}] {name}: skipped ({reason})", self.done);
        write_json(
            &self.layout.stage(name),
            &json!({ "name": name, "skipped": reason, "seconds": 0.0, "output": Value::Null }),
        )?;
        self.ran.push((name.to_string(), 0.0, false));
        Ok(())
    }
}

fn s<T: ToString>(v: T) -> String {
    v.to_string()
}

/// Runs `nestdex pipeline`.
pub fn run(a: PipelineArgs) -> CliResult<Output> {
    let plan = Plan::new(a.quick, a.full, a.seed);
    let layout = Layout {
        root: a.out.clone(),
    };
    if a.fresh && a.out.exists() {
        std::fs::remove_dir_all(&a.out)
            .map_err(|e| CliError::Failed(format!("removing {}: {e}", a.out.display())))?;
    }
    if layout.plan().exists() {
        let earlier = layout.read_plan()?;
        if earlier != plan {
            return usage(format!(
                "{} holds a {} run with seed {} (tasks {:?}); this is a {} run with seed {}: add --fresh to start over, or choose another --out",
                a.out.display(),
                earlier.mode,
                earlier.seed,
                earlier.tasks,
                plan.mode,
                plan.seed
            ));
        }
        eprintln!("resuming the run in {}", a.out.display());
    } else {
        std::fs::create_dir_all(&a.out)
            .map_err(|e| CliError::Failed(format!("creating {}: {e}", a.out.display())))?;
        write_json(
            &layout.plan(),
            &serde_json::to_value(&plan).map_err(|e| CliError::Failed(e.to_string()))?,
        )?;
    }
    let t0 = Instant::now();
    let mut r = Runner {
        layout: layout.clone(),
        quiet: a.quiet,
        done: 0,
        ran: Vec::new(),
    };
    let seed = s(plan.seed);

    // 1–2. Skill demonstrations and one inner policy per skill.
    let mut manifest = Vec::new();
    for skill in &plan.skills {
        let demos = layout.demos(skill);
        r.stage(
            &format!("skill-demos-{skill}"),
            vec![
                s("skill-demos"),
                s("--skill"),
                s(skill),
                s("--demos"),
                s(plan.demos),
                s("--seed"),
                seed.clone(),
                s("--out"),
                path_str(&demos),
            ],
            std::slice::from_ref(&demos),
        )?;
        let inner = layout.inner(skill);
        let (preset, steps, h, hh) = &plan.inner;
        r.stage(
            &format!("train-inner-{skill}"),
            vec![
                s("train-inner"),
                s("--dataset"),
                path_str(&demos),
                s("--skill"),
                s(skill),
                s("--out"),
                path_str(&inner),
                s("--preset"),
                s(preset),
                s("--steps"),
                s(steps),
                s("--history"),
                s(h),
                s("--horizon"),
                s(hh),
                s("--seed"),
                seed.clone(),
            ],
            std::slice::from_ref(&inner),
        )?;
        manifest.push(json!({
            "name": skill,
            "description": skill_description(skill),
            // Relative to the manifest (the run directory can be moved).
            "checkpoint": format!("policies/inner/{skill}"),
        }));
    }
    write_json(&layout.skills(), &json!({ "skills": manifest }))?;

    // 3–6 per task: collection (copilot and baseline), H-VAE, outer policies, rollouts.
    for task in &plan.tasks {
        let mut successes = [0u64; 2];
        for (i, baseline) in [false, true].into_iter().enumerate() {
            let out = layout.collection(task, baseline);
            let mut args = vec![
                s("collect"),
                s("--task"),
                s(task),
                s("--skills"),
                path_str(&layout.skills()),
                s("--until"),
                s(plan.successes),
                s("--episodes"),
                s(plan.attempts),
                s("--seed"),
                seed.clone(),
                s("--out"),
                path_str(&out),
            ];
            if baseline {
                args.extend([
                    s("--hand"),
                    s("operator"),
                    s("--hand-noise"),
                    s(plan.hand_noise),
                ]);
            }
            let name = if baseline { "baseline" } else { "collect" };
            let v = r.stage(&format!("{name}-{task}"), args, std::slice::from_ref(&out))?;
            successes[i] = v["summary"]["successes"].as_u64().unwrap_or(0);
        }
        let held_out = layout.held_out(task);
        r.stage(
            &format!("held-out-{task}"),
            vec![
                s("collect"),
                s("--task"),
                s(task),
                s("--skills"),
                path_str(&layout.skills()),
                s("--until"),
                s(plan.held_out),
                s("--episodes"),
                s(plan.held_out * 5),
                s("--seed"),
                s(plan.seed.wrapping_add(HELD_OUT_SEED_OFFSET)),
                s("--out"),
                path_str(&held_out),
            ],
            std::slice::from_ref(&held_out),
        )?;
        if successes[0] == 0 {
            return fail(format!(
                "task {task}: the copilot collected no successful demonstration in {} attempts; nothing to train the outer policy on (see {})",
                plan.attempts,
                layout.collection(task, false).display()
            ));
        }
        let hvae = layout.hvae(task);
        r.stage(
            &format!("train-hvae-{task}"),
            vec![
                s("train-hvae"),
                s("--dataset"),
                path_str(&layout.collection(task, false)),
                s("--out"),
                path_str(&hvae),
                s("--epochs"),
                s(plan.hvae_epochs),
                s("--all-pairs"),
                s("--seed"),
                seed.clone(),
            ],
            std::slice::from_ref(&hvae),
        )?;
        for variant in Variant::ALL {
            let name = format!("train-outer-{task}-{}", variant.name());
            if variant == Variant::Baseline && successes[1] == 0 {
                r.skip(&name, "the baseline collected no successful demonstration")?;
                r.skip(
                    &format!("rollout-{task}-{}", variant.name()),
                    "no baseline outer policy",
                )?;
                continue;
            }
            let policy = layout.outer(task, variant);
            let (preset, steps, batch, horizon) = &plan.outer;
            let mut args = vec![
                s("train-outer"),
                s("--dataset"),
                path_str(&layout.collection(task, variant == Variant::Baseline)),
                s("--out"),
                path_str(&policy),
                s("--preset"),
                s(preset),
                s("--steps"),
                s(steps),
                s("--batch"),
                s(batch),
                s("--horizon"),
                s(horizon),
                s("--held-out"),
                path_str(&held_out),
                s("--until-converged"),
                s(plan.outer_min_steps),
                s("--eval-every"),
                s(plan.eval_every),
                // Data-parallel over every core (docs/benchmarks.md).
                s("--threads"),
                s(0),
                // Arm and hand positions (docs/benchmarks.md: arm efforts leave the training
                // range in closed loop).
                s("--state-features"),
                s("positions"),
                // Step checkpoints for the diagnostics' success-vs-steps curve.
                s("--snapshots"),
                [1, 2, 3]
                    .map(|q| (plan.outer.1 * q / 4).to_string())
                    .join(","),
                s("--seed"),
                seed.clone(),
            ];
            if variant == Variant::CopilotHvae {
                args.extend([s("--hvae"), path_str(&hvae)]);
            }
            r.stage(&name, args, std::slice::from_ref(&policy))?;
            let rollouts = layout.rollouts(task, variant);
            let mut args = vec![
                s("rollout"),
                s("--task"),
                s(task),
                s("--policy"),
                path_str(&policy),
                s("--episodes"),
                s(plan.rollouts),
                s("--seed"),
                s(plan.seed.wrapping_add(ROLLOUT_SEED_OFFSET)),
                s("--out"),
                path_str(&rollouts),
            ];
            if variant == Variant::CopilotHvae {
                args.extend([s("--hvae"), path_str(&hvae)]);
            }
            r.stage(
                &format!("rollout-{task}-{}", variant.name()),
                args,
                std::slice::from_ref(&rollouts),
            )?;
        }
    }

    // 7. The experiments that run trials of their own, then the report.
    let run_dir = path_str(&a.out);
    r.stage(
        "experiment-q4",
        vec![
            s("experiment"),
            s("q4"),
            s("--run"),
            run_dir.clone(),
            s("--trials"),
            s(plan.q4_trials),
        ],
        &[layout.experiment("q4")],
    )?;
    r.stage(
        "experiment-q5",
        vec![s("experiment"), s("q5"), s("--run"), run_dir.clone()],
        &[layout.experiment("q5")],
    )?;
    if plan
        .tasks
        .iter()
        .any(|t| t == "two-stage" || t == "bimanual-lift")
    {
        r.stage(
            "experiment-q6",
            vec![s("experiment"), s("q6"), s("--run"), run_dir.clone()],
            &[layout.experiment("q6")],
        )?;
    }
    let total = t0.elapsed().as_secs_f64();
    let peak = peak_memory_mib();
    let stages: Vec<Value> = r
        .ran
        .iter()
        .map(|(n, sec, now)| json!({"stage": n, "seconds": sec, "ran_now": now}))
        .collect();
    write_json(
        &a.out.join("stages").join("timing.json"),
        &json!({ "total_s": total, "peak_memory_mib": peak, "stages": stages }),
    )?;
    let report = run_args(&["experiment", "report", "--run", &run_dir])?;
    let mut text = String::new();
    text.push_str(&format!(
        "pipeline ({} mode, seed {}): {} stages in {:.0} s (this invocation), peak memory {}\n",
        plan.mode,
        plan.seed,
        r.done,
        total,
        peak.map_or("n/a".into(), |m| format!("{m:.0} MiB"))
    ));
    text.push_str(&report.text);
    Ok(Output {
        text,
        json: json!({ "plan": plan, "total_s": total, "peak_memory_mib": peak, "stages": stages, "report": report.json }),
    })
}

/// The text a skill selector sees for each built-in skill.
fn skill_description(skill: &str) -> &'static str {
    match skill {
        "grasp" => "close the whole hand around the object (power grasp)",
        "pinch" => "pinch the small object between thumb and index finger",
        _ => "a hand skill",
    }
}
