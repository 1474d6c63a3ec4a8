//! The pipeline over several seeds (`nestdex pipeline --seeds N`): the plan run for seeds S,
//! S + 1, …, S + N − 1, each in its own run directory `OUT/seed-S/`, then every headline number
//! of the reports as its value per seed, median and range ([`aggregate`]), with Fisher's exact
//! and Mann–Whitney tests on the trials pooled over the seeds where the paper pools trials
//! (success counts of one method against another; Q4's closing-phase jerk).
//!
//! The summary is written to `OUT/seeds.md` and `OUT/seeds.json`.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use nestdex_eval::{SuccessSummary, fisher_exact, mann_whitney_u, median};
use serde::{Deserialize, Serialize};

use crate::layout::{write_atomic, write_json};
use crate::pipeline::{PipelineRun, PipelineSpec};
use crate::{CommandRunner, Error, Result, usage};

/// Largest `--seeds` (each seed is a whole pipeline run).
pub const MAX_SEEDS: usize = 100;

/// One headline number over the seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Headline {
    /// What it is (`q2q3 bottle-grasp copilot-hvae success rate`).
    pub name: String,
    /// Its value in each seed's run (`None`: that run did not measure it).
    pub per_seed: Vec<Option<f64>>,
    /// The median over the seeds that measured it.
    pub median: Option<f64>,
    /// The smallest value.
    pub min: Option<f64>,
    /// The largest value.
    pub max: Option<f64>,
}

impl Headline {
    fn of(name: String, per_seed: Vec<Option<f64>>) -> Headline {
        let v: Vec<f64> = per_seed.iter().flatten().copied().collect();
        Headline {
            name,
            median: median(&v).ok(),
            min: v.iter().copied().reduce(f64::min),
            max: v.iter().copied().reduce(f64::max),
            per_seed,
        }
    }
}

/// Two success counts pooled over the seeds, compared.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PooledSuccess {
    /// What is compared (`q1 bottle-grasp: copilot vs baseline`).
    pub name: String,
    /// Successes and trials of the first.
    pub a: (u64, u64),
    /// Successes and trials of the second.
    pub b: (u64, u64),
    /// Fisher's exact p (two-sided).
    pub fisher_p: Option<f64>,
}

/// Q4's no-ensemble against temporal-ensemble closing-phase P95 jerk (executed, 0.21 s
/// window), every trial of every seed pooled.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PooledJerk {
    /// Trials with a jerk value, no ensemble and temporal ensemble.
    pub trials: (usize, usize),
    /// Median over the median.
    pub median_ratio: Option<f64>,
    /// Two-sided Mann–Whitney U p.
    pub mann_whitney_p: Option<f64>,
}

/// The headline numbers of several seeds' runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedSummary {
    /// The seeds, in run order.
    pub seeds: Vec<u64>,
    /// Each headline number.
    pub numbers: Vec<Headline>,
    /// Success counts compared on the pooled trials.
    pub pooled: Vec<PooledSuccess>,
    /// Q4's jerk contrast on the pooled trials (when Q4 ran with both conditions).
    pub pooled_jerk: Option<PooledJerk>,
}

// Typed views of the parts of `results.json` the summary reads.

#[derive(Deserialize)]
struct Results {
    plan: PlanView,
    #[serde(default)]
    q1: Option<Q1View>,
    #[serde(default)]
    q2q3: Option<Q2Q3View>,
    #[serde(default)]
    q4: Option<Q4View>,
}

#[derive(Deserialize)]
struct PlanView {
    seed: u64,
}

#[derive(Deserialize)]
struct Q1View {
    tasks: Vec<Q1TaskView>,
}

#[derive(Deserialize)]
struct Q1TaskView {
    task: String,
    copilot: SuccessSummary,
    baseline: SuccessSummary,
}

#[derive(Deserialize)]
struct Q2Q3View {
    tasks: Vec<Q2Q3TaskView>,
}

#[derive(Deserialize)]
struct Q2Q3TaskView {
    task: String,
    rows: Vec<PolicyView>,
}

