//! `nestdex view`: one recorded episode, as a short text summary or as PNG figures (one per
//! arm–hand pair) of its signals with markers at skill changes and events.

use std::collections::BTreeMap;
use std::path::PathBuf;

use clap::Args;
use nestdex_data::{Dataset, DatasetDescription, Episode, EventKind, PairRecord, Signal};
use serde_json::json;

use crate::plot::{Figure, Panel, PanelKind, Series, render_png};
use crate::{CliError, CliResult, Output, fail};

/// Width of a figure in pixels.
const FIGURE_WIDTH: u32 = 1400;
/// Height of the figure's title band and of each panel, in pixels.
const TITLE_HEIGHT: u32 = 40;
const PANEL_HEIGHT: u32 = 250;

/// Event kinds too frequent to mark with a line (the clutch direction changes often, a guard
/// may clamp every step); they are counted in the summary, and the clutch and execution-index
/// panels show them.
const UNMARKED: [EventKind; 4] = [
    EventKind::Forward,
    EventKind::Backward,
    EventKind::Hold,
    EventKind::GuardClamp,
];

/// Arguments of `nestdex view`.
#[derive(Args, Debug)]
pub struct ViewArgs {
    /// The dataset directory, or DIR:N for its episode N.
    #[arg(value_name = "EPISODE")]
    source: String,
    /// Index of the episode in the dataset (default: N of DIR:N, else 0).
    #[arg(long = "episode", value_name = "N")]
    index: Option<usize>,
    /// Write one figure per arm–hand pair k into this directory (created when missing):
    /// OUTDIR/episode{N}_pair{k}.png.
    #[arg(long, value_name = "OUTDIR")]
    png: Option<PathBuf>,
    /// Write the episode as a rerun recording (link poses from forward kinematics, wrist
    /// frames, every signal as scalars, events); needs a build with `--features rerun`.
    #[arg(long, value_name = "FILE")]
    rrd: Option<PathBuf>,
}

/// Runs `nestdex view`.
pub fn run(args: ViewArgs) -> CliResult<Output> {
    let (dir, index) = locate(&args.source, args.index)?;
    let ds =
        Dataset::open(&dir).map_err(|e| CliError(format!("dataset {}: {e}", dir.display())))?;
    let n = ds.len();
    if n == 0 {
        return fail(format!("dataset {} has no episodes", dir.display()));
    }
    if index >= n {
        let count = if n == 1 {
            "1 episode (0)".to_string()
        } else {
            format!("{n} episodes (0 to {})", n - 1)
        };
        return fail(format!(
            "episode {index} is out of range: {} has {count}",
            dir.display()
        ));
    }
    let ep = ds
        .episode(index)
        .map_err(|e| CliError(format!("dataset {}: {e}", dir.display())))?;
    let desc = ds.description();
    let summary = Summary::of(&ep, desc);

    let mut files = Vec::new();
    if let Some(out) = &args.png {
        std::fs::create_dir_all(out).map_err(|e| {
            CliError(format!(
                "cannot create output directory {}: {e}",
                out.display()
            ))
        })?;
        for k in 0..ep.pairs.len() {
            let fig = pair_figure(&ep, desc, index, k, &summary);
            let path = out.join(format!("episode{index}_pair{k}.png"));
            render_png(&fig, &path)?;
            files.push(json!({
                "path": path.display().to_string(),
                "pair": k,
                "width": fig.width,
                "height": fig.height,
                "panels": fig.panels.iter().map(|p| p.title.clone()).collect::<Vec<_>>(),
            }));
        }
    }

    if let Some(path) = &args.rrd {
        let steps = crate::rrd::export(desc, &ep, path)?;
        files.push(json!({ "path": path.display().to_string(), "rerun_steps": steps }));
    }

    let mut text = summary.text(&ep, &ds, index);
    for f in &files {
        text.push_str(&format!(
            "\nwrote {}",
            f["path"].as_str().unwrap_or_default()
        ));
    }
    let pairs: Vec<_> = desc
        .pairs
        .iter()
        .zip(&summary.signals)
        .map(|(p, s)| json!({ "name": p.name, "signals": s }))
        .collect();
    let json = json!({
        "dataset": dir.display().to_string(),
        "name": desc.name,
        "episode": index,
        "episodes": n,
        "steps": summary.steps,
        "duration_s": summary.duration,
        "success": ep.success,
        "task": ep.task(),
        "events": ep.events.len(),
        "event_kinds": summary.event_kinds,
        "skills": summary.skills,
        "pairs": pairs,
        "files": files,
    });
    Ok(Output { text, json })
}

