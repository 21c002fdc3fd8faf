//! The integration tests, one module a file, in one test binary: the release profile's fat LTO
//! links it once instead of once a file (the build's longest part), and one harness keeps both
//! cores busy across the files' long tests instead of idling at the end of each file. Run one
//! file's tests with `cargo test --release --test suite walls::` (the fast tier) or
//! `cargo test --release --test suite walls:: -- --ignored` (its long tier). `tests/alloc.rs`,
//! which installs a counting global allocator, stays a binary of its own.

mod common;

mod cli;
mod element;
mod export;
mod fuzz;
mod implicit;
mod material;
mod reliability;
mod scenes;
mod sph;
mod stability;
mod studies;
mod walls;