#[derive(Deserialize)]
struct PolicyView {
    policy: String,
    successes: Option<u64>,
    rollouts: Option<u64>,
}

#[derive(Deserialize)]
struct Q4View {
    trials: BTreeMap<String, Vec<TrialView>>,
}

#[derive(Deserialize)]
struct TrialView {
    success: bool,
    jerk_executed: Vec<Option<f64>>,
}

/// Reads `dir/results.json`.
fn read_results(dir: &Path) -> Result<Results> {
    let path = dir.join("results.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::Failed(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Error::Failed(format!("{}: {e}", path.display())))
}

/// Collects values by name in first-seen order, one slot per run.
struct Table {
    runs: usize,
    names: Vec<String>,
    values: BTreeMap<String, Vec<Option<f64>>>,
}

impl Table {
    fn put(&mut self, name: String, run: usize, value: Option<f64>) {
        if !self.values.contains_key(&name) {
            self.names.push(name.clone());
        }
        self.values
            .entry(name)
            .or_insert_with(|| vec![None; self.runs])[run] = value;
    }
}

/// median(a) / median(b) (`None` when either is empty or the denominator is not positive).
fn median_ratio(a: &[f64], b: &[f64]) -> Option<f64> {
    match (median(a), median(b)) {
        (Ok(x), Ok(y)) if y > 0.0 => Some(x / y),
        _ => None,
    }
}

/// Adds successes and trials to the pooled count `name`.
fn pool(counts: &mut BTreeMap<String, [(u64, u64); 2]>, name: String, side: usize, s: u64, n: u64) {
    let c = counts.entry(name).or_default();
    c[side].0 += s;
    c[side].1 += n;
}

/// The headline numbers of the runs in `dirs` (each a pipeline run directory with its
/// `results.json`), and the pooled comparisons.
pub fn aggregate(dirs: &[PathBuf]) -> Result<SeedSummary> {
    let results: Vec<Results> = dirs
        .iter()
        .map(|d| read_results(d))
        .collect::<Result<_>>()?;
    let mut t = Table {
        runs: results.len(),
        names: Vec::new(),
        values: BTreeMap::new(),
    };
    let mut counts: BTreeMap<String, [(u64, u64); 2]> = BTreeMap::new();
    let (mut first_jerk, mut temporal_jerk) = (Vec::new(), Vec::new());
    for (i, r) in results.iter().enumerate() {
        for q in r.q1.iter().flat_map(|q| &q.tasks) {
            let task = &q.task;
            for (who, s) in [("copilot", &q.copilot), ("baseline", &q.baseline)] {
                t.put(format!("q1 {task} {who} success rate"), i, Some(s.rate));
                t.put(
                    format!("q1 {task} {who} time per success (s)"),
                    i,
                    s.time_per_success_s,
                );
            }
            let name = format!("q1 {task}: copilot vs baseline");
            pool(
                &mut counts,
                name.clone(),
                0,
                q.copilot.successes,
                q.copilot.trials,
            );
            pool(
                &mut counts,
                name,
                1,
                q.baseline.successes,
                q.baseline.trials,
            );
        }
        for q in r.q2q3.iter().flat_map(|q| &q.tasks) {
            let task = &q.task;
            for p in &q.rows {
                let rate = match (p.successes, p.rollouts) {
                    (Some(s), Some(n)) if n > 0 => Some(s as f64 / n as f64),
                    _ => None,
                };
                t.put(format!("q2q3 {task} {} success rate", p.policy), i, rate);
            }
            let get = |label: &str| {
                q.rows
                    .iter()
                    .find(|p| p.policy == label)
                    .and_then(|p| Some((p.successes?, p.rollouts?)))
            };
            use crate::layout::Variant;
            if let (Some(a), Some(b)) = (
                get(Variant::CopilotHvae.label()),
                get(Variant::Copilot.label()),
            ) {
                let name = format!("q2q3 {task}: copilot with vs without the H-VAE");
                pool(&mut counts, name.clone(), 0, a.0, a.1);
                pool(&mut counts, name, 1, b.0, b.1);
            }
        }
        if let Some(q4) = &r.q4 {
            for (cond, trials) in &q4.trials {
                let ok = trials.iter().filter(|x| x.success).count() as u64;
                let n = trials.len() as u64;
                t.put(
                    format!("q4 {cond} success rate"),
                    i,
                    (n > 0).then(|| ok as f64 / n as f64),
                );
            }
            let jerk = |cond: &str| -> Vec<f64> {
                q4.trials
                    .get(cond)
                    .into_iter()
                    .flatten()
                    .filter_map(|x| x.jerk_executed.get(1).copied().flatten())
                    .collect()
            };
            let (f, tm) = (jerk("first"), jerk("temporal"));
            let ratio = median_ratio(&f, &tm);
            t.put(
                "q4 no-ensemble / temporal P95 jerk (executed, 0.21 s), median ratio".into(),
                i,
                ratio,
            );
            first_jerk.extend(f);
            temporal_jerk.extend(tm);
            let count = |cond: &str| {
                let v = q4.trials.get(cond)?;
                Some((
                    v.iter().filter(|x| x.success).count() as u64,
                    v.len() as u64,
                ))
            };
            if let (Some(a), Some(b)) = (count("temporal"), count("replay")) {
                let name = "q4: temporal ensemble vs replay".to_string();
                pool(&mut counts, name.clone(), 0, a.0, a.1);
                pool(&mut counts, name, 1, b.0, b.1);
            }
        }
    }
    let numbers = t
        .names
        .iter()
        .map(|n| Headline::of(n.clone(), t.values[n].clone()))
        .collect();
    let pooled = counts
        .into_iter()
        .map(|(name, [a, b])| PooledSuccess {
            fisher_p: fisher_exact(a.0, a.1, b.0, b.1).ok(),
            name,
            a,
            b,
        })
        .collect();
    let pooled_jerk = (!first_jerk.is_empty() && !temporal_jerk.is_empty()).then(|| PooledJerk {
        trials: (first_jerk.len(), temporal_jerk.len()),
        median_ratio: median_ratio(&first_jerk, &temporal_jerk),
        mann_whitney_p: mann_whitney_u(&first_jerk, &temporal_jerk)
            .ok()
            .map(|r| r.p),
    });
    Ok(SeedSummary {
        seeds: results.iter().map(|r| r.plan.seed).collect(),
        numbers,
        pooled,
        pooled_jerk,
    })
}

fn num(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |v| format!("{v:.3}"))
}

