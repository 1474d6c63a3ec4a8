//! One plan run on both platforms — the embedded simulator and MuJoCo — with the same seed:
//! Q4's and Q5's figures side by side, and each of the paper's Q4/Q5 findings checked on both
//! (`nestdex experiment platforms --run MUJOCO_RUN --beside SIM_RUN`; the MuJoCo run's report
//! carries the section once it is there).
//!
//! A finding is a measured inequality (for example "no ensemble / temporal ensemble executed
//! P95 jerk at 0.21 s > 1"); on each platform it holds, fails, or could not be measured (the
//! experiment did not run or a median is missing), and the two platforms agree when it holds on
//! both or fails on both. Nothing here explains a difference: the section lists the numbers.

use std::collections::BTreeMap;

use nestdex_eval::online::{Comparison, Condition, ConditionSummary, Contrast, JERK_WINDOWS};
use serde::Serialize;
use serde_json::Value;

use crate::experiment::{Section, read_section};
use crate::layout::{Layout, Plan, path_str};
use crate::{Error, Result};

/// The side-by-side figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Beside {
    /// The MuJoCo run's directory.
    pub mujoco_run: String,
    /// The embedded simulator's run's directory.
    pub sim_run: String,
    /// The plans' common seed.
    pub seed: u64,
    /// The plans' common mode.
    pub mode: String,
    /// Q4 on both (absent when either run lacks it).
    pub q4: Option<Q4Beside>,
    /// Q5 on both (absent when either run lacks it).
    pub q5: Option<Q5Beside>,
    /// The paper's Q4/Q5 findings, checked on each platform.
    pub findings: Vec<Finding>,
    /// Experiments one of the runs lacks, as `q4: not on the MuJoCo run`.
    pub missing: Vec<String>,
    /// The objects each run's grasp demonstrations were recorded on (its `skill-demos-grasp`
    /// stage; empty where the run has none): the embedded simulator's.
    pub sim_grasp_demo_objects: Vec<String>,
    /// The same for the MuJoCo run.
    pub mujoco_grasp_demo_objects: Vec<String>,
}

/// The objects of a run's grasp demonstrations, from its `stages/skill-demos-grasp.json`.
fn grasp_demo_objects(layout: &Layout) -> Vec<String> {
    let path = layout.root.join("stages").join("skill-demos-grasp.json");
    let Some(v) = std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
    else {
        return Vec::new();
    };
    v["output"]["objects"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|o| o["object"].as_str().map(String::from))
        .collect()
}

/// A p-value in words: three decimals, or two significant digits below 0.001.
fn p_text(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// Q4's comparison on each platform.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q4Beside {
    /// The task the trials ran.
    pub task: String,
    /// The embedded simulator's.
    pub sim: Comparison,
    /// MuJoCo's.
    pub mujoco: Comparison,
}

/// Q5's headline figures on one platform.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q5Figures {
    /// Smallest distance between two objects' final commanded postures (closed loop, rad).
    pub between_min_rad: f64,
    /// Largest distance within one object over its scenes (the noise floor, rad).
    pub within_max_rad: f64,
    /// Every pair of objects' distance (closed loop, commanded, rad), as `a–b`.
    pub pairs_rad: BTreeMap<String, f64>,
    /// Final normal force on each object under the closed-loop policy (N).
    pub normal_force_n: BTreeMap<String, f64>,
}

/// Q5 on each platform.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Q5Beside {
    /// The embedded simulator's.
    pub sim: Q5Figures,
    /// MuJoCo's.
    pub mujoco: Q5Figures,
}

/// One finding on both platforms.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Finding {
    /// The finding, as the inequality checked.
    pub claim: String,
    /// What the paper measured on hardware.
    pub paper: String,
    /// The embedded simulator's value, in words.
    pub sim_value: String,
    /// Whether it holds there (`None`: not measured).
    pub sim_holds: Option<bool>,
    /// MuJoCo's value, in words.
    pub mujoco_value: String,
    /// Whether it holds there.
    pub mujoco_holds: Option<bool>,
}

impl Finding {
    /// `agree` (holds on both or fails on both), `differ`, or `not measured on both`.
    pub fn verdict(&self) -> &'static str {
        match (self.sim_holds, self.mujoco_holds) {
            (Some(true), Some(true)) => "agree: holds on both",
            (Some(false), Some(false)) => "agree: fails on both",
            (Some(_), Some(_)) => "differ",
            _ => "not measured on both",
        }
    }
}