/// The dataset directory and episode index named by `EPISODE` (`DIR` or `DIR:N`) and
/// `--episode`. A path that exists is taken as it is, even when it contains `:`.
fn locate(source: &str, index: Option<usize>) -> CliResult<(PathBuf, usize)> {
    let whole = PathBuf::from(source);
    let (dir, from_source) = if whole.exists() {
        (whole, None)
    } else if let Some((dir, n)) = source.rsplit_once(':')
        && let Ok(n) = n.parse::<usize>()
    {
        (PathBuf::from(dir), Some(n))
    } else {
        (whole, None)
    };
    let index = match (from_source, index) {
        (Some(a), Some(b)) if a != b => {
            return fail(format!(
                "{source} names episode {a} but --episode says {b}: give one of them"
            ));
        }
        (Some(a), _) => a,
        (None, b) => b.unwrap_or(0),
    };
    if !dir.is_dir() {
        return fail(format!("no dataset directory at {}", dir.display()));
    }
    Ok((dir, index))
}

/// What the text summary and the JSON report say about an episode.
struct Summary {
    /// Control steps.
    steps: usize,
    /// Last time stamp minus the first, in seconds.
    duration: f64,
    /// Event counts by kind name.
    event_kinds: BTreeMap<String, usize>,
    /// Names of the skills that were active, in order of first use (from the pairs' skill
    /// signals, else the episode's `skill` metadata).
    skills: Vec<String>,
    /// Per pair: the names of the signals it recorded.
    signals: Vec<Vec<&'static str>>,
}

impl Summary {
    /// The summary of `ep`, a member of the dataset described by `desc`.
    fn of(ep: &Episode, desc: &DatasetDescription) -> Summary {
        let mut event_kinds = BTreeMap::new();
        for e in &ep.events {
            *event_kinds.entry(e.kind.name().to_string()).or_insert(0) += 1;
        }
        let mut skills: Vec<String> = Vec::new();
        for rec in &ep.pairs {
            for &s in rec.skill.iter().flatten() {
                let name = skill_name(desc, s);
                if s >= 0 && !skills.contains(&name) {
                    skills.push(name);
                }
            }
        }
        if skills.is_empty()
            && let Some(s) = ep.metadata.get("skill")
        {
            skills.push(s.clone());
        }
        Summary {
            steps: ep.len(),
            duration: match (ep.time.first(), ep.time.last()) {
                (Some(a), Some(b)) => b - a,
                _ => 0.0,
            },
            event_kinds,
            skills,
            signals: ep.pairs.iter().map(signal_names).collect(),
        }
    }

    /// A few lines for people.
    fn text(&self, ep: &Episode, ds: &Dataset, index: usize) -> String {
        let desc = ds.description();
        let mut lines = vec![format!(
            "episode {index} of {} (dataset '{}', {} episodes): {} steps, {:.2} s, {}",
            ds.dir().display(),
            desc.name,
            ds.len(),
            self.steps,
            self.duration,
            outcome(ep.success)
        )];
        if let Some(task) = ep.task() {
            lines.push(format!("  task: {task}"));
        }
        for (k, (p, signals)) in desc.pairs.iter().zip(&self.signals).enumerate() {
            lines.push(format!("  pair {k} '{}': {}", p.name, signals.join(", ")));
        }
        let kinds: Vec<String> = self
            .event_kinds
            .iter()
            .map(|(name, n)| format!("{name} {n}"))
            .collect();
        if kinds.is_empty() {
            lines.push("  events: none".into());
        } else {
            lines.push(format!(
                "  events: {} ({})",
                ep.events.len(),
                kinds.join(", ")
            ));
        }
        lines.push(format!(
            "  skills used: {}",
            if self.skills.is_empty() {
                "none recorded".to_string()
            } else {
                self.skills.join(", ")
            }
        ));
        lines.join("\n")
    }
}

/// The names of the signals `rec` holds, in the format's order.
fn signal_names(rec: &PairRecord) -> Vec<&'static str> {
    let mut v = vec!["hand_q", "hand_effort"];
    let optional: [(&'static str, bool); 9] = [
        ("hand_command_raw", rec.hand_command_raw.is_some()),
        ("hand_command", rec.hand_command.is_some()),
        ("arm_q", rec.arm_q.is_some()),
        ("arm_effort", rec.arm_effort.is_some()),
        ("arm_command_raw", rec.arm_command_raw.is_some()),
        ("arm_command", rec.arm_command.is_some()),
        ("clutch", rec.clutch.is_some()),
        ("skill", rec.skill.is_some()),
        ("exec", rec.exec.is_some()),
    ];
    v.extend(optional.iter().filter(|(_, has)| *has).map(|(n, _)| *n));
    v
}

/// The name of skill index `s` (`none` for −1).
fn skill_name(desc: &DatasetDescription, s: i64) -> String {
    usize::try_from(s)
        .ok()
        .and_then(|i| desc.skills.get(i).cloned())
        .unwrap_or_else(|| {
            if s < 0 {
                "none".into()
            } else {
                format!("skill {s}")
            }
        })
}

