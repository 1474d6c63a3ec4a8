//! Ctrl-C (SIGINT) and SIGTERM for a process that runs NestDex's loops (the `nestdex`
//! command, or a team's own binary): after [`install`], the first asks the running loop to
//! stop cleanly through [`stop_flag`] — an episode
//! ends at its current step with the last safe commands sent and is saved with a stop event
//! and the `interrupted` outcome; training saves its checkpoint at the current step — after
//! which the command prints its summary and exits with [`exit_code`]: 130 (SIGINT) or 143
//! (SIGTERM). A second signal exits at once.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use nestdex_core::StopFlag;

struct Flags {
    int: Arc<AtomicBool>,
    term: Arc<AtomicBool>,
    stop: StopFlag,
}

static FLAGS: OnceLock<Flags> = OnceLock::new();

/// Installs the handlers (once per process; later calls do nothing).
pub fn install() -> std::io::Result<()> {
    if FLAGS.get().is_some() {
        return Ok(());
    }
    use signal_hook::consts::{SIGINT, SIGTERM};
    let any = Arc::new(AtomicBool::new(false));
    let int = Arc::new(AtomicBool::new(false));
    let term = Arc::new(AtomicBool::new(false));
    // Registered first, so they see the flag as it was before this signal: set only by an
    // earlier one.
    signal_hook::flag::register_conditional_shutdown(SIGINT, 130, Arc::clone(&any))?;
    signal_hook::flag::register_conditional_shutdown(SIGTERM, 143, Arc::clone(&any))?;
    for (sig, own) in [(SIGINT, &int), (SIGTERM, &term)] {
        signal_hook::flag::register(sig, Arc::clone(&any))?;
        signal_hook::flag::register(sig, Arc::clone(own))?;
    }
    let _ = FLAGS.set(Flags {
        int,
        term,
        stop: StopFlag::from_atomic(any),
    });
    Ok(())
}

/// The flag the handlers set (a fresh, never-set one when none are installed).
pub fn stop_flag() -> StopFlag {
    FLAGS.get().map(|f| f.stop.clone()).unwrap_or_default()
}

/// The exit status the received signal asks for: 130 after SIGINT, 143 after SIGTERM.
pub fn exit_code() -> Option<i32> {
    let f = FLAGS.get()?;
    if f.int.load(Ordering::SeqCst) {
        Some(130)
    } else if f.term.load(Ordering::SeqCst) {
        Some(143)
    } else {
        None
    }
}