/// The plan of `layout`'s run, refusing a directory that holds none.
fn plan_of(layout: &Layout, which: &str) -> Result<Plan> {
    layout
        .read_plan()
        .map_err(|e| Error::Usage(format!("{which} run {}: {e}", path_str(&layout.root))))
}

/// Q4's task and comparison from a run's `experiments/q4/result.json`.
fn q4_of(v: &Value) -> Result<(String, Comparison)> {
    let c = serde_json::from_value(v["comparison"].clone())
        .map_err(|e| Error::Failed(format!("q4's comparison does not read back: {e}")))?;
    Ok((v["task"].as_str().unwrap_or("?").to_string(), c))
}

/// Q5's headline figures from a run's `experiments/q5/result.json`.
fn q5_of(v: &Value) -> Result<Q5Figures> {
    let num = |x: &Value, what: &str| {
        x.as_f64()
            .ok_or_else(|| Error::Failed(format!("q5's result has no number at {what}")))
    };
    let objects: Vec<String> = v["objects"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|o| o.as_str().map(String::from))
        .collect();
    let mut pairs_rad = BTreeMap::new();
    for d in v["distances"]["policy_commanded"]
        .as_array()
        .into_iter()
        .flatten()
    {
        let name = format!(
            "{}–{}",
            d["a"].as_str().unwrap_or("?"),
            d["b"].as_str().unwrap_or("?")
        );
        pairs_rad.insert(name, num(&d["distance_rad"], "a distance")?);
    }
    let forces = v["normal_force_n"]["policy"].as_array();
    let normal_force_n = objects
        .iter()
        .zip(forces.into_iter().flatten())
        .map(|(o, f)| Ok((o.clone(), num(f, "a normal force")?)))
        .collect::<Result<_>>()?;
    Ok(Q5Figures {
        between_min_rad: num(&v["noise_floor"]["between_min_rad"], "between_min_rad")?,
        within_max_rad: num(&v["noise_floor"]["within_max_rad"], "within_max_rad")?,
        pairs_rad,
        normal_force_n,
    })
}

fn summary(c: &Comparison, k: Condition) -> Option<&ConditionSummary> {
    c.conditions.get(&k)
}

fn successes(c: &Comparison, k: Condition) -> Option<(u64, usize)> {
    summary(c, k).map(|s| (s.successes, s.trials))
}

/// A success-count finding: condition `a` succeeds more often than `b`.
fn more_successes(
    c: Option<&Comparison>,
    a: Condition,
    b: Condition,
    p: Option<f64>,
) -> (String, Option<bool>) {
    match c.and_then(|c| Some((successes(c, a)?, successes(c, b)?))) {
        Some(((sa, na), (sb, nb))) => (
            format!(
                "{sa}/{na} vs {sb}/{nb}{}",
                p.map_or(String::new(), |p| format!(" (Fisher p {})", p_text(p)))
            ),
            Some(sa * nb as u64 > sb * na as u64),
        ),
        None => ("not run".into(), None),
    }
}

/// A ratio finding: `ratio > 1` (or `≥ 1` when `or_equal`).
fn ratio_above_one(r: Option<Contrast>, or_equal: bool) -> (String, Option<bool>) {
    match r.and_then(|r| Some((r.median_ratio?, r.mann_whitney_p))) {
        Some((x, p)) => (
            format!(
                "{x:.2}×{}",
                p.map_or(String::new(), |p| format!(
                    " (Mann–Whitney p {})",
                    p_text(p)
                ))
            ),
            Some(if or_equal { x >= 1.0 } else { x > 1.0 }),
        ),
        None => ("not measured".into(), None),
    }
}

/// The jerk contrast at window `w` (executed or pre-limit).
fn jerk(c: Option<&Comparison>, w: usize, raw: bool) -> Option<Contrast> {
    let w = c?.first_vs_temporal_jerk.as_ref()?.get(w)?;
    Some(if raw { w.raw } else { w.executed })
}