/// `success`, `failure` or `not labelled`.
fn outcome(success: Option<bool>) -> &'static str {
    match success {
        Some(true) => "success",
        Some(false) => "failure",
        None => "not labelled",
    }
}

/// The figure of pair `k`: one panel per recorded signal over time, markers at skill changes
/// and events.
fn pair_figure(
    ep: &Episode,
    desc: &DatasetDescription,
    index: usize,
    k: usize,
    summary: &Summary,
) -> Figure {
    let rec = &ep.pairs[k];
    let pd = &desc.pairs[k];
    let time = &ep.time;
    let markers = markers(ep, desc, k);
    let mut panels = Vec::new();
    let mut add = |title: &str, y_label: &str, series: Vec<Series>| {
        panels.push(Panel {
            title: title.to_string(),
            x_label: "time (s)".into(),
            y_label: y_label.to_string(),
            kind: PanelKind::Lines(series),
            vlines: markers.clone(),
        });
    };
    let joints = |sig: &Signal, names: &[String]| joint_series(time, sig, names);
    add(
        "hand joint positions q",
        "q",
        joints(&rec.hand_q, &pd.hand_joints),
    );
    if let Some(c) = &rec.hand_command {
        add(
            "hand command sent (after the guards)",
            "command",
            joints(c, &pd.hand_joints),
        );
    }
    if let Some(c) = &rec.hand_command_raw {
        add(
            "hand command before the guards",
            "command",
            joints(c, &pd.hand_joints),
        );
    }
    add(
        "hand joint efforts",
        "effort",
        joints(&rec.hand_effort, &pd.hand_joints),
    );
    if let Some(q) = &rec.arm_q {
        add("arm joint positions q", "q", joints(q, &pd.arm_joints));
    }
    if let Some(c) = &rec.arm_command {
        add(
            "arm command sent (after the guards)",
            "command",
            joints(c, &pd.arm_joints),
        );
    }
    if let Some(c) = &rec.arm_command_raw {
        add(
            "arm command before the guards",
            "command",
            joints(c, &pd.arm_joints),
        );
    }
    if let Some(c) = &rec.clutch {
        add(
            "clutch",
            "clutch",
            vec![one_series("clutch", time, c.iter().copied())],
        );
    }
    if let Some(r) = &rec.exec {
        // Steps without a skill (−1) are gaps, unless no skill ever executes.
        let any = r.iter().any(|&v| v >= 0);
        let values = r
            .iter()
            .map(|&v| if any && v < 0 { f64::NAN } else { v as f64 });
        add(
            "execution index r (gaps: no skill executing)",
            "r",
            vec![one_series("r", time, values)],
        );
    }
    let title = format!(
        "{}: episode {index}, pair {k} ({}) - {} steps, {:.2} s, {}",
        desc.name,
        pd.name,
        summary.steps,
        summary.duration,
        outcome(ep.success)
    );
    let height = TITLE_HEIGHT + PANEL_HEIGHT * panels.len() as u32;
    Figure {
        width: FIGURE_WIDTH,
        height,
        title,
        panels,
    }
}

/// One series per column of `sig` against `time`, named after the joints.
fn joint_series(time: &[f64], sig: &Signal, names: &[String]) -> Vec<Series> {
    (0..sig.cols())
        .map(|j| {
            let name = names
                .get(j)
                .cloned()
                .unwrap_or_else(|| format!("joint {j}"));
            one_series(&name, time, sig.column(j))
        })
        .collect()
}

/// A series named `name` of `values` against `time`.
fn one_series(name: &str, time: &[f64], values: impl Iterator<Item = f64>) -> Series {
    Series {
        name: name.to_string(),
        points: time.iter().copied().zip(values).collect(),
    }
}

/// Marker lines for pair `k`: where its active skill changes (labelled with the new skill's
/// name) and its events and the whole episode's (labelled with the kind), one line per step
/// with the labels joined.
fn markers(ep: &Episode, desc: &DatasetDescription, k: usize) -> Vec<(f64, String)> {
    let mut at: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    let mut push = |step: usize, label: String| {
        let labels = at.entry(step).or_default();
        if !labels.contains(&label) {
            labels.push(label);
        }
    };
    if let Some(skill) = &ep.pairs[k].skill {
        let mut prev = -1;
        for (t, &s) in skill.iter().enumerate() {
            if s != prev {
                push(t, skill_name(desc, s));
                prev = s;
            }
        }
    }
    for e in &ep.events {
        if e.pair.is_some_and(|p| p != k) || UNMARKED.contains(&e.kind) {
            continue;
        }
        let label = match e.kind {
            EventKind::SuccessLabel if e.value >= 0.5 => "success".to_string(),
            EventKind::SuccessLabel => "failure".to_string(),
            _ => e.kind.name().to_string(),
        };
        push(e.step, label);
    }
    at.into_iter()
        .filter_map(|(step, labels)| ep.time.get(step).map(|&t| (t, labels.join(","))))
        .collect()
}
