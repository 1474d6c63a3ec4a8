//! The whole pipeline on the simulator as a sequence of `nestdex` commands (`nestdex
//! pipeline`).
//!
//! Each stage is one of the other subcommands, run through a [`CommandRunner`] with the
//! arguments it prints (so any stage can be rerun alone by copying its line). A finished stage
//! writes `DIR/stages/NAME.json` (its command, wall time and output); a rerun skips finished
//! stages and reruns an interrupted one from scratch (its outputs are removed first), so an
//! interrupted pipeline resumes from the last finished stage. `DIR/plan.json` pins the sizes:
//! resuming with other settings is refused.

use std::path::PathBuf;
use std::time::Instant;

use nestdex_core::StopFlag;
use serde::Serialize;
use serde_json::{Value, json};

use crate::drive::OperatorModel;
use crate::layout::{
    HELD_OUT_SEED_OFFSET, Layout, Plan, ROLLOUT_SEED_OFFSET, Variant, path_str, peak_memory_mib,
    write_json,
};
use crate::{CommandRunner, Error, Output, Result, fail, usage};

/// What `nestdex pipeline` was asked for.
#[derive(Clone, Debug, Default)]
pub struct PipelineSpec {
    /// Output directory: datasets, checkpoints, plots, report.md, results.json. A run there
    /// with the same settings is resumed.
    pub out: PathBuf,
    /// Tiny sizes: a few minutes, for a first look and the tests.
    pub quick: bool,
    /// Every task (and Q1's sweep on each).
    pub full: bool,
    /// Only these tasks, by name, at the plan's sizes (empty: the plan's tasks: the first, or
    /// every one under `full`): each task gets the stages and sizes it gets in a run of every
    /// task, with the skills those tasks use.
    pub tasks: Vec<String>,
    /// Seed of the demonstrations, the scenes and the training.
    pub seed: u64,
    /// Delete an earlier run in `out` first instead of resuming it.
    pub fresh: bool,
    /// Pass `--quiet` to every stage.
    pub quiet: bool,
    /// A stop request (Ctrl-C): the stage in progress is not recorded as finished.
    pub stop: Option<StopFlag>,
    /// The platform every stage runs on: `sim` (also when empty) or `mujoco`; `tasks` must be
    /// that platform's catalogue.
    pub platform: String,
    /// A MuJoCo run only: the embedded simulator's run of the same plan (mode, seed, tasks),
    /// whose Q4 and Q5 the report sets beside this run's
    /// ([`crate::beside::platforms`], the stage `experiment-platforms`).
    pub beside: Option<PathBuf>,
}

/// Runs the stages in order, skipping finished ones.
struct Runner<'a> {
    commands: &'a mut dyn CommandRunner,
    stop: Option<StopFlag>,
    layout: Layout,
    quiet: bool,
    done: usize,
    ran: Vec<(String, f64, bool)>,
}

