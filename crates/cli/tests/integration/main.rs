//! The crate's integration tests, one test binary (each module was a binary of its own;
//! one binary links the dependencies once). Tests that install a counting global
//! allocator stay binaries of their own.

#[path = "../common/mod.rs"]
mod common;

mod cli;
mod collect;
mod demos;
mod embed;
mod fuzz;
mod learn;
mod mujoco;
mod pipeline;
mod retarget;
mod sim;
mod view;
