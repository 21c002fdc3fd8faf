//! Time-discrete stress update of the seed paper (Eqs. 7–8) and the penalty pressure.

use super::fibers::Fibers;
use super::tensor::Sym3;
use super::viscosity::Viscosity;

/// The time integration of the viscous stress over one increment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StressUpdate {
    /// VUMAT-style explicit update, ξτ = 0, ξη = 1: τ¹ = η⁰ : ΔE/Δt. It lags the exact
    /// curve by one step (its stress equals the exact one at γ − Δγ).
    Explicit,
    /// UMAT-style regularised update with fading memory, ξτ = ξη = ξ (seed Eqs. 7–8):
    /// τ¹ = [ξ η⁰ + (1−ξ) η¹] : ΔE / ((1−ξ)Δt) − ξ/(1−ξ) τ⁰.
    /// The first increment (τ⁰ = 0) uses ξτ = 0, ξη = 1/2.
    Regularized {
        /// ξ, dimensionless, 0 ≤ ξ ≤ 1/2 (0.3–0.45 damps rate jumps; 1/2 is the midpoint rule).
        xi: f64,
    },
}

impl StressUpdate {
    /// Whether the update needs the stiffness at the end of the increment (η¹).
    pub fn needs_end_state(&self) -> bool {
        matches!(self, StressUpdate::Regularized { .. })
    }

    /// The weights (ξτ, ξη) used for an increment.
    pub fn weights(&self, first_increment: bool) -> (f64, f64) {
        match *self {
            StressUpdate::Explicit => (0.0, 1.0),
            StressUpdate::Regularized { .. } if first_increment => (0.0, 0.5),
            StressUpdate::Regularized { xi } => (xi, xi),
        }
    }

    /// The stress τ¹ (Pa) at the end of an increment.
    ///
    /// `rate` is ΔE/Δt (1/s), `tau0` the stress at the start (Pa), `start`/`end` the fiber
    /// states at the start and end of the increment. For the explicit update `end` is unused.
    #[inline]
    pub fn stress(
        &self,
        law: &Viscosity,
        first_increment: bool,
        tau0: Sym3,
        start: Fibers<'_>,
        end: Fibers<'_>,
        rate: Sym3,
    ) -> Sym3 {
        let (xi_tau, xi_eta) = self.weights(first_increment);
        let mut s = law.stress(start, rate) * xi_eta;
        if xi_eta < 1.0 {
            s += law.stress(end, rate) * (1.0 - xi_eta);
        }
        if xi_tau == 0.0 {
            s
        } else {
            let inv = 1.0 / (1.0 - xi_tau);
            s * inv - tau0 * (xi_tau * inv)
        }
    }
}

/// Penalty pressure P = −K(J − 1), Pa (positive in compression), from the volume ratio J and
/// the bulk modulus K (Pa) — the seed's penalty bulk modulus (seed §2, Fig. 5).
#[inline]
pub fn penalty_pressure(bulk_modulus: f64, j: f64) -> f64 {
    // `+ 0.0` turns −0 (at J = 1) into +0 for tidy output.
    -bulk_modulus * (j - 1.0) + 0.0
}
