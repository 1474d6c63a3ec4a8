//! # NestDex
//!
//! Nested policy learning with copilot-assisted teleoperation for dexterous manipulation: the
//! facade crate re-exporting the NestDex library crates under one name. Depend on a single crate
//! (say `nestdex-ensemble`) if that is all you need.
//!
//! Features: none by default — the control stack (`core`, `ensemble`, `clutch`, `kinematics`,
//! `retarget`, `hardware`, `copilot`, `eval`, `data`, and `select` without its HTTP client);
//! `learn` adds `nn`, `vision`, `act` and `hvae` (candle); `sim` the embedded simulator; `vlm`
//! the vision-language-model selector's HTTP client; `plots` the PNG figures and episode views;
//! `lerobot` the LeRobot v3 dataset export; `paper` the experiments, training runs and pipeline
//! (`nestdex-paper`);
//! `full` all of them.
//!
//! ```
//! use nestdex::ensemble::TemporalEnsembler;
//! use nestdex::core::{ActionChunk, Ensembler};
//!
//! let mut ens = TemporalEnsembler::new(3, 1, 0.01)?;
//! ens.add(&ActionChunk::from_rows(3, 1, vec![1.0, 2.0, 3.0])?)?;
//! let mut cmd = [0.0];
//! ens.next(&mut cmd)?;
//! assert_eq!(cmd, [1.0]);
//! # Ok::<(), nestdex::core::Error>(())
//! ```

#[cfg(feature = "learn")]
pub use nestdex_act as act;
pub use nestdex_clutch as clutch;
pub use nestdex_copilot as copilot;
pub use nestdex_core as core;
pub use nestdex_data as data;
pub use nestdex_ensemble as ensemble;
pub use nestdex_eval as eval;
pub use nestdex_hardware as hardware;
#[cfg(feature = "learn")]
pub use nestdex_hvae as hvae;
pub use nestdex_kinematics as kinematics;
#[cfg(feature = "lerobot")]
pub use nestdex_lerobot as lerobot;
#[cfg(feature = "learn")]
pub use nestdex_nn as nn;
#[cfg(feature = "paper")]
pub use nestdex_paper as paper;
#[cfg(feature = "plots")]
pub use nestdex_plot as plot;
pub use nestdex_retarget as retarget;
pub use nestdex_select as select;
#[cfg(feature = "sim")]
pub use nestdex_sim as sim;
#[cfg(feature = "learn")]
pub use nestdex_vision as vision;

/// The code blocks of `docs/hardware.md` compile and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../docs/hardware.md")]
mod hardware_guide {}
