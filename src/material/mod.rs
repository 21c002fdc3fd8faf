//! Material physics: fiber populations, viscous laws, the time-discrete stress update and the
//! penalty pressure. One implementation, called by the element driver, the particle solver and
//! the tests.

pub mod fibers;
pub mod tensor;
pub mod update;
pub mod viscosity;

pub use fibers::{FiberPopulation, FiberUpdate, Fibers};
pub use tensor::Sym3;
pub use update::{penalty_pressure, StressUpdate};
pub use viscosity::{Anisotropic, Newtonian, Viscosity};

/// A complete material: viscous law, density and penalty bulk modulus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub viscosity: Viscosity,
    /// Density ρ, kg/m³.
    pub density: f64,
    /// Penalty bulk modulus K, Pa.
    pub bulk_modulus: f64,
}

impl Material {
    /// Cauchy stress σ = τ − P I (Pa).
    pub fn cauchy(tau: Sym3, pressure: f64) -> Sym3 {
        tau - Sym3::IDENTITY * pressure
    }
}
