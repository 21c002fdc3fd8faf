//! The material pass: FΔ = I + LΔt + (LΔt)²/2 (second-order consistent), the explicit
//! (VUMAT-style, seed Eq. 7 with ξτ = 0, ξη = 1) stress update τ = η(fibersⁿ) : D of
//! [`crate::material`], the affine fiber update p ← FΔp/|FΔp|, continuity ρ ← ρ/det FΔ (plus the
//! δ-SPH rate) and the penalty pressure P = −K(ρ0/ρ − 1); then σ/ρ² for the force pass.

use crate::material::{Material, StressUpdate, Sym3};
use crate::sph::pairs::stress_over_rho2;
use crate::sph::particles::Particles;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// How the material pass integrates its step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialStep {
    /// The stress update (seed Eq. 7): explicit, or regularised with the fibers' end state.
    pub update: StressUpdate,
    /// The run's first increment (τ⁰ = 0: ξτ = 0, ξη = 1/2 for the regularised update).
    pub first: bool,
    /// FΔ = exp(LΔt), exact for a constant L over the step (the implicit step's large steps),
    /// instead of the series I + LΔt + (LΔt)²/2.
    pub exact: bool,
}

impl MaterialStep {
    /// The explicit step: the VUMAT update and the second-order series.
    pub const EXPLICIT: MaterialStep = MaterialStep {
        update: StressUpdate::Explicit,
        first: false,
        exact: false,
    };
}

/// exp(A) of a 3×3 matrix (nalgebra's scaling and squaring with Padé approximants).
pub fn exp3(a: DMat3) -> DMat3 {
    let m = nalgebra::Matrix3::from_column_slice(&a.to_cols_array()).exp();
    DMat3::from_cols_slice(m.as_slice())
}

/// Updates τ, the fibers (when `affine`), ρ and P of every particle over the step `dt` (s) from
/// its velocity gradient, and writes σ/ρ² into `s`; `drho` is the δ-SPH density rate, kg/m³/s.
pub fn material(
    p: &mut Particles,
    s: &mut [Sym3],
    drho: &[f64],
    material: &Material,
    affine: bool,
    step: MaterialStep,
    dt: f64,
) {
    let law = material.viscosity;
    let k = material.bulk_modulus;
    let np = p.np;
    let (l, rho0) = (&p.l, &p.rho0);
    let per_particle = |i: usize,
                        tau: &mut Sym3,
                        pr: &mut f64,
                        rho: &mut f64,
                        s: &mut Sym3,
                        dirs: &mut [DVec3],
                        w: &[f64]| {
        let li = l[i];
        let d = Sym3::sym(&li);
        let ldt = li * dt;
        let finc = if step.exact {
            exp3(ldt)
        } else {
            DMat3::IDENTITY + ldt + ldt * ldt * 0.5
        };
        if affine && step.update.needs_end_state() && !dirs.is_empty() {
            // Regularised update: the stiffness at the start and at the end of the step.
            let old = dirs.to_vec();
            crate::material::fibers::affine_update(dirs, &finc);
            let start = crate::material::Fibers {
                directions: &old,
                weights: w,
            };
            let end = crate::material::Fibers {
                directions: dirs,
                weights: w,
            };
            *tau = step.update.stress(&law, step.first, *tau, start, end, d);
        } else {
            // Explicit (VUMAT-style) update: the stiffness of the fibers at the start of the
            // step (also the end state of fibers that do not move).
            let start = crate::material::Fibers {
                directions: dirs,
                weights: w,
            };
            *tau = step.update.stress(&law, step.first, *tau, start, start, d);
            if affine {
                crate::material::fibers::affine_update(dirs, &finc);
            }
        }
        *rho = *rho / finc.determinant() + dt * drho[i];
        *pr = crate::material::penalty_pressure(k, rho0[i] / *rho);
        *s = stress_over_rho2(*tau, *pr, *rho);
    };
    let base = p
        .tau
        .par_iter_mut()
        .zip(p.p.par_iter_mut())
        .zip(p.rho.par_iter_mut())
        .zip(s.par_iter_mut());
    if np == 0 {
        base.enumerate()
            .for_each(|(i, (((tau, pr), rho), s))| per_particle(i, tau, pr, rho, s, &mut [], &[]));
    } else {
        base.zip(p.fiber_dir.par_chunks_mut(np))
            .zip(p.fiber_w.par_chunks(np))
            .enumerate()
            .for_each(|(i, (((((tau, pr), rho), s), dirs), w))| {
                per_particle(i, tau, pr, rho, s, dirs, w)
            });
    }
}
