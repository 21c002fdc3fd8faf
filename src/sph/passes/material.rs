//! The material pass: FΔ = I + LΔt + (LΔt)²/2 (second-order consistent), the explicit
//! (VUMAT-style, seed Eq. 7 with ξτ = 0, ξη = 1) stress update τ = η(fibersⁿ) : D of
//! [`crate::material`], the affine fiber update p ← FΔp/|FΔp|, continuity ρ ← ρ/det FΔ (plus the
//! δ-SPH rate) and the penalty pressure P = −K(ρ0/ρ − 1); then σ/ρ² for the force pass.

use crate::material::{Material, StressUpdate, Sym3};
use crate::sph::pairs::stress_over_rho2;
use crate::sph::particles::Particles;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Updates τ, the fibers (when `affine`), ρ and P of every particle over the step `dt` (s) from
/// its velocity gradient, and writes σ/ρ² into `s`; `drho` is the δ-SPH density rate, kg/m³/s.
pub fn material(
    p: &mut Particles,
    s: &mut [Sym3],
    drho: &[f64],
    material: &Material,
    affine: bool,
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
        let finc = DMat3::IDENTITY + ldt + ldt * ldt * 0.5;
        // Explicit (VUMAT-style) update: the stiffness of the fibers at the start of the step.
        let start = crate::material::Fibers {
            directions: dirs,
            weights: w,
        };
        *tau = StressUpdate::Explicit.stress(&law, false, *tau, start, start, d);
        if affine {
            crate::material::fibers::affine_update(dirs, &finc);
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