impl Runner<'_> {
    /// Runs stage `name` (`nestdex ARGS`) unless it finished earlier; `outputs` are removed
    /// before a (re)run. Returns the stage's output JSON.
    fn stage(&mut self, name: &str, args: Vec<String>, outputs: &[PathBuf]) -> Result<Value> {
        self.done += 1;
        let line = format!("nestdex {}", args.join(" "));
        if let Some(rec) = self.layout.stage_record(name)? {
            self.commands
                .note(&format!("[{:>2}] {name}: done earlier", self.done));
            let seconds = rec["seconds"].as_f64().unwrap_or(0.0);
            self.ran.push((name.to_string(), seconds, false));
            return Ok(rec["output"].clone());
        }
        self.commands
            .note(&format!("[{:>2}] {name}: {line}", self.done));
        for out in outputs {
            if out.is_dir() {
                std::fs::remove_dir_all(out)
                    .map_err(|e| Error::Failed(format!("removing {}: {e}", out.display())))?;
            } else if out.exists() {
                std::fs::remove_file(out)
                    .map_err(|e| Error::Failed(format!("removing {}: {e}", out.display())))?;
            }
        }
        let mut args = args;
        if self.quiet {
            args.push("--quiet".into());
        }
        let t0 = Instant::now();
        let out: Output = self
            .commands
            .run(&args)
            .map_err(|e| Error::Failed(format!("stage {name}: {e}")))?;
        if self.stop.as_ref().is_some_and(StopFlag::is_requested) {
            // What the stage saved is complete, but the stage is not: no record, so the next
            // run redoes it.
            return Err(Error::Failed(format!(
                "interrupted during stage {name}; run the same command again to resume from it"
            )));
        }
        let seconds = t0.elapsed().as_secs_f64();
        let lines: Vec<&str> = out.text.lines().collect();
        if lines.len() <= 4 {
            for l in lines {
                self.commands.note(&format!("     {l}"));
            }
        } else {
            // An experiment's section: its heading, the rest is in the report.
            self.commands.note(&format!(
                "     {} (in the report)",
                lines[0].trim_start_matches('#').trim()
            ));
        }
        write_json(
            &self.layout.stage(name),
            &json!({ "name": name, "command": line, "seconds": seconds, "output": out.json }),
        )?;
        self.ran.push((name.to_string(), seconds, true));
        Ok(out.json)
    }

    /// Records a stage that does not apply, with the reason.
    fn skip(&mut self, name: &str, reason: &str) -> Result<()> {
        self.done += 1;
        self.commands
            .note(&format!("[{:>2}] {name}: skipped ({reason})", self.done));
        write_json(
            &self.layout.stage(name),
            &json!({ "name": name, "skipped": reason, "seconds": 0.0, "output": Value::Null }),
        )?;
        self.ran.push((name.to_string(), 0.0, false));
        Ok(())
    }
}

/// The `nestdex train-outer` command line of the pipeline's stage that trains `variant` of
/// `task` (the plan's sizes, held-out set and seed), writing to `out`: the autonomy
/// diagnostics train their oracle variant with the same one.
pub fn outer_training_args(
    plan: &Plan,
    layout: &Layout,
    task: &str,
    variant: Variant,
    out: &std::path::Path,
) -> Vec<String> {
    let (preset, steps, batch, horizon) = &plan.outer;
    let mut args = vec![
        s("train-outer"),
        s("--dataset"),
        path_str(&layout.collection(task, variant == Variant::Baseline)),
        s("--out"),
        path_str(out),
        s("--preset"),
        s(preset),
        s("--steps"),
        s(steps),
        s("--batch"),
        s(batch),
        s("--horizon"),
        s(horizon),
        s("--held-out"),
        path_str(&layout.held_out(task)),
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
        // Interior pauses out of the demonstrations (docs/benchmarks.md: the copilot's
        // release waits 1.3 s with nothing observable changing, and the policies trained on
        // every step stopped there).
        s("--trim-pauses"),
        // Step checkpoints for the diagnostics' success-vs-steps curve.
        s("--snapshots"),
        [1, 2, 3]
            .map(|q| (plan.outer.1 * q / 4).to_string())
            .join(","),
        s("--seed"),
        s(plan.seed),
    ];
    if variant == Variant::CopilotHvae {
        args.extend([s("--hvae"), path_str(&layout.hvae(task))]);
    }
    args
}

fn s<T: ToString>(v: T) -> String {
    v.to_string()
}

