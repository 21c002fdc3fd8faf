//! The settings the scene fills in and the engine reads: the particle solver's numerical
//! settings, the kernel's name and the periodic box ([`domain`]). Plain data (the box's minimum
//! image included); it imports nothing of the scene or the engine, so neither imports the other.

pub mod domain;

pub use domain::Domain;

use crate::material::FiberUpdate;
use glam::DVec3;

/// Kernel names accepted in scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KernelName {
    WendlandC2,
    CubicSpline,
}

/// Numerical settings of the particle solver. Defaults are the scene defaults
/// (`crate::scene`), which document each value.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverConfig {
    pub kernel: KernelName,
    /// Initial lattice spacing dx, m.
    pub dx: f64,
    /// Smoothing length h, m (support 2h).
    pub h: f64,
    /// Verlet skin, m.
    pub skin: f64,
    /// Neighbour rebuilds between locality reorders.
    pub reorder_every: u32,
    /// δ-SPH coefficient (0 = off), dimensionless.
    pub density_diffusion: f64,
    /// Monaghan artificial-viscosity α (0 = off), dimensionless.
    pub artificial_viscosity: f64,
    /// Hourglass-control coefficient c_hg (0 = off), dimensionless
    /// ([`crate::sph::passes::forces::hourglass_term`]).
    pub hourglass: f64,
    /// Particle-shifting coefficient A (0 = off), dimensionless: after each step, particles
    /// move by δr = −D ∇C, ∇C = Σ_j V_j ∇W_ij, the Fickian shifting of Lind et al. 2012
    /// (Skillen et al. 2013, Eq. 23), with the diffusivity D = A h² × rate × Δt (at most
    /// [`crate::sph::passes::shifting::SHIFT_MAX_STEP`] h²), the rate given by
    /// [`SolverConfig::shifting_rate`]. At a free surface only along the complete directions
    /// ([`crate::sph::passes::shifting::shift_direction`]). It keeps the particles of a stretching
    /// flow from pulling into pairs and tearing apart.
    pub shifting: f64,
    /// What sets the shifting rate: the strain rate |D| = (D:D)^½ (Galilean invariant, zero in
    /// a rigid motion) or, as in Lind et al. 2012's D = A h |v| Δt, the speed over h (the speed
    /// relative to the frame, the mold's in a filling).
    pub shifting_rate: ShiftingRate,
    /// Volume-consistency shifting coefficient A_v (0 = off), dimensionless: particles also move
    /// by δr = −A_v h² × rate × Δt × Σ_j V_j (e_i + e_j) ∇W_ij with e = χ/χ₀ − 1 the error of the
    /// volume sum χ = Σ_j V_j W_ij (faded out at free surfaces), so that the volumes m/ρ they carry
    /// tile the space they fill ([`crate::sph::passes::volume`]); the rate as for shifting.
    pub volume_shifting: f64,
    /// What a shifted particle's volume does: stay (the default) or follow the shift's
    /// Jacobian ([`crate::sph::passes::integrate`]).
    pub shift_volume: ShiftVolume,
    /// Body force per unit mass, m/s².
    pub gravity: DVec3,
    /// Mass scaling S ≥ 1 (inertia × S), dimensionless.
    pub mass_scaling: f64,
    /// Safety factor on the automatic step, dimensionless.
    pub safety: f64,
    /// A fixed step that overrides the automatic one, s.
    pub fixed_dt: Option<f64>,
    pub fiber_update: FiberUpdate,
    /// The time integration: the seed's explicit (VUMAT-style) step, or the implicit velocity
    /// solve ([`crate::sph::implicit`]).
    pub integrator: Integrator,
}

/// The time integration of the particle solver (`time.integrator`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    /// Symplectic Euler with the explicit stress update (the default): the seed's VUMAT path,
    /// bound by the acoustic, viscous and force limits.
    Explicit,
    /// Backward Euler in velocity, the step bound by the flow, the fibers' rotation and the
    /// tools ([`crate::sph::implicit`]).
    Implicit(ImplicitSettings),
}

/// The implicit step's settings (`[time]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImplicitSettings {
    /// The stress update over a step (seed Eqs. 7–8): ξτ = 0, ξη = 1 (the stiffness at the
    /// start of the step) or regularised with ξτ = ξη = ξ.
    pub update: crate::material::StressUpdate,
    /// CG's tolerance on the residual relative to the right-hand side, dimensionless.
    pub tolerance: f64,
    /// CG's iteration budget per solve.
    pub max_iterations: usize,
    /// Times a failed solve is retried with a quarter of the step before the run stops.
    pub retries: u32,
    /// CG's preconditioner.
    pub preconditioner: PreconditionerName,
}

/// The implicit step's preconditioner (`time.preconditioner`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PreconditionerName {
    /// 3×3 block Jacobi (the default).
    Jacobi,
    /// Block Jacobi plus the aggregation coarse correction ([`crate::sph::coarse`]).
    TwoLevel,
}

impl ImplicitSettings {
    /// The defaults of `[time]`: the explicit update (ξτ = 0, ξη = 1), CG to 1e-8 within 2000
    /// iterations, three retries, block Jacobi.
    pub const DEFAULT: ImplicitSettings = ImplicitSettings {
        update: crate::material::StressUpdate::Explicit,
        tolerance: 1e-8,
        max_iterations: 2000,
        retries: 3,
        preconditioner: PreconditionerName::Jacobi,
    };
}

impl SolverConfig {
    /// Kernel support 2h plus the skin: the radius of the Verlet lists, m.
    pub fn list_radius(&self) -> f64 {
        2.0 * self.h + self.skin
    }
}

/// What a shifted particle's volume does ([`SolverConfig::shift_volume`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShiftVolume {
    /// The particle keeps its density, so its volume m/ρ (the default).
    Keep,
    /// The volume follows the shift: ρ ← ρ / det(I + ∇δr), faded out where the fluid
    /// neighbourhood is truncated.
    Follow,
}

/// What sets the particle-shifting rate ([`SolverConfig::shifting_rate`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShiftingRate {
    /// The strain rate |D|, 1/s (the default).
    Strain,
    /// The speed over the smoothing length |v|/h, 1/s.
    Speed,
}