impl SeedSummary {
    /// The summary as a markdown section.
    pub fn markdown(&self) -> String {
        let seeds: Vec<String> = self.seeds.iter().map(|s| format!("seed {s}")).collect();
        let mut md = format!(
            "# NestDex pipeline over {} seeds\n\nEach headline number of the {} runs (`seed-S/report.md`), its median and range over the seeds that measured it.\n\n| number | {} | median | range |\n|---|{}---:|---|\n",
            self.seeds.len(),
            self.seeds.len(),
            seeds.join(" | "),
            "---:|".repeat(self.seeds.len())
        );
        for h in &self.numbers {
            let cells: Vec<String> = h.per_seed.iter().map(|v| num(*v)).collect();
            md.push_str(&format!(
                "| {} | {} | {} | {} – {} |\n",
                h.name,
                cells.join(" | "),
                num(h.median),
                num(h.min),
                num(h.max)
            ));
        }
        if !self.pooled.is_empty() {
            md.push_str("\nSuccess counts pooled over the seeds, Fisher's exact test (two-sided):\n\n| comparison | first | second | p |\n|---|---:|---:|---:|\n");
            for p in &self.pooled {
                md.push_str(&format!(
                    "| {} | {}/{} | {}/{} | {} |\n",
                    p.name,
                    p.a.0,
                    p.a.1,
                    p.b.0,
                    p.b.1,
                    p.fisher_p.map_or("n/a".into(), |p| format!("{p:.4}"))
                ));
            }
        }
        if let Some(j) = &self.pooled_jerk {
            md.push_str(&format!(
                "\nQ4, every trial of every seed pooled: no-ensemble / temporal-ensemble P95 jerk (executed commands, 0.21 s window) median ratio {} over {} and {} trials, Mann–Whitney p {}.\n",
                num(j.median_ratio),
                j.trials.0,
                j.trials.1,
                j.mann_whitney_p.map_or("n/a".into(), |p| format!("{p:.4}"))
            ));
        }
        md
    }
}

