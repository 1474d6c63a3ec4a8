//! One recorded episode, as a short summary ([`EpisodeSummary`]) or as one figure per arm–hand
//! pair ([`pair_figure`]) of its signals, with markers at skill changes and events
//! (`nestdex view`).

use std::collections::BTreeMap;

use nestdex_data::{Dataset, DatasetDescription, Episode, EventKind, PairRecord, Signal};

use crate::figure::{Figure, Panel, PanelKind, Series};

/// Width of an episode figure in pixels.
pub const FIGURE_WIDTH: u32 = 1400;
/// Height of an episode figure's title band, in pixels.
pub const TITLE_HEIGHT: u32 = 40;
/// Height of each panel of an episode figure, in pixels.
pub const PANEL_HEIGHT: u32 = 250;

/// Event kinds too frequent to mark with a line (the clutch direction changes often, a guard
/// may clamp every step); they are counted in the summary, and the clutch and execution-index
/// panels show them.
const UNMARKED: [EventKind; 4] = [
    EventKind::Forward,
    EventKind::Backward,
    EventKind::Hold,
    EventKind::GuardClamp,
];

/// What a summary of an episode says: its length, its events and skills, its signals.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// Control steps.
    pub steps: usize,
    /// Last time stamp minus the first, in seconds.
    pub duration: f64,
    /// Event counts by kind name.
    pub event_kinds: BTreeMap<String, usize>,
    /// Names of the skills that were active, in order of first use (from the pairs' skill
    /// signals, else the episode's `skill` metadata).
    pub skills: Vec<String>,
    /// Per pair: the names of the signals it recorded.
    pub signals: Vec<Vec<&'static str>>,
}

impl EpisodeSummary {
    /// The summary of `ep`, a member of the dataset described by `desc`.
    pub fn of(ep: &Episode, desc: &DatasetDescription) -> EpisodeSummary {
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
        EpisodeSummary {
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

    /// A few lines for people about episode `index` of `ds`.
    pub fn text(&self, ep: &Episode, ds: &Dataset, index: usize) -> String {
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
pub fn signal_names(rec: &PairRecord) -> Vec<&'static str> {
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
pub fn skill_name(desc: &DatasetDescription, s: i64) -> String {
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
pub fn outcome(success: Option<bool>) -> &'static str {
    match success {
        Some(true) => "success",
        Some(false) => "failure",
        None => "not labelled",
    }
}

/// The figure of pair `k` of episode `index`: one panel per recorded signal over time, markers
/// at skill changes and events. `k` must be a pair of `ep` (panics otherwise).
pub fn pair_figure(
    ep: &Episode,
    desc: &DatasetDescription,
    index: usize,
    k: usize,
    summary: &EpisodeSummary,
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
pub fn markers(ep: &Episode, desc: &DatasetDescription, k: usize) -> Vec<(f64, String)> {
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
