//! Contact: particles that came closer to a wall than the contact gap are pushed back out of it
//! and lose their approach velocity; particles found inside a wall solid, or whose step crossed
//! a wall surface, are counted as leaks.

use super::Boundary;
use crate::sph::particles::Particles;
use crate::walls::{Probe, Wall};
use glam::DVec3;
use rayon::prelude::*;

/// Distance below which a particle is pushed back out of a wall, as a fraction of dx.
pub const CONTACT_GAP: f64 = 0.1;

/// A ghost's contact test in a step.
#[derive(Debug, Clone, Copy)]
enum Probed {
    /// An image (in a symmetry plane, a concave crease or corner): its source's plain ghost
    /// is tested.
    Image,
    /// Too far from its wall to reach it in the step.
    Far,
    /// Probed: whether the step's motion crossed the wall, and the probe at the end.
    Near(bool, Probe),
}

/// The contact's per-step scratch (kept, reused).
#[derive(Debug, Clone, Default)]
pub struct ContactScratch {
    tests: Vec<Probed>,
    /// Particles moved by a correction in this step.
    moved: std::collections::HashSet<usize>,
}

impl Boundary {
    /// Limits the step's shifts `dr` (m) so that no shift carries a particle towards a wall
    /// past the contact gap (`CONTACT_GAP` × `dx`): at each plain ghost, the shift's part
    /// along the wall's normal towards it is at most the source's distance at the step's start
    /// less the gap and less the particle's own approach over `dt` (s). Shifting is a
    /// regularisation of the particles' spacing, not a motion of the fluid: it has no business
    /// pushing a particle into a wall, which it does where the mirror ghosts of a sharp convex
    /// edge leave the particle concentration's gradient pointing into the mold (measured on the
    /// STL plate mold with the implicit step, README "Implicit step").
    pub fn clamp_shift(&self, p: &Particles, dr: &mut [DVec3], dx: f64, dt: f64) {
        let g = &self.ghosts;
        let gap = CONTACT_GAP * dx;
        for k in 0..g.len() {
            if !g.is_plain(k) {
                continue;
            }
            let i = g.src[k] as usize;
            let n = g.n[k];
            let approach = (-p.v[i].dot(n) * dt).max(0.0);
            let allowed = (g.dist[k] - gap - approach).max(0.0);
            let towards = -dr[i].dot(n);
            if towards > allowed {
                dr[i] += n * (towards - allowed);
            }
        }
    }

    /// Pushes particles that came closer than the contact gap (`CONTACT_GAP` × `dx`, m) back
    /// out of the walls at the end of the step, time `t1` (s), removes their approach velocity,
    /// and counts particles found inside a wall or crossing one. `step_move` is how far each
    /// particle moved in the step of `dt` seconds, m.
    pub fn contact(&mut self, p: &mut Particles, step_move: &[f64], dx: f64, dt: f64, t1: f64) {
        if self.ghosts.is_empty() {
            self.leaks_last_step = 0;
            return;
        }
        for ((m, w), d0) in self.moved.iter_mut().zip(&self.walls).zip(&self.disp_start) {
            *m = (w.displacement(t1) - *d0).length();
        }
        let gap = CONTACT_GAP * dx;
        let mut leaks = 0u64;
        // The probes and crossing tests of every plain ghost (images share their source's),
        // in parallel; the corrections below are applied in ghost order, and a particle moved by
        // an earlier correction is probed again.
        // The crossing test runs from the unwrapped start of the step's motion.
        let test = |w: &Wall, x: DVec3, v: DVec3| (w.crosses(x - v * dt, x, t1), w.probe(x, t1));
        let (walls, g, wall_move) = (&self.walls, &self.ghosts, &self.moved);
        // A ghost's distance at the start of the step less the particle's and the wall's motion
        // bounds the distance now (the signed distance changes by at most the displacement):
        // beyond the gap the particle can neither touch nor cross that wall, and is not probed.
        let scratch = &mut self.contact;
        scratch.tests.clear();
        let pr = &*p;
        scratch
            .tests
            .par_extend((0..g.len()).into_par_iter().map(|k| {
                let i = g.src[k] as usize;
                let w = g.wall[k] as usize;
                if !g.is_plain(k) {
                    Probed::Image
                } else if g.dist[k] - step_move[i] - wall_move[w] > gap {
                    Probed::Far
                } else {
                    let (crossed, probe) = test(&walls[w], pr.x[i], pr.v[i]);
                    Probed::Near(crossed, probe)
                }
            }));
        scratch.moved.clear();
        for (k, found) in scratch.tests.iter().enumerate() {
            let i = g.src[k] as usize;
            let w = &walls[g.wall[k] as usize];
            let (crossed, probe) = match *found {
                Probed::Image => continue,
                _ if scratch.moved.contains(&i) => test(w, p.x[i], p.v[i]),
                Probed::Far => continue,
                Probed::Near(crossed, probe) => (crossed, probe),
            };
            if probe.distance < gap {
                scratch.moved.insert(i);
                if probe.distance < 0.0 || crossed {
                    leaks += 1;
                }
                p.x[i] += probe.normal * (gap - probe.distance);
                let vw = w.velocity(t1);
                let vn = (p.v[i] - vw).dot(probe.normal);
                if vn < 0.0 {
                    p.v[i] -= probe.normal * vn;
                }
                self.wall_corrections += 1;
            } else if crossed {
                leaks += 1;
            }
        }
        self.leaks_last_step = leaks;
        self.leaks += leaks;
    }
}
