//! `nestdex experiment …`: the paper's evaluation (Section 5, Q1–Q6) on a pipeline run
//! directory (see [`crate::layout::Layout`]), and the report that gathers them.
//!
//! Q1 and Q2/Q3 only read the run's datasets; Q4, Q5 and Q6 run trials of their own on the
//! simulator and keep them as datasets under `experiments/NAME/`, so their analysis can be
//! rerun and checked. Every number comes from the simulator, not from the paper's hardware.

use std::collections::BTreeMap;
use std::fmt;

use nestdex_core::StopFlag;
use std::path::{Path, PathBuf};

use crate::rollout::RolloutOutcome;
use nestdex_act::HeldOutLoss;
use nestdex_clutch::{ClutchExecutor, ClutchMap, ExecutorConfig, ReplayPolicy, SkillSlot};
use nestdex_copilot::{OperatorModel, Platform, Tasks};
use nestdex_core::{Blocking, ChunkPolicy, ClutchReading, SelectionService, SkillId};
use nestdex_data::{Dataset, Episode};
use nestdex_ensemble::EnsembleMode;
use nestdex_eval::online::{self, Comparison, Condition, JERK_WINDOWS, Trial, TrialSignals};
use nestdex_eval::{Attempt, SuccessInterval, SuccessSummary, fisher_exact, summarize};
use nestdex_hardware::DexterousHand;
use nestdex_hardware::bench::{GraspBench, Placement};
use nestdex_select::{PrototypeSelector, SkillsManifest, Thumbnail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::drive::{
    CopilotRun, HandDrive, RunOptions, Skills, run_copilot, scripted_choices, selection_frames,
    selection_intents, selections,
};
use crate::layout::{Layout, Plan, Variant, path_str, peak_memory_mib, write_atomic, write_json};
use crate::{CommandRunner, Error, Result, fail, usage};
use nestdex_copilot::StopRule;
use nestdex_plot::{Figure, Panel, PanelKind, Series, StripPoint, render_png};

/// The experiments.
/// What the Q4 experiment is asked for (`nestdex experiment q4`).
#[derive(Clone, Debug)]
pub struct Q4Spec {
    /// Adjudicated trials per condition (paper: 10).
    pub trials: usize,
    /// Do not run trials: analyse the datasets already in DIR/experiments/q4/{temporal,first,
    /// replay}.
    pub analyse_only: bool,
    /// The grasp skill's T_max (default: the grasp policy's, from DIR/skills.json).
    pub t_max: Option<usize>,
    /// Hide the progress bars.
    pub quiet: bool,
    /// A stop request (Ctrl-C): the trial in progress ends and is kept.
    pub stop: Option<StopFlag>,
}

/// What the autonomy diagnostics are asked for (`nestdex experiment autonomy-diagnostics`).
#[derive(Clone, Debug, PartialEq)]
pub struct DiagnosticsSpec {
    /// Rollouts per measurement.
    pub rollouts: usize,
    /// Cut each rollout after this many steps (quick checks only).
    pub max_steps: Option<usize>,
    /// Also train each copilot variant again with the privileged scene state appended to its
    /// state (an oracle: `train-outer --scene-state`, otherwise the pipeline's command line)
    /// and roll it out on the rollout scenes.
    pub oracle: bool,
}

// ---------------------------------------------------------------------------------------------
// Shared helpers.

fn open(dir: &Path) -> Result<(Dataset, Vec<Episode>)> {
    let ds =
        Dataset::open(dir).map_err(|e| Error::Failed(format!("dataset {}: {e}", dir.display())))?;
    let eps = ds
        .load_all()
        .map_err(|e| Error::Failed(format!("dataset {}: {e}", dir.display())))?;
    Ok((ds, eps))
}

/// Joint-major columns of a row-major signal.
fn columns(s: &nestdex_data::Signal) -> Vec<Vec<f64>> {
    (0..s.cols()).map(|j| s.column(j).collect()).collect()
}

/// `a/b` as "a/b (rate %)".
fn frac(a: u64, b: u64) -> String {
    if b == 0 {
        "0/0".into()
    } else {
        format!("{a}/{b} ({:.0} %)", 100.0 * a as f64 / b as f64)
    }
}

fn fmt_p(p: Option<f64>) -> String {
    match p {
        None => "n/a".into(),
        Some(p) if p < 1e-3 => format!("{p:.1e}"),
        Some(p) => format!("{p:.4}"),
    }
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("n/a".into(), |v| format!("{v:.digits$}"))
}

/// One experiment's result: its typed figures (serialised flat: the section's
/// `result.json` and its `--json` object) and its markdown section of the report (the text).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Section<F> {
    /// What was measured.
    #[serde(flatten)]
    pub figures: F,
    /// The report's section, in markdown.
    #[serde(skip)]
    pub markdown: String,
}

impl<F> fmt::Display for Section<F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.markdown)
    }
}

impl<F: Serialize> Section<F> {
    /// Saves the section (`result.json` and `section.md`) under the experiment's directory.
    pub(crate) fn save(self, layout: &Layout, name: &str) -> Result<Self> {
        let dir = layout.experiment(name);
        write_json(&dir.join("result.json"), &value(name, &self.figures)?)?;
        write_atomic(&dir.join("section.md"), self.markdown.as_bytes())?;
        Ok(self)
    }
}

/// The platform of `task` from `tasks`, scenes drawn from `seed` (a name the catalog lacks is
/// a refused setting).
fn platform_of<T: Tasks>(tasks: &T, task: &str, seed: u64) -> Result<T::Platform> {
    tasks
        .platform(task, seed)
        .map_err(|e| Error::Usage(e.to_string()))
}

/// The skills task `task` uses, in stage order (its platform's; none named: `[]`).
fn task_skills<T: Tasks>(tasks: &T, task: &str, seed: u64) -> Result<Vec<String>> {
    Ok(platform_of(tasks, task, seed)?
        .skill_order()
        .unwrap_or_default())
}

const SIM_NOTE: &str = "These numbers come from the embedded simulator (`nestdex-sim`), not from the paper's hardware; compare their shape, not their values.";
const MUJOCO_NOTE: &str = "These numbers come from the simulator's tasks on MuJoCo physics (`nestdex-mujoco`, the thumb-post grasp: docs/simulator.md), not from the paper's hardware; compare their shape, not their values.";

// ---------------------------------------------------------------------------------------------
// Q1: collection.

/// Duration of a recorded episode (s): its steps over the dataset's control rate.
fn duration(ep: &Episode, rate: f64) -> f64 {
    ep.len() as f64 / rate
}

/// The first `n` attempts of a collection, as eval attempts.
fn attempts(dir: &Path, n: usize) -> Result<Vec<Attempt>> {
    let (ds, eps) = open(dir)?;
    let rate = ds.description().control_rate_hz;
    Ok(eps
        .iter()
        .take(n)
        .map(|e| Attempt {
            success: e.success == Some(true),
            duration_s: duration(e, rate),
        })
        .collect())
}

/// The failed episodes' diagnosed failure modes, counted: `never_held 3, slipped 1` (episodes
/// recorded before diagnoses were kept count as `undiagnosed`).
fn failure_counts(eps: &[Episode]) -> String {
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    for e in eps.iter().filter(|e| e.success != Some(true)) {
        *counts.entry(failure_mode(e).to_string()).or_insert(0) += 1;
    }
    counts_text(&counts)
}

/// An episode's diagnosed failure mode (`undiagnosed` when it was recorded without one).
fn failure_mode(e: &Episode) -> &str {
    e.metadata
        .get(crate::platforms::META_FAILURE)
        .map_or("undiagnosed", String::as_str)
}

/// Counts as text: `never_held 3, slipped 1`.
fn counts_text(counts: &BTreeMap<String, u64>) -> String {
    let parts: Vec<String> = counts.iter().map(|(k, n)| format!("{k} {n}")).collect();
    parts.join(", ")
}

/// The recorded time of a skill-demonstration dataset (s).
fn demo_time(dir: &Path) -> Result<(usize, f64)> {
    let (ds, eps) = open(dir)?;
    let rate = ds.description().control_rate_hz;
    Ok((eps.len(), eps.iter().map(|e| duration(e, rate)).sum()))
}

/// Q1 over the first 20 attempts of each collection.
pub const Q1_ATTEMPTS: usize = 20;

/// Q1's figures: per task, the copilot's and the baseline's collection.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q1 {
    /// Attempts counted per method ([`Q1_ATTEMPTS`]).
    pub attempts_per_method: usize,
    /// One row per task.
    pub tasks: Vec<Q1Task>,
}

/// Q1 on one task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q1Task {
    /// The task.
    pub task: String,
    /// The copilot's collection (time per success includes the skill demonstrations).
    pub copilot: SuccessSummary,
    /// The direct-retargeting baseline's.
    pub baseline: SuccessSummary,
    /// Recorded time of the skill demonstrations the task needs (s).
    pub skill_demo_time_s: f64,
    /// Their number.
    pub skill_demos: usize,
    /// Fisher's exact p, copilot vs baseline success.
    pub fisher_p: Option<f64>,
}

/// Q1's rows of a run laid out as `layout` (the main run, or one cell of Q1's sweep), and its
/// table's rows in markdown.
fn q1_rows<T: Tasks>(layout: &Layout, plan: &Plan, tasks: &T) -> Result<(Vec<Q1Task>, String)> {
    let mut md = String::new();
    let mut rows = Vec::new();
    for task in &plan.tasks {
        let skills = task_skills(tasks, task, plan.seed)?;
        let mut demo_s = 0.0;
        let mut demo_n = 0;
        for skill in &skills {
            let (n, t) = demo_time(&layout.demos(skill))?;
            demo_n += n;
            demo_s += t;
        }
        let mut per = Vec::new();
        for baseline in [false, true] {
            let a = attempts(&layout.collection(task, baseline), Q1_ATTEMPTS)?;
            if a.is_empty() {
                return fail(format!(
                    "{}: no attempts recorded",
                    layout.collection(task, baseline).display()
                ));
            }
            let one_time = if baseline { 0.0 } else { demo_s };
            let s = summarize(&a, one_time)?;
            let method = if baseline {
                "Direct retargeting (baseline)"
            } else {
                "NestDex copilot"
            };
            md.push_str(&format!(
                "| {task} | {method} | {} | {} | {} | {} |\n",
                s.trials,
                frac(s.successes, s.trials),
                if baseline {
                    "—".to_string()
                } else {
                    format!("{demo_s:.1} ({demo_n} demos)")
                },
                fmt_opt(s.time_per_success_s, 2)
            ));
            per.push(s);
        }
        let p = fisher_exact(
            per[0].successes,
            per[0].trials,
            per[1].successes,
            per[1].trials,
        )
        .ok();
        rows.push(Q1Task {
            task: task.clone(),
            copilot: per[0],
            baseline: per[1],
            skill_demo_time_s: demo_s,
            skill_demos: demo_n,
            fisher_p: p,
        });
    }
    Ok((rows, md))
}

/// Q1: collection success and time per successful demonstration, copilot vs the
/// direct-retargeting baseline.
pub fn q1<T: Tasks>(layout: &Layout, plan: &Plan, tasks: &T) -> Result<Section<Q1>> {
    let mut md = String::from(
        "## Q1: collection (Table II)\n\nFirst 20 attempts of each collection. Time per successful demonstration = (sum of the attempts' durations + the recorded time of the skill demonstrations the task needs) / successes; the baseline needs no skill demonstrations.\n\n| task | method | attempts | successes | skill-demo time (s) | time per success (s) |\n|---|---|---:|---:|---:|---:|\n",
    );
    let (rows, table) = q1_rows(layout, plan, tasks)?;
    md.push_str(&table);
    md.push_str("\nFisher's exact p (copilot vs baseline success): ");
    md.push_str(
        &rows
            .iter()
            .map(|r| format!("{} {}", r.task, fmt_p(r.fisher_p)))
            .collect::<Vec<_>>()
            .join(", "),
    );
    md.push_str(".\n\n*Paper (hardware, Table II):* the copilot succeeded in 100 % of attempts on all six tasks; AnyTeleop in 0 %, 50 %, 30 %, 75 %, 0 % and 0 %, with 1.28–3.36× the copilot's time per success where it succeeded.\n\n");
    md.push_str(&q1_notes(&rows, &plan.human));
    md.push('\n');
    Ok(Section {
        figures: Q1 {
            attempts_per_method: Q1_ATTEMPTS,
            tasks: rows,
        },
        markdown: md,
    })
}

// ---------------------------------------------------------------------------------------------
// Q2/Q3: autonomy.

/// Q2/Q3's figures: per task, each outer policy's rollouts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q2Q3 {
    /// One entry per task.
    pub tasks: Vec<Q2Q3Task>,
}

/// Q2/Q3 on one task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q2Q3Task {
    /// The task.
    pub task: String,
    /// One row per variant ([`Variant::ALL`]'s order).
    pub rows: Vec<PolicyRollouts>,
    /// Fisher's exact p, copilot with vs without the H-VAE.
    pub fisher_p_hvae: Option<f64>,
    /// The task's H-VAE: its objective and where its training ended (`None`: none trained).
    pub hvae: Option<HvaeFigures>,
}

/// The H-VAE a task's latent-space policies decode through.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HvaeFigures {
    /// β, the KL term's weight in the negative ELBO (the decoder's Gaussian negative
    /// log-likelihood of the standardised command + β · KL); 1 is the original VAE's objective.
    pub kl_weight: f64,
    /// Whether the decoder's output variance was learned (`false`: fixed at 1).
    pub learned_variance: bool,
    /// Latent dimensions in use after training (`None`: not recorded).
    pub active_latents: Option<u64>,
    /// Hand command width.
    pub command_dim: usize,
    /// Latent width.
    pub latent_dim: usize,
    /// Epochs trained.
    pub epochs: Option<u64>,
    /// Reconstruction error of the last epoch (mean squared error per standardised joint).
    pub final_recon: Option<f64>,
    /// KL term of the last epoch (per command).
    pub final_kl: Option<f64>,
}

/// The H-VAE of `task` in the run, with its training stage's last losses.
fn hvae_figures(layout: &Layout, task: &str) -> Result<Option<HvaeFigures>> {
    let dir = layout.hvae(task);
    if !dir.exists() {
        return Ok(None);
    }
    let vae = nestdex_hvae::Hvae::load(&dir, &candle_core::Device::Cpu)
        .map_err(|e| Error::Failed(format!("H-VAE {}: {e}", dir.display())))?;
    let c = vae.config();
    let out = layout
        .stage_record(&format!("train-hvae-{task}"))?
        .map(|r| r["output"].clone())
        .unwrap_or(Value::Null);
    Ok(Some(HvaeFigures {
        kl_weight: c.kl_weight,
        learned_variance: c.decoder_variance == nestdex_hvae::DecoderVariance::Learned,
        active_latents: out["active_latents"].as_u64(),
        command_dim: c.command_dim,
        latent_dim: c.latent_dim,
        epochs: out["epochs"].as_u64(),
        final_recon: out["final_recon"].as_f64(),
        final_kl: out["final_kl"].as_f64(),
    }))
}

/// One outer policy's rollouts (counts `None`: the variant had nothing to train on).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PolicyRollouts {
    /// The variant's label.
    pub policy: String,
    /// Successful rollouts.
    pub successes: Option<u64>,
    /// Rollouts.
    pub rollouts: Option<u64>,
    /// The Wilson 95 % interval of the success rate.
    pub wilson95: Option<SuccessInterval>,
    /// Each rollout.
    pub per_rollout: Option<Vec<RolloutRecord>>,
}

/// One recorded rollout, as its episode's metadata tell it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RolloutRecord {
    /// The scene it played.
    pub scene_seed: Option<u64>,
    /// Whether it succeeded.
    pub success: bool,
    /// Its steps.
    pub steps: usize,
    /// How it failed (the platform's diagnosis).
    pub failure: Option<String>,
    /// When the object was first held (s).
    pub first_hold_s: Option<f64>,
    /// The object's largest lift (m).
    pub max_lift_m: Option<f64>,
}

impl RolloutRecord {
    /// The record of episode `e`.
    pub fn of(e: &Episode) -> RolloutRecord {
        let number = |k: &str| e.metadata.get(k).and_then(|s| s.parse::<f64>().ok());
        RolloutRecord {
            scene_seed: e
                .metadata
                .get(crate::platforms::META_SCENE_SEED)
                .and_then(|s| s.parse::<u64>().ok()),
            success: e.success == Some(true),
            steps: e.len(),
            failure: e.metadata.get(crate::platforms::META_FAILURE).cloned(),
            first_hold_s: number("first_hold_s"),
            max_lift_m: number("max_lift_m"),
        }
    }
}

