//! (crate documentation is written when the crate is complete)
