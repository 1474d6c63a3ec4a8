//! Figures of NestDex runs, as PNG files that need no system fonts:
//!
//! * [`figure`]: a [`Figure`] is a title over [`Panel`]s stacked vertically, each a set of
//!   line [`Series`] or a categorical strip plot of [`StripPoint`]s (the experiments'
//!   per-trial results), with vertical markers; [`render_png`] writes it atomically, and
//!   [`encode_png`] returns the file's bytes. Text is drawn with a built-in bitmap font.
//! * [`episode`]: one recorded episode as an [`EpisodeSummary`] and one figure per arm–hand
//!   pair ([`episode::pair_figure`]) of every signal it recorded, with markers at skill
//!   changes and events (what `nestdex view` shows).
//! * [`retarget`]: one retargeted frame's human target vectors beside the robot's, in the x–z
//!   and y–z planes of the hand's root frame (what `nestdex retarget --png` draws).
//! * [`rerun_export`]: the episode as a recording for the rerun viewer (`rerun` feature).
//!
//! Every failure is a [`PlotError`] naming the problem: a figure too small or without finite
//! data is refused before anything is drawn.
//!
//! ```
//! use nestdex_plot::{Figure, Panel, PanelKind, Series, encode_png};
//!
//! let sine = Series {
//!     name: "sin".into(),
//!     points: (0..100).map(|i| (i as f64 * 0.1, (i as f64 * 0.1).sin())).collect(),
//! };
//! let fig = Figure {
//!     width: 400,
//!     height: 240,
//!     title: "one panel".into(),
//!     panels: vec![Panel {
//!         title: "a sine".into(),
//!         x_label: "t (s)".into(),
//!         y_label: "y".into(),
//!         kind: PanelKind::Lines(vec![sine]),
//!         vlines: vec![(5.0, "half".into())],
//!     }],
//! };
//! let png = encode_png(&fig)?;
//! assert_eq!(&png[1..4], b"PNG");
//!
//! // A panel with nothing finite to draw is refused by name.
//! let mut empty = fig.clone();
//! empty.panels[0].kind = PanelKind::Lines(vec![Series { name: "nan".into(), points: vec![(f64::NAN, 1.0)] }]);
//! let err = encode_png(&empty).unwrap_err().to_string();
//! assert!(err.contains("no finite data"), "{err}");
//! # Ok::<(), nestdex_plot::PlotError>(())
//! ```

use std::path::PathBuf;

pub mod episode;
pub mod figure;
pub mod rerun_export;
pub mod retarget;

pub use episode::EpisodeSummary;
pub use figure::{
    Figure, MAX_LEGEND, PALETTE, Panel, PanelKind, Series, StripPoint, encode_png, render_png,
};

/// What can go wrong making a figure.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The figure cannot be drawn as given (no panels, too small or too large, a panel without
    /// finite data, a strip point of an unknown category); the message names it.
    #[error("{0}")]
    Figure(String),
    /// The drawing library or the PNG encoder failed.
    #[error("drawing the figure: {0}")]
    Draw(String),
    /// The file could not be written.
    #[error("cannot write {}: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The rerun SDK refused the recording.
    #[error("rerun export {}: {message}", path.display())]
    Rerun {
        /// The recording file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// This build has no rerun export.
    #[error(
        "cannot write {}: this nestdex was built without the `rerun` feature (cargo run --release -p nestdex-cli --features rerun -- view … --rrd FILE)",
        path.display()
    )]
    NoRerun {
        /// The recording file that was asked for.
        path: PathBuf,
    },
}

/// `Result` of this crate.
pub type Result<T> = std::result::Result<T, PlotError>;