/// The paper's Q4 and Q5 findings on both platforms.
fn findings(q4: [Option<&Comparison>; 2], q5: [Option<&Q5Figures>; 2]) -> Vec<Finding> {
    let mut out = Vec::new();
    let mut push = |claim: String, paper: &str, f: &dyn Fn(usize) -> (String, Option<bool>)| {
        let ((sv, sh), (mv, mh)) = (f(0), f(1));
        out.push(Finding {
            claim,
            paper: paper.into(),
            sim_value: sv,
            sim_holds: sh,
            mujoco_value: mv,
            mujoco_holds: mh,
        });
    };
    push(
        "Q4: closed loop with temporal ensembling succeeds more often than fixed-command replay"
            .into(),
        "9/10 vs 3/10 (p 0.0198)",
        &|k| {
            more_successes(
                q4[k],
                Condition::Temporal,
                Condition::Replay,
                q4[k].and_then(|c| c.fisher_p.replay_vs_temporal),
            )
        },
    );
    push(
        "Q4: closed loop without ensembling succeeds more often than fixed-command replay".into(),
        "7/10 vs 3/10",
        &|k| {
            more_successes(
                q4[k],
                Condition::First,
                Condition::Replay,
                q4[k].and_then(|c| c.fisher_p.replay_vs_first),
            )
        },
    );
    for (w, window) in JERK_WINDOWS.iter().enumerate() {
        push(
            format!(
                "Q4: no ensemble / temporal ensemble executed-command P95 jerk > 1 ({window} s window)"
            ),
            if w == 1 {
                "2.30× (p 1.8e-4)"
            } else {
                "the same trend"
            },
            &|k| ratio_above_one(jerk(q4[k], w, false), false),
        );
    }
    push(
        "Q4: no ensemble / temporal ensemble pre-limit P95 jerk > 1 (0.21 s window)".into(),
        "the same trend",
        &|k| ratio_above_one(jerk(q4[k], 1, true), false),
    );
    push(
        "Q4: no ensemble / temporal ensemble closing duration ≥ 1 (ensembling does not lengthen closing)".into(),
        "without increasing closing duration",
        &|k| ratio_above_one(q4[k].and_then(|c| c.first_vs_temporal_closing), true),
    );
    push(
        "Q4: successful trials' post-closure effort, no ensemble / temporal ensemble > 1".into(),
        "greater without ensembling",
        &|k| {
            ratio_above_one(
                q4[k].and_then(|c| c.first_vs_temporal_effort_successful),
                false,
            )
        },
    );
    push(
        "Q5: the smallest distance between two objects' final postures exceeds the largest spread within one object".into(),
        "distinct configurations across the four objects",
        &|k| match q5[k] {
            Some(f) => (
                format!("{:.3} vs {:.3} rad", f.between_min_rad, f.within_max_rad),
                Some(f.between_min_rad > f.within_max_rad),
            ),
            None => ("not run".into(), None),
        },
    );
    out
}

/// The keys of either map, in order, each once.
fn union_keys<'a>(a: &'a BTreeMap<String, f64>, b: &'a BTreeMap<String, f64>) -> Vec<&'a String> {
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter().collect()
}

