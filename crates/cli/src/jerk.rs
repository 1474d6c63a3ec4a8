//! `nestdex jerk TRAJ.csv`: P95 absolute joint jerk.

use std::path::PathBuf;

use clap::Args;
use nestdex_eval::{JerkConfig, p95_jerk};
use serde_json::json;

use crate::{CliResult, Output, fail, usage};
use nestdex_paper::table::{Table, write_columns};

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
pub fn run(args: JerkArgs) -> CliResult<Output> {
    if args.order < 3 {
        return usage(format!(
            "--order {0}: invalid order = {0}: must be at least 3 (a lower polynomial has no third derivative)",
            args.order
        ));
    }
    for (flag, v) in [("--rate", args.rate), ("--window", args.window)] {
        if !(v.is_finite() && v > 0.0) {
            return usage(format!("{flag} {v}: must be a finite positive number"));
        }
    }
    let src = args.traj.display().to_string();
    let table = Table::read(&args.traj)?;
    if table.names[0] != "t" {
        return fail(format!(
            "{src}: the first column must be 't' (seconds), found '{}'",
            table.names[0]
        ));
    }
    if table.names.len() < 2 {
        return fail(format!("{src}: no joint columns after 't'"));
    }
    let times = table.column("t", &src)?;
    let joints = &table.columns[1..];
    let cfg = JerkConfig {
        rate_hz: args.rate,
        window_s: args.window,
        order: args.order,
    };
    let report = p95_jerk(times, joints, &cfg)
        .map_err(|e| crate::CliError::Failed(format!("{src}: {e}")))?;
    let samples = report.jerk.first().map_or(0, Vec::len);
    if let Some(out) = &args.series {
        let t: Vec<f64> = (0..samples)
            .map(|k| times[0] + k as f64 / args.rate)
            .collect();
        let mut cols: Vec<&[f64]> = vec![&t];
        cols.extend(report.jerk.iter().map(Vec::as_slice));
        write_columns(out, &table.names, &cols)?;
    }
    let text = format!(
        "{src}: {} joints, {samples} samples at {} Hz, Savitzky–Golay window {} samples, order {}\nP95 |jerk| = {}",
        joints.len(),
        args.rate,
        report.window,
        args.order,
        report.p95
    );
    Ok(Output {
        text,
        json: json!({
            "p95": report.p95,
            "window_samples": report.window,
            "rate": args.rate,
            "order": args.order,
            "joints": joints.len(),
            "samples": samples,
        }),
    })
}
