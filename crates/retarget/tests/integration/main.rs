//! The crate's integration tests, one test binary (each module was a binary of its own;
//! one binary links the dependencies once). Tests that install a counting global
//! allocator stay binaries of their own.

// Shared with the `dex_parity` example, which also reads the timings.
#[allow(dead_code)]
mod dex_fixture;
mod dex_parity;
mod retargeting;
mod triangulation;