/// Q2/Q3: outer-policy success over the rollouts (Table III).
pub fn q2q3(layout: &Layout, plan: &Plan) -> Result<Section<Q2Q3>> {
    let mut md = String::from(
        "## Q2/Q3: autonomous outer policies (Table III)\n\nSuccess over the rollouts of each outer policy, trained on the successful demonstrations of its collection, with the Wilson 95 % interval, and how the failed rollouts failed (the platform's diagnosis of each).\n\n| task | policy | successes | Wilson 95 % | failures |\n|---|---|---:|---|---|\n",
    );
    let mut rows = Vec::new();
    for task in &plan.tasks {
        let mut counts = BTreeMap::new();
        let mut per_rollout = BTreeMap::new();
        for v in Variant::ALL {
            let dir = layout.rollouts(task, v);
            let (cell, ci, failures) = if dir.join("dataset.json").exists() {
                let (_, eps) = open(&dir)?;
                let ok = eps.iter().filter(|e| e.success == Some(true)).count() as u64;
                let n = eps.len() as u64;
                counts.insert(v.name(), (ok, n));
                per_rollout.insert(v.name(), eps.iter().map(RolloutRecord::of).collect());
                let ci = nestdex_eval::success_interval(ok, n, 0.95).ok();
                (
                    frac(ok, n),
                    ci.map_or("n/a".into(), |c| {
                        format!("{:.0}–{:.0} %", 100.0 * c.lower, 100.0 * c.upper)
                    }),
                    failure_counts(&eps),
                )
            } else {
                (
                    "N/A (no successful demonstration to train on)".into(),
                    String::new(),
                    String::new(),
                )
            };
            md.push_str(&format!(
                "| {task} | {} | {cell} | {ci} | {failures} |\n",
                v.label()
            ));
        }
        let p = match (counts.get("copilot"), counts.get("copilot-hvae")) {
            (Some(a), Some(b)) => fisher_exact(a.0, a.1, b.0, b.1).ok(),
            _ => None,
        };
        rows.push(Q2Q3Task {
            task: task.clone(),
            rows: Variant::ALL
                .iter()
                .map(|v| {
                    let c = counts.get(v.name());
                    PolicyRollouts {
                        policy: v.label().to_string(),
                        successes: c.map(|c| c.0),
                        rollouts: c.map(|c| c.1),
                        wilson95: c
                            .and_then(|c| nestdex_eval::success_interval(c.0, c.1, 0.95).ok()),
                        per_rollout: per_rollout.remove(v.name()),
                    }
                })
                .collect(),
            fisher_p_hvae: p,
            hvae: hvae_figures(layout, task)?,
        });
        md.push_str(&format!(
            "\n{task}: Fisher's exact p, with vs without the H-VAE: {}.\n",
            fmt_p(p)
        ));
        if let Some(h) = rows.last().and_then(|r| r.hvae.as_ref()) {
            md.push_str(&format!(
                "\n{task}: the H-VAE ({} → {}) minimises the Gaussian negative log-likelihood of the standardised hand command ({}) + β · KL with β = {}{}; after {} epochs a reconstruction error of {} (mean squared error per standardised joint), a KL term of {} per command, and {} of its {} latent dimensions in use.\n",
                h.command_dim,
                h.latent_dim,
                if h.learned_variance {
                    "a learned variance per joint"
                } else {
                    "unit variance: ½ · summed squared error"
                },
                h.kl_weight,
                if (h.kl_weight - 1.0).abs() < 1e-12 {
                    " (the original VAE's objective)"
                } else {
                    ""
                },
                h.epochs.map_or("n/a".into(), |e| e.to_string()),
                fmt_opt(h.final_recon, 4),
                fmt_opt(h.final_kl, 3),
                h.active_latents.map_or("n/a".into(), |n| n.to_string()),
                h.latent_dim,
            ));
        }
    }
    md.push_str("\n*Paper (hardware, Table III):* copilot without H-VAE 60–85 %, with H-VAE 75–100 %, AnyTeleop without H-VAE N/A–75 % over four tasks.\n");
    md.push_str(&format!(
        "\n{} rollouts per policy on scenes neither the collection nor the held-out demonstrations saw (seed + {}; each rollout's scene seed and outcome are in `results.json`). Outer policies: preset `{}`, batch {}, H = {}, trained until the held-out loss converged (mean over the last 20 % of the steps within 2 % of its minimum, at least {} steps) or {} steps; each policy's step count and held-out curve are in `stages/train-outer-*.json`.\n",
        plan.rollouts,
        crate::layout::ROLLOUT_SEED_OFFSET,
        plan.outer.0,
        plan.outer.2,
        plan.outer.3,
        plan.outer_min_steps,
        plan.outer.1
    ));
    // The image input, read from the first task's collection.
    if let Some(task) = plan.tasks.first()
        && let Ok(ds) = Dataset::open(layout.collection(task, false))
        && let Some(cam) = ds.description().cameras.first()
    {
        md.push_str(&format!(
            "\nImage input: each outer policy trains its own convolutional encoder (three stride-2 convolutions) on the {}×{} frames of camera `{}` at {} Hz; no pretrained encoder (DINOv3 needs `train-outer --encoder`).\n",
            cam.width, cam.height, cam.name, cam.fps
        ));
    }
    if plan.mode.starts_with("quick") {
        md.push_str("\n**`--quick` budget:** these outer policies trained for a few dozen steps on a handful of demonstrations; their success rates say nothing about the method.\n");
    }
    Ok(Section {
        figures: Q2Q3 { tasks: rows },
        markdown: md,
    })
}

// ---------------------------------------------------------------------------------------------
// Q4: online execution.

/// Measures one recorded copilot trial of pair 0 ([`nestdex_eval::online::measure_trial`]);
/// `last` is the skill's last execution index (T_max − 1). Signals the analysis needs and the
/// episode lacks are an error naming them.
pub fn measure_trial(ep: &Episode, rate: f64, last: usize) -> Result<Trial> {
    let pair = ep
        .pairs
        .first()
        .ok_or_else(|| Error::Failed("episode has no arm–hand pair".into()))?;
    let exec: Vec<usize> = pair
        .exec
        .as_ref()
        .ok_or_else(|| {
            Error::Failed("episode has no execution index (not a copilot trial)".into())
        })?
        .iter()
        .map(|&i| i.max(0) as usize)
        .collect();
    let executed = columns(
        pair.hand_command
            .as_ref()
            .ok_or_else(|| Error::Failed("episode has no hand commands".into()))?,
    );
    let raw = pair.hand_command_raw.as_ref().map(columns);
    let efforts = columns(&pair.hand_effort);
    Ok(online::measure_trial(&TrialSignals {
        time: &ep.time,
        exec: &exec,
        executed: &executed,
        raw: raw.as_deref(),
        efforts: &efforts,
        rate_hz: rate,
        last,
        success: ep.success == Some(true),
    }))
}

/// The replay trajectory of a recorded trial: row k is the executed hand command the first
/// time the execution index reached k on the way to full closure (a reversal's revisits are
/// ignored), up to `last`.
pub fn replay_rows(ep: &Episode, last: usize) -> Result<Vec<Vec<f64>>> {
    let pair = ep
        .pairs
        .first()
        .ok_or_else(|| Error::Failed("episode has no arm–hand pair".into()))?;
    let (Some(exec), Some(cmd)) = (&pair.exec, &pair.hand_command) else {
        return fail("episode has no execution index or hand commands to replay");
    };
    let reached = exec.iter().copied().max().unwrap_or(0);
    if reached < last as i64 {
        return fail(format!(
            "the trial never reached full closure (index {reached} of {last}): nothing to replay"
        ));
    }
    let mut rows: Vec<Option<Vec<f64>>> = vec![None; last + 1];
    for (t, &k) in exec.iter().enumerate() {
        let k = k.max(0) as usize;
        if k <= last && rows[k].is_none() {
            rows[k] = Some(cmd.row(t).to_vec());
        }
        if k >= last {
            break;
        }
    }
    let mut out = Vec::with_capacity(last + 1);
    for (k, r) in rows.into_iter().enumerate() {
        match r.or_else(|| out.last().cloned()) {
            Some(r) => out.push(r),
            None => return fail(format!("the trial never executed index {k}")),
        }
    }
    Ok(out)
}

/// The first `trials` adjudicated trials recorded in the dataset at `dir`, measured (`None`
/// when there is no dataset there).
fn recorded_trials(dir: &Path, trials: usize, last: usize) -> Result<Option<Vec<Trial>>> {
    if !dir.join("dataset.json").exists() {
        return Ok(None);
    }
    let (ds, eps) = open(dir)?;
    let rate = ds.description().control_rate_hz;
    eps.iter()
        .filter(|e| e.success.is_some())
        .take(trials)
        .enumerate()
        .map(|(i, e)| {
            measure_trial(e, rate, last)
                .map_err(|err| Error::Failed(format!("{} trial {i}: {err}", dir.display())))
        })
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

/// Every condition recorded under `dir` (`dir/{temporal,first,replay}`), measured, in
/// [`Condition::ALL`]'s order; the conditions without a dataset are left out.
fn recorded_conditions(
    dir: &Path,
    trials: usize,
    last: usize,
) -> Result<Vec<(Condition, Vec<Trial>)>> {
    let mut ordered = Vec::new();
    for c in Condition::ALL {
        if let Some(t) = recorded_trials(&dir.join(c.key()), trials, last)? {
            ordered.push((c, t));
        }
    }
    Ok(ordered)
}

/// A condition's successes as a table cell (`not run` when it did not run).
fn successes_cell(c: &Comparison, k: Condition) -> String {
    c.conditions.get(&k).map_or("not run".to_string(), |s| {
        frac(s.successes, s.trials as u64)
    })
}

/// A condition's median executed-command P95 jerk at the 0.21 s window as a table cell.
fn jerk_cell(c: &Comparison, k: Condition) -> String {
    fmt_opt(
        c.conditions.get(&k).and_then(|s| s.median_jerk_executed[1]),
        1,
    )
}

/// Q4: fixed-command replay vs closed loop without / with temporal ensembling on the bottle
/// grasp ([`nestdex_eval::online`]), trials run on the simulator (or analysed as recorded).
pub fn q4<T: Tasks>(layout: &Layout, a: &Q4Spec, tasks: &T) -> Result<Section<Q4>> {
    let (trials, quiet) = (a.trials, a.quiet);
    if trials == 0 {
        return usage("--trials must be at least 1");
    }
    let dir = layout.experiment("q4");
    let mut notes = Vec::new();
    let (last, seed) = if a.analyse_only {
        let last = match a.t_max {
            Some(t) if t >= 2 => t - 1,
            Some(t) => return usage(format!("--t-max must be at least 2, got {t}")),
            None => grasp_t_max(layout)? - 1,
        };
        notes.push(format!(
            "Analysed the recorded trials in {} (no new trials run).",
            dir.display()
        ));
        (last, None)
    } else {
        let (last, seed) = q4_run(layout, tasks, trials, quiet, a.stop.clone(), &mut notes)?;
        (last, Some(seed))
    };
    let ordered = recorded_conditions(&dir, trials, last)?;
    if ordered.is_empty() {
        return fail(format!(
            "Q4: no trial datasets in {} (expected temporal/, first/, replay/)",
            dir.display()
        ));
    }
    let cmp = online::compare(&ordered);
    let plots = q4_plots(&dir, &ordered)?;
    // The plan's horizon, where the run's grasp policy can tell it.
    let horizon = grasp_skill(layout, "Q4")
        .and_then(|(m, g)| load_inner(&m, g))
        .ok()
        .map(|p| p.skill().chunk_horizon);
    let horizons = q4_horizons(&dir, horizon, &cmp, trials, last)?;
    let mut md = q4_markdown(&cmp, &ordered, trials, &notes);
    md.push_str(&q4_horizon_markdown(&horizons));
    let figures = Q4 {
        task: "bottle-grasp".into(),
        trials_per_condition: trials,
        seed,
        t_max: last + 1,
        jerk_windows_s: JERK_WINDOWS.to_vec(),
        comparison: cmp,
        trials: ordered
            .iter()
            .map(|(k, t)| (k.key().to_string(), t.iter().map(TrialRecord::of).collect()))
            .collect(),
        plots,
        notes,
        horizons,
    };
    Section {
        figures,
        markdown: md,
    }
    .save(layout, "q4")
}

/// Q4's figures: each condition's trials, measured and compared.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q4 {
    /// The task the trials ran.
    pub task: String,
    /// Adjudicated trials per condition.
    pub trials_per_condition: usize,
    /// The trials' seed (`None`: recorded trials analysed).
    pub seed: Option<u64>,
    /// The grasp skill's T_max.
    pub t_max: usize,
    /// The closing-phase jerk windows (s).
    pub jerk_windows_s: Vec<f64>,
    /// The comparison of the conditions.
    pub comparison: Comparison,
    /// Each condition's trials, by [`Condition::key`].
    pub trials: BTreeMap<String, Vec<TrialRecord>>,
    /// The figures drawn.
    pub plots: Vec<String>,
    /// What was run or analysed, in words.
    pub notes: Vec<String>,
    /// The conditions at each inner horizon that ran (the plan's first; empty when the run's
    /// grasp policy is not there to tell its horizon).
    pub horizons: Vec<HorizonComparison>,
}

/// One Q4 trial's measures (its effort curve stays in the plots).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrialRecord {
    /// The adjudicated outcome.
    pub success: bool,
    /// Closing-phase P95 jerk of the executed commands, per window.
    pub jerk_executed: Vec<Option<f64>>,
    /// The same before the per-step command limit.
    pub jerk_raw: Vec<Option<f64>>,
    /// Duration of the closing phase (s).
    pub closing_s: Option<f64>,
    /// Median whole-hand effort RMS after full closure.
    pub effort: Option<f64>,
}

impl TrialRecord {
    /// The record of `t`.
    pub fn of(t: &Trial) -> TrialRecord {
        TrialRecord {
            success: t.success,
            jerk_executed: t.jerk_executed.clone(),
            jerk_raw: t.jerk_raw.clone(),
            closing_s: t.closing_s,
            effort: t.effort,
        }
    }
}

/// The run's skills manifest and its grasp skill (Q4 and Q5 run the grasp policy).
fn grasp_skill(layout: &Layout, what: &str) -> Result<(SkillsManifest, SkillId)> {
    let path = layout.skills();
    let manifest = SkillsManifest::load(&path)
        .map_err(|e| Error::Failed(format!("skills manifest {}: {e}", path.display())))?;
    let grasp = manifest
        .id("grasp")
        .map_err(|e| Error::Failed(format!("{what} needs the grasp skill: {e}")))?;
    Ok((manifest, grasp))
}

/// Loads skill `id` of `manifest` on the CPU.
fn load_inner(manifest: &SkillsManifest, id: SkillId) -> Result<nestdex_act::InnerPolicy> {
    let s = &manifest.skills[id.0];
    nestdex_act::InnerPolicy::load(&s.checkpoint, &candle_core::Device::Cpu)
        .map_err(|e| Error::Failed(format!("skill '{}' policy: {e}", s.name)))
}

/// The grasp policy's T_max, from the run's skills manifest.
fn grasp_t_max(layout: &Layout) -> Result<usize> {
    let (manifest, grasp) = grasp_skill(layout, "Q4 (without --t-max)")?;
    Ok(load_inner(&manifest, grasp)?.skill().t_max)
}

/// Simulator run options for the experiments' own trials (the collection's guard limits).
fn sim_common(
    task: &str,
    episodes: usize,
    seed: u64,
    quiet: bool,
    stop: Option<StopFlag>,
) -> RunOptions {
    RunOptions {
        quiet,
        stop,
        ..RunOptions::new(task, episodes, seed)
    }
}

/// Runs the Q4 trials into DIR/experiments/q4/{temporal,first,replay}; returns (T_max − 1,
/// the scenes' seed).
fn q4_run<T: Tasks>(
    layout: &Layout,
    tasks: &T,
    trials: usize,
    quiet: bool,
    stop: Option<StopFlag>,
    notes: &mut Vec<String>,
) -> Result<(usize, u64)> {
    let plan = layout.read_plan()?;
    let dir = layout.experiment("q4");
    if dir.exists() {
        std::fs::remove_dir_all(&dir)
            .map_err(|e| Error::Failed(format!("removing {}: {e}", dir.display())))?;
    }
    let (manifest, grasp) = grasp_skill(layout, "Q4")?;
    let seed = plan.seed.wrapping_add(4000);
    let common = sim_common("bottle-grasp", 3 * trials, seed, quiet, stop);
    let last = q4_trials(
        &mut || platform_of(tasks, "bottle-grasp", seed),
        &Q4Trials {
            manifest: &manifest,
            grasp,
            dir: &dir,
            trials,
            options: &common,
            replay: None,
        },
        notes,
    )?;
    // The same trials with the grasp skill trained at the short horizon, where the run has it.
    let short = crate::layout::Q4_SHORT_HORIZON;
    let short_policy = layout.inner_at("grasp", short);
    if short_policy.join(nestdex_nn::MANIFEST_FILE).exists() {
        let mut short_manifest = manifest.clone();
        short_manifest.skills[grasp.0].checkpoint = short_policy;
        let mut short_notes = Vec::new();
        let short_last = q4_trials(
            &mut || platform_of(tasks, "bottle-grasp", seed),
            &Q4Trials {
                manifest: &short_manifest,
                grasp,
                dir: &dir.join(format!("h{short}")),
                trials,
                options: &common,
                replay: None,
            },
            &mut short_notes,
        )?;
        if short_last != last {
            return fail(format!(
                "Q4: the grasp policies at H_in {short} and at the plan's horizon disagree on T_max ({} vs {})",
                short_last + 1,
                last + 1
            ));
        }
        notes.extend(
            short_notes
                .into_iter()
                .map(|n| format!("H_in = {short}: {n}")),
        );
    }
    Ok((last, seed))
}

/// The conditions measured at each inner horizon H_in that ran: the plan's (`main`, whose
/// policy `horizon` reports) and, where `dir/hN/` holds trials, the short one.
fn q4_horizons(
    dir: &Path,
    horizon: Option<usize>,
    main: &Comparison,
    trials: usize,
    last: usize,
) -> Result<Vec<HorizonComparison>> {
    let Some(h_in) = horizon else {
        return Ok(Vec::new());
    };
    let mut rows = vec![HorizonComparison {
        h_in,
        comparison: main.clone(),
    }];
    let short = crate::layout::Q4_SHORT_HORIZON;
    let short_dir = dir.join(format!("h{short}"));
    if short != h_in && short_dir.is_dir() {
        let ordered = recorded_conditions(&short_dir, trials, last)?;
        if !ordered.is_empty() {
            rows.push(HorizonComparison {
                h_in: short,
                comparison: online::compare(&ordered),
            });
        }
    }
    Ok(rows)
}

