//! The particle engine: storage, kernels, neighbour search, the passes of the explicit step, the
//! mirror-ghost wall method and the solver that runs them in order. It imports nothing of the
//! scene, the run driver or the output.
//!
//! - [`config`] (the crate's `config`, shared with the scene): the solver's settings and the
//!   periodic box; [`state`]: particles, lists and the clock;
//! - [`particles`], [`kernel`], [`neighbors`]: storage, kernels, Verlet lists; [`timestep`]: the explicit limits; [`reduce`]: deterministic sums;
//! - [`pairs`]: the one pair loop, generic over the neighbour source;
//! - [`passes`]: gradient, material, forces, shifting, integration;
//! - [`boundary`]: ghosts, contact, friction;
//! - [`solver`]: the step; [`diagnostics`]: what a run reports of the state.

pub mod boundary;
pub mod coarse;
pub mod diagnostics;
pub mod implicit;
pub mod kernel;
pub mod neighbors;
pub mod pairs;
pub mod particles;
pub mod passes;
pub mod reduce;
pub mod solver;
pub mod state;
pub mod timestep;

pub use crate::config::{self, domain};
