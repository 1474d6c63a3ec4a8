//! `nestdex view`: one recorded episode, as a short text summary or as PNG figures (one per
//! arm–hand pair) of its signals with markers at skill changes and events.

use std::path::PathBuf;

use clap::Args;
use nestdex_data::Dataset;
use nestdex_plot::episode::{EpisodeSummary, pair_figure};
use nestdex_plot::render_png;
use serde_json::json;

use crate::{CliError, CliResult, Output, fail, usage};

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
    let ds = Dataset::open(&dir)
        .map_err(|e| CliError::Failed(format!("dataset {}: {e}", dir.display())))?;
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
        return usage(format!(
            "episode {index} is out of range: {} has {count}",
            dir.display()
        ));
    }
    let ep = ds
        .episode(index)
        .map_err(|e| CliError::Failed(format!("dataset {}: {e}", dir.display())))?;
    let desc = ds.description();
    let summary = EpisodeSummary::of(&ep, desc);

    let mut files = Vec::new();
    if let Some(out) = &args.png {
        std::fs::create_dir_all(out).map_err(|e| {
            CliError::Failed(format!(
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
        // The hand on the flange as the simulator mounts it.
        let p = nestdex_sim::world::palm_mount();
        let mount = nestdex_plot::rerun_export::HandMount {
            rot: std::array::from_fn(|i| std::array::from_fn(|j| p.rot[(i, j)])),
            pos: [p.pos.x, p.pos.y, p.pos.z],
        };
        let steps = nestdex_plot::rerun_export::export(desc, &ep, path, &mount)?;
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
            return usage(format!(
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