/// The pipeline over several seeds ([`run`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedsRun {
    /// Each seed's run.
    pub runs: Vec<PipelineRun>,
    /// Their headline numbers.
    pub summary: SeedSummary,
    /// `seeds.md`.
    pub markdown: PathBuf,
    /// `seeds.json`.
    pub json: PathBuf,
}

impl fmt::Display for SeedsRun {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for r in &self.runs {
            writeln!(
                f,
                "seed {}: {} stages in {:.0} s, report {}",
                r.plan.seed,
                r.stages_run,
                r.total_s,
                r.report.report.display()
            )?;
        }
        write!(
            f,
            "{}\nwrote {} and {}",
            self.summary.markdown(),
            self.markdown.display(),
            self.json.display()
        )
    }
}

/// Runs the pipeline `a` asks for once per seed `a.seed`, `a.seed + 1`, … (`seeds` of them),
/// each into `a.out/seed-S/` (resumed like a single run), then writes the summary.
pub fn run<T: nestdex_copilot::Tasks>(
    a: &PipelineSpec,
    seeds: usize,
    tasks: &T,
    commands: &mut dyn CommandRunner,
) -> Result<SeedsRun> {
    if seeds == 0 || seeds > MAX_SEEDS {
        return usage(format!("--seeds {seeds}: between 1 and {MAX_SEEDS}"));
    }
    let mut runs = Vec::new();
    let mut dirs = Vec::new();
    for k in 0..seeds as u64 {
        let seed = a.seed.wrapping_add(k);
        let dir = a.out.join(format!("seed-{seed}"));
        commands.note(&format!(
            "== seed {seed} ({} of {seeds}): {}",
            k + 1,
            dir.display()
        ));
        let spec = PipelineSpec {
            out: dir.clone(),
            seed,
            beside: a.beside.as_ref().map(|b| b.join(format!("seed-{seed}"))),
            ..a.clone()
        };
        runs.push(crate::pipeline::run(&spec, tasks, commands)?);
        dirs.push(dir);
    }
    let summary = aggregate(&dirs)?;
    let markdown = a.out.join("seeds.md");
    let json = a.out.join("seeds.json");
    write_atomic(&markdown, summary.markdown().as_bytes())?;
    write_json(
        &json,
        &serde_json::to_value(&summary).map_err(|e| Error::Failed(e.to_string()))?,
    )?;
    Ok(SeedsRun {
        runs,
        summary,
        markdown,
        json,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn run_dir(name: &str, results: serde_json::Value) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("nestdex-seeds-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("results.json"), results.to_string()).unwrap();
        dir
    }

    fn summary(trials: u64, successes: u64, per_success: Option<f64>) -> serde_json::Value {
        json!({ "trials": trials, "successes": successes, "rate": successes as f64 / trials as f64,
                "total_time_s": 100.0, "time_per_success_s": per_success })
    }

    fn trials(jerks: &[f64], ok: usize) -> serde_json::Value {
        let v: Vec<_> = jerks
            .iter()
            .enumerate()
            .map(|(i, j)| json!({ "success": i < ok, "jerk_executed": [null, j, null] }))
            .collect();
        json!(v)
    }

    fn results(seed: u64, hvae: u64, plain: u64, q4: serde_json::Value) -> serde_json::Value {
        json!({
            "plan": { "seed": seed },
            "q1": { "tasks": [{ "task": "bottle-grasp",
                "copilot": summary(20, 20, Some(11.0 + seed as f64)),
                "baseline": summary(20, 15 + seed, None) }] },
            "q2q3": { "tasks": [{ "task": "bottle-grasp", "rows": [
                { "policy": "Copilot, w/o H-VAE", "successes": plain, "rollouts": 20 },
                { "policy": "Copilot, w/ H-VAE", "successes": hvae, "rollouts": 20 },
                { "policy": "Baseline, w/o H-VAE", "successes": null, "rollouts": null } ] }] },
            "q4": q4,
        })
    }

    #[test]
    fn headlines_are_per_seed_medians_and_pooled_tests_count_every_trial() {
        // Two seeds with opposite H-VAE outcomes.
        let a = run_dir(
            "a",
            results(
                0,
                20,
                9,
                json!({ "trials": { "temporal": trials(&[10.0, 20.0], 2),
                                    "first": trials(&[30.0, 40.0], 1),
                                    "replay": trials(&[50.0], 0) } }),
            ),
        );
        let b = run_dir(
            "b",
            results(
                1,
                10,
                12,
                json!({ "trials": { "temporal": trials(&[12.0], 1),
                                    "first": trials(&[24.0, 36.0], 2) } }),
            ),
        );
        let s = aggregate(&[a.clone(), b.clone()]).unwrap();
        assert_eq!(s.seeds, [0, 1]);
        let get = |name: &str| s.numbers.iter().find(|h| h.name == name).unwrap();
        let hvae = get("q2q3 bottle-grasp Copilot, w/ H-VAE success rate");
        assert_eq!(hvae.per_seed, [Some(1.0), Some(0.5)]);
        assert_eq!(
            (hvae.median, hvae.min, hvae.max),
            (Some(0.75), Some(0.5), Some(1.0))
        );
        // A variant no seed trained has no value, not zero.
        let base = get("q2q3 bottle-grasp Baseline, w/o H-VAE success rate");
        assert_eq!(
            (base.per_seed.clone(), base.median),
            (vec![None, None], None)
        );
        let t = get("q1 bottle-grasp copilot time per success (s)");
        assert_eq!(t.median, Some(11.5));
        // Q4: seed 0 has replay, seed 1 does not.
        assert_eq!(get("q4 replay success rate").per_seed, [Some(0.0), None]);
        let ratio = get("q4 no-ensemble / temporal P95 jerk (executed, 0.21 s), median ratio");
        let (ra, rb) = (35.0 / 15.0, 30.0 / 12.0);
        assert!((ratio.median.unwrap() - (ra + rb) / 2.0).abs() < 1e-12);

        let pooled = |name: &str| s.pooled.iter().find(|p| p.name == name).unwrap();
        let h = pooled("q2q3 bottle-grasp: copilot with vs without the H-VAE");
        assert_eq!((h.a, h.b), ((30, 40), (21, 40)));
        assert_eq!(h.fisher_p, fisher_exact(30, 40, 21, 40).ok());
        let q1 = pooled("q1 bottle-grasp: copilot vs baseline");
        assert_eq!((q1.a, q1.b), ((40, 40), (31, 40)));
        assert_eq!(pooled("q4: temporal ensemble vs replay").b, (0, 1));
        // Every first and temporal trial pooled: medians 33 and 12.
        let j = s.pooled_jerk.as_ref().unwrap();
        assert_eq!(j.trials, (4, 3));
        assert!((j.median_ratio.unwrap() - 33.0 / 12.0).abs() < 1e-12);
        let md = s.markdown();
        assert!(md.contains("| q2q3 bottle-grasp Copilot, w/ H-VAE success rate | 1.000 | 0.500 | 0.750 | 0.500 – 1.000 |"), "{md}");
        assert!(
            md.contains("| q2q3 bottle-grasp: copilot with vs without the H-VAE | 30/40 | 21/40 |"),
            "{md}"
        );
        for d in [a, b] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    #[test]
    fn a_run_without_results_is_named() {
        let missing = std::env::temp_dir().join("nestdex-seeds-none");
        let e = aggregate(&[missing]).unwrap_err().to_string();
        assert!(e.contains("nestdex-seeds-none/results.json"), "{e}");
    }
}
