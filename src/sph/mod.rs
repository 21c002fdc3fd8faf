//! The particle engine: storage, kernels, neighbour search, the explicit step, setup from a
//! scene and the run loop.

pub mod bench;
pub mod domain;
pub mod kernel;
pub mod neighbors;
pub mod particles;
pub mod run;
pub mod setup;
pub mod solver;
