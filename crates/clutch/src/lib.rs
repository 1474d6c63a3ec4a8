//! # nestdex-clutch
//!
//! Clutch-guided inner-policy execution (NestDex Section 4.2), generic over
//! [`nestdex_core::ChunkPolicy`] and [`nestdex_core::Ensembler`]:
//!
//! * Eq. 6, [`ClutchMap::progress`]: p_t = clip((c_t − c_start)/(c_end − c_start), 0, 1), either
//!   direction of the clutch axis;
//! * Eq. 7, [`target_index`]: s_t = ⌊p_t·(T_max − 1)⌋, with c_t = c_end giving T_max − 1 exactly;
//! * Eq. 8, [`ClutchExecutor::step`]: the current index r moves at most one step per cycle
//!   towards s_t; forward steps query the policy and execute the ensembled command, backward
//!   steps replay the trajectory buffer, holds re-send buffer\[r\];
//! * reversal clears the ensembler and keeps the buffer; arrival at r = 0 is reported as
//!   [`Event::Reselect`], the only moment [`ClutchExecutor::select`] accepts a new skill;
//! * [`ReplayPolicy`]: a fixed command trajectory as a chunk policy (the replay baseline).
//!
//! ```
//! use nestdex_clutch::{ClutchExecutor, ClutchMap, Event, ExecutorConfig, ReplayPolicy, SkillSlot};
//! use nestdex_core::{ClutchReading, ExecIndex, SkillId, SkillSpec};
//! use nestdex_ensemble::TemporalEnsembler;
//!
//! // A one-joint skill whose demonstration closes from 0.0 to 0.9 over 10 indices.
//! let demo: Vec<Vec<f64>> = (0..10).map(|i| vec![0.1 * i as f64]).collect();
//! let spec = SkillSpec {
//!     name: "grasp".into(), description: "close the hand".into(),
//!     start_posture: vec![0.0], t_max: 10, history_len: 1, chunk_horizon: 4,
//!     joint_names: vec!["j0".into()],
//! };
//! let slot = SkillSlot {
//!     spec,
//!     policy: ReplayPolicy::new(&demo, 4)?,
//!     ensembler: TemporalEnsembler::new(4, 1, 0.01)?,
//! };
//! let config = ExecutorConfig::new(ClutchMap::new(0.0, 1.0)?);
//! let mut ex = ClutchExecutor::new(config, vec![slot], SkillId(0))?;
//!
//! // Start-up reports the reselection moment once, then the clutch is squeezed fully.
//! assert_eq!(ex.step(ClutchReading(0.0), &[0.0], &[0.0])?.event, Event::Reselect);
//! for r in 1..=9 {
//!     let step = ex.step(ClutchReading(1.0), &[0.0], &[0.0])?;
//!     assert_eq!((step.event, step.index), (Event::Forward, ExecIndex(r)));
//! }
//! assert_eq!(ex.step(ClutchReading(1.0), &[0.0], &[0.0])?.event, Event::AtEnd);
//! // Releasing the clutch walks back through the buffer, one index per cycle.
//! let back = ex.step(ClutchReading(0.0), &[0.0], &[0.0])?;
//! assert_eq!((back.event, back.index), (Event::Backward, ExecIndex(8)));
//! assert_eq!(ex.buffer_len(), 9);
//! # Ok::<(), nestdex_core::Error>(())
//! ```

mod executor;
mod map;
mod replay;

pub use executor::{ClutchExecutor, Event, ExecutorConfig, SkillSlot, Step};
pub use map::{ClutchMap, INDEX_ROUNDING_TOLERANCE, target_index};
pub use replay::ReplayPolicy;
