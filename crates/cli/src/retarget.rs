//! `nestdex retarget`: a recorded landmark sequence → robot hand joint positions.

use clap::Args;
use nestdex_paper::tools::{RetargetSpec, retarget_file};
use std::path::PathBuf;

use crate::{CliResult, Output};

/// Arguments of `nestdex retarget`.
#[derive(Args, Debug)]
pub struct RetargetArgs {
    /// The hand's URDF (default: the config's `urdf_path`; without a config, the built-in hand).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Where the config's relative `urdf_path` is (dex-retargeting's `assets/robots/hands`).
    #[arg(long, conflicts_with = "urdf")]
    urdf_dir: Option<PathBuf>,
    /// A dex-retargeting config (YAML: vector, position or DexPilot). Default: the built-in hand's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Landmarks CSV: `frame,x0,y0,z0,…,x20,y20,z20`, wrist-frame landmarks in metres.
    #[arg(long)]
    keypoints: PathBuf,
    /// Output CSV: `frame,<joints in URDF order>,solved` (0: landmarks unusable, row held).
    #[arg(long)]
    out: PathBuf,
    /// Write the raw solutions, without the config's low-pass filter.
    #[arg(long)]
    no_filter: bool,
    /// Draw the human target vectors beside the robot's for 4 frames as PNGs in this directory.
    #[arg(long)]
    png: Option<PathBuf>,
}

/// Runs `nestdex retarget`.
pub fn run(a: RetargetArgs) -> CliResult<Output> {
    let r = retarget_file(&RetargetSpec {
        urdf: a.urdf,
        urdf_dir: a.urdf_dir,
        config: a.config,
        keypoints: a.keypoints,
        out: a.out,
        no_filter: a.no_filter,
        png: a.png,
    })?;
    Ok(Output::of(&r))
}
