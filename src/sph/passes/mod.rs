//! The passes of the explicit step, each a function over explicit inputs: what it reads is
//! borrowed, what it writes is borrowed mutably, and its scratch is its own.
//!
//! Every pass writes only particle i (gather, no locks, no atomics), so results do not depend
//! on the number of threads. Their pair loops are [`super::pairs::for_each_pair`], generic over
//! where the neighbours come from (the fluid itself or the wall ghosts).

pub mod forces;
pub mod gradient;
pub mod integrate;
pub mod material;
pub mod shifting;
pub mod volume;

pub use gradient::GradientScratch;