/// Q4's conditions at one inner chunk horizon.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HorizonComparison {
    /// The grasp policy's h = H_in.
    pub h_in: usize,
    /// Its conditions compared.
    pub comparison: Comparison,
}

/// The horizon table of Q4's section.
fn q4_horizon_markdown(rows: &[HorizonComparison]) -> String {
    if rows.len() < 2 {
        return String::new();
    }
    let mut md = String::from(
        "\nTemporal ensembling at two inner chunk horizons (the same scenes; the grasp policy trained at h = H_in on the same demonstrations, steps and seed):\n\n| H_in | temporal: successes | no ensemble: successes | replay: successes | P95 jerk executed, 0.21 s: temporal | no ensemble | no ensemble / temporal (median ratio) | Mann–Whitney p |\n|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let c = &r.comparison;
        let cell = |k| successes_cell(c, k);
        let jerk = |k| jerk_cell(c, k);
        let w = c.first_vs_temporal_jerk.as_ref().and_then(|w| w.get(1));
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.h_in,
            cell(Condition::Temporal),
            cell(Condition::First),
            cell(Condition::Replay),
            jerk(Condition::Temporal),
            jerk(Condition::First),
            fmt_opt(w.and_then(|w| w.executed.median_ratio), 2),
            fmt_p(w.and_then(|w| w.executed.mann_whitney_p)),
        ));
    }
    md.push('\n');
    md
}

/// What [`q4_trials`] runs.
#[derive(Clone, Copy)]
pub struct Q4Trials<'a> {
    /// The skills manifest.
    pub manifest: &'a SkillsManifest,
    /// Its grasp skill (what drives the hand).
    pub grasp: SkillId,
    /// Where the three datasets go (`temporal/`, `first/`, `replay/`).
    pub dir: &'a Path,
    /// Adjudicated trials per condition.
    pub trials: usize,
    /// Seed, guard limits, progress, stop request.
    pub options: &'a RunOptions,
    /// The hand-command trajectory the replay condition replays (row k: the command at
    /// execution index k); `None`: the first successful temporal trial's of this run.
    pub replay: Option<&'a [Vec<f64>]>,
}

/// Runs the Q4 trials on any platform: per condition (closed loop with temporal ensembling,
/// without, then fixed-command replay of `t.replay` or of the first successful temporal
/// trial's hand commands), fresh episodes from `platform` until `t.trials` were adjudicated
/// (at most 3 × `trials` attempts), recorded into `t.dir/{temporal,first,replay}`, the datasets
/// [`q4`]`(…, analyse_only)` measures. Returns the skill's last execution index (T_max − 1).
pub fn q4_trials<P: Platform>(
    platform: &mut dyn FnMut() -> Result<P>,
    t: &Q4Trials<'_>,
    notes: &mut Vec<String>,
) -> Result<usize> {
    let Q4Trials {
        manifest,
        grasp,
        dir,
        trials,
        options,
        replay,
    } = *t;
    let skills = Skills {
        manifest,
        device: candle_core::Device::Cpu,
    };
    let last = load_inner(manifest, grasp)?.skill().t_max - 1;
    let mut replay_source = None;
    for key in ["temporal", "first", "replay"] {
        let rows;
        let drive = match key {
            "temporal" => HandDrive::Skills(EnsembleMode::default()),
            "first" => HandDrive::Skills(EnsembleMode::FirstAction),
            _ => match (replay, &replay_source) {
                (Some(given), _) => HandDrive::Replay(given),
                (None, Some(ep)) => {
                    rows = replay_rows(ep, last)?;
                    HandDrive::Replay(&rows)
                }
                (None, None) => {
                    notes.push("No closed-loop temporal-ensemble trial succeeded, so there was no command trajectory to replay: the replay condition was not run.".to_string());
                    continue;
                }
            },
        };
        let mut platform = platform()?;
        let mut description = nestdex_copilot::Platform::description(&platform);
        description.skills = manifest.skills.iter().map(|s| s.name.clone()).collect();
        let out = dir.join(key);
        let mut ds = Dataset::create(&out, description)
            .map_err(|e| Error::Failed(format!("creating {}: {e}", out.display())))?;
        let label = format!("q4 {key}");
        let run = CopilotRun {
            options,
            skills: &skills,
            drive: &drive,
            order: &[grasp],
            stop: StopRule {
                attempts: 3 * trials,
                successes: None,
                adjudicated: Some(trials),
                on_fault: false,
            },
            label: &label,
            realtime: false,
        };
        run_copilot(
            &mut platform,
            &run,
            &mut |setup| Ok(scripted_choices(setup)),
            &mut |_, ep, attempt| {
                ds.append(&ep)
                    .map_err(|e| Error::Failed(format!("recording into {}: {e}", out.display())))?;
                if key == "temporal" && attempt.success() && replay_source.is_none() {
                    replay_source = Some(ep);
                }
                Ok(())
            },
        )?;
    }
    Ok(last)
}

/// One scene perturbation of the Q4 sweep: the object moved along +x and scaled after the
/// operator planned for it (the simulator's `ScenePerturbation`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// Object displacement along +x, away from the robot (m).
    pub offset_m: f64,
    /// Object size factor.
    pub scale: f64,
}

/// The sweep's perturbations: none, then the placement offset and the object scale each swept
/// alone in steps.
pub const Q4_PERTURBATIONS: [Perturbation; 7] = [
    Perturbation {
        offset_m: 0.0,
        scale: 1.0,
    },
    Perturbation {
        offset_m: 0.01,
        scale: 1.0,
    },
    Perturbation {
        offset_m: 0.02,
        scale: 1.0,
    },
    Perturbation {
        offset_m: 0.03,
        scale: 1.0,
    },
    Perturbation {
        offset_m: 0.0,
        scale: 0.9,
    },
    Perturbation {
        offset_m: 0.0,
        scale: 1.1,
    },
    Perturbation {
        offset_m: 0.0,
        scale: 1.2,
    },
];

/// What the perturbation sweep is asked for (`nestdex experiment q4-perturbation`).
#[derive(Clone, Debug)]
pub struct SweepSpec {
    /// Adjudicated trials per condition and perturbation.
    pub trials: usize,
    /// Hide the progress bars.
    pub quiet: bool,
    /// A stop request (Ctrl-C).
    pub stop: Option<StopFlag>,
}

/// The Q4 conditions under one perturbation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PerturbedConditions {
    /// The perturbation.
    pub perturbation: Perturbation,
    /// The conditions measured and compared.
    pub comparison: Comparison,
}

/// The perturbation sweep's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PerturbationSweep {
    /// Adjudicated trials per condition and perturbation.
    pub trials_per_condition: usize,
    /// The scenes' seed (Q4's).
    pub seed: u64,
    /// The Q4 trial whose hand commands every replay replays (its scene seed).
    pub replayed_scene_seed: Option<u64>,
    /// One row per perturbation.
    pub rows: Vec<PerturbedConditions>,
    /// Wall time (s).
    pub seconds: f64,
}

/// Q4's three conditions on the same scenes under growing perturbations the operator does not
/// see ([`Q4_PERTURBATIONS`]): where each condition starts to fail. Every replay replays the
/// hand commands of Q4's first successful temporal-ensemble trial (recorded unperturbed), so
/// run `q4` first. `platform(p, seed)` makes the bottle grasp perturbed by `p`.
pub fn q4_perturbations<P: Platform>(
    layout: &Layout,
    a: &SweepSpec,
    platform: &mut dyn FnMut(&Perturbation, u64) -> Result<P>,
) -> Result<Section<PerturbationSweep>> {
    if a.trials == 0 {
        return usage("--trials must be at least 1");
    }
    if layout.platform()? == "mujoco" {
        return usage(
            "q4-perturbation on a MuJoCo run: its perturbed scenes are the embedded simulator's (not offered on MuJoCo yet)",
        );
    }
    let t0 = std::time::Instant::now();
    let plan = layout.read_plan()?;
    let (manifest, grasp) = grasp_skill(layout, "the perturbation sweep")?;
    let last = grasp_t_max(layout)? - 1;
    let source = layout.experiment("q4").join(Condition::Temporal.key());
    let replayed = if source.join("dataset.json").exists() {
        open(&source)?
            .1
            .into_iter()
            .find(|e| e.success == Some(true))
    } else {
        None
    };
    let Some(replayed) = replayed else {
        return fail(format!(
            "the perturbation sweep replays Q4's first successful temporal-ensemble trial: none in {} (run `nestdex experiment q4` first)",
            source.display()
        ));
    };
    let rows = replay_rows(&replayed, last)?;
    let dir = layout.experiment("q4-perturbation");
    if dir.exists() {
        std::fs::remove_dir_all(&dir)
            .map_err(|e| Error::Failed(format!("removing {}: {e}", dir.display())))?;
    }
    let seed = plan.seed.wrapping_add(4000);
    let common = sim_common("bottle-grasp", 3 * a.trials, seed, a.quiet, a.stop.clone());
    let mut out = Vec::new();
    for p in Q4_PERTURBATIONS {
        let sub = dir.join(format!(
            "offset{:.0}mm-scale{:.2}",
            p.offset_m * 1e3,
            p.scale
        ));
        let mut notes = Vec::new();
        q4_trials(
            &mut || platform(&p, seed),
            &Q4Trials {
                manifest: &manifest,
                grasp,
                dir: &sub,
                trials: a.trials,
                options: &common,
                replay: Some(&rows),
            },
            &mut notes,
        )?;
        let ordered = recorded_conditions(&sub, a.trials, last)?;
        out.push(PerturbedConditions {
            perturbation: p,
            comparison: online::compare(&ordered),
        });
        if a.stop.as_ref().is_some_and(StopFlag::is_requested) {
            break;
        }
    }
    let figures = PerturbationSweep {
        trials_per_condition: a.trials,
        seed,
        replayed_scene_seed: replayed
            .metadata
            .get(crate::platforms::META_SCENE_SEED)
            .and_then(|s| s.parse().ok()),
        rows: out,
        seconds: t0.elapsed().as_secs_f64(),
    };
    let markdown = sweep_markdown(&figures);
    Section { figures, markdown }.save(layout, "q4-perturbation")
}

/// The sweep's section of the report.
fn sweep_markdown(f: &PerturbationSweep) -> String {
    let mut md = format!(
        "## Q4 under scene perturbations\n\nQ4's three conditions on its scenes (seed {}), each object moved along +x and scaled after the scripted operator planned its approach and grasp for the object as drawn; {} adjudicated trials per condition and perturbation. Every replay replays the hand commands of Q4's first successful temporal-ensemble trial, recorded unperturbed.\n\n| offset (mm) | scale | temporal ensemble | no ensemble | fixed-command replay | P95 jerk executed, 0.21 s: temporal / no ensemble / replay |\n|---:|---:|---:|---:|---:|---|\n",
        f.seed, f.trials_per_condition
    );
    for r in &f.rows {
        let c = &r.comparison;
        let cell = |k| successes_cell(c, k);
        let jerk = |k| jerk_cell(c, k);
        md.push_str(&format!(
            "| {:.0} | {:.2} | {} | {} | {} | {} / {} / {} |\n",
            r.perturbation.offset_m * 1e3,
            r.perturbation.scale,
            cell(Condition::Temporal),
            cell(Condition::First),
            cell(Condition::Replay),
            jerk(Condition::Temporal),
            jerk(Condition::First),
            jerk(Condition::Replay),
        ));
    }
    md.push_str(&format!("\nWall time of the sweep: {:.0} s.\n", f.seconds));
    md
}

fn q4_markdown(
    cmp: &Comparison,
    ordered: &[(Condition, Vec<Trial>)],
    trials: usize,
    notes: &[String],
) -> String {
    let mut md = format!(
        "## Q4: online execution (bottle grasp, first {trials} adjudicated trials per condition)\n\n| condition | successes | P95 jerk executed, 0.21 s (rad/s³) | P95 jerk pre-limit, 0.21 s | closing duration (s) | effort RMS, successful | effort RMS, failed |\n|---|---:|---:|---:|---:|---:|---:|\n"
    );
    for key in Condition::ALL {
        let label = key.label();
        let (Some(c), true) = (
            cmp.conditions.get(&key),
            ordered.iter().any(|(k, _)| *k == key),
        ) else {
            md.push_str(&format!("| {label} | not run | | | | | |\n"));
            continue;
        };
        md.push_str(&format!(
            "| {label} | {} | {} | {} | {} | {} | {} |\n",
            frac(c.successes, c.trials as u64),
            fmt_opt(c.median_jerk_executed[1], 1),
            fmt_opt(c.median_jerk_raw[1], 1),
            fmt_opt(c.median_closing_s, 2),
            fmt_opt(c.median_effort_successful, 3),
            fmt_opt(c.median_effort_failed, 3),
        ));
    }
    md.push_str("\nMedians over trials. Jerk: closing phase (λ 5–95 %), resampled at 100 Hz, Savitzky–Golay order 3. Effort: median whole-hand effort RMS 0.5–5.5 s after full closure (the simulated drive's units, N·m).\n\n");
    let f = &cmp.fisher_p;
    md.push_str(&format!(
        "Fisher's exact p: replay vs temporal {}, replay vs no-ensemble {}, no-ensemble vs temporal {}.\n\n",
        fmt_p(f.replay_vs_temporal),
        fmt_p(f.replay_vs_first),
        fmt_p(f.first_vs_temporal)
    ));
    if let Some(w) = &cmp.first_vs_temporal_jerk {
        md.push_str("No ensemble vs temporal ensemble, closing-phase P95 jerk:\n\n| window (s) | executed: median ratio | executed: Mann–Whitney p | pre-limit: median ratio | pre-limit: Mann–Whitney p |\n|---:|---:|---:|---:|---:|\n");
        for x in w {
            md.push_str(&format!(
                "| {:.2} | {} | {} | {} | {} |\n",
                x.window_s,
                fmt_opt(x.executed.median_ratio, 2),
                fmt_p(x.executed.mann_whitney_p),
                fmt_opt(x.raw.median_ratio, 2),
                fmt_p(x.raw.mann_whitney_p),
            ));
        }
        let none = online::Contrast {
            mann_whitney_p: None,
            median_ratio: None,
        };
        let c = cmp.first_vs_temporal_closing.unwrap_or(none);
        let e = cmp.first_vs_temporal_effort_successful.unwrap_or(none);
        md.push_str(&format!(
            "\nClosing duration, no ensemble / temporal: median ratio {} (p {}). Post-closure effort of successful trials, no ensemble / temporal: median ratio {} (p {}).\n",
            fmt_opt(c.median_ratio, 2),
            fmt_p(c.mann_whitney_p),
            fmt_opt(e.median_ratio, 2),
            fmt_p(e.mann_whitney_p),
        ));
    }
    md.push_str("\n*Paper (hardware):* replay 3/10, no ensemble 7/10, temporal ensemble 9/10 (replay vs temporal p = 0.0198); no-ensemble executed-command P95 jerk 2.30× the temporal ensemble's (p = 1.8 × 10⁻⁴), the same trend before the command limit and at every window, closing duration not increased; greater post-closure effort without ensembling.\n\n");
    md.push_str(&q4_verdict(cmp));
    md.push_str("\nPlots: `experiments/q4/jerk.png` (each dot a trial; filled: successful), `experiments/q4/effort.png` (effort RMS aligned at full closure), `experiments/q4/effort_trials.png`.\n");
    for n in notes {
        md.push_str(&format!("\n{n}\n"));
    }
    md
}

/// Q1's sweep ([`q1_sweep`]): Q1 in every cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q1Sweep {
    /// Attempts counted per method and cell ([`Q1_ATTEMPTS`]).
    pub attempts_per_method: usize,
    /// One cell per simulated person, in the plan's order.
    pub cells: Vec<Q1Cell>,
}

/// One cell of Q1's sweep: the simulated person and Q1's rows with it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q1Cell {
    /// The simulated person of both methods.
    pub human: OperatorModel,
    /// Whether the cell is the main run's (its collections are Q1's).
    pub main_run: bool,
    /// One row per task.
    pub tasks: Vec<Q1Task>,
}

