//! `nestdex view`: one recorded episode, as a short text summary or as PNG figures (one per
//! arm–hand pair) of its signals with markers at skill changes and events.

use std::path::PathBuf;

use clap::Args;
use nestdex_paper::tools::{ViewSpec, view};
use nestdex_plot::rerun_export::HandMount;

use crate::{CliResult, Output};

/// Arguments of `nestdex view`.
#[derive(Args, Debug)]
pub struct ViewArgs {
    /// The dataset directory, or DIR:N for its episode N.
    #[arg(value_name = "EPISODE")]
    source: String,
    /// Index of the episode in the dataset (default: N of DIR:N, else 0).
    #[arg(long = "episode", value_name = "N")]
    index: Option<usize>,
    /// Write one figure per arm–hand pair k as OUTDIR/episode{N}_pair{k}.png (OUTDIR created).
    #[arg(long, value_name = "OUTDIR")]
    png: Option<PathBuf>,
    /// Write the episode as a rerun recording (link poses from forward kinematics, wrist
    /// frames, every signal as scalars, events); needs a build with `--features rerun`.
    #[arg(long, value_name = "FILE")]
    rrd: Option<PathBuf>,
}

/// Runs `nestdex view`.
pub fn run(a: ViewArgs) -> CliResult<Output> {
    // The hand on the flange as the simulator mounts it.
    let p = nestdex_sim::world::palm_mount();
    let mount = HandMount {
        rot: std::array::from_fn(|i| std::array::from_fn(|j| p.rot[(i, j)])),
        pos: [p.pos.x, p.pos.y, p.pos.z],
    };
    let r = view(&ViewSpec {
        source: a.source,
        index: a.index,
        png: a.png,
        rrd: a.rrd,
        mount,
    })?;
    Ok(Output::of(&r))
}