/// Runs the pipeline `a` asks for on the tasks of `tasks` (the plan's; the stages' commands
/// name them), each stage through `commands`.
pub fn run<T: nestdex_copilot::Tasks>(
    a: &PipelineSpec,
    tasks: &T,
    commands: &mut dyn CommandRunner,
) -> Result<PipelineRun> {
    let mut plan = Plan::for_tasks(a.quick, a.full, a.seed, tasks, &a.tasks)?;
    match a.platform.as_str() {
        "" | "sim" => {}
        "mujoco" => {
            plan.platform = a.platform.clone();
            // Q6's selection tasks are the embedded simulator's multi-skill ones: not planned
            // on MuJoCo yet.
            plan.q6_tasks.clear();
            plan.q6_skills.clear();
            plan.q6_episodes = 0;
        }
        other => {
            return usage(format!(
                "--platform {other}: the pipeline runs on sim or mujoco"
            ));
        }
    }
    if let Some(b) = &a.beside {
        if !plan.on_mujoco() {
            return usage(format!(
                "--beside {}: sets the embedded simulator's run beside a MuJoCo run; add --platform mujoco",
                b.display()
            ));
        }
        if !b.join("plan.json").exists() {
            return usage(format!(
                "--beside {}: holds no pipeline run (no plan.json); run `nestdex pipeline` with the same settings there first",
                b.display()
            ));
        }
    }
    let layout = Layout {
        root: a.out.clone(),
    };
    if a.fresh && a.out.exists() {
        std::fs::remove_dir_all(&a.out)
            .map_err(|e| Error::Failed(format!("removing {}: {e}", a.out.display())))?;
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
        commands.note(&format!("resuming the run in {}", a.out.display()));
    } else {
        std::fs::create_dir_all(&a.out)
            .map_err(|e| Error::Failed(format!("creating {}: {e}", a.out.display())))?;
        write_json(
            &layout.plan(),
            &serde_json::to_value(&plan).map_err(|e| Error::Failed(e.to_string()))?,
        )?;
    }
    let t0 = Instant::now();
    let mut r = Runner {
        commands,
        stop: a.stop.clone(),
        layout: layout.clone(),
        quiet: a.quiet,
        done: 0,
        ran: Vec::new(),
    };
    let seed = s(plan.seed);

    // 1–2. Skill demonstrations and one inner policy per skill.
    skills_stages(&mut r, &plan, &layout, &plan.human, "", true)?;

    // 3–6 per task: collection (copilot and baseline), H-VAE, outer policies, rollouts.
    for task in &plan.tasks {
        let successes = collection_stages(&mut r, &plan, &layout, task, &plan.human, "")?;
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
            ]
            .into_iter()
            .chain(plan.platform_args())
            .collect(),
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
            let args = outer_training_args(&plan, &layout, task, variant, &policy);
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
            args.extend(plan.platform_args());
            r.stage(
                &format!("rollout-{task}-{}", variant.name()),
                args,
                std::slice::from_ref(&rollouts),
            )?;
        }
    }

    // 7. Q1's sweep over the simulated person, the experiments that run trials of their own,
    // then the report.
    q1_sweep_stages(&mut r, &plan, &layout)?;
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
    if plan.q1_sweep.len() > 1 {
        r.stage(
            "experiment-q1-sweep",
            vec![s("experiment"), s("q1-sweep"), s("--run"), run_dir.clone()],
            &[layout.experiment("q1-sweep")],
        )?;
    }
    r.stage(
        "experiment-q5",
        vec![s("experiment"), s("q5"), s("--run"), run_dir.clone()],
        &[layout.experiment("q5")],
    )?;
    if plan.q6_episodes > 0 && !plan.q6_tasks.is_empty() {
        q6_skills_stages(&mut r, &plan, &layout)?;
        r.stage(
            "experiment-q6",
            vec![s("experiment"), s("q6"), s("--run"), run_dir.clone()],
            &[layout.experiment("q6")],
        )?;
    }
    if let Some(b) = &a.beside {
        r.stage(
            "experiment-platforms",
            vec![
                s("experiment"),
                s("platforms"),
                s("--run"),
                run_dir.clone(),
                s("--beside"),
                path_str(b),
            ],
            &[layout.experiment("platforms")],
        )?;
    }
    let total = t0.elapsed().as_secs_f64();
    let peak = peak_memory_mib();
    let stages: Vec<StageTime> = r
        .ran
        .iter()
        .map(|(n, sec, now)| StageTime {
            stage: n.clone(),
            seconds: *sec,
            ran_now: *now,
        })
        .collect();
    write_json(
        &a.out.join("stages").join("timing.json"),
        &json!({ "total_s": total, "peak_memory_mib": peak, "stages": stages }),
    )?;
    let report = r.commands.run(&[
        "experiment".to_string(),
        "report".into(),
        "--run".into(),
        run_dir.clone(),
    ])?;
    Ok(PipelineRun {
        plan,
        stages_run: r.done,
        total_s: total,
        peak_memory_mib: peak,
        stages,
        report: serde_json::from_value(report.json)
            .map_err(|e| Error::Failed(format!("the report stage's result: {e}")))?,
        report_text: report.text,
    })
}

