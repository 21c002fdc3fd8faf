//! Integration (symplectic Euler): v ← v + aΔt, x ← x + vΔt, plus the particle shift
//! ([`super::shifting`]) and the volume-consistency shift ([`super::volume`]); positions are
//! wrapped into the periodic domain.

use super::shifting::{shift, shift_step};
use crate::sph::config::SolverConfig;
use crate::sph::domain::Domain;
use crate::sph::particles::Particles;
use glam::DVec3;
use rayon::prelude::*;

/// Advances velocities and positions by `dt` (s); `shift_dir` is the gradient pass's shifting
/// direction (1/m), `vol_grad` the volume pass's Σ_j V_j (e_i + e_j) ∇W_ij (1/m, empty with
/// the volume-consistency shift off); writes the distance each particle moved into `moved` (m).
pub fn integrate(
    p: &mut Particles,
    shift_dir: &[DVec3],
    vol_grad: &[DVec3],
    moved: &mut [f64],
    domain: &Domain,
    config: &SolverConfig,
    dt: f64,
) {
    let shifting = config.shifting > 0.0;
    let volume = !vol_grad.is_empty();
    let lgrad = &p.l;
    p.v.par_iter_mut()
        .zip(p.x.par_iter_mut())
        .zip(p.a.par_iter())
        .zip(shift_dir.par_iter())
        .zip(moved.par_iter_mut())
        .enumerate()
        .for_each(|(i, ((((v, x), a), sh), moved))| {
            *v += *a * dt;
            let mut next = *x + *v * dt;
            if shifting {
                next += shift(*sh, &lgrad[i], *v, config, dt);
            }
            if volume {
                next -= vol_grad[i] * shift_step(config.volume_shifting, &lgrad[i], *v, config, dt);
            }
            *moved = (next - *x).length();
            *x = domain.wrap(next);
        });
}
