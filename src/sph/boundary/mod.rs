//! The mirror-ghost wall method: mold walls and tools enter the step as ghost particles
//! ([`ghosts`]), particles that come too close are pushed back ([`contact`]), and Coulomb walls
//! relax each particle's stick fraction and force-controlled tools follow their target
//! ([`friction`]). The geometry and motion of the walls, and every parry3d type, stay in
//! [`crate::walls`].

pub mod contact;
pub mod friction;
pub mod ghosts;

pub use ghosts::{GhostSource, Ghosts, StickScratch, NO_WALL};

use super::config::SolverConfig;
use super::domain::Domain;
use super::neighbors::{self, NeighborList};
use super::particles::Particles;
use super::reduce::det_sum_vec;
use crate::walls::{ContactLaw, Creases, Wall};
use glam::DVec3;

/// Walls, their ghosts and the counters of the contact.
pub struct Boundary {
    /// Mold walls and tools.
    pub walls: Vec<Wall>,
    /// Each wall's sharp convex edges, where its ghosts overlap.
    pub creases: Vec<Creases>,
    /// Mirror ghosts of the particles near walls.
    pub ghosts: Ghosts,
    /// Fluid particle → ghost neighbour lists.
    pub ghost_lists: NeighborList,
    /// Reaction force of each wall from each particle's ghost pairs, N × walls, N.
    pub wall_force: Vec<DVec3>,
    /// Particles pushed back out of a wall, summed over the run.
    pub wall_corrections: u64,
    /// Particles found inside a wall solid or crossing a wall surface, summed over the run.
    pub leaks: u64,
    /// Leaks of the last step.
    pub leaks_last_step: u64,
    /// Wall displacements when the lists were built, m.
    disp_build: Vec<DVec3>,
    /// Wall displacements at the start of the step, m.
    disp_start: Vec<DVec3>,
    /// The force-controlled walls' state when the lists were built.
    pub force_state_build: Vec<crate::walls::ForceState>,
    /// How far each wall moved in the step, m.
    moved: Vec<f64>,
    /// The stick sources' stress gradients ([`Ghosts::update_stress`]).
    pub stick: StickScratch,
    contact: contact::ContactScratch,
}

impl Boundary {
    /// The walls of `particles`, whose stick fractions start at 1 (0 at slip walls).
    pub fn new(walls: Vec<Wall>, particles: &mut Particles) -> Boundary {
        let n = particles.len();
        let nw = walls.len();
        particles.walls = nw;
        particles.wall_beta = (0..n)
            .flat_map(|_| {
                walls.iter().map(|w| {
                    if w.contact == ContactLaw::Slip {
                        0.0
                    } else {
                        1.0
                    }
                })
            })
            .collect();
        Boundary {
            disp_build: vec![DVec3::ZERO; nw],
            disp_start: vec![DVec3::ZERO; nw],
            force_state_build: Vec::new(),
            moved: vec![0.0; nw],
            wall_force: vec![DVec3::ZERO; n * nw],
            creases: walls.iter().map(Wall::creases).collect(),
            walls,
            ghosts: Ghosts::default(),
            ghost_lists: NeighborList::default(),
            wall_corrections: 0,
            leaks: 0,
            leaks_last_step: 0,
            stick: StickScratch::default(),
            contact: contact::ContactScratch::default(),
        }
    }

    /// Clears the per-particle scratch for `n` particles (after a restart).
    pub fn reset(&mut self, n: usize) {
        self.wall_force = vec![DVec3::ZERO; n * self.walls.len()];
        self.stick = StickScratch::default();
    }

    /// The heap bytes of the wall ghosts and their lists now (for the memory estimate): 483
    /// bytes a ghost (its source, wall, position, velocity, normal, stress, kernel correction,
    /// gradient, reflection, velocity map and the flags of [`Ghosts`]) and 4 a list entry.
    pub fn ghost_bytes(&self) -> usize {
        let l = &self.ghost_lists;
        483 * self.ghosts.len() + 4 * (l.start.len() + l.idx.len())
    }

    /// Creates a ghost for every particle within 2h + skin of a wall at time `t` (s) and the
    /// fluid → ghost lists.
    pub fn rebuild(&mut self, p: &Particles, domain: &Domain, config: &SolverConfig, t: f64) {
        let reach = config.list_radius();
        self.ghosts = Ghosts::find(&p.x, &self.walls, &self.creases, reach, t);
        self.ghosts
            .update_kinematics(p, &self.walls, &self.creases, domain, config.dx, t);
        self.ghost_lists = neighbors::build_cross_lists(&p.x, &self.ghosts.x, domain, reach);
        for (w, wall) in self.walls.iter().enumerate() {
            self.disp_build[w] = wall.displacement(t);
        }
        self.force_state_build = self.walls.iter().map(|w| w.force_state).collect();
    }

    /// Records where the walls are at the start of a step at time `t` (s) and returns the
    /// largest wall displacement since the last list build, m.
    pub fn begin_step(&mut self, t: f64) -> f64 {
        for (d, w) in self.disp_start.iter_mut().zip(&self.walls) {
            *d = w.displacement(t);
        }
        self.displacement_since_build(t)
    }

    /// The largest wall displacement at time `t` (s) since the last list build, m.
    pub fn displacement_since_build(&self, t: f64) -> f64 {
        self.walls
            .iter()
            .zip(&self.disp_build)
            .map(|(w, d0)| (w.displacement(t) - *d0).length())
            .fold(0.0, f64::max)
    }

    /// Ghost positions and velocities from their sources at time `t` (s).
    pub fn update_kinematics(&mut self, p: &Particles, domain: &Domain, dx: f64, t: f64) {
        self.ghosts
            .update_kinematics(p, &self.walls, &self.creases, domain, dx, t);
    }

    /// Total reaction force on each wall from the last force pass, N.
    pub fn wall_forces(&self, n: usize) -> Vec<DVec3> {
        let nw = self.walls.len();
        (0..nw)
            .map(|w| det_sum_vec(n, |i| self.wall_force[i * nw + w]))
            .collect()
    }

    /// The force the fluid exerts against the motion of the moving walls at time `t` (s), N:
    /// the sum over moving walls of −F·v̂, given the walls' reaction forces `forces`
    /// ([`Self::wall_forces`]).
    pub fn press_force(&self, forces: &[DVec3], t: f64) -> f64 {
        self.walls
            .iter()
            .zip(forces)
            .map(|(w, f)| {
                let v = w.velocity(t);
                if v.length() > 0.0 {
                    -f.dot(v.normalize())
                } else {
                    0.0
                }
            })
            .sum()
    }
}