/// A command-line value.
fn on_off(v: bool) -> String {
    if v { "on" } else { "off" }.to_string()
}

/// The human-model flags of `skill-demos` and `collect --hand operator`.
fn human_args(human: &OperatorModel) -> [String; 4] {
    [
        s("--hand-noise"),
        s(human.hand_noise),
        s("--contact-cue"),
        on_off(human.contact_cue),
    ]
}

/// Stages 1–2 into `layout`: each skill's demonstrations by the simulated person `human` and
/// its inner policy (and, when `q4_horizon`, the grasp policy at Q4's short horizon), then the
/// skills manifest. Stage names start with `prefix`.
fn skills_stages(
    r: &mut Runner<'_>,
    plan: &Plan,
    layout: &Layout,
    human: &OperatorModel,
    prefix: &str,
    q4_horizon: bool,
) -> Result<()> {
    let mut manifest = Vec::new();
    for skill in &plan.skills {
        manifest.push(skill_stages(
            r, plan, layout, human, prefix, skill, q4_horizon,
        )?);
    }
    write_json(&layout.skills(), &json!({ "skills": manifest }))
}

/// Q6's skills into `layout` (by the plan's person) and Q6's manifest: the plan's skills, then
/// Q6's own.
fn q6_skills_stages(r: &mut Runner<'_>, plan: &Plan, layout: &Layout) -> Result<()> {
    let mut manifest: Vec<Value> = plan.skills.iter().map(|s| manifest_entry(s)).collect();
    for skill in &plan.q6_skills {
        manifest.push(skill_stages(
            r,
            plan,
            layout,
            &plan.human,
            "",
            skill,
            false,
        )?);
    }
    write_json(&layout.q6_skills(), &json!({ "skills": manifest }))
}

/// A skill's manifest entry in a run directory.
fn manifest_entry(skill: &str) -> Value {
    json!({
        "name": skill,
        "description": skill_description(skill),
        // Relative to the manifest (the run directory can be moved).
        "checkpoint": format!("policies/inner/{skill}"),
    })
}

/// One skill's demonstrations and inner policy (see [`skills_stages`]); returns its manifest
/// entry.
fn skill_stages(
    r: &mut Runner<'_>,
    plan: &Plan,
    layout: &Layout,
    human: &OperatorModel,
    prefix: &str,
    skill: &str,
    q4_horizon: bool,
) -> Result<Value> {
    let seed = s(plan.seed);
    let demos = layout.demos(skill);
    let mut args = vec![
        s("skill-demos"),
        s("--skill"),
        s(skill),
        s("--demos"),
        s(plan.demos),
        s("--seed"),
        seed.clone(),
        s("--out"),
        path_str(&demos),
    ];
    args.extend(human_args(human));
    args.extend(plan.platform_args());
    if plan.on_mujoco() && skill == "grasp" {
        // On MuJoCo the grasp is demonstrated on the upright objects (docs/simulator.md,
        // "Grasping on MuJoCo": the thumb post applies to them only, and a policy trained on
        // lying objects too holds the thumb half-way).
        args.extend([s("--objects"), s("bottle,cup")]);
    }
    r.stage(
        &format!("{prefix}skill-demos-{skill}"),
        args,
        std::slice::from_ref(&demos),
    )?;
    let (preset, steps, h, hh) = &plan.inner;
    let train_inner = |out: &PathBuf, history: usize, horizon: usize| {
        vec![
            s("train-inner"),
            s("--dataset"),
            path_str(&demos),
            s("--skill"),
            s(skill),
            s("--out"),
            path_str(out),
            s("--preset"),
            s(preset),
            s("--steps"),
            s(steps),
            s("--history"),
            s(history),
            s("--horizon"),
            s(horizon),
            s("--seed"),
            seed.clone(),
        ]
    };
    let inner = layout.inner(skill);
    r.stage(
        &format!("{prefix}train-inner-{skill}"),
        train_inner(&inner, *h, *hh),
        std::slice::from_ref(&inner),
    )?;
    // Q4 compares the grasp policy's ensembling at the plan's horizon and a short one.
    let short = crate::layout::Q4_SHORT_HORIZON;
    if q4_horizon && skill == "grasp" && (*h, *hh) != (short, short) {
        let inner_short = layout.inner_at(skill, short);
        r.stage(
            &format!("{prefix}train-inner-{skill}-h{short}"),
            train_inner(&inner_short, short, short),
            std::slice::from_ref(&inner_short),
        )?;
    }
    Ok(manifest_entry(skill))
}

