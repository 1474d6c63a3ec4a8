//! Test helpers shared by the NestDex crates (not published).
//!
//! * [`CountingAllocator`] — a global allocator that counts heap allocations per thread, so a test
//!   can assert that a hot path (an ensembler step, a clutch cycle) allocates nothing.
//! * [`shared_dir`] — where the third-party fixtures (`../shared/robots`, `../shared/data`) live,
//!   or `None` with a printed skip message when they are absent.
//!
//! ```
//! use nestdex_testkit::CountingAllocator;
//! // In a test binary: `#[global_allocator] static A: CountingAllocator = CountingAllocator;`
//! let n = CountingAllocator::count_in(|| { let v = vec![1u8; 4]; std::hint::black_box(v); });
//! // Without the global allocator installed nothing is counted, so n is 0 here.
//! assert_eq!(n, 0);
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

/// A global allocator that forwards to [`System`] and counts allocations on the calling thread.
///
/// Counting is per thread, so tests running in parallel in the same binary do not disturb each
/// other.
pub struct CountingAllocator;

// SAFETY: every method forwards to `System` unchanged; the counter is a const-initialised
// thread-local `Cell`, which never allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded with the caller's pointer, layout and size.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's pointer and layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

impl CountingAllocator {
    /// Allocations made so far on this thread (only counts while installed as global allocator).
    pub fn allocations() -> u64 {
        ALLOCS.with(|c| c.get())
    }

    /// Runs `f` and returns how many heap allocations (including reallocations) it made on this
    /// thread.
    pub fn count_in<F: FnOnce()>(f: F) -> u64 {
        let before = Self::allocations();
        f();
        Self::allocations() - before
    }
}

/// The project's `../shared` fixture directory (beside the repository root), if present.
///
/// Looked up at run time: `NESTDEX_SHARED` if set, else the first ancestor of the running test's
/// `CARGO_MANIFEST_DIR` (or of the current directory) that has a `shared/robots` folder. When
/// none is found this prints `skipping <test>: ../shared not found` and returns `None`, so a test
/// can `let Some(dir) = shared_dir("name") else { return };`.
pub fn shared_dir(test: &str) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("NESTDEX_SHARED") {
        let p = PathBuf::from(p);
        if p.is_dir() {
            return Some(p);
        }
    }
    let start = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::current_dir().ok());
    if let Some(start) = start {
        for dir in start.ancestors() {
            let candidate = dir.join("shared");
            if candidate.join("robots").is_dir() {
                return Some(candidate);
            }
        }
    }
    eprintln!(
        "skipping {test}: fixture directory ../shared not found (set NESTDEX_SHARED to point at it)"
    );
    None
}