fn markdown(b: &Beside) -> String {
    let mut md = format!(
        "## Q4 and Q5 on both platforms\n\nThis MuJoCo run beside the embedded simulator's run `{}` (seed {}, {} mode), the same plan on both; every number measured, each platform's own trials.\n\n",
        b.sim_run, b.seed, b.mode
    );
    let objects = |o: &[String]| {
        if o.is_empty() {
            "none recorded by the run".to_string()
        } else {
            o.join(", ")
        }
    };
    md.push_str(&format!(
        "The grasp skill's demonstrations were recorded on: {} (embedded simulator); {} (MuJoCo).\n\n",
        objects(&b.sim_grasp_demo_objects),
        objects(&b.mujoco_grasp_demo_objects)
    ));
    md.push_str("| finding | paper (hardware) | embedded simulator | MuJoCo | verdict |\n|---|---|---|---|---|\n");
    for f in &b.findings {
        let mark = |h: Option<bool>| match h {
            Some(true) => " ✓",
            Some(false) => " ✗",
            None => "",
        };
        md.push_str(&format!(
            "| {} | {} | {}{} | {}{} | {} |\n",
            f.claim,
            f.paper,
            f.sim_value,
            mark(f.sim_holds),
            f.mujoco_value,
            mark(f.mujoco_holds),
            f.verdict()
        ));
    }
    let agree = b
        .findings
        .iter()
        .filter(|f| f.verdict().starts_with("agree"))
        .count();
    let differ = b
        .findings
        .iter()
        .filter(|f| f.verdict() == "differ")
        .count();
    md.push_str(&format!(
        "\nThe platforms agree on {agree} of {} findings and differ on {differ}.\n",
        b.findings.len()
    ));
    if let Some(q4) = &b.q4 {
        md.push_str(&format!(
            "\nQ4 ({}): successes and median executed P95 jerk (0.21 s) per condition.\n\n| condition | embedded simulator | MuJoCo |\n|---|---|---|\n",
            q4.task
        ));
        for k in Condition::ALL {
            let cell = |c: &Comparison| match summary(c, k) {
                Some(s) => format!(
                    "{}/{}, jerk {}",
                    s.successes,
                    s.trials,
                    s.median_jerk_executed
                        .get(1)
                        .copied()
                        .flatten()
                        .map_or("n/a".into(), |j| format!("{j:.1}"))
                ),
                None => "not run".into(),
            };
            md.push_str(&format!(
                "| {} | {} | {} |\n",
                k.label(),
                cell(&q4.sim),
                cell(&q4.mujoco)
            ));
        }
    }
    if let Some(q5) = &b.q5 {
        md.push_str("\nQ5: distances between the objects' final commanded postures (closed loop, rad) and final normal forces (N).\n\n| | embedded simulator | MuJoCo |\n|---|---:|---:|\n");
        let names = union_keys(&q5.sim.pairs_rad, &q5.mujoco.pairs_rad);
        let cell = |m: &BTreeMap<String, f64>, k: &str| {
            m.get(k).map_or("—".into(), |v| format!("{v:.3}"))
        };
        for n in names {
            md.push_str(&format!(
                "| {n} | {} | {} |\n",
                cell(&q5.sim.pairs_rad, n),
                cell(&q5.mujoco.pairs_rad, n)
            ));
        }
        md.push_str(&format!(
            "| within one object, largest | {:.3} | {:.3} |\n",
            q5.sim.within_max_rad, q5.mujoco.within_max_rad
        ));
        let objects = union_keys(&q5.sim.normal_force_n, &q5.mujoco.normal_force_n);
        for o in objects {
            md.push_str(&format!(
                "| normal force, {o} (N) | {} | {} |\n",
                cell(&q5.sim.normal_force_n, o),
                cell(&q5.mujoco.normal_force_n, o)
            ));
        }
    }
    for m in &b.missing {
        md.push_str(&format!("\nNot compared: {m}.\n"));
    }
    md
}

/// Q4 and Q5 of the MuJoCo run `mujoco` beside those of the embedded simulator's run `sim`
/// (the same mode and seed; each run's `experiments/q4` and `experiments/q5` as its own
/// `experiment` commands wrote them), saved as the MuJoCo run's `experiments/platforms/`.
///
/// Refused ([`Error::Usage`]): runs that are not one on each platform, or whose plans differ
/// in mode, seed or tasks.
pub fn platforms(mujoco: &Layout, sim: &Layout) -> Result<Section<Beside>> {
    let (pm, ps) = (
        plan_of(mujoco, "the MuJoCo")?,
        plan_of(sim, "the embedded simulator's")?,
    );
    if !pm.on_mujoco() {
        return Err(Error::Usage(format!(
            "--run {}: a run on the embedded simulator; --run takes the MuJoCo run (`pipeline --platform mujoco`)",
            path_str(&mujoco.root)
        )));
    }
    if ps.on_mujoco() {
        return Err(Error::Usage(format!(
            "--beside {}: a MuJoCo run; --beside takes the embedded simulator's run of the same plan",
            path_str(&sim.root)
        )));
    }
    let differs = |what: &str, a: String, b: String| {
        Error::Usage(format!(
            "the runs' plans differ in {what} ({a} on MuJoCo, {b} on the embedded simulator): run the same plan on both"
        ))
    };
    if pm.mode != ps.mode {
        return Err(differs("mode", pm.mode.clone(), ps.mode.clone()));
    }
    if pm.seed != ps.seed {
        return Err(differs("seed", pm.seed.to_string(), ps.seed.to_string()));
    }
    if pm.tasks != ps.tasks {
        return Err(differs("tasks", pm.tasks.join(","), ps.tasks.join(",")));
    }
    let mut missing = Vec::new();
    let mut both = |name: &str| -> Result<Option<[Value; 2]>> {
        let (s, m) = (read_section(sim, name)?, read_section(mujoco, name)?);
        match (s, m) {
            (Some((s, _)), Some((m, _))) => Ok(Some([s, m])),
            (s, m) => {
                let lacking: Vec<&str> = [
                    (s.is_none(), "the embedded simulator's run"),
                    (m.is_none(), "the MuJoCo run"),
                ]
                .into_iter()
                .filter_map(|(l, n)| l.then_some(n))
                .collect();
                missing.push(format!(
                    "{name}: not on {} (`nestdex experiment {name} --run DIR`)",
                    lacking.join(" nor ")
                ));
                Ok(None)
            }
        }
    };
    let q4 = match both("q4")? {
        Some([s, m]) => {
            let ((task, sim_c), (_, mj_c)) = (q4_of(&s)?, q4_of(&m)?);
            Some(Q4Beside {
                task,
                sim: sim_c,
                mujoco: mj_c,
            })
        }
        None => None,
    };
    let q5 = match both("q5")? {
        Some([s, m]) => Some(Q5Beside {
            sim: q5_of(&s)?,
            mujoco: q5_of(&m)?,
        }),
        None => None,
    };
    let findings = findings(
        [q4.as_ref().map(|q| &q.sim), q4.as_ref().map(|q| &q.mujoco)],
        [q5.as_ref().map(|q| &q.sim), q5.as_ref().map(|q| &q.mujoco)],
    );
    let figures = Beside {
        mujoco_run: path_str(&mujoco.root),
        sim_run: path_str(&sim.root),
        seed: pm.seed,
        mode: pm.mode,
        q4,
        q5,
        findings,
        missing,
        sim_grasp_demo_objects: grasp_demo_objects(sim),
        mujoco_grasp_demo_objects: grasp_demo_objects(mujoco),
    };
    let markdown = markdown(&figures);
    Section { figures, markdown }.save(mujoco, "platforms")
}

