//! Integration (symplectic Euler): v ← v + aΔt, x ← x + vΔt, plus the particle shift
//! ([`super::shifting`]); positions are wrapped into the periodic domain.

use super::shifting::shift;
use crate::sph::config::SolverConfig;
use crate::sph::domain::Domain;
use crate::sph::particles::Particles;
use glam::DVec3;
use rayon::prelude::*;

/// Advances velocities and positions by `dt` (s); `shift_dir` is the gradient pass's shifting
/// direction (1/m); writes the distance each particle moved into `moved` (m).
pub fn integrate(
    p: &mut Particles,
    shift_dir: &[DVec3],
    moved: &mut [f64],
    domain: &Domain,
    config: &SolverConfig,
    dt: f64,
) {
    let shifting = config.shifting > 0.0;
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
            *moved = (next - *x).length();
            *x = domain.wrap(next);
        });
}
