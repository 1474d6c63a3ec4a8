//! `nestdex retarget`: a recorded landmark sequence → robot hand joint positions.

use std::path::PathBuf;

use clap::Args;
use nestdex_kinematics::{KinematicTree, robots};
use nestdex_retarget::landmark_csv::LandmarkSequence;
use nestdex_retarget::{RetargetConfig, SequenceRetargeter};
use serde_json::json;

use crate::{CliError, CliResult, Output};
use nestdex_paper::table::write_columns;

/// Arguments of `nestdex retarget`.
#[derive(Args, Debug)]
pub struct RetargetArgs {
    /// The robot hand's URDF (default: the config's `urdf_path`, relative to the config file;
    /// without a config, the project's built-in 20-DoF hand).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// A dex-retargeting vector config (YAML). Default: the built-in hand's config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Landmarks CSV: `frame,x0,y0,z0,…,x20,y20,z20`, wrist-frame landmarks in metres.
    #[arg(long)]
    keypoints: PathBuf,
    /// Output CSV: `frame,<joint names in URDF order>,solved` (`solved` 0: the frame's
    /// landmarks were missing or unusable and its row repeats the previous solution).
    #[arg(long)]
    out: PathBuf,
    /// Write the raw solutions, without the config's low-pass filter.
    #[arg(long)]
    no_filter: bool,
}

fn err<E: std::fmt::Display>(context: &str) -> impl FnOnce(E) -> CliError + '_ {
    move |e| CliError::Failed(format!("{context}: {e}"))
}

/// Runs `nestdex retarget`.
pub fn run(args: RetargetArgs) -> CliResult<Output> {
    let (config, tree): (RetargetConfig, KinematicTree) = match &args.config {
        Some(path) => {
            let (cfg, dir) = RetargetConfig::from_yaml_file(path).map_err(err("config"))?;
            let tree = cfg
                .load_tree(&dir, args.urdf.as_deref())
                .map_err(err("robot description"))?;
            (cfg, tree)
        }
        None => {
            let tree = match &args.urdf {
                Some(p) => KinematicTree::from_urdf_file(p).map_err(err("robot description"))?,
                None => robots::hand(),
            };
            (RetargetConfig::builtin_hand(), tree)
        }
    };
    let solver = config.build(tree).map_err(err("config"))?;
    let alpha = if args.no_filter {
        None
    } else {
        config.filter_alpha()
    };
    let src = args.keypoints.display().to_string();
    let landmarks =
        LandmarkSequence::read(&args.keypoints).map_err(|e| CliError::Failed(e.to_string()))?;
    let names: Vec<String> = solver.tree().dof_names().map(str::to_string).collect();
    let dof = names.len();
    let mut seq = SequenceRetargeter::new(solver, alpha);
    let out = seq.retarget_all(&landmarks).map_err(err(&src))?;
    let frame_col: Vec<f64> = out.frames.iter().map(|&f| f as f64).collect();
    let solved_col: Vec<f64> = out.solved.iter().map(|&s| f64::from(u8::from(s))).collect();
    let out_cols = out.joints;
    let mut header = vec!["frame".to_string()];
    header.extend(names.iter().cloned());
    header.push("solved".into());
    let mut cols: Vec<&[f64]> = vec![&frame_col];
    cols.extend(out_cols.iter().map(Vec::as_slice));
    cols.push(&solved_col);
    write_columns(&args.out, &header, &cols)?;
    let s = seq.stats();
    let median = s.solve_time_percentile(50.0).unwrap_or(f64::NAN) * 1e6;
    let p99 = s.solve_time_percentile(99.0).unwrap_or(f64::NAN) * 1e6;
    let mean_err = s.mean_error().unwrap_or(f64::NAN);
    let text = format!(
        "{src}: {} frames, {} solved, {} skipped (missing or non-finite landmarks)\n\
         solve time per frame: median {median:.1} µs, p99 {p99:.1} µs\n\
         mean key-vector error: {:.2} mm\nwrote {} ({dof} joints)",
        s.frames,
        s.solved,
        s.skipped,
        mean_err * 1e3,
        args.out.display()
    );
    Ok(Output {
        text,
        json: json!({
            "frames": s.frames,
            "solved": s.solved,
            "skipped": s.skipped,
            "median_solve_us": median,
            "p99_solve_us": p99,
            "mean_error_m": mean_err,
            "joints": names,
        }),
    })
}
