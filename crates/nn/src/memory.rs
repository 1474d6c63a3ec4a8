//! Keeping freed tensor buffers in the process instead of returning them to the system.
//!
//! candle allocates a fresh buffer for the result of every operation and frees it when the
//! tensor drops. With glibc's default malloc settings, buffers above a dynamic threshold are
//! `mmap`ed and `munmap`ed one by one, and the heap's top is trimmed back to the kernel as soon
//! as it is free, so every training step faults the same pages in again: on the tiny outer
//! policy (H = 100, batch 16, one thread) 570 000 minor page faults in 35 steps, against
//! 52 000 with the buffers kept, and 1.6× the steps per second (`docs/benchmarks.md`).

/// Buffers up to this size come from malloc's heap (glibc's upper limit for the setting on
/// 64-bit systems), so freed ones are reused.
pub const MMAP_THRESHOLD: usize = 32 << 20;
/// Free memory at the top of a heap is returned to the system only beyond this size.
pub const TRIM_THRESHOLD: usize = 1 << 30;

/// Tells the C allocator to keep freed buffers for reuse: allocations up to
/// [`MMAP_THRESHOLD`] are served from the heap, and free memory at a heap's top is released
/// only beyond [`TRIM_THRESHOLD`]. Returns whether the settings were applied: `true` on
/// Linux with glibc (both `mallopt` calls accepted), `false` elsewhere, where it does nothing
/// (other allocators keep freed memory by their own rules).
///
/// The settings are process-wide and cost resident memory only up to the peak a workload
/// already reached. The training loops of `nestdex-act` and `nestdex-hvae` call this once
/// before their first step; a robot stack that runs policies may call it at start-up too.
/// Calling it again changes nothing.
///
/// ```
/// let applied = nestdex_nn::reuse_freed_buffers();
/// assert_eq!(applied, cfg!(all(target_os = "linux", target_env = "gnu")));
/// assert_eq!(nestdex_nn::reuse_freed_buffers(), applied);
/// ```
pub fn reuse_freed_buffers() -> bool {
    static APPLIED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *APPLIED.get_or_init(apply)
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn apply() -> bool {
    let mmap = i32::try_from(MMAP_THRESHOLD).unwrap_or(i32::MAX);
    let trim = i32::try_from(TRIM_THRESHOLD).unwrap_or(i32::MAX);
    // SAFETY: mallopt only changes two of the allocator's tuning parameters under its own
    // lock; it takes plain integers and touches no memory of ours.
    #[allow(unsafe_code)]
    let ok = unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, mmap) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, trim) == 1
    };
    ok
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn apply() -> bool {
    false
}
