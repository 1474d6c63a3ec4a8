//! # nestdex-data
//!
//! NestDex datasets on disk and the training samples built from them.
//!
//! * A dataset is a directory: `dataset.json` ([`DatasetDescription`]: name, control rate,
//!   arm–hand pairs with joint names, skills, cameras, free-form `meta`; schema version
//!   [`SCHEMA_VERSION`]) and one `episode_NNNNNN.safetensors` per [`Episode`]. Python reads an
//!   episode with `safetensors.numpy.load_file` and nothing else.
//! * [`Dataset`] creates, opens (validating), appends (validating, atomically: temp file, fsync,
//!   rename, fsync directory), reads and summarises ([`DatasetInfo`]).
//! * [`Episode`] holds f64 [`Signal`]s (`[T, D]` row-major) per pair — hand q/effort/command
//!   before and after the guards, arm q/effort/command, clutch, skill and execution index —
//!   [`Event`]s, the success label, [`CameraFrames`] and string metadata. Reading checks every
//!   tensor's presence, dtype and shape, finiteness and strictly increasing time; every error
//!   names the file and the tensor or field. Written episodes read back bit for bit.
//! * [`InnerWindows`]: the Eq. 4 samples of the inner hand policies (h states → the next H_in
//!   measured positions). [`OuterSamples`]: images, arm–hand states and the H sent commands (with
//!   padding mask) for the outer policy. Both fill caller buffers without allocating.
//! * [`NormStats`]: per-feature mean/std with a std floor, saved as JSON beside a model.
//!
//! The tensor names, dtypes and shapes are in [`format::names`] and `docs/data-format.md`.
//!
//! ```
//! use nestdex_data::{Dataset, DatasetDescription, Episode, InnerWindows, Signal};
//!
//! let dir = std::env::temp_dir().join(format!("nestdex-data-doc-{}", std::process::id()));
//! # let _ = std::fs::remove_dir_all(&dir);
//! let joints = vec!["thumb".to_string(), "index".to_string()];
//! let description = DatasetDescription::skill_demos("grasp-demos", 100.0, "right", joints, vec!["grasp".into()]);
//! let mut ds = Dataset::create(&dir, description)?;
//!
//! // A 6-step skill demonstration at 100 Hz: q closes linearly, effort grows.
//! let time: Vec<f64> = (0..6).map(|t| t as f64 * 0.01).collect();
//! let q = Signal::from_fn(6, 2, |t, j| 0.1 * t as f64 + j as f64);
//! let effort = Signal::from_fn(6, 2, |t, _| 0.5 * t as f64);
//! let demo = Episode::skill_demo(time, q, effort);
//! assert_eq!(ds.append(&demo)?, 0);
//!
//! let ds = Dataset::open(&dir)?;
//! let episodes = ds.load_all()?;
//! assert_eq!(episodes[0], demo);
//!
//! // Eq. 4 windows with h = 2, H_in = 3: t ∈ {1, 2}.
//! let windows = InnerWindows::from_episodes(&episodes, 0, 2, 3)?;
//! assert_eq!(windows.len(), 2);
//! let mut obs = vec![0.0f32; windows.obs_len()]; // 2 × [q (2), effort (2)]
//! let mut target = vec![0.0f32; windows.target_len()]; // q_{t+1} … q_{t+3}
//! windows.fill(0, &mut obs, &mut target)?;
//! assert_eq!(windows.sample(0)?, (0, 1));
//! assert_eq!(target[..2], [0.2f32, 1.2]);
//! assert_eq!(ds.info()?.total_steps, 6);
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok::<(), nestdex_data::Error>(())
//! ```

pub mod atomic;
pub mod dataset;
pub mod description;
pub mod episode;
pub mod error;
pub mod format;
pub mod inner;
pub mod norm;
pub mod outer;
pub mod pause;
pub mod signal;

pub use dataset::{DATASET_FILE, Dataset, DatasetInfo, episode_file_name, parse_episode_file_name};
pub use description::{CameraDescription, DatasetDescription, PairDescription, SCHEMA_VERSION};
pub use episode::{
    CameraFrames, Episode, Event, EventKind, META_FAULT_REASON, META_OPERATOR, META_SCENE_STATE,
    META_TASK, PairRecord,
};
pub use error::{Error, Result};
pub use format::names;
pub use inner::{InnerWindows, Trajectory};
pub use norm::{DEFAULT_STD_FLOOR, NormAccumulator, NormStats};
pub use outer::OuterSamples;
pub use pause::PauseRule;
pub use signal::Signal;
