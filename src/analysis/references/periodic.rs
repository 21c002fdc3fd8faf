//! Decays in a periodic box (DESIGN §4): the shear wave v1 = U sin(k x3), whose amplitude decays
//! as exp(−η* k² t/(Sρ)) with η* the effective shear stiffness of the orientation state, and
//! the Taylor–Green vortex, whose kinetic energy decays as exp(−4νk²t).

use super::{to_map, Columns, Reference};
use crate::analysis::exact::{
    effective_shear_viscosity, gradient_symbol, hourglass_symbol, log_slope,
};
use crate::scene::{Scene, SphSetup};
use crate::sph::config::SolverConfig;
use crate::sph::reduce::det_sum;
use crate::sph::solver::Solver;
use serde_json::{Map, Value};
use std::f64::consts::PI;

/// The shear wave: one wavelength across the periodic z length.
pub struct ShearWave {
    /// Wavenumber, 1/m.
    k: f64,
    /// Effective shear stiffness η* of the initial state, Pa·s.
    eta: f64,
    /// The inertia per volume the run integrates, Sρ, kg/m³.
    rho_inertia: f64,
    /// Whether the lattice is perfect (the discrete prediction holds there only).
    regular: bool,
    config: SolverConfig,
    dx: f64,
}

#[derive(serde::Serialize)]
struct ShearWaveMetrics {
    /// 1/m.
    wavenumber: f64,
    /// Pa·s.
    effective_viscosity: f64,
    /// η* k²/(Sρ), 1/s.
    decay_rate_expected: f64,
    /// The measured decay rate of the amplitude, 1/s.
    decay_rate: Option<f64>,
    decay_rate_error: Option<f64>,
    /// What the discretisation itself predicts on a perfect lattice, 1/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    decay_rate_discrete: Option<f64>,
}

impl ShearWave {
    pub fn of(scene: &Scene, setup: &SphSetup, solver: &Solver) -> ShearWave {
        ShearWave {
            k: 2.0 * PI / solver.domain.size().z,
            eta: effective_shear_viscosity(scene),
            rho_inertia: scene.material.density * setup.solver.mass_scaling,
            regular: setup.jitter == 0.0,
            config: setup.solver.clone(),
            dx: setup.dx,
        }
    }

    /// Amplitude of the sin(kz) mode of v1: A = 2 Σ m v1 sin(k z) / Σ m, m/s.
    pub fn amplitude(&self, solver: &Solver) -> f64 {
        let p = solver.particles();
        let k = self.k;
        let z0 = solver.domain.min.z;
        let num = det_sum(p.len(), |i| p.m[i] * p.v[i].x * (k * (p.x[i].z - z0)).sin());
        let den = det_sum(p.len(), |i| p.m[i]);
        2.0 * num / den
    }
}

impl Reference for ShearWave {
    fn columns(&self) -> &'static [&'static str] {
        &["amplitude"]
    }

    fn sample(&self, solver: &Solver, out: &mut Vec<f64>) {
        out.push(self.amplitude(solver));
    }

    fn metrics(&self, solver: &Solver, c: &Columns<'_>) -> Map<String, Value> {
        let (k, eta) = (self.k, self.eta);
        let expected = eta * k * k / self.rho_inertia;
        let rate = log_slope(c.time, &c.own[0]).map(|r| -r);
        // What the discretisation itself predicts on a perfect lattice: η* ĝ(k)²/(Sρ) (the
        // velocity gradient and the momentum divergence each contribute one ĝ).
        let discrete = self.regular.then(|| {
            let cfg = &self.config;
            let g = gradient_symbol(cfg.kernel, cfg.h, self.dx, k);
            // Hourglass control adds μ_hg·(its symbol)/ρ, μ_hg = c_hg λ_min/2 (its sensor adds a
            // fraction (q/ε)⁴ of that for a resolved wave, `passes::forces::hourglass_viscosity`).
            let lam = solver
                .particles()
                .lambda_min
                .first()
                .copied()
                .unwrap_or(0.0);
            let mu_hg = cfg.hourglass * 0.5 * lam;
            let hg = mu_hg * hourglass_symbol(cfg.kernel, cfg.h, self.dx, k);
            (eta * g * g + hg) / self.rho_inertia
        });
        to_map(ShearWaveMetrics {
            wavenumber: k,
            effective_viscosity: eta,
            decay_rate_expected: expected,
            decay_rate: rate,
            decay_rate_error: rate.map(|r| r / expected - 1.0),
            decay_rate_discrete: discrete,
        })
    }
}

/// The Taylor–Green vortex, k = 2π/Lx.
pub struct TaylorGreen {
    /// Wavenumber, 1/m.
    k: f64,
    /// 4νk² for a Newtonian fluid (ν = μ/(Sρ)), 1/s.
    expected: Option<f64>,
}

#[derive(serde::Serialize)]
struct TaylorGreenMetrics {
    wavenumber: f64,
    /// The measured decay rate of the kinetic energy, 1/s.
    energy_decay_rate: Option<f64>,
    #[serde(flatten)]
    newtonian: Option<TaylorGreenExpected>,
}

#[derive(serde::Serialize)]
struct TaylorGreenExpected {
    energy_decay_rate_expected: f64,
    energy_decay_rate_error: Option<f64>,
}

impl TaylorGreen {
    pub fn of(scene: &Scene, setup: &SphSetup, solver: &Solver) -> TaylorGreen {
        let k = 2.0 * PI / solver.domain.size().x;
        let rho_inertia = scene.material.density * setup.solver.mass_scaling;
        let expected = match scene.material.viscosity {
            crate::material::Viscosity::Newtonian(n) => {
                Some(4.0 * n.viscosity / rho_inertia * k * k)
            }
            crate::material::Viscosity::Anisotropic(_) => None,
        };
        TaylorGreen { k, expected }
    }
}

impl Reference for TaylorGreen {
    fn columns(&self) -> &'static [&'static str] {
        &[]
    }

    fn sample(&self, _: &Solver, _: &mut Vec<f64>) {}

    fn metrics(&self, _: &Solver, c: &Columns<'_>) -> Map<String, Value> {
        let rate = log_slope(c.time, c.kinetic_energy).map(|r| -r);
        to_map(TaylorGreenMetrics {
            wavenumber: self.k,
            energy_decay_rate: rate,
            newtonian: self.expected.map(|e| TaylorGreenExpected {
                energy_decay_rate_expected: e,
                energy_decay_rate_error: rate.map(|r| r / e - 1.0),
            }),
        })
    }
}