/// Q1 as a sweep over the simulated person (hand noise × contact cue): in every cell the skill
/// demonstrations and inner policies were made with that person and both methods collected on
/// the same scenes. A table per task, and `experiments/q1-sweep/success.png` (success against
/// hand noise, one line per method and cue).
pub fn q1_sweep<T: Tasks>(layout: &Layout, plan: &Plan, tasks: &T) -> Result<Section<Q1Sweep>> {
    let mut cells = Vec::new();
    for human in &plan.q1_sweep {
        let main_run = *human == plan.human;
        let cell = if main_run {
            layout.clone()
        } else {
            layout.q1_cell(human)
        };
        let (rows, _) = q1_rows(&cell, plan, tasks)?;
        cells.push(Q1Cell {
            human: *human,
            main_run,
            tasks: rows,
        });
    }
    let figures = Q1Sweep {
        attempts_per_method: Q1_ATTEMPTS,
        cells,
    };
    let mut markdown = q1_sweep_markdown(&figures, plan);
    let dir = layout.experiment("q1-sweep");
    std::fs::create_dir_all(&dir)
        .map_err(|e| Error::Failed(format!("creating {}: {e}", dir.display())))?;
    let (mut written, mut plots) = (Vec::new(), Vec::new());
    for task in &plan.tasks {
        let mut series = Vec::new();
        for cue in [true, false] {
            for (method, baseline) in [("copilot", false), ("baseline", true)] {
                let points: Vec<(f64, f64)> = figures
                    .cells
                    .iter()
                    .filter(|c| c.human.contact_cue == cue)
                    .filter_map(|c| {
                        let row = c.tasks.iter().find(|r| &r.task == task)?;
                        let s = if baseline {
                            &row.baseline
                        } else {
                            &row.copilot
                        };
                        Some((c.human.hand_noise, s.rate))
                    })
                    .collect();
                if !points.is_empty() {
                    let cue = if cue { "cue on" } else { "cue off" };
                    series.push(Series {
                        name: format!("{method}, {cue}"),
                        points,
                    });
                }
            }
        }
        let panel = Panel {
            title: task.clone(),
            x_label: "hand noise (fraction of the closure range)".into(),
            y_label: "success rate".into(),
            kind: PanelKind::Lines(series),
            vlines: Vec::new(),
        };
        let path = dir.join(format!("success-{task}.png"));
        stacked(
            &path,
            "Q1: collection success against the simulated person",
            vec![panel],
            &mut written,
        )?;
        plots.push(format!("`experiments/q1-sweep/success-{task}.png`"));
    }
    if !plots.is_empty() {
        markdown.push_str(&format!("\nPlots: {}.\n", plots.join(", ")));
    }
    Section { figures, markdown }.save(layout, "q1-sweep")
}

/// Q1's sweep as tables: per task, one row per cell.
fn q1_sweep_markdown(f: &Q1Sweep, plan: &Plan) -> String {
    let mut md = format!(
        "## Q1 over the simulated person\n\nEach cell makes the skill demonstrations and inner policies again with its simulated person (the same person drives the baseline's hand) and collects with both methods on the same scenes (seed {}); first {} attempts per method. Hand noise: the standard deviation of each finger's closure wander (fraction of the closure range); contact cue: whether the person sees a finger touch the object (after a 150–250 ms reaction time). The main run's cell is marked *.\n",
        plan.seed, f.attempts_per_method
    );
    for task in &plan.tasks {
        md.push_str(&format!(
            "\n**{task}**\n\n| hand noise | contact cue | copilot successes | copilot time per success (s) | baseline successes | baseline time per success (s) | Fisher p |\n|---:|---|---:|---:|---:|---:|---:|\n"
        ));
        for c in &f.cells {
            let Some(r) = c.tasks.iter().find(|r| &r.task == task) else {
                continue;
            };
            md.push_str(&format!(
                "| {:.2}{} | {} | {} | {} | {} | {} | {} |\n",
                c.human.hand_noise,
                if c.main_run { " *" } else { "" },
                if c.human.contact_cue { "on" } else { "off" },
                frac(r.copilot.successes, r.copilot.trials),
                fmt_opt(r.copilot.time_per_success_s, 2),
                frac(r.baseline.successes, r.baseline.trials),
                fmt_opt(r.baseline.time_per_success_s, 2),
                fmt_p(r.fisher_p),
            ));
        }
    }
    md
}

/// The measured outcome of Q1 in words: the simulated operator's setting, then on which tasks
/// the baseline succeeded less often than the copilot and on which as often or more. States
/// what was measured only.
fn q1_notes(rows: &[Q1Task], human: &OperatorModel) -> String {
    let named = |keep: &dyn Fn(&Q1Task) -> bool| -> Vec<String> {
        rows.iter()
            .filter(|r| keep(r))
            .map(|r| r.task.clone())
            .collect()
    };
    let lower = named(&|r| r.baseline.rate < r.copilot.rate);
    let equal = named(&|r| r.baseline.rate >= r.copilot.rate);
    let mut md = format!(
        "*In the simulator:* one simulated person for both methods (the skill demonstrator and the baseline's operator, `docs/simulator.md`): finger wander {:.2} of the closure range, advanced every cycle; contact cue {}. ",
        human.hand_noise,
        if human.contact_cue {
            "on (a finger's contact seen after a 150–250 ms reaction time)"
        } else {
            "off"
        }
    );
    if !lower.is_empty() {
        md.push_str(&format!(
            "The baseline succeeded less often than the copilot on {}. ",
            lower.join(", ")
        ));
    }
    if !equal.is_empty() {
        md.push_str(&format!(
            "It succeeded as often as the copilot or more on {}; the paper's collection gap is not reproduced there.",
            equal.join(", ")
        ));
    }
    md
}

/// What the simulator's Q4 numbers do and do not show, in words.
fn q4_verdict(cmp: &Comparison) -> String {
    let mut out = String::from("*In the simulator:* ");
    match cmp.fisher_p.replay_vs_temporal {
        Some(p) if p < 0.05 => out.push_str(&format!(
            "closed-loop execution succeeds significantly more often than replay (p = {}). ",
            fmt_p(Some(p))
        )),
        Some(p) => out.push_str(&format!(
            "the success gap between replay and closed-loop execution is not reproduced (p = {}). ",
            fmt_p(Some(p))
        )),
        None => out.push_str("there is no replay condition to compare. "),
    }
    if let Some(w) = &cmp.first_vs_temporal_jerk {
        let shown: Vec<String> = w
            .iter()
            .filter(|x| {
                x.executed.mann_whitney_p.is_some_and(|p| p < 0.05)
                    && x.executed.median_ratio.is_some_and(|r| r > 1.0)
            })
            .map(|x| format!("{:.2} s", x.window_s))
            .collect();
        if shown.is_empty() {
            out.push_str("Temporal ensembling does not measurably smooth the executed commands at any window.");
        } else if shown.len() == w.len() {
            out.push_str("Temporal ensembling smooths the executed commands significantly at every window, as in the paper.");
        } else {
            out.push_str(&format!(
                "Temporal ensembling smooths the executed commands significantly at the {} window(s) only.",
                shown.join(", ")
            ));
        }
    }
    out.push('\n');
    out
}

/// Renders `panels` (if any) stacked 300 px each into `path` and records it in `written`.
fn stacked(path: &Path, title: &str, panels: Vec<Panel>, written: &mut Vec<String>) -> Result<()> {
    if panels.is_empty() {
        return Ok(());
    }
    render_png(
        &Figure {
            width: 900,
            height: 300 * panels.len() as u32,
            title: title.into(),
            panels,
        },
        path,
    )?;
    written.push(path.display().to_string());
    Ok(())
}

fn q4_plots(dir: &Path, ordered: &[(Condition, Vec<Trial>)]) -> Result<Vec<String>> {
    let categories: Vec<String> = ordered.iter().map(|(k, _)| k.label().to_string()).collect();
    let strip = |f: &dyn Fn(&Trial) -> Option<f64>| -> Vec<StripPoint> {
        ordered
            .iter()
            .enumerate()
            .flat_map(|(c, (_, trials))| {
                trials.iter().filter_map(move |t| {
                    f(t).map(|value| StripPoint {
                        category: c,
                        value,
                        filled: t.success,
                    })
                })
            })
            .collect()
    };
    let mut panels = Vec::new();
    for (w, seconds) in JERK_WINDOWS.iter().enumerate() {
        panels.push(Panel {
            title: format!(
                "executed command, P95 |jerk| in the closing phase, SG window {seconds:.2} s"
            ),
            x_label: String::new(),
            y_label: "rad/s^3".into(),
            kind: PanelKind::Strip {
                categories: categories.clone(),
                points: strip(&|t: &Trial| t.jerk_executed[w]),
            },
            vlines: vec![],
        });
    }
    panels.push(Panel {
        title: "pre-limit command, P95 |jerk|, SG window 0.21 s".into(),
        x_label: String::new(),
        y_label: "rad/s^3".into(),
        kind: PanelKind::Strip {
            categories: categories.clone(),
            points: strip(&|t: &Trial| t.jerk_raw[1]),
        },
        vlines: vec![],
    });
    let mut written = Vec::new();
    let panels: Vec<Panel> = panels
        .into_iter()
        .filter(|p| matches!(&p.kind, PanelKind::Strip { points, .. } if !points.is_empty()))
        .collect();
    stacked(
        &dir.join("jerk.png"),
        "Q4: closing-phase jerk (filled: successful trial, hollow: failed)",
        panels,
        &mut written,
    )?;
    let mut panels = Vec::new();
    for ((_, trials), label) in ordered.iter().zip(&categories) {
        let series: Vec<Series> = trials
            .iter()
            .enumerate()
            .filter(|(_, t)| !t.effort_curve.is_empty())
            .map(|(i, t)| Series {
                name: format!("{} {}", if t.success { "ok" } else { "fail" }, i + 1),
                points: t.effort_curve.clone(),
            })
            .collect();
        if !series.is_empty() {
            panels.push(Panel {
                title: format!("{label}: whole-hand effort RMS aligned at full closure"),
                x_label: "time from full closure (s)".into(),
                y_label: "effort RMS".into(),
                kind: PanelKind::Lines(series),
                vlines: vec![(0.0, "closure".into())],
            });
        }
    }
    stacked(
        &dir.join("effort.png"),
        "Q4: contact effort",
        panels,
        &mut written,
    )?;
    let points = strip(&|t: &Trial| t.effort);
    if !points.is_empty() {
        let path = dir.join("effort_trials.png");
        render_png(
            &Figure {
                width: 900,
                height: 360,
                title: "Q4: post-closure effort per trial (filled: successful)".into(),
                panels: vec![Panel {
                    title: "median effort RMS 0.5-5.5 s after closure".into(),
                    x_label: String::new(),
                    y_label: "effort RMS".into(),
                    kind: PanelKind::Strip { categories, points },
                    vlines: vec![],
                }],
            },
            &path,
        )?;
        written.push(path.display().to_string());
    }
    Ok(written)
}

// ---------------------------------------------------------------------------------------------
// Q5: contact adaptation.

/// Final postures of one grasp on one object.
struct Grasped {
    commanded: Vec<f64>,
    measured: Vec<f64>,
    force: f64,
    /// Executed command at each execution index (for replay).
    by_index: Vec<Vec<f64>>,
}

/// Closes `policy` around `object`, placed on `bench` by `at`, through the clutch executor
/// (clutch ramp 0 → 1 over 3 s, then held 1.5 s).
fn grasp_object<B: GraspBench>(
    bench: &mut B,
    object: &str,
    at: &Placement,
    spec: &nestdex_core::SkillSpec,
    policy: Box<dyn ChunkPolicy>,
    mode: EnsembleMode,
) -> Result<Grasped> {
    let mut hand = bench
        .place(object, at)
        .map_err(|e| Error::Failed(format!("Q5 bench: {e}")))?;
    let device = |step: usize, e: &dyn std::fmt::Display| {
        Error::Failed(format!("{object} step {step}: {e}"))
    };
    let ensembler = mode
        .build(spec.chunk_horizon, spec.dof())
        .map_err(|e| Error::Failed(format!("ensembler: {e}")))?;
    let mut ex = ClutchExecutor::new(
        ExecutorConfig::new(ClutchMap::new(0.0, 1.0).map_err(|e| Error::Failed(e.to_string()))?),
        vec![SkillSlot {
            spec: spec.clone(),
            policy,
            ensembler,
        }],
        SkillId(0),
    )
    .map_err(|e| Error::Failed(format!("executor: {e}")))?;
    let dof = spec.dof();
    if hand.dof() != dof {
        return fail(format!(
            "Q5 bench: the hand has {} joints, the grasp skill {dof}",
            hand.dof()
        ));
    }
    let limits = hand.limits().to_vec();
    let mut state = nestdex_core::JointState::zeros(dof);
    let mut command = vec![0.0; dof];
    let mut by_index: Vec<Vec<f64>> = Vec::new();
    let steps = 450;
    for step in 0..steps {
        hand.read_state(&mut state).map_err(|e| device(step, &e))?;
        let clutch = (step as f64 / 300.0).min(1.0);
        let s = ex
            .step(ClutchReading(clutch), &state.q, &state.effort)
            .map_err(|err| device(step, &err))?;
        for (j, c) in command.iter_mut().enumerate() {
            *c = s.command[j].clamp(limits[j].0, limits[j].1);
        }
        if command.iter().any(|c| !c.is_finite()) {
            return fail(format!("{object} step {step}: non-finite command"));
        }
        let k = s.index.0;
        if k == by_index.len() {
            by_index.push(command.clone());
        }
        hand.command(&command).map_err(|e| device(step, &e))?;
    }
    hand.read_state(&mut state).map_err(|e| device(steps, &e))?;
    Ok(Grasped {
        commanded: command,
        measured: state.q,
        force: bench.normal_force(&hand),
        by_index,
    })
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Mean and largest distance over every pair of `postures` (None for fewer than two).
fn spread(postures: &[Vec<f64>]) -> Option<(f64, f64)> {
    let mut d = Vec::new();
    for i in 0..postures.len() {
        for j in i + 1..postures.len() {
            d.push(distance(&postures[i], &postures[j]));
        }
    }
    let max = d.iter().copied().fold(f64::NAN, f64::max);
    (!d.is_empty()).then(|| (d.iter().sum::<f64>() / d.len() as f64, max))
}

/// Scenes per object of Q5's noise floor.
const Q5_SCENES: u64 = 5;

fn pairwise(names: &[&str], postures: &[Vec<f64>]) -> Vec<PostureDistance> {
    let mut out = Vec::new();
    for i in 0..postures.len() {
        for j in i + 1..postures.len() {
            out.push(PostureDistance {
                a: names[i].to_string(),
                b: names[j].to_string(),
                distance_rad: distance(&postures[i], &postures[j]),
            });
        }
    }
    out
}

/// Q5's figures: the final postures per object, their distances, the noise floor and the
/// normal forces.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q5 {
    /// The objects, in the order of every per-object list.
    pub objects: Vec<String>,
    /// The scenes' seed.
    pub seed: u64,
    /// Final commanded postures (rad) per object.
    pub commanded: PolicyAndReplay<Vec<Vec<f64>>>,
    /// Final measured postures (rad) per object.
    pub measured: PolicyAndReplay<Vec<Vec<f64>>>,
    /// Distances between the objects' postures.
    pub distances: Q5Distances,
    /// The spread within one object over scenes drawn with the demonstrations' ranges.
    pub noise_floor: NoiseFloor,
    /// Final normal force on each object (N).
    pub normal_force_n: PolicyAndReplay<Vec<f64>>,
    /// The postures figure.
    pub plot: String,
}

/// A measure of the closed-loop policy and of the fixed-command replay.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PolicyAndReplay<T> {
    /// The closed-loop policy's.
    pub policy: T,
    /// The replay's.
    pub replay: T,
}

/// Q5's distance tables.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q5Distances {
    /// Between the policy's commanded postures.
    pub policy_commanded: Vec<PostureDistance>,
    /// Between the replay's commanded postures.
    pub replay_commanded: Vec<PostureDistance>,
    /// Between the policy's measured postures.
    pub policy_measured: Vec<PostureDistance>,
}

/// The joint-space distance between two objects' postures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PostureDistance {
    /// One object.
    pub a: String,
    /// The other.
    pub b: String,
    /// Euclidean distance over the hand's joints (rad).
    pub distance_rad: f64,
}

/// Q5's noise floor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NoiseFloor {
    /// Scenes per object.
    pub scenes_per_object: u64,
    /// Placement range of the scenes (m).
    pub jitter_m: f64,
    /// Size range of the scenes (fraction).
    pub size_variation: f64,
    /// Each object's spread.
    pub objects: Vec<ObjectSpread>,
    /// Smallest distance between objects (fixed scenes, closed loop, commanded).
    pub between_min_rad: f64,
    /// Largest distance within one object.
    pub within_max_rad: f64,
}

/// The spread of one object's final commanded postures over scenes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObjectSpread {
    /// The object.
    pub object: String,
    /// Scenes.
    pub scenes: u64,
    /// Mean pairwise distance (rad).
    pub mean_within_rad: f64,
    /// Largest pairwise distance (rad).
    pub max_within_rad: f64,
}

