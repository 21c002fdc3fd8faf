//! The state the step advances: particles, their neighbour lists and the clock. No scratch
//! and no walls (those live with the passes and in [`super::boundary`]).

use super::neighbors::NeighborList;
use super::particles::Particles;

/// Particles, neighbour lists and the clock.
#[derive(Debug, Clone, Default)]
pub struct State {
    pub particles: Particles,
    /// Fluid → fluid Verlet lists (radius 2h + skin).
    pub lists: NeighborList,
    /// Steps taken.
    pub step: u64,
    /// Simulated time, s.
    pub time: f64,
    /// Neighbour-list rebuilds, over the run.
    pub rebuilds: u64,
    /// Rebuilds since the last locality reorder.
    pub rebuilds_since_reorder: u32,
    /// Time of the last list build, s.
    pub time_build: f64,
}