/// Q1's two collections of `task` into `layout` (the copilot with `layout`'s skills, and the
/// direct-retargeting baseline with the simulated person `human`); returns their successes.
fn collection_stages(
    r: &mut Runner<'_>,
    plan: &Plan,
    layout: &Layout,
    task: &str,
    human: &OperatorModel,
    prefix: &str,
) -> Result<[u64; 2]> {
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
            s(plan.seed),
            s("--out"),
            path_str(&out),
        ];
        if baseline {
            args.extend([s("--hand"), s("operator")]);
            args.extend(human_args(human));
        }
        args.extend(plan.platform_args());
        let name = if baseline { "baseline" } else { "collect" };
        let v = r.stage(
            &format!("{prefix}{name}-{task}"),
            args,
            std::slice::from_ref(&out),
        )?;
        successes[i] = v["summary"]["successes"].as_u64().unwrap_or(0);
    }
    Ok(successes)
}

/// Q1's sweep: for each of the plan's human models but its own (whose cell is the main run's),
/// the skill demonstrations and inner policies made again with that person and both
/// collections of every task, in [`Layout::q1_cell`].
fn q1_sweep_stages(r: &mut Runner<'_>, plan: &Plan, layout: &Layout) -> Result<()> {
    for human in plan.q1_sweep.iter().filter(|h| **h != plan.human) {
        let cell = layout.q1_cell(human);
        let prefix = format!("q1-{}-", crate::layout::q1_cell_name(human));
        skills_stages(r, plan, &cell, human, &prefix, false)?;
        for task in &plan.tasks {
            collection_stages(r, plan, &cell, task, human, &prefix)?;
        }
    }
    Ok(())
}

/// One stage's wall time in this invocation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageTime {
    /// The stage.
    pub stage: String,
    /// Its wall time (s) when it ran (now or earlier).
    pub seconds: f64,
    /// Whether it ran in this invocation (not done earlier).
    pub ran_now: bool,
}

/// A pipeline run ([`run`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PipelineRun {
    /// The plan it followed.
    pub plan: Plan,
    /// Stages run or skipped.
    #[serde(skip)]
    pub stages_run: usize,
    /// Wall time of this invocation (s).
    pub total_s: f64,
    /// Peak resident memory (MiB) where the platform tells it.
    pub peak_memory_mib: Option<f64>,
    /// Each stage's time.
    pub stages: Vec<StageTime>,
    /// Where the report stage wrote `report.md` and `results.json`.
    pub report: crate::experiment::Reported,
    /// The report stage's text.
    #[serde(skip)]
    pub report_text: String,
}

impl std::fmt::Display for PipelineRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "pipeline ({} mode, seed {}): {} stages in {:.0} s (this invocation), peak memory {}",
            self.plan.mode,
            self.plan.seed,
            self.stages_run,
            self.total_s,
            self.peak_memory_mib
                .map_or("n/a".into(), |m| format!("{m:.0} MiB"))
        )?;
        f.write_str(&self.report_text)
    }
}

/// The text a skill selector sees for each built-in skill.
fn skill_description(skill: &str) -> &'static str {
    match skill {
        "grasp" => "close the whole hand around the object (power grasp)",
        "pinch" => "pinch the small object between thumb and index finger",
        _ => "a hand skill",
    }
}