/// Q5: one grasp policy on the four objects: distances between final commanded postures.
pub fn q5<B: GraspBench>(layout: &Layout, bench: &mut B) -> Result<Section<Q5>> {
    let plan = layout.read_plan()?;
    let dir = layout.experiment("q5");
    let (manifest, grasp) = grasp_skill(layout, "Q5")?;
    let load = || load_inner(&manifest, grasp);
    let spec = load()?.skill().clone();
    let seed = plan.seed.wrapping_add(5000);
    let objects = bench.objects();
    if objects.len() < 2 {
        return fail(format!(
            "Q5 needs at least two objects on the bench, it has {}",
            objects.len()
        ));
    }
    let names: Vec<&str> = objects.iter().map(String::as_str).collect();
    let nominal = Placement::nominal(seed);
    let mut closed = Vec::new();
    for o in &names {
        closed.push(grasp_object(
            bench,
            o,
            &nominal,
            &spec,
            Box::new(load()?),
            EnsembleMode::default(),
        )?);
    }
    // The replay: the bottle grasp's executed commands (the first object's on a bench without
    // a bottle), replayed on every object.
    let bottle = names.iter().position(|o| *o == "bottle").unwrap_or(0);
    let rows = closed[bottle].by_index.clone();
    let mut replayed = Vec::new();
    for o in &names {
        let replay = ReplayPolicy::new(&rows, spec.chunk_horizon)
            .map_err(|e| Error::Failed(format!("replay: {e}")))?;
        replayed.push(grasp_object(
            bench,
            o,
            &nominal,
            &spec,
            Box::new(replay),
            EnsembleMode::FirstAction,
        )?);
    }
    let cmd: Vec<Vec<f64>> = closed.iter().map(|g| g.commanded.clone()).collect();
    let meas: Vec<Vec<f64>> = closed.iter().map(|g| g.measured.clone()).collect();
    let rcmd: Vec<Vec<f64>> = replayed.iter().map(|g| g.commanded.clone()).collect();
    let rmeas: Vec<Vec<f64>> = replayed.iter().map(|g| g.measured.clone()).collect();
    let d_cmd = pairwise(&names, &cmd);
    let d_rcmd = pairwise(&names, &rcmd);
    let d_meas = pairwise(&names, &meas);
    // Noise floor: each object again in Q5_SCENES scenes drawn with the skill demonstrations'
    // placement and size ranges; the spread of its final commanded postures.
    let demo_ranges = bench.demonstration_placement(seed);
    let mut floor = Vec::new();
    for o in &names {
        let mut posts = Vec::new();
        for k in 0..Q5_SCENES {
            let at = bench.demonstration_placement(seed.wrapping_add(100 + k));
            let g = grasp_object(
                bench,
                o,
                &at,
                &spec,
                Box::new(load()?),
                EnsembleMode::default(),
            )?;
            posts.push(g.commanded);
        }
        let (mean, max) = spread(&posts).unwrap_or((f64::NAN, f64::NAN));
        floor.push(ObjectSpread {
            object: o.to_string(),
            scenes: Q5_SCENES,
            mean_within_rad: mean,
            max_within_rad: max,
        });
    }
    let between_min = d_cmd
        .iter()
        .map(|d| d.distance_rad)
        .filter(|d| d.is_finite())
        .fold(f64::INFINITY, f64::min);
    let within_max = floor
        .iter()
        .map(|f| f.max_within_rad)
        .filter(|d| d.is_finite())
        .fold(f64::NAN, f64::max);
    let mut md = String::from(
        "## Q5: contact adaptation (one grasp policy, four objects)\n\nJoint-space distance (rad, Euclidean over the 20 joints) between the final *commanded* postures, after a 3 s clutch ramp and 1.5 s hold in a fixed grasp scene per object. The replay column replays the policy's bottle grasp command trajectory unchanged.\n\n| objects | closed-loop policy: commanded | fixed-command replay: commanded | closed-loop policy: measured |\n|---|---:|---:|---:|\n",
    );
    for ((a, b), c) in d_cmd.iter().zip(&d_rcmd).zip(&d_meas) {
        md.push_str(&format!(
            "| {} – {} | {:.3} | {:.3} | {:.3} |\n",
            a.a, a.b, a.distance_rad, b.distance_rad, c.distance_rad,
        ));
    }
    md.push_str(&format!(
        "\nNoise floor: each object in {Q5_SCENES} scenes drawn with the skill demonstrations' ranges (placement ±{:.0} mm, size ±{:.0} %), closed-loop policy, final commanded posture:\n\n| object | mean distance within the object (rad) | largest (rad) |\n|---|---:|---:|\n",
        demo_ranges.jitter_m * 1e3,
        demo_ranges.size_variation * 100.0
    ));
    for f in &floor {
        md.push_str(&format!(
            "| {} | {:.3} | {:.3} |\n",
            f.object, f.mean_within_rad, f.max_within_rad
        ));
    }
    md.push_str(&format!(
        "\nSmallest distance between objects (closed loop, commanded, fixed scenes): {between_min:.3} rad; largest within one object: {within_max:.3} rad.\n"
    ));
    md.push_str("\nFinal normal force on the object (N): ");
    md.push_str(
        &names
            .iter()
            .zip(&closed)
            .zip(&replayed)
            .map(|((n, c), r)| format!("{n} {:.1} (replay {:.1})", c.force, r.force))
            .collect::<Vec<_>>()
            .join(", "),
    );
    md.push_str(".\n\nThe policy's inputs are the hand's joint positions and efforts only; replay commands the same posture for every object by construction. Picture: `experiments/q5/postures.png`.\n");
    let joint_series = |post: &[Vec<f64>]| -> Vec<Series> {
        names
            .iter()
            .zip(post)
            .map(|(n, p)| Series {
                name: n.to_string(),
                points: p.iter().enumerate().map(|(j, v)| (j as f64, *v)).collect(),
            })
            .collect()
    };
    let panel = |title: &str, post: &[Vec<f64>]| Panel {
        title: title.into(),
        x_label: "hand joint".into(),
        y_label: "rad".into(),
        kind: PanelKind::Lines(joint_series(post)),
        vlines: vec![],
    };
    std::fs::create_dir_all(&dir)
        .map_err(|e| Error::Failed(format!("creating {}: {e}", dir.display())))?;
    let png = dir.join("postures.png");
    render_png(
        &Figure {
            width: 900,
            height: 1000,
            title: "Q5: final hand postures per object".into(),
            panels: vec![
                panel("closed-loop policy: final commanded posture", &cmd),
                panel("fixed-command replay: final commanded posture", &rcmd),
                panel("closed-loop policy: final measured posture", &meas),
                panel("fixed-command replay: final measured posture", &rmeas),
            ],
        },
        &png,
    )?;
    let figures = Q5 {
        objects: names.iter().map(|n| n.to_string()).collect(),
        seed,
        commanded: PolicyAndReplay {
            policy: cmd,
            replay: rcmd,
        },
        measured: PolicyAndReplay {
            policy: meas,
            replay: rmeas,
        },
        distances: Q5Distances {
            policy_commanded: d_cmd,
            replay_commanded: d_rcmd,
            policy_measured: d_meas,
        },
        noise_floor: NoiseFloor {
            scenes_per_object: Q5_SCENES,
            jitter_m: demo_ranges.jitter_m,
            size_variation: demo_ranges.size_variation,
            objects: floor,
            between_min_rad: between_min,
            within_max_rad: within_max,
        },
        normal_force_n: PolicyAndReplay {
            policy: closed.iter().map(|g| g.force).collect(),
            replay: replayed.iter().map(|g| g.force).collect(),
        },
        plot: png.display().to_string(),
    };
    Section {
        figures,
        markdown: md,
    }
    .save(layout, "q5")
}

// ---------------------------------------------------------------------------------------------
// Q6: skill selection.

/// Each selection (pair, step, chosen) with its true skill: a pair's n-th selection should
/// pick the task's n-th stage (the last stage again after the order runs out).
pub fn judge_selections(
    selections: &[(usize, usize, usize)],
    order: &[SkillId],
) -> Vec<(usize, usize, usize, usize)> {
    let mut seen = BTreeMap::<usize, usize>::new();
    selections
        .iter()
        .map(|&(pair, step, chosen)| {
            let nth = seen.entry(pair).or_insert(0);
            let truth = order.get(*nth).or(order.last()).map_or(0, |s| s.0);
            *nth += 1;
            (pair, step, chosen, truth)
        })
        .collect()
}

/// Selections counted by true skill (row) and chosen skill (column).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Confusion {
    /// `counts[truth][chosen]`.
    pub counts: Vec<Vec<u64>>,
}

impl Confusion {
    /// An empty matrix over `n` skills.
    pub fn new(n: usize) -> Self {
        Confusion {
            counts: vec![vec![0; n]; n],
        }
    }

    /// Counts one selection (out-of-range indices are not counted; returns whether it was).
    pub fn add(&mut self, truth: usize, chosen: usize) -> bool {
        match self.counts.get_mut(truth).and_then(|r| r.get_mut(chosen)) {
            Some(c) => {
                *c += 1;
                true
            }
            None => false,
        }
    }

    /// Adds every count of `other` (the same skills).
    pub fn merge(&mut self, other: &Confusion) {
        for (row, o) in self.counts.iter_mut().zip(&other.counts) {
            for (c, x) in row.iter_mut().zip(o) {
                *c += x;
            }
        }
    }

    /// Selections counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    /// Selections whose chosen skill was the true one.
    pub fn correct(&self) -> u64 {
        (0..self.counts.len()).map(|i| self.counts[i][i]).sum()
    }

    /// Selections a selector that always answers `skill` gets right: those whose true skill
    /// is `skill`.
    pub fn correct_if_always(&self, skill: usize) -> u64 {
        self.counts.get(skill).map_or(0, |r| r.iter().sum())
    }
}

/// One selector on one task: successes and the judged selections.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SelectorOutcome {
    /// Episodes run.
    pub episodes: usize,
    /// Successful ones.
    pub successes: u64,
    /// The judged selections.
    pub confusion: Confusion,
    /// Correct selections.
    pub correct: u64,
    /// Selections.
    pub selections: u64,
    /// Selections that came right after a wrong one on the same pair (the operator
    /// reselecting).
    pub after_wrong: u64,
    /// The failed episodes by the platform's diagnosis (`slipped`, …; `undiagnosed`).
    pub failures: BTreeMap<String, u64>,
    /// Each episode's selections.
    pub sequences: Vec<SelectionSequence>,
}

/// Runs `episodes` copilot episodes of `task` (scenes from `seed`) with the selectors
/// `make` hands out and judges every selection against the task's stage order; `on_episode`
/// sees each recording.
#[allow(clippy::too_many_arguments)]
fn selection_trials<T: Tasks>(
    tasks: &T,
    task: &str,
    seed: u64,
    episodes: usize,
    skills: &Skills<'_>,
    quiet: bool,
    stop: Option<StopFlag>,
    label: &str,
    realtime: bool,
    make: &mut crate::drive::MakeSelector<'_>,
    on_episode: &mut dyn FnMut(&Episode) -> Result<()>,
) -> Result<SelectorOutcome> {
    let names: Vec<String> = skills
        .manifest
        .skills
        .iter()
        .map(|s| s.name.clone())
        .collect();
    let mut platform = platform_of(tasks, task, seed)?;
    let order: Vec<SkillId> = platform
        .skill_order()
        .unwrap_or_default()
        .iter()
        .map(|s| skills.manifest.id(s))
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::Failed(format!("{task}'s skill order: {e}")))?;
    let common = sim_common(task, episodes, seed, quiet, stop);
    let drive = HandDrive::Skills(EnsembleMode::default());
    let run = CopilotRun {
        options: &common,
        skills,
        drive: &drive,
        order: &order,
        stop: StopRule::attempts(episodes),
        label,
        realtime,
    };
    let mut out = SelectorOutcome {
        episodes,
        successes: 0,
        confusion: Confusion::new(names.len()),
        correct: 0,
        selections: 0,
        after_wrong: 0,
        failures: BTreeMap::new(),
        sequences: Vec::new(),
    };
    run_copilot(&mut platform, &run, make, &mut |_, ep, attempt| {
        if !attempt.success() {
            *out.failures
                .entry(failure_mode(&ep).to_string())
                .or_insert(0) += 1;
        }
        let mut wrong = BTreeMap::<usize, bool>::new();
        out.successes += u64::from(attempt.success());
        let mut seq = Vec::new();
        // The operator's recorded intent where the platform has one, else the stage order.
        let meant = selection_intents(&ep, &names);
        for (i, (pair, step, chosen, counted)) in judge_selections(&selections(&ep), &order)
            .into_iter()
            .enumerate()
        {
            let truth = meant
                .as_ref()
                .and_then(|m| m.get(i).copied().flatten())
                .unwrap_or(counted);
            out.confusion.add(truth, chosen);
            if wrong.insert(pair, truth != chosen) == Some(true) {
                out.after_wrong += 1;
            }
            seq.push(Selection {
                pair,
                step,
                chosen: names.get(chosen).cloned(),
                truth: names.get(truth).cloned(),
            });
        }
        out.sequences.push(SelectionSequence {
            success: attempt.success(),
            selections: seq,
        });
        on_episode(&ep)
    })?;
    out.correct = out.confusion.correct();
    out.selections = out.confusion.total();
    Ok(out)
}

/// Q6: skill selection and reuse, leave-one-task-out. Every task of the plan's Q6 list runs
/// its episodes with the scripted selector (the upper bound: the true stage every time); the
/// wrist frames at its selections are the examples of a nearest-prototype selector, which then
/// runs each task on the same scenes trained on the other tasks' frames only (a task whose
/// skills do not all appear in the other tasks is not tested). Beside it: the accuracy of
/// always answering the training frames' most frequent skill (the floor). With `vlm`, a
/// vision-language model server, the same tasks and scenes run once more with it choosing (in
/// real time: the simulated world waits for its answers as a robot would).
pub fn q6<T: Tasks>(
    layout: &Layout,
    quiet: bool,
    stop: Option<StopFlag>,
    tasks: &T,
    vlm: Option<&nestdex_select::VlmConfig>,
) -> Result<Section<Q6>> {
    let plan = layout.read_plan()?;
    if plan.q6_tasks.is_empty() || plan.q6_episodes == 0 {
        return fail("Q6: this run's plan has no Q6 tasks (a platform with fewer than two tasks)");
    }
    let dir = layout.experiment("q6");
    let manifest_path = layout.q6_skills();
    let manifest = SkillsManifest::load(&manifest_path)
        .map_err(|e| Error::Failed(format!("Q6's skills manifest: {e}")))?;
    let skill_names: Vec<String> = manifest.skills.iter().map(|s| s.name.clone()).collect();
    let n = skill_names.len();
    // A rerun replaces the earlier one's recordings.
    if dir.exists() {
        std::fs::remove_dir_all(&dir)
            .map_err(|e| Error::Failed(format!("removing {}: {e}", dir.display())))?;
    }
    let skills = Skills {
        manifest: &manifest,
        device: candle_core::Device::Cpu,
    };
    let episodes = plan.q6_episodes;
    let seed = plan.seed.wrapping_add(6000);
    // 1. The scripted selector on every task; its selection frames.
    let mut scripted = Vec::new();
    let mut frames: Vec<Vec<(usize, nestdex_core::RgbImage)>> = Vec::new();
    for task in &plan.q6_tasks {
        let mut seen = Vec::new();
        let out = selection_trials(
            tasks,
            task,
            seed,
            episodes,
            &skills,
            quiet,
            stop.clone(),
            &format!("q6 {task} scripted"),
            false,
            &mut |setup| Ok(scripted_choices(setup)),
            &mut |ep| {
                seen.extend(selection_frames(std::slice::from_ref(ep))?);
                Ok(())
            },
        )?;
        scripted.push(out);
        frames.push(seen);
    }
    // 2. Each task held out: prototypes from the others' frames.
    let mut rows = Vec::new();
    let mut not_tested = Vec::new();
    let mut pooled = Q6Pooled {
        prototype: Confusion::new(n),
        scripted: Confusion::new(n),
        floor_correct: 0,
    };
    for (t, task) in plan.q6_tasks.iter().enumerate() {
        let mut selector = PrototypeSelector::new(Thumbnail);
        let mut examples = vec![0usize; n];
        let mut trained_on = Vec::new();
        for (o, other) in plan.q6_tasks.iter().enumerate() {
            if o == t || frames[o].is_empty() {
                continue;
            }
            trained_on.push(other.clone());
            for (skill, img) in &frames[o] {
                selector
                    .add_example(SkillId(*skill), &img.view())
                    .map_err(|e| Error::Failed(format!("Q6 prototype example: {e}")))?;
                if let Some(c) = examples.get_mut(*skill) {
                    *c += 1;
                }
            }
        }
        let stages = task_skills(tasks, task, seed)?;
        if let Some(missing) = stages.iter().find(|s| {
            skill_names
                .iter()
                .position(|k| k == *s)
                .is_none_or(|i| examples[i] == 0)
        }) {
            not_tested.push(Q6NotTested {
                task: task.clone(),
                missing_skill: missing.clone(),
            });
            continue;
        }
        // The floor: the skill with the most training frames (the first on a tie).
        let majority = (0..n)
            .max_by_key(|&i| (examples[i], std::cmp::Reverse(i)))
            .unwrap_or(0);
        let out = dir.join(task);
        let mut description =
            nestdex_copilot::Platform::description(&platform_of(tasks, task, seed)?);
        description.skills = skill_names.clone();
        let mut ds = Dataset::create(&out, description)
            .map_err(|e| Error::Failed(format!("creating {}: {e}", out.display())))?;
        let prototype = selection_trials(
            tasks,
            task,
            seed,
            episodes,
            &skills,
            quiet,
            stop.clone(),
            &format!("q6 {task} prototype"),
            false,
            &mut |_| Ok(Box::new(Blocking::new(selector.clone())) as Box<dyn SelectionService>),
            &mut |ep| {
                ds.append(ep)
                    .map(|_| ())
                    .map_err(|e| Error::Failed(format!("recording into {}: {e}", out.display())))
            },
        )?;
        let floor_correct = prototype.confusion.correct_if_always(majority);
        pooled.prototype.merge(&prototype.confusion);
        pooled.scripted.merge(&scripted[t].confusion);
        pooled.floor_correct += floor_correct;
        rows.push(Q6Task {
            task: task.clone(),
            stages,
            trained_on,
            examples_per_skill: examples,
            majority_skill: skill_names[majority].clone(),
            floor_correct,
            prototype,
            scripted: scripted[t].clone(),
        });
    }
    // 3. A vision-language model, where one was named: every task, no training.
    let vlm = match vlm {
        None => None,
        Some(config) => {
            let mut make = crate::drive::selector_maker(
                &crate::drive::SelectorSpec::Vlm(config.clone()),
                &manifest,
            )?;
            let mut pooled = Confusion::new(n);
            let mut per_task = Vec::new();
            for task in &plan.q6_tasks {
                let out = selection_trials(
                    tasks,
                    task,
                    seed,
                    episodes,
                    &skills,
                    quiet,
                    stop.clone(),
                    &format!("q6 {task} vlm"),
                    true,
                    &mut *make,
                    &mut |_| Ok(()),
                )?;
                pooled.merge(&out.confusion);
                per_task.push(Q6VlmTask {
                    task: task.clone(),
                    outcome: out,
                });
            }
            Some(Q6Vlm {
                url: config.base_url.clone(),
                model: config.model.clone(),
                tasks: per_task,
                pooled,
            })
        }
    };
    let figures = Q6 {
        skills: skill_names,
        episodes,
        seed,
        tasks: rows,
        not_tested,
        pooled,
        vlm,
    };
    let markdown = q6_markdown(&figures);
    Section { figures, markdown }.save(layout, "q6")
}

