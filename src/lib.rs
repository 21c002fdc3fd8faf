//! fibersph: explicit SPH flow simulation of fiber-filled polymers, with the anisotropic viscous
//! law and fiber update of the seed paper "Anisotropic Viscous Flow Simulation in Abaqus".
//!
//! Rooms: [`scene`] (TOML schema → validated setup), [`material`] (the physics, written once),
//! [`element`] (material-point driver), [`output`] (CSV, PNG; every writer returns `Result`).

// Cargo.toml sets `test = false` for the library: a `#[cfg(test)]` module here would never run;
// tests go into tests/suite.rs.
pub mod analysis;
pub mod config;
pub mod element;
pub mod error;
pub mod material;
pub mod output;
pub mod scene;
pub mod sim;
pub mod sph;
pub mod study;
pub mod walls;

pub use error::{Error, Result};
