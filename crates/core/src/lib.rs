//! # nestdex-core
//!
//! The shared vocabulary of NestDex and the small traits its crates meet through. It depends on
//! no other NestDex crate and on no tensor library, so a team can use the temporal ensembler or
//! the clutch executor without pulling candle.
//!
//! * states: [`JointState`] (positions + efforts), [`ProprioHistory`] (the last h states of
//!   Eq. 4, a fixed-capacity ring buffer), [`ActionChunk`] (H actions, Eq. 1);
//! * meaning-carrying newtypes: [`ExecIndex`], [`SkillId`], [`ClutchReading`], [`Progress`];
//! * [`LeaderFollowerMap`]: per-joint sign, offset and limits from a leader device to a follower;
//! * [`SkillSpec`]: name, selector text, start posture, T_max (Eq. 5), h, H_in, joint names;
//! * the seams: [`ChunkPolicy`], [`Ensembler`], [`ActionCodec`] (with [`IdentityCodec`]),
//!   [`SkillSelector`], [`ImageEncoder`];
//! * [`Error`], the common error vocabulary: every error names what was wrong.
//!
//! ```
//! use nestdex_core::{ActionChunk, ChunkPolicy, Observation, ProprioHistory, Result};
//!
//! /// A policy that predicts "stay where you are" for every future index.
//! struct Hold { dof: usize, horizon: usize }
//!
//! impl ChunkPolicy for Hold {
//!     fn horizon(&self) -> usize { self.horizon }
//!     fn action_dim(&self) -> usize { self.dof }
//!     fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
//!         let latest = obs.history.latest().expect("history is filled before predicting");
//!         for i in 0..self.horizon {
//!             out.row_mut(i).copy_from_slice(&latest[..self.dof]); // the q part of [q, effort]
//!         }
//!         Ok(())
//!     }
//! }
//!
//! let mut history = ProprioHistory::new(2, 4)?; // h = 2 states of [q (2), effort (2)]
//! history.push_parts(&[&[0.1, 0.2], &[0.0, 0.5]])?;
//! let mut policy = Hold { dof: 2, horizon: 3 };
//! let mut chunk = ActionChunk::zeros(3, 2);
//! policy.predict(&Observation::proprio(&history), &mut chunk)?;
//! assert_eq!(chunk.row(2), &[0.1, 0.2]);
//! # Ok::<(), nestdex_core::Error>(())
//! ```

pub mod error;
pub mod mapping;
pub mod names;
pub mod rng;
pub mod skill;
pub mod state;
pub mod stop;
pub mod traits;
pub mod types;

pub use error::{BoxError, Error, Result, all_finite, check_finite, check_len, rows_of};
pub use mapping::{JointMap, LeaderFollowerMap};
pub use names::{edit_distance, nearest, suggest_field};
pub use rng::SplitMix64;
pub use skill::SkillSpec;
pub use state::{ActionChunk, JointState, ProprioHistory};
pub use stop::StopFlag;
pub use traits::{
    ActionCodec, Blocking, ChunkPolicy, Ensembler, IdentityCodec, ImageEncoder, ImageView,
    Observation, RgbImage, SelectionService, SkillSelector, Tokens,
};
pub use types::{ClutchReading, ExecIndex, Progress, SkillId};