/// Q6's section: one row per held-out task, the pooled confusion matrix, and the reuse task's
/// first sequence.
fn q6_markdown(q: &Q6) -> String {
    let mut md = format!(
        "## Q6: skill selection and reuse (leave-one-task-out)\n\nA nearest-prototype selector (8×8 colour thumbnails of the wrist camera, cosine similarity) chooses the skill at start-up and after each full release. For each task it is trained only on the frames at which the scripted selector chose during the other tasks' episodes, and runs {} episodes of the held-out task on the same scenes (seed {}) as the scripted selector, which answers the skill the operator means (the upper bound). A selection's true skill is the one the simulated operator meant at that moment (its current stage, recorded with each episode; the stage order where a platform records none). When shown a skill other than the one it means, the operator squeezes and fully releases the clutch to reselect (up to three times per stage). Floor: always answering the training frames' most frequent skill.\n\n| held-out task | stages | trained on | prototype correct | floor | scripted correct | reselections after a wrong one | successes, prototype | successes, scripted |\n|---|---|---|---:|---:|---:|---:|---:|---:|\n",
        q.episodes, q.seed
    );
    for t in &q.tasks {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} ({}) | {} | {} | {} | {} |\n",
            t.task,
            t.stages.join(" → "),
            t.trained_on.join(", "),
            frac(t.prototype.correct, t.prototype.selections),
            frac(t.floor_correct, t.prototype.selections),
            t.majority_skill,
            frac(t.scripted.correct, t.scripted.selections),
            t.prototype.after_wrong,
            frac(t.prototype.successes, t.prototype.episodes as u64),
            frac(t.scripted.successes, t.scripted.episodes as u64),
        ));
    }
    for nt in &q.not_tested {
        md.push_str(&format!(
            "| {} | not tested: no other task uses {} | | | | | | | |\n",
            nt.task, nt.missing_skill
        ));
    }
    md.push_str("\n| held-out task | failures, prototype | failures, scripted |\n|---|---|---|\n");
    for t in &q.tasks {
        md.push_str(&format!(
            "| {} | {} | {} |\n",
            t.task,
            counts_text(&t.prototype.failures),
            counts_text(&t.scripted.failures)
        ));
    }
    let p = &q.pooled;
    md.push_str(&format!(
        "\nPooled over the held-out tasks: prototype {} correct, floor {}, scripted {}.\n\n| true \\ chosen (prototype, pooled) | {} |\n|---|{}\n",
        frac(p.prototype.correct(), p.prototype.total()),
        frac(p.floor_correct, p.prototype.total()),
        frac(p.scripted.correct(), p.scripted.total()),
        q.skills.join(" | "),
        "---:|".repeat(q.skills.len())
    ));
    for (i, row) in p.prototype.counts.iter().enumerate() {
        md.push_str(&format!(
            "| {} | {} |\n",
            q.skills[i],
            row.iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(" | ")
        ));
    }
    if let Some(v) = &q.vlm {
        md.push_str(&format!(
            "\nA vision-language model ({} at {}) choosing on the same scenes, no training: {} selections correct.\n\n| task | correct | reselections after a wrong one | successes |\n|---|---:|---:|---:|\n",
            v.model,
            v.url,
            frac(v.pooled.correct(), v.pooled.total())
        ));
        for t in &v.tasks {
            let o = &t.outcome;
            md.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                t.task,
                frac(o.correct, o.selections),
                o.after_wrong,
                frac(o.successes, o.episodes as u64)
            ));
        }
    }
    // The first held-out task that returns to an earlier skill: its first episode's choices.
    let reuse = q.tasks.iter().find(|t| {
        t.stages
            .iter()
            .enumerate()
            .any(|(i, s)| t.stages[..i].contains(s) && t.stages[i - 1] != *s)
    });
    if let Some(t) = reuse
        && let Some(first) = t.prototype.sequences.first()
    {
        let seq: Vec<String> = first
            .selections
            .iter()
            .map(|s| {
                format!(
                    "{} (true {})",
                    s.chosen.as_deref().unwrap_or("?"),
                    s.truth.as_deref().unwrap_or("?")
                )
            })
            .collect();
        md.push_str(&format!(
            "\nReuse ({}, {}): the prototype selector's choices in its first episode ({}): {}.\n",
            t.task,
            t.stages.join(" → "),
            if first.success {
                "successful"
            } else {
                "failed"
            },
            seq.join(", ")
        ));
    }
    md.push('\n');
    md
}

/// Q6's figures ([`q6`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q6 {
    /// The skills, in the confusion matrices' order (Q6's manifest).
    pub skills: Vec<String>,
    /// Episodes per task and selector.
    pub episodes: usize,
    /// The scenes' seed (both selectors play the same scenes).
    pub seed: u64,
    /// One entry per held-out task.
    pub tasks: Vec<Q6Task>,
    /// Tasks not tested: a skill of theirs appears in no other task.
    pub not_tested: Vec<Q6NotTested>,
    /// Pooled over the held-out tasks.
    pub pooled: Q6Pooled,
    /// A vision-language model's selections on every task, where one was asked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vlm: Option<Q6Vlm>,
}

/// Q6 with a vision-language model choosing.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q6Vlm {
    /// The server's root URL.
    pub url: String,
    /// The model.
    pub model: String,
    /// Per task.
    pub tasks: Vec<Q6VlmTask>,
    /// Its selections pooled over the tasks.
    pub pooled: Confusion,
}

/// A vision-language model on one task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q6VlmTask {
    /// The task.
    pub task: String,
    /// How it went.
    #[serde(flatten)]
    pub outcome: SelectorOutcome,
}

/// Q6 on one held-out task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q6Task {
    /// The task.
    pub task: String,
    /// Its stages' skills, in order.
    pub stages: Vec<String>,
    /// The tasks whose frames trained the prototype selector.
    pub trained_on: Vec<String>,
    /// Training frames per skill.
    pub examples_per_skill: Vec<usize>,
    /// The training frames' most frequent skill (the floor's answer).
    pub majority_skill: String,
    /// Selections the floor gets right on this task's prototype episodes.
    pub floor_correct: u64,
    /// The prototype selector, trained without this task.
    pub prototype: SelectorOutcome,
    /// The scripted selector on the same scenes.
    pub scripted: SelectorOutcome,
}

/// A task Q6 could not hold out.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q6NotTested {
    /// The task.
    pub task: String,
    /// A skill of it that no other task uses.
    pub missing_skill: String,
}

/// Q6 pooled over the held-out tasks.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q6Pooled {
    /// The prototype selector's selections.
    pub prototype: Confusion,
    /// The scripted selector's.
    pub scripted: Confusion,
    /// Selections the floor gets right.
    pub floor_correct: u64,
}

/// One episode's selections.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SelectionSequence {
    /// Whether the episode succeeded.
    pub success: bool,
    /// The selections, in order.
    pub selections: Vec<Selection>,
}

/// One selection: which skill was chosen for a pair, and which was the true stage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Selection {
    /// The pair.
    pub pair: usize,
    /// The step.
    pub step: usize,
    /// The chosen skill.
    pub chosen: Option<String>,
    /// The true skill.
    #[serde(rename = "true")]
    pub truth: Option<String>,
}

// ---------------------------------------------------------------------------------------------
// The report.

// ---------------------------------------------------------------------------------------------
// Autonomy diagnostics.

/// One diagnostic rollout set: its label, successes and the scene seeds it played.
fn diag_rollouts(
    commands: &mut dyn CommandRunner,
    args: Vec<String>,
    label: &str,
    rows: &mut Vec<DiagnosticRollouts>,
    md: &mut String,
) -> Result<(u64, u64)> {
    let out = commands.run(&args)?;
    let command = format!("nestdex {}", args.join(" "));
    let attempts: Vec<RolloutOutcome> = serde_json::from_value(out.json["attempts"].clone())
        .map_err(|e| Error::Failed(format!("`{command}` did not report its rollouts: {e}")))?;
    let ok = attempts.iter().filter(|a| a.success).count() as u64;
    let n = attempts.len() as u64;
    let ci = nestdex_eval::success_interval(ok, n.max(1), 0.95).ok();
    let mut modes: BTreeMap<&str, usize> = BTreeMap::new();
    for a in attempts.iter().filter(|a| !a.success) {
        let mode = a
            .diagnosis
            .as_ref()
            .and_then(|d| d.failure.as_deref())
            .unwrap_or("undiagnosed");
        *modes.entry(mode).or_insert(0) += 1;
    }
    let modes: Vec<String> = modes.iter().map(|(k, n)| format!("{k} {n}")).collect();
    md.push_str(&format!(
        "| {label} | {} | {} | {} |\n",
        frac(ok, n),
        ci.map_or("n/a".into(), |c| format!(
            "{:.0}–{:.0} %",
            100.0 * c.lower,
            100.0 * c.upper
        )),
        modes.join(", ")
    ));
    rows.push(DiagnosticRollouts {
        what: label.to_string(),
        successes: ok,
        rollouts: n,
        wilson95: ci,
        command,
        attempts,
    });
    Ok((ok, n))
}

/// The autonomy diagnostics' figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Diagnostics {
    /// One entry per task.
    pub tasks: Vec<TaskDiagnostics>,
    /// Wall time (s).
    pub seconds: f64,
    /// Rollouts per measurement.
    pub rollouts_per_row: usize,
}

/// The diagnostics of one task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskDiagnostics {
    /// The task.
    pub task: String,
    /// Each measurement's rollouts.
    pub rollouts: Vec<DiagnosticRollouts>,
    /// Each outer policy's training curves and success against training steps.
    pub curves: Vec<PolicyCurves>,
}

/// One measurement of the diagnostics: a set of rollouts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DiagnosticRollouts {
    /// What was measured.
    pub what: String,
    /// Successful rollouts.
    pub successes: u64,
    /// Rollouts.
    pub rollouts: u64,
    /// The Wilson 95 % interval.
    pub wilson95: Option<SuccessInterval>,
    /// The command that reruns it.
    pub command: String,
    /// Each rollout.
    pub attempts: Vec<RolloutOutcome>,
}

/// One outer policy's curves.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PolicyCurves {
    /// Robot-state shift of the final policy's rollouts against the demonstrations.
    pub state_shift: Vec<StateShift>,
    /// The variant's label.
    pub policy: String,
    /// Training steps of the final policy.
    pub steps: usize,
    /// The step its held-out loss converged at.
    pub converged_at: Option<usize>,
    /// (step, training loss).
    pub train_loss: Vec<(usize, f64)>,
    /// Held-out losses during training.
    pub held_out: Vec<HeldOutLoss>,
    /// Rollout success at each kept step count.
    pub success_by_steps: Vec<SuccessAtSteps>,
    /// The same training with the privileged scene state appended to the policy's state
    /// (`None`: not asked for, or the demonstrations record no scene state).
    pub oracle: Option<OracleRun>,
}

/// The oracle variant of one policy: trained on the same demonstrations with the same
/// command line plus `--scene-state`, rolled out on the rollout scenes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OracleRun {
    /// The training command.
    pub command: String,
    /// Training steps.
    pub steps: usize,
    /// The step its held-out loss converged at.
    pub converged_at: Option<usize>,
    /// Its last held-out loss.
    pub held_out_last: Option<HeldOutLoss>,
    /// Successful rollouts.
    pub successes: u64,
    /// Rollouts.
    pub rollouts: u64,
}

/// Rollout success after some training steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SuccessAtSteps {
    /// Training steps.
    pub steps: usize,
    /// Successful rollouts.
    pub successes: u64,
    /// Rollouts.
    pub rollouts: u64,
}

/// How far one robot-state feature group strays from the demonstrations'.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StateShift {
    /// The feature group.
    pub group: String,
    /// 99th percentile over the demonstrations' steps of the largest |z|.
    pub demonstrations_p99_abs_z: Option<f64>,
    /// The same over the rollouts' steps.
    pub rollouts_p99_abs_z: Option<f64>,
}

/// What the diagnostics read of a `train-outer` stage's record.
#[derive(Clone, Debug, Default, Deserialize)]
struct TrainedRecord {
    #[serde(default)]
    steps: usize,
    #[serde(default)]
    converged_at: Option<usize>,
    #[serde(default)]
    losses: Vec<(usize, f64)>,
    #[serde(default)]
    held_out: Vec<HeldOutLoss>,
}

/// The `output` of a stage record file (default: the file is missing or unreadable).
fn trained_record(stage: &Path) -> TrainedRecord {
    #[derive(Deserialize)]
    struct Stage {
        output: TrainedRecord,
    }
    std::fs::read_to_string(stage)
        .ok()
        .and_then(|t| serde_json::from_str::<Stage>(&t).ok())
        .map(|s| s.output)
        .unwrap_or_default()
}

/// The robot-state feature groups of pair 0, as the outer policy's state lays them out.
const STATE_GROUPS: [&str; 4] = ["arm q", "arm effort", "hand q", "hand effort"];

fn state_group(p: &nestdex_data::PairRecord, g: usize) -> Option<&nestdex_data::Signal> {
    match g {
        0 => p.arm_q.as_ref(),
        1 => p.arm_effort.as_ref(),
        2 => Some(&p.hand_q),
        _ => Some(&p.hand_effort),
    }
}

