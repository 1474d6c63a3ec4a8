//! `nestdex jerk TRAJ.csv`: P95 absolute joint jerk.

use std::path::PathBuf;

use clap::Args;
use nestdex_paper::tools::{JerkSpec, jerk_file};

use crate::{CliResult, Output};

/// Arguments of `nestdex jerk`.
#[derive(Args, Debug)]
pub struct JerkArgs {
    /// CSV with a header, a first column `t` (seconds) and one column per joint.
    traj: PathBuf,
    /// Resampling rate in Hz.
    #[arg(long, default_value_t = 100.0)]
    rate: f64,
    /// Savitzky–Golay window in seconds (0.21 s at 100 Hz is 21 samples).
    #[arg(long, default_value_t = 0.21)]
    window: f64,
    /// Savitzky–Golay polynomial order (≥ 3).
    #[arg(long, default_value_t = 3)]
    order: usize,
    /// Write the resampled jerk of every joint to this CSV.
    #[arg(long)]
    series: Option<PathBuf>,
}

/// Runs `nestdex jerk`.
pub fn run(a: JerkArgs) -> CliResult<Output> {
    let r = jerk_file(&JerkSpec {
        traj: a.traj,
        rate: a.rate,
        window: a.window,
        order: a.order,
        series: a.series,
    })?;
    Ok(Output::of(&r))
}
