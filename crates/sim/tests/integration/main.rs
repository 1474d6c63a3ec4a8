//! The crate's integration tests, one test binary (each module was a binary of its own;
//! one binary links the dependencies once). Tests that install a counting global
//! allocator stay binaries of their own.

mod demos;
mod devices;
mod human;
#[cfg(feature = "mujoco")]
mod mujoco;
#[cfg(feature = "mujoco")]
mod mujoco_engine;
mod physics;
mod tasks;
