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
        for (k, w, _, slot) in self.coulomb_slots() {
            // The normal of this step's ghost update (the particle has not moved since).
            let next =
                w.relax_stick_fraction(p.wall_beta[slot], self.wall_force[slot], self.ghosts.n[k]);
            p.wall_beta[slot] = next;
        }
    }

    /// The plain ghosts at Coulomb walls: (ghost, its wall, its source particle, the source's
    /// particle × walls + wall slot).
    fn coulomb_slots(&self) -> impl Iterator<Item = (usize, &crate::walls::Wall, usize, usize)> {
        let nw = self.walls.len();
        let g = &self.ghosts;
        let any = self.has_coulomb_walls();
        (0..if any { g.len() } else { 0 }).filter_map(move |k| {
            let w = &self.walls[g.wall[k] as usize];
            (w.contact == ContactLaw::Coulomb && g.is_plain(k)).then(|| {
                let i = g.src[k] as usize;
                (k, w, i, i * nw + g.wall[k] as usize)
            })
        })
    }

    /// One pass of the implicit step's Coulomb walls, an active set on the last solve: a
    /// sticking particle (β = 1) whose ghost pairs pull the wall tangentially past the limit
    /// μ_f·N ([`crate::walls::Wall::friction_limit`], N its normal push) starts to slide; a
    /// sliding one (β = 0, a slip ghost) carries the friction traction μ_f·N against its slip
    /// velocity relative to the wall as a load, and sticks again when it no longer slips
    /// against its load. `v` are the solved velocities (m/s), `t` the time of the ghost maps
    /// (s), and `load` the loads of the last pass on each particle × wall slot (N, on the
    /// fluid), replaced by this pass's. The stick fractions of the particles that changed go
    /// into `p`. Returns whether a particle changed and the largest change of a load relative
    /// to the largest load.
    pub fn coulomb_pass(
        &self,
        p: &mut Particles,
        v: &[glam::DVec3],
        t: f64,
        load: &mut [glam::DVec3],
    ) -> (bool, f64) {
        let (mut changed, mut moved, mut largest) = (false, 0.0f64, 0.0f64);
        for (k, w, i, slot) in self.coulomb_slots() {
            let n = self.ghosts.n[k];
            let (ft, limit) = w.friction_limit(self.wall_force[slot], n);
            let before = load[slot];
            let next = if p.wall_beta[slot] >= 1.0 {
                // The force on the fluid is −f_t: capped at the limit, it keeps its direction.
                let l = ft.length();
                if l > limit && l > 0.0 {
                    p.wall_beta[slot] = 0.0;
                    changed = true;
                    ft * (-limit / l)
                } else {
                    glam::DVec3::ZERO
                }
            } else {
                let rel = v[i] - w.velocity(t);
                let slip = rel - n * rel.dot(n);
                let s = slip.length();
                if s > 0.0 && slip.dot(before) <= 0.0 {
                    slip * (-limit / s)
                } else {
                    p.wall_beta[slot] = 1.0;
                    changed = true;
                    glam::DVec3::ZERO
                }
            };
            moved = moved.max((next - before).length());
            largest = largest.max(next.length());
            load[slot] = next;
        }
        (changed, if largest > 0.0 { moved / largest } else { 0.0 })
    }

    /// Whether any wall takes Coulomb friction.
    pub fn has_coulomb_walls(&self) -> bool {
        self.walls.iter().any(|w| w.contact == ContactLaw::Coulomb)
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