/// How far the robot states of `rollouts` stray from those of the training demonstrations
/// `demos`: each feature standardised by its mean and spread over the demonstrations (spread
/// floored at 1 % of the feature's largest magnitude, and at 1e-6), then per group of pair 0
/// the 99th percentile over steps of the largest |z| of the group's features, for the
/// demonstrations and for the rollouts. A rollout group far above the demonstrations' is a
/// policy input the training never showed.
fn state_shift(demos: &[Episode], rollouts: &[Episode]) -> Vec<StateShift> {
    let mut out = Vec::new();
    for (g, name) in STATE_GROUPS.iter().enumerate() {
        let cols = demos
            .iter()
            .find_map(|e| e.pairs.first().and_then(|p| state_group(p, g)))
            .map_or(0, |s| s.cols());
        if cols == 0 {
            continue;
        }
        let (mut n, mut sum, mut sq, mut big) =
            (0f64, vec![0f64; cols], vec![0f64; cols], vec![0f64; cols]);
        for s in demos
            .iter()
            .filter_map(|e| e.pairs.first().and_then(|p| state_group(p, g)))
        {
            for t in 0..s.rows() {
                n += 1.0;
                for (j, v) in s.row(t).iter().enumerate().take(cols) {
                    sum[j] += v;
                    sq[j] += v * v;
                    big[j] = big[j].max(v.abs());
                }
            }
        }
        if n == 0.0 {
            continue;
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = (0..cols)
            .map(|j| {
                let var = (sq[j] / n - mean[j] * mean[j]).max(0.0);
                var.sqrt().max(0.01 * big[j]).max(1e-6)
            })
            .collect();
        let p99 = |eps: &[Episode]| -> Option<f64> {
            let mut m: Vec<f64> = eps
                .iter()
                .filter_map(|e| e.pairs.first().and_then(|p| state_group(p, g)))
                .flat_map(|s| {
                    let (mean, std) = (&mean, &std);
                    (0..s.rows()).map(move |t| {
                        s.row(t)
                            .iter()
                            .zip(mean)
                            .zip(std)
                            .map(|((v, m), sd)| ((v - m) / sd).abs())
                            .fold(0.0, f64::max)
                    })
                })
                .collect();
            if m.is_empty() {
                return None;
            }
            m.sort_by(f64::total_cmp);
            Some(m[((m.len() - 1) as f64 * 0.99).round() as usize])
        };
        out.push(StateShift {
            group: name.to_string(),
            demonstrations_p99_abs_z: p99(demos),
            rollouts_p99_abs_z: p99(rollouts),
        });
    }
    out
}

/// The scene seeds of a dataset's successful episodes (the `scene_seed` metadata; a
/// collection recorded before it existed played `platform`'s scene of its index).
fn success_scene_seeds<P: Platform>(dir: &Path, platform: &P) -> Result<Vec<u64>> {
    let (_, eps) = open(dir)?;
    Ok(eps
        .iter()
        .enumerate()
        .filter(|(_, e)| e.success == Some(true))
        .map(|(i, e)| {
            e.metadata
                .get(crate::platforms::META_SCENE_SEED)
                .and_then(|s| s.parse().ok())
                .unwrap_or_else(|| platform.scene_seed(i as u64))
        })
        .collect())
}

/// Why autonomy succeeds or fails: the outer policies on their own training scenes, at their
/// step checkpoints, their loss curves, the rollouts' state shift, and an open-loop replay of
/// the demonstrations on the rollout scenes; the rollouts run as `nestdex rollout` commands
/// through `commands`.
pub fn autonomy_diagnostics<T: Tasks>(
    layout: &Layout,
    a: &DiagnosticsSpec,
    commands: &mut dyn CommandRunner,
    catalog: &T,
) -> Result<Section<Diagnostics>> {
    let t0 = std::time::Instant::now();
    let plan = layout.read_plan()?;
    let n = a.rollouts.max(1);
    let dir = layout.experiment("autonomy");
    if dir.exists() {
        std::fs::remove_dir_all(&dir)
            .map_err(|e| Error::Failed(format!("removing {}: {e}", dir.display())))?;
    }
    let mut md = format!(
        "## Autonomy diagnostics\n\n{n} rollouts per row (rollout scenes: seed + {}, the first {n} of those the pipeline's rollouts played; training scenes: those of the first {n} training demonstrations).\n\n",
        crate::layout::ROLLOUT_SEED_OFFSET
    );
    let mut tasks = Vec::new();
    let s = |v: &str| v.to_string();
    let quiet = |mut v: Vec<String>| {
        v.push(s("--quiet"));
        if let Some(m) = a.max_steps {
            v.extend([s("--max-steps"), m.to_string()]);
        }
        v
    };
    for task in &plan.tasks {
        let mut rows = Vec::new();
        md.push_str(&format!(
            "### {task}\n\n| measurement | successes | Wilson 95 % | failures |\n|---|---:|---|---|\n"
        ));
        let rollout_seed = plan
            .seed
            .wrapping_add(crate::layout::ROLLOUT_SEED_OFFSET)
            .to_string();
        let copilot = layout.collection(task, false);
        let train_seeds = success_scene_seeds(&copilot, &platform_of(catalog, task, plan.seed)?)?;
        let train_seeds: Vec<String> = train_seeds.iter().take(n).map(u64::to_string).collect();
        // Open-loop replay of the training demonstrations on the rollout scenes.
        diag_rollouts(
            commands,
            quiet(vec![
                s("rollout"),
                s("--task"),
                s(task),
                s("--replay"),
                path_str(&copilot),
                s("--episodes"),
                n.to_string(),
                s("--seed"),
                rollout_seed.clone(),
                s("--out"),
                path_str(&dir.join(task).join("replay")),
            ]),
            "open-loop replay of training demonstration i on rollout scene i",
            &mut rows,
            &mut md,
        )?;
        let mut curves = Vec::new();
        let mut shifts: Vec<(&str, Vec<StateShift>)> = Vec::new();
        for v in [Variant::Copilot, Variant::CopilotHvae] {
            let policy = layout.outer(task, v);
            if !policy.join(nestdex_nn::MANIFEST_FILE).exists() {
                continue;
            }
            let hvae: Vec<String> = if v == Variant::CopilotHvae {
                vec![s("--hvae"), path_str(&layout.hvae(task))]
            } else {
                Vec::new()
            };
            let base = |pol: &Path, out: &str| {
                let mut args = vec![
                    s("rollout"),
                    s("--task"),
                    s(task),
                    s("--policy"),
                    path_str(pol),
                    s("--out"),
                    path_str(&dir.join(task).join(v.name()).join(out)),
                ];
                args.extend(hvae.iter().cloned());
                args
            };
            // On the scenes the demonstrations were recorded on.
            let mut args = base(&policy, "training-scenes");
            args.extend([s("--scene-seeds"), train_seeds.join(",")]);
            diag_rollouts(
                commands,
                quiet(args),
                &format!("{} on its training scenes", v.label()),
                &mut rows,
                &mut md,
            )?;
            // Success against training steps: the step checkpoints, then the final policy.
            let mut steps: Vec<(usize, PathBuf)> = std::fs::read_dir(policy.join("steps"))
                .into_iter()
                .flatten()
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let k: usize = e.file_name().to_string_lossy().parse().ok()?;
                    Some((k, e.path()))
                })
                .collect();
            steps.sort();
            let stage = layout
                .root
                .join("stages")
                .join(format!("train-outer-{task}-{}.json", v.name()));
            let out = trained_record(&stage);
            let final_steps = out.steps;
            steps.retain(|(k, _)| *k < final_steps);
            steps.push((final_steps, policy.clone()));
            let mut by_steps = Vec::new();
            for (k, pol) in &steps {
                let mut args = base(pol, &format!("steps-{k}"));
                args.extend([
                    s("--episodes"),
                    n.to_string(),
                    s("--seed"),
                    rollout_seed.clone(),
                ]);
                let (ok, m) = diag_rollouts(
                    commands,
                    quiet(args),
                    &format!("{} after {k} steps, rollout scenes", v.label()),
                    &mut rows,
                    &mut md,
                )?;
                by_steps.push(SuccessAtSteps {
                    steps: *k,
                    successes: ok,
                    rollouts: m,
                });
            }
            // Do the rollouts' robot states stay where the demonstrations' were?
            let demos: Vec<Episode> = open(&copilot)?
                .1
                .into_iter()
                .filter(|e| e.success == Some(true))
                .collect();
            // Perception or control: the same training with the scene's true state given.
            let oracle = if !a.oracle {
                None
            } else if demos
                .iter()
                .any(|e| !e.metadata.contains_key(nestdex_data::META_SCENE_STATE))
            {
                md.push_str(&format!(
                    "| {} with the scene state (oracle) | not run: the demonstrations record no scene state | | |\n",
                    v.label()
                ));
                None
            } else {
                let oracle_dir = dir.join(task).join(v.name()).join("oracle-policy");
                let mut args =
                    crate::pipeline::outer_training_args(&plan, layout, task, v, &oracle_dir);
                if let Some(k) = args.iter().position(|x| x == "--snapshots") {
                    args.drain(k..k + 2);
                }
                args.extend([s("--scene-state"), s("--quiet")]);
                let trained = commands.run(&args)?;
                let rollout_args = {
                    let mut r = base(&oracle_dir, "oracle");
                    r.extend([
                        s("--episodes"),
                        n.to_string(),
                        s("--seed"),
                        rollout_seed.clone(),
                    ]);
                    r
                };
                let (ok, m) = diag_rollouts(
                    commands,
                    quiet(rollout_args),
                    &format!(
                        "{} with the scene state (oracle), rollout scenes",
                        v.label()
                    ),
                    &mut rows,
                    &mut md,
                )?;
                let out: TrainedRecord =
                    serde_json::from_value(trained.json.clone()).unwrap_or_default();
                Some(OracleRun {
                    command: format!("nestdex {}", args.join(" ")),
                    steps: out.steps,
                    converged_at: out.converged_at,
                    held_out_last: out.held_out.last().copied(),
                    successes: ok,
                    rollouts: m,
                })
            };
            let final_dir = dir
                .join(task)
                .join(v.name())
                .join(format!("steps-{final_steps}"));
            let shift = match open(&final_dir) {
                Ok((_, rolled)) => state_shift(&demos, &rolled),
                Err(_) => Vec::new(),
            };
            shifts.push((v.label(), shift.clone()));
            curves.push(PolicyCurves {
                state_shift: shift,
                policy: v.label().to_string(),
                steps: final_steps,
                converged_at: out.converged_at,
                train_loss: out.losses,
                held_out: out.held_out,
                success_by_steps: by_steps,
                oracle,
            });
        }
        md.push_str("\n| policy | steps | final train loss | held-out loss: first → min → last | held-out arm / hand error (last) | held-out hand command error, rad (last) |\n|---|---:|---:|---|---|---:|\n");
        for c in &curves {
            let held = &c.held_out;
            let min = held.iter().map(|h| h.loss).fold(f64::INFINITY, f64::min);
            let train_last = c.train_loss.last().map_or(f64::NAN, |p| p.1);
            md.push_str(&format!(
                "| {} | {}{} | {train_last:.4} | {} | {} | {} |\n",
                c.policy,
                c.steps,
                c.converged_at
                    .map_or(String::new(), |s| format!(" (converged at {s})")),
                match (held.first(), held.last()) {
                    (Some(f), Some(l)) => format!("{:.4} → {min:.4} → {:.4}", f.loss, l.loss),
                    _ => "n/a".into(),
                },
                held.last()
                    .map_or("n/a".into(), |l| format!("{:.4} / {:.4}", l.arm, l.hand)),
                held.last()
                    .map_or("n/a".into(), |l| format!("{:.4}", l.hand_joint))
            ));
        }
        for c in &curves {
            if let Some(o) = &c.oracle {
                md.push_str(&format!(
                    "| {} with the scene state (oracle) | {}{} | | {} | {} | {} |\n",
                    c.policy,
                    o.steps,
                    o.converged_at
                        .map_or(String::new(), |s| format!(" (converged at {s})")),
                    o.held_out_last
                        .map_or("n/a".into(), |l| format!("last {:.4}", l.loss)),
                    o.held_out_last
                        .map_or("n/a".into(), |l| format!("{:.4} / {:.4}", l.arm, l.hand)),
                    o.held_out_last
                        .map_or("n/a".into(), |l| format!("{:.4}", l.hand_joint))
                ));
            }
        }
        if !shifts.is_empty() {
            md.push_str("\nRobot states met in the rollouts (the final policy, rollout scenes) against the training demonstrations: per feature group of pair 0, the 99th percentile over steps of the largest |z| (each feature standardised by the demonstrations' mean and spread).\n\n| policy | group | demonstrations | rollouts |\n|---|---|---:|---:|\n");
            for (label, rows) in &shifts {
                for r in rows {
                    md.push_str(&format!(
                        "| {label} | {} | {} | {} |\n",
                        r.group,
                        fmt_opt(r.demonstrations_p99_abs_z, 2),
                        fmt_opt(r.rollouts_p99_abs_z, 2)
                    ));
                }
            }
        }
        md.push_str("\nLosses are masked L1 in the policy's normalised action units (per column, over valid chunk rows); the held-out set is the plan's held-out copilot demonstrations (their own scenes). The hand command error is the mean absolute error, in radians, of the hand commands the predicted chunks come to (an H-VAE policy's latents decoded) against the recorded commands, the same quantity for both variants. Every curve point is in `result.json`.\n\n");
        tasks.push(TaskDiagnostics {
            task: task.clone(),
            rollouts: rows,
            curves,
        });
    }
    let seconds = t0.elapsed().as_secs_f64();
    md.push_str(&format!("Wall time of the diagnostics: {seconds:.0} s.\n"));
    Section {
        figures: Diagnostics {
            tasks,
            seconds,
            rollouts_per_row: n,
        },
        markdown: md,
    }
    .save(layout, "autonomy")
}

/// An experiment's saved `result.json` and `section.md` (`None` when it has not run).
pub(crate) fn read_section(layout: &Layout, name: &str) -> Result<Option<(Value, String)>> {
    let dir = layout.experiment(name);
    let (j, m) = (dir.join("result.json"), dir.join("section.md"));
    if !j.exists() || !m.exists() {
        return Ok(None);
    }
    let io = |p: &Path, e: std::io::Error| Error::Failed(format!("{}: {e}", p.display()));
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&j).map_err(|e| io(&j, e))?)
        .map_err(|e| Error::Failed(format!("{}: {e}", j.display())))?;
    let md = std::fs::read_to_string(&m).map_err(|e| io(&m, e))?;
    Ok(Some((json, md)))
}

/// Gathers the experiments into DIR/report.md and DIR/results.json.
pub fn report<T: Tasks>(layout: &Layout, tasks: &T) -> Result<Reported> {
    let plan = layout.read_plan()?;
    let mut md = format!(
        "# NestDex pipeline report\n\nRun `{}` ({} mode, seed {}; tasks: {}). {}\n\n",
        layout.root.display(),
        plan.mode,
        plan.seed,
        plan.tasks.join(", "),
        if plan.on_mujoco() {
            MUJOCO_NOTE
        } else {
            SIM_NOTE
        }
    );
    let mut results = serde_json::Map::new();
    results.insert(
        "plan".into(),
        serde_json::to_value(&plan).map_err(|e| Error::Failed(e.to_string()))?,
    );
    // Stage outputs: datasets and training curves.
    let mut stages = serde_json::Map::new();
    let stage_dir = layout.root.join("stages");
    let mut names: Vec<(std::time::SystemTime, PathBuf)> = std::fs::read_dir(&stage_dir)
        .map_err(|e| Error::Failed(format!("{}: {e}", stage_dir.display())))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .map(|e| {
            let t = e
                .metadata()
                .and_then(|m| m.modified())
                .unwrap_or(std::time::UNIX_EPOCH);
            (t, e.path())
        })
        .collect();
    // In the order the stages finished.
    names.sort();
    let names: Vec<PathBuf> = names.into_iter().map(|(_, p)| p).collect();
    md.push_str("## Stages\n\n| stage | wall time (s) | result |\n|---|---:|---|\n");
    for p in &names {
        let text = std::fs::read_to_string(p)
            .map_err(|e| Error::Failed(format!("{}: {e}", p.display())))?;
        let v: Value = serde_json::from_str(&text)
            .map_err(|e| Error::Failed(format!("{}: {e}", p.display())))?;
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        if name == "timing" {
            results.insert("timing".into(), v);
            continue;
        }
        let o = &v["output"];
        let what = if let Some(r) = v["skipped"].as_str() {
            format!("skipped: {r}")
        } else if let Some(f) = o["final_loss"].as_f64() {
            format!(
                "loss {:.4} → {f:.4} over {} steps",
                o["initial_loss"].as_f64().unwrap_or(f64::NAN),
                o["steps"]
            )
        } else if let Some(f) = o["final_recon"].as_f64() {
            format!(
                "reconstruction {:.4} → {f:.4}, KL {:.3}",
                o["initial_recon"].as_f64().unwrap_or(f64::NAN),
                o["final_kl"].as_f64().unwrap_or(f64::NAN)
            )
        } else if o["summary"].is_object() {
            format!(
                "{} of {} episodes successful",
                o["summary"]["successes"], o["summary"]["episodes"]
            )
        } else if let Some(d) = o["demos"].as_u64() {
            format!(
                "{d} demos, mean {:.2} s",
                o["mean_duration_s"].as_f64().unwrap_or(f64::NAN)
            )
        } else {
            "see experiments/".into()
        };
        md.push_str(&format!(
            "| {name} | {:.1} | {what} |\n",
            v["seconds"].as_f64().unwrap_or(0.0)
        ));
        stages.insert(name, v);
    }
    md.push('\n');
    results.insert("stages".into(), Value::Object(stages));
    let s1 = q1(layout, &plan, tasks)?.save(layout, "q1")?;
    md.push_str(&s1.markdown);
    md.push('\n');
    results.insert("q1".into(), value("q1", &s1.figures)?);
    let s23 = q2q3(layout, &plan)?.save(layout, "q2q3")?;
    md.push_str(&s23.markdown);
    md.push('\n');
    results.insert("q2q3".into(), value("q2q3", &s23.figures)?);
    for name in [
        "q1-sweep",
        "autonomy",
        "q4",
        "q4-perturbation",
        "q5",
        "q6",
        "platforms",
    ] {
        match read_section(layout, name)? {
            Some((j, m)) => {
                md.push_str(&m);
                md.push('\n');
                results.insert(name.into(), j);
            }
            None if name == "q1-sweep" => md.push_str("## Q1 over the simulated person\n\nNot run: the plan has no sweep (`nestdex experiment q1-sweep --run DIR` after its stages).\n\n"),
            None if name == "q6" => md.push_str("## Q6: skill selection\n\nNot run: the plan has no Q6 tasks (`nestdex experiment q6 --run DIR` after its stages).\n\n"),
            None if name == "autonomy" => md.push_str("## Autonomy diagnostics\n\nNot run (outside the pipeline's budget): `nestdex experiment autonomy-diagnostics --run DIR`.\n\n"),
            None if name == "platforms" && !plan.on_mujoco() => {}
            None if name == "platforms" => md.push_str("## Q4 and Q5 on both platforms\n\nNot run: `nestdex experiment platforms --run DIR --beside SIM_RUN` (SIM_RUN: the same plan on the embedded simulator; `pipeline --platform mujoco --beside SIM_RUN` runs it).\n\n"),
            None if name == "q4-perturbation" => md.push_str("## Q4 under scene perturbations\n\nNot run (outside the pipeline's budget): `nestdex experiment q4-perturbation --run DIR`.\n\n"),
            None => md.push_str(&format!("## {}\n\nNot run yet (`nestdex experiment {name} --run DIR`).\n\n", name.to_uppercase())),
        }
    }
    results.insert("peak_memory_mib_report".into(), json!(peak_memory_mib()));
    let report = layout.root.join("report.md");
    write_atomic(&report, md.as_bytes())?;
    let results = Value::Object(results);
    let results_path = layout.root.join("results.json");
    write_json(&results_path, &results)?;
    Ok(Reported {
        headline: headline(&results),
        report,
        results: results_path,
    })
}

/// An experiment's figures as one JSON value of the results document.
fn value<F: Serialize>(name: &str, figures: &F) -> Result<Value> {
    serde_json::to_value(figures)
        .map_err(|e| Error::Failed(format!("{name}: serialising the result: {e}")))
}

/// The report written ([`report`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reported {
    /// `report.md`.
    pub report: PathBuf,
    /// `results.json`: the plan, every stage's output, and each experiment's figures.
    pub results: PathBuf,
    /// Collection, autonomy and Q4 at a glance.
    #[serde(skip)]
    pub headline: String,
}

impl fmt::Display for Reported {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}wrote {} and {}",
            self.headline,
            self.report.display(),
            self.results.display()
        )
    }
}

