//! `nestdex retarget`: a recorded landmark sequence → robot hand joint positions.

use std::path::PathBuf;

use clap::Args;
use nestdex_paper::tools::{RetargetSpec, retarget_file};

use crate::{CliResult, Output};

/// Arguments of `nestdex retarget`.
#[derive(Args, Debug)]
pub struct RetargetArgs {
    /// The robot hand's URDF (default: the config's `urdf_path`, relative to the config file;
    /// without a config, the project's built-in 20-DoF hand).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// The directory the config's relative `urdf_path` is under (dex-retargeting's
    /// `set_default_urdf_dir`; for its repository, `assets/robots/hands`).
    #[arg(long, conflicts_with = "urdf")]
    urdf_dir: Option<PathBuf>,
    /// A dex-retargeting config (YAML: vector, position or DexPilot). Default: the built-in hand's.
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

/// Runs `nestdex retarget`.
pub fn run(a: RetargetArgs) -> CliResult<Output> {
    let r = retarget_file(&RetargetSpec {
        urdf: a.urdf,
        urdf_dir: a.urdf_dir,
        config: a.config,
        keypoints: a.keypoints,
        out: a.out,
        no_filter: a.no_filter,
    })?;
    Ok(Output::of(&r))
}