#[cfg(test)]
mod tests {
    use super::*;
    use nestdex_eval::online::{Trial, compare};
    use serde_json::json;

    struct Reach;
    impl nestdex_copilot::Tasks for Reach {
        type Platform = nestdex_hardware::reach::StubReach;
        type Error = std::convert::Infallible;
        fn names(&self) -> Vec<String> {
            vec!["reach".into()]
        }
        fn platform(&self, _: &str, seed: u64) -> std::result::Result<Self::Platform, Self::Error> {
            Ok(crate::platforms::stub("reach", seed).unwrap())
        }
    }

    fn trial(success: bool, jerk: f64, closing: f64, effort: f64) -> Trial {
        Trial {
            success,
            jerk_executed: vec![Some(jerk); 3],
            jerk_raw: vec![Some(2.0 * jerk); 3],
            closing_s: Some(closing),
            effort: Some(effort),
            effort_curve: vec![],
        }
    }

    /// A run directory with a plan (`platform`, `seed`), Q4 (first-action jerk `first_jerk`
    /// against the ensemble's 10) and Q5 (between-object distance `between`, spread 0.1).
    fn run(name: &str, platform: &str, seed: u64, first_jerk: f64, between: f64) -> Layout {
        let root =
            std::env::temp_dir().join(format!("nestdex-beside-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let layout = Layout { root };
        let mut plan = Plan::new(true, false, seed, &Reach).unwrap();
        plan.platform = platform.into();
        crate::layout::write_json(&layout.plan(), &serde_json::to_value(&plan).unwrap()).unwrap();
        let cmp = compare(&[
            (Condition::Replay, vec![trial(false, 5.0, 1.0, 1.0); 3]),
            (
                Condition::First,
                (0..3)
                    .map(|i| trial(i < 2, first_jerk + i as f64, 1.0, 3.0))
                    .collect(),
            ),
            (
                Condition::Temporal,
                (0..3)
                    .map(|i| trial(true, 10.0 + i as f64, 1.2, 2.0))
                    .collect(),
            ),
        ]);
        crate::layout::write_json(
            &layout.experiment("q4").join("result.json"),
            &json!({ "task": "reach", "comparison": cmp }),
        )
        .unwrap();
        std::fs::write(layout.experiment("q4").join("section.md"), "## Q4\n").unwrap();
        crate::layout::write_json(
            &layout.experiment("q5").join("result.json"),
            &json!({
                "objects": ["bottle", "cup"],
                "distances": { "policy_commanded": [{ "a": "bottle", "b": "cup", "distance_rad": between }] },
                "noise_floor": { "between_min_rad": between, "within_max_rad": 0.1 },
                "normal_force_n": { "policy": [4.0, 2.5], "replay": [1.0, 1.0] },
            }),
        )
        .unwrap();
        std::fs::write(layout.experiment("q5").join("section.md"), "## Q5\n").unwrap();
        layout
    }

    fn finding<'a>(b: &'a Beside, starts: &str) -> &'a Finding {
        b.findings
            .iter()
            .find(|f| f.claim.starts_with(starts))
            .unwrap()
    }