/// The pipeline's summary lines: collection, autonomy and Q4 at a glance (simulator numbers).
fn headline(r: &Value) -> String {
    let mut out = String::new();
    let count = |v: &Value| format!("{}/{}", v["successes"], v["trials"]);
    for t in r["q1"]["tasks"].as_array().into_iter().flatten() {
        out.push_str(&format!(
            "{}: collection copilot {} (time per success {} s), baseline {}",
            t["task"].as_str().unwrap_or("?"),
            count(&t["copilot"]),
            fmt_opt(t["copilot"]["time_per_success_s"].as_f64(), 1),
            count(&t["baseline"]),
        ));
        let rows = r["q2q3"]["tasks"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|q| q["task"] == t["task"]);
        if let Some(rows) = rows {
            let cells: Vec<String> = rows["rows"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|row| match row["rollouts"].as_u64() {
                    Some(n) => format!(
                        "{} {}/{n}",
                        row["policy"].as_str().unwrap_or("?"),
                        row["successes"]
                    ),
                    None => format!("{} N/A", row["policy"].as_str().unwrap_or("?")),
                })
                .collect();
            out.push_str(&format!("; autonomy: {}", cells.join(", ")));
        }
        out.push('\n');
    }
    let c = &r["q4"]["comparison"];
    if c.is_object() {
        let cells: Vec<String> = Condition::ALL
            .iter()
            .filter(|k| c["conditions"][k.key()].is_object())
            .map(|k| {
                let x = &c["conditions"][k.key()];
                format!("{} {}/{}", k.label(), x["successes"], x["trials"])
            })
            .collect();
        out.push_str(&format!(
            "Q4: {}; no-ensemble / temporal P95 jerk at 0.21 s: {}\n",
            cells.join(", "),
            fmt_opt(
                c["first_vs_temporal_jerk"][1]["executed"]["median_ratio"].as_f64(),
                2
            )
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_horizon_table_reports_each_horizons_medians_and_their_ratio() {
        use super::*;
        let trial = |success: bool, jerk: f64| Trial {
            success,
            jerk_executed: vec![Some(jerk / 2.0), Some(jerk), Some(jerk * 2.0)],
            jerk_raw: vec![Some(jerk); 3],
            closing_s: Some(1.0),
            effort: Some(0.5),
            effort_curve: vec![],
        };
        let at = |h_in: usize, temporal: [f64; 3], first: [f64; 3], ok: bool| HorizonComparison {
            h_in,
            comparison: online::compare(&[
                (
                    Condition::Temporal,
                    temporal.map(|j| trial(true, j)).to_vec(),
                ),
                (Condition::First, first.map(|j| trial(ok, j)).to_vec()),
            ]),
        };
        let rows = [
            at(30, [10.0, 12.0, 14.0], [24.0, 30.0, 36.0], true),
            at(10, [20.0, 21.0, 22.0], [20.0, 21.0, 22.0], false),
        ];
        let md = q4_horizon_markdown(&rows);
        // Medians 12 and 30: ratio 2.5; three against three fully separated: exact p = 0.1.
        assert!(
            md.contains(
                "| 30 | 3/3 (100 %) | 3/3 (100 %) | not run | 12.0 | 30.0 | 2.50 | 0.1000 |"
            ),
            "{md}"
        );
        assert!(
            md.contains("| 10 | 3/3 (100 %) | 0/3 (0 %) | not run | 21.0 | 21.0 | 1.00 | 1.0000 |"),
            "{md}"
        );
        // One horizon alone makes no table.
        assert!(q4_horizon_markdown(&rows[..1]).is_empty());
    }

    use super::*;
    use nestdex_data::Signal;

    /// A 10 s trial at 100 Hz whose 20 commands follow open + (t / 3)³ (full closure at 3 s,
    /// where the execution index reaches 299), pre-limit commands twice as far, and a constant
    /// effort of 0.3 on every joint.
    fn cubic_trial(success: bool) -> Episode {
        let rate = 100.0;
        let n = 1000;
        let time: Vec<f64> = (0..n).map(|i| i as f64 / rate).collect();
        let cmd = Signal::from_fn(n, 20, |t, j| 0.1 * j as f64 + (time[t] / 3.0).powi(3));
        let raw = Signal::from_fn(n, 20, |t, j| 0.1 * j as f64 + 2.0 * (time[t] / 3.0).powi(3));
        let effort = Signal::from_fn(n, 20, |_, _| 0.3);
        let mut ep = Episode::skill_demo(time, cmd.clone(), effort);
        let p = &mut ep.pairs[0];
        p.hand_command = Some(cmd);
        p.hand_command_raw = Some(raw);
        p.exec = Some((0..n as i64).map(|t| t.min(299)).collect());
        ep.success = Some(success);
        ep
    }

    /// An episode of `n` steps whose arm effort is `effort(t)` on every joint and whose other
    /// state features follow t.
    fn state_episode(n: usize, effort: impl Fn(usize) -> f64) -> Episode {
        let time: Vec<f64> = (0..n).map(|i| i as f64 / 100.0).collect();
        let mut ep = Episode::skill_demo(
            time,
            Signal::from_fn(n, 3, |t, _| t as f64 * 1e-3),
            Signal::from_fn(n, 3, |t, _| (t % 7) as f64 * 0.1),
        );
        let p = &mut ep.pairs[0];
        p.arm_q = Some(Signal::from_fn(n, 2, |t, j| (t + j) as f64 * 1e-3));
        p.arm_effort = Some(Signal::from_fn(n, 2, |t, _| effort(t)));
        ep
    }

    #[test]
    fn state_shift_finds_the_feature_the_rollouts_drive_out_of_range() {
        // Demonstrations: arm effort alternating ±0.1 (mean 0, spread 0.1). Rollouts: the same
        // states but an arm effort of 3 — z = 30 — on the last 10 % of their steps.
        let demos = vec![
            state_episode(200, |t| if t % 2 == 0 { 0.1 } else { -0.1 }),
            state_episode(100, |t| if t % 2 == 0 { 0.1 } else { -0.1 }),
        ];
        let rolled = vec![state_episode(100, |t| if t >= 90 { 3.0 } else { 0.1 })];
        let shift = state_shift(&demos, &rolled);
        assert_eq!(shift.len(), 4);
        let get = |g: &str| shift.iter().find(|r| r.group == g).unwrap();
        let z = |v: Option<f64>| v.unwrap();
        assert!((z(get("arm effort").demonstrations_p99_abs_z) - 1.0).abs() < 1e-9);
        assert!((z(get("arm effort").rollouts_p99_abs_z) - 30.0).abs() < 1e-9);
        // The hand states of the rollouts are those of the demonstrations' first 100 steps.
        let hand = get("hand q");
        assert!(z(hand.rollouts_p99_abs_z) <= z(hand.demonstrations_p99_abs_z));
    }

    /// Words that introduce a cause; none may appear in a section's prose unless a diagnostic
    /// measured in the same run backs it.
    const CAUSE_WORDS: [&str; 8] = [
        "because",
        "due to",
        "since",
        "forgive",
        "vary little",
        "filter away",
        "budget limit",
        "as a result",
    ];

    fn assert_neutral(text: &str) {
        let lower = text.to_lowercase();
        for w in CAUSE_WORDS {
            assert!(!lower.contains(w), "cause wording '{w}' in: {text}");
        }
    }

    #[test]
    fn q1_and_q4_prose_states_outcomes_only_whichever_way_they_go() {
        let rate = |r: f64| SuccessSummary {
            rate: r,
            ..summarize(
                &[Attempt {
                    success: true,
                    duration_s: 1.0,
                }],
                0.0,
            )
            .unwrap()
        };
        let row = |task: &str, copilot: f64, baseline: f64| Q1Task {
            task: task.into(),
            copilot: rate(copilot),
            baseline: rate(baseline),
            skill_demo_time_s: 0.0,
            skill_demos: 0,
            fisher_p: None,
        };
        // Opposite outcomes: the baseline behind, then level.
        let behind = q1_notes(&[row("bottle-grasp", 1.0, 0.4)], &OperatorModel::default());
        assert!(
            behind.contains("less often than the copilot on bottle-grasp"),
            "{behind}"
        );
        assert!(!behind.contains("as often as"), "{behind}");
        let level = q1_notes(&[row("bottle-grasp", 1.0, 1.0)], &OperatorModel::default());
        assert!(
            level.contains("as often as the copilot or more on bottle-grasp"),
            "{level}"
        );
        assert!(!level.contains("less often"), "{level}");
        let cmp = |p: f64, jerk_p: f64| {
            let contrast = |p: f64, r: f64| online::Contrast {
                mann_whitney_p: Some(p),
                median_ratio: Some(r),
            };
            let window = |w: f64, p: f64, r: f64| online::WindowContrast {
                window_s: w,
                executed: contrast(p, r),
                raw: contrast(p, r),
            };
            Comparison {
                conditions: Default::default(),
                fisher_p: online::FisherP {
                    replay_vs_temporal: Some(p),
                    ..Default::default()
                },
                first_vs_temporal_jerk: Some(vec![
                    window(0.11, jerk_p, 1.6),
                    window(0.31, 0.4, 1.1),
                ]),
                first_vs_temporal_closing: None,
                first_vs_temporal_effort_successful: None,
            }
        };
        let shown = q4_verdict(&cmp(0.01, 0.001));
        assert!(
            shown.contains("significantly more often than replay (p = 0.0100)"),
            "{shown}"
        );
        assert!(shown.contains("at the 0.11 s window(s) only"), "{shown}");
        let not_shown = q4_verdict(&cmp(0.6, 0.3));
        assert!(
            not_shown.contains("not reproduced (p = 0.6000)"),
            "{not_shown}"
        );
        assert!(
            not_shown.contains("does not measurably smooth"),
            "{not_shown}"
        );
        for text in [behind, level, shown, not_shown] {
            assert_neutral(&text);
        }
    }

    #[test]
    fn q6_prose_states_the_counts_whichever_way_the_selector_does() {
        let outcome = |chosen: usize, successes: u64| {
            let mut confusion = Confusion::new(2);
            // Three-stage truths: grasp, pinch, grasp.
            for truth in [0, 1, 0] {
                confusion.add(truth, chosen);
            }
            SelectorOutcome {
                episodes: 1,
                successes,
                correct: confusion.correct(),
                selections: confusion.total(),
                after_wrong: 0,
                failures: BTreeMap::new(),
                confusion,
                sequences: vec![SelectionSequence {
                    success: successes > 0,
                    selections: vec![Selection {
                        pair: 0,
                        step: 0,
                        chosen: Some(["grasp", "pinch"][chosen].into()),
                        truth: Some("grasp".into()),
                    }],
                }],
            }
        };
        let q6 = |chosen: usize| {
            let prototype = outcome(chosen, u64::from(chosen == 0));
            let mut pooled = Q6Pooled {
                prototype: Confusion::new(2),
                scripted: Confusion::new(2),
                floor_correct: 2,
            };
            pooled.prototype.merge(&prototype.confusion);
            Q6 {
                skills: vec!["grasp".into(), "pinch".into()],
                episodes: 1,
                seed: 6000,
                tasks: vec![Q6Task {
                    task: "three-stage".into(),
                    stages: vec!["grasp".into(), "pinch".into(), "grasp".into()],
                    trained_on: vec!["two-stage".into()],
                    examples_per_skill: vec![3, 1],
                    majority_skill: "grasp".into(),
                    floor_correct: 2,
                    prototype,
                    scripted: outcome(0, 1),
                }],
                not_tested: vec![],
                pooled,
                vlm: None,
            }
        };
        // Always grasp: right on the two grasp stages; always pinch: right on the pinch only.
        let grasp = q6_markdown(&q6(0));
        assert!(grasp.contains("| three-stage | grasp → pinch → grasp | two-stage | 2/3 (67 %) | 2/3 (67 %) (grasp) |"), "{grasp}");
        assert!(
            grasp.contains("| grasp | 2 | 0 |\n| pinch | 1 | 0 |"),
            "{grasp}"
        );
        let pinch = q6_markdown(&q6(1));
        assert!(
            pinch.contains("| 1/3 (33 %) | 2/3 (67 %) (grasp) |"),
            "{pinch}"
        );
        assert!(
            pinch.contains("| grasp | 0 | 2 |\n| pinch | 0 | 1 |"),
            "{pinch}"
        );
        assert!(
            pinch.contains("Reuse (three-stage, grasp → pinch → grasp)"),
            "{pinch}"
        );
        for text in [grasp, pinch] {
            assert_neutral(&text);
        }
    }

    #[test]
    fn a_cubic_closing_has_its_known_jerk_duration_and_effort() {
        let t = measure_trial(&cubic_trial(true), 100.0, 299).unwrap();
        // q = (t/3)³ has jerk 6/27 everywhere; the order-3 Savitzky–Golay filter is exact on a
        // cubic, edges included.
        for w in 0..3 {
            let j = t.jerk_executed[w].unwrap();
            assert!((j - 6.0 / 27.0).abs() < 1e-6, "window {w}: {j}");
            let r = t.jerk_raw[w].unwrap();
            assert!((r - 12.0 / 27.0).abs() < 1e-6, "window {w}: {r}");
        }
        // λ = (t / 2.99)³ (closure at step 299): 5 % at t = 2.99·0.05^⅓ → sample 111,
        // 95 % at 2.99·0.95^⅓ → sample 294.
        let start = (299.0 * 0.05f64.cbrt()).ceil();
        let end = (299.0 * 0.95f64.cbrt()).ceil();
        let want = (end - start) / 100.0;
        assert!(
            (t.closing_s.unwrap() - want).abs() < 1e-9,
            "{:?} vs {want}",
            t.closing_s
        );
        assert!((t.effort.unwrap() - 0.3).abs() < 1e-12);
        // The curve spans −1 … 6 s around closure.
        let (t0, t1) = (t.effort_curve[0].0, t.effort_curve.last().unwrap().0);
        assert!(
            (t0 + 1.0).abs() < 1e-9 && (t1 - 6.0).abs() < 1e-9,
            "{t0} {t1}"
        );
    }

    #[test]
    fn a_trial_that_never_closes_has_no_closing_measures() {
        let mut ep = cubic_trial(false);
        ep.pairs[0].exec = Some(vec![10; 1000]);
        let t = measure_trial(&ep, 100.0, 299).unwrap();
        assert!(t.jerk_executed.iter().all(Option::is_none));
        assert_eq!((t.closing_s, t.effort), (None, None));
        assert!(t.effort_curve.is_empty());
        ep.pairs[0].exec = None;
        let e = measure_trial(&ep, 100.0, 299).unwrap_err();
        assert!(e.to_string().contains("execution index"), "{e}");
    }

    #[test]
    fn the_noise_floor_is_the_mean_and_largest_pairwise_distance() {
        let posts = vec![vec![0.0, 0.0], vec![3.0, 4.0], vec![0.0, 0.0]];
        let (mean, max) = spread(&posts).unwrap();
        assert!((mean - 10.0 / 3.0).abs() < 1e-12 && (max - 5.0).abs() < 1e-12);
        assert_eq!(spread(&posts[..1]), None);
    }

    #[test]
    fn replay_rows_take_the_first_visit_of_each_index() {
        let n = 8;
        let cmd = Signal::from_fn(n, 2, |t, j| (10 * t + j) as f64);
        let mut ep = Episode::skill_demo(
            (0..n).map(|i| i as f64 / 100.0).collect(),
            cmd.clone(),
            Signal::zeros(n, 2),
        );
        ep.pairs[0].hand_command = Some(cmd);
        ep.pairs[0].exec = Some(vec![0, 0, 1, 2, 1, 2, 3, 3]);
        let rows = replay_rows(&ep, 3).unwrap();
        let firsts: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        assert_eq!(firsts, vec![0.0, 20.0, 30.0, 60.0]);
        assert_eq!(rows[3][1], 61.0);
        assert!(replay_rows(&ep, 5).is_err());
    }

    #[test]
    fn a_selector_that_always_answers_skill_0_fills_column_0_by_true_stage() {
        // The three-stage order (grasp, pinch, grasp) on one pair, two episodes of four
        // selections (the fourth after the order ran out: its truth is the last stage).
        let order = [SkillId(0), SkillId(1), SkillId(0)];
        let mut c = Confusion::new(2);
        for _ in 0..2 {
            let sel = [(0, 1, 0), (0, 900, 0), (0, 1800, 0), (0, 2700, 0)];
            for (_, _, chosen, truth) in judge_selections(&sel, &order) {
                assert!(c.add(truth, chosen));
            }
        }
        assert_eq!(c.counts, vec![vec![6, 0], vec![2, 0]]);
        assert_eq!((c.correct(), c.total()), (6, 8));
        // The floor: always grasp is right 6 times, always pinch twice.
        assert_eq!((c.correct_if_always(0), c.correct_if_always(1)), (6, 2));
        assert!(!c.add(2, 0) && !c.add(0, 2));
        let mut pooled = Confusion::new(2);
        pooled.merge(&c);
        pooled.merge(&c);
        assert_eq!(pooled.counts, vec![vec![12, 0], vec![4, 0]]);
        assert_eq!(serde_json::to_value(&c).unwrap(), json!([[6, 0], [2, 0]]));
    }

    #[test]
    fn selections_are_judged_against_each_pairs_stage_order() {
        let mut ep = cubic_trial(true);
        let sel = |step, pair, skill: usize| nestdex_data::Event {
            step,
            pair: Some(pair),
            kind: nestdex_data::EventKind::Reselect,
            value: skill as f64,
        };
        // Pair 0: grasp, then pinch (right), then pinch again; pair 1: pinch first (wrong).
        ep.events = vec![sel(1, 0, 0), sel(2, 1, 1), sel(50, 0, 1), sel(90, 0, 1)];
        let order = [SkillId(0), SkillId(1)];
        let judged = judge_selections(&selections(&ep), &order);
        let truths: Vec<(usize, usize)> = judged.iter().map(|j| (j.2, j.3)).collect();
        assert_eq!(truths, vec![(0, 0), (1, 0), (1, 1), (1, 1)]);
    }
}
