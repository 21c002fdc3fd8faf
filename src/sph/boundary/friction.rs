//! Coulomb friction at the walls (each particle's stick fraction relaxes so that the wall shear
//! traction stays at μ × the normal traction, [`crate::walls::Wall::relax_stick_fraction`]) and
//! force-controlled tools (their speed follows the fluid's resistance,
//! [`crate::walls::Wall::control`]).

use super::Boundary;
use crate::sph::particles::Particles;
use crate::walls::{ContactLaw, Motion};

impl Boundary {
    /// Updates every particle's stick fraction at the Coulomb walls it has a ghost at.
    pub fn relax_friction(&mut self, p: &mut Particles) {
        if !self.walls.iter().any(|w| w.contact == ContactLaw::Coulomb) {
            return;
        }
        let nw = self.walls.len();
        let g = &self.ghosts;
        for k in 0..g.len() {
            let w = &self.walls[g.wall[k] as usize];
            if w.contact != ContactLaw::Coulomb || !g.is_plain(k) {
                continue;
            }
            let i = g.src[k] as usize;
            let slot = i * nw + g.wall[k] as usize;
            // The normal of this step's ghost update (the particle has not moved since).
            let next = w.relax_stick_fraction(p.wall_beta[slot], self.wall_force[slot], g.n[k]);
            p.wall_beta[slot] = next;
        }
    }

    /// Moves the force-controlled tools over the step `dt` (s) from the fluid's reaction on
    /// them; `n` is the number of particles.
    pub fn control_tools(&mut self, n: usize, dt: f64) {
        if !self
            .walls
            .iter()
            .any(|w| matches!(w.motion, Motion::Force { .. }))
        {
            return;
        }
        let forces = self.wall_forces(n);
        for (w, f) in self.walls.iter_mut().zip(forces) {
            if let Motion::Force { axis, .. } = w.motion {
                w.control(-f.dot(axis), dt);
            }
        }
    }
}