    #[test]
    fn each_finding_is_checked_on_both_runs_and_the_verdict_follows_the_numbers() {
        // The first action's jerk: 2.1× the ensemble's on the simulator, 0.8× on MuJoCo; Q5's
        // objects apart beyond the noise floor on both.
        let sim = run("sim", "sim", 3, 21.0, 0.5);
        let mj = run("mj", "mujoco", 3, 8.0, 0.3);
        let b = platforms(&mj, &sim).unwrap().figures;
        let jerk = finding(
            &b,
            "Q4: no ensemble / temporal ensemble executed-command P95 jerk > 1 (0.21",
        );
        assert_eq!(
            (jerk.sim_holds, jerk.mujoco_holds),
            (Some(true), Some(false))
        );
        assert_eq!(jerk.verdict(), "differ");
        assert!(jerk.sim_value.starts_with("2.00×"), "{}", jerk.sim_value);
        assert!(
            jerk.mujoco_value.starts_with("0.82×"),
            "{}",
            jerk.mujoco_value
        );
        assert_eq!(p_text(1.8267e-4), "1.8e-4");
        assert_eq!(p_text(0.2730), "0.273");
        // Neither constructed run recorded grasp demonstrations.
        assert!(b.sim_grasp_demo_objects.is_empty());
        // Temporal 3/3 vs replay 0/3 on both.
        let succ = finding(&b, "Q4: closed loop with temporal");
        assert_eq!(succ.verdict(), "agree: holds on both");
        assert!(
            succ.sim_value.starts_with("3/3 vs 0/3 (Fisher p 0.100)"),
            "{}",
            succ.sim_value
        );
        // Closing 1.0 s vs 1.2 s: ensembling lengthens it on both.
        assert_eq!(
            finding(&b, "Q4: no ensemble / temporal ensemble closing").verdict(),
            "agree: fails on both"
        );
        // Effort of the successful trials 3 vs 2.
        assert_eq!(
            finding(&b, "Q4: successful trials").verdict(),
            "agree: holds on both"
        );
        let q5 = finding(&b, "Q5");
        assert_eq!(q5.verdict(), "agree: holds on both");
        assert_eq!(q5.mujoco_value, "0.300 vs 0.100 rad");
        let md = platforms(&mj, &sim).unwrap().markdown;
        assert!(md.contains("| bottle–cup | 0.500 | 0.300 |"), "{md}");
        assert!(
            md.contains("| normal force, cup (N) | 2.500 | 2.500 |"),
            "{md}"
        );
        // Saved for the MuJoCo run's report.
        assert!(mj.experiment("platforms").join("result.json").exists());
        for l in [sim, mj] {
            let _ = std::fs::remove_dir_all(&l.root);
        }
    }

    #[test]
    fn runs_of_different_plans_or_the_wrong_platforms_are_refused_by_name() {
        let sim = run("sim2", "sim", 0, 21.0, 0.5);
        let mj = run("mj2", "mujoco", 1, 8.0, 0.3);
        let e = platforms(&mj, &sim).unwrap_err().to_string();
        assert!(
            e.contains("differ in seed (1 on MuJoCo, 0 on the embedded simulator)"),
            "{e}"
        );
        let e = platforms(&sim, &mj).unwrap_err().to_string();
        assert!(
            e.contains("a run on the embedded simulator; --run takes the MuJoCo run"),
            "{e}"
        );
        let e = platforms(&mj, &mj).unwrap_err().to_string();
        assert!(e.contains("a MuJoCo run; --beside takes"), "{e}");
        // A run without Q5 is compared on Q4 alone, and says so.
        let mj3 = run("mj3", "mujoco", 0, 8.0, 0.3);
        std::fs::remove_dir_all(mj3.experiment("q5")).unwrap();
        let b = platforms(&mj3, &sim).unwrap().figures;
        assert!(b.q5.is_none() && b.q4.is_some());
        assert_eq!(
            b.missing,
            vec!["q5: not on the MuJoCo run (`nestdex experiment q5 --run DIR`)"]
        );
        assert_eq!(finding(&b, "Q5").verdict(), "not measured on both");
        for l in [sim, mj, mj3] {
            let _ = std::fs::remove_dir_all(&l.root);
        }
    }
}
