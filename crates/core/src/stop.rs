//! A stop request shared between a signal handler (or an operator's button, or a robot stack)
//! and a running loop: the loop polls it once per control step and ends cleanly.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A cloneable, thread-safe "please stop" flag. Every clone shares one state; once requested
/// it stays requested.
///
/// ```
/// let stop = nestdex_core::StopFlag::new();
/// let handler = stop.clone();
/// assert!(!stop.is_requested());
/// handler.request();
/// assert!(stop.is_requested());
/// ```
#[derive(Clone, Debug, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag not yet requested.
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag sharing this atomic (e.g. one a signal handler sets).
    pub fn from_atomic(flag: Arc<AtomicBool>) -> Self {
        StopFlag(flag)
    }

    /// Asks the loops watching this flag to stop.
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was asked for.
    pub fn is_requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}
