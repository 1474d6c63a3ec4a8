//! tmp
pub use nestdex_core as core;
