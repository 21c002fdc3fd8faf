//! The references a scene is checked against: each owns its history columns, samples them from
//! the solver, and reduces them to its typed metrics, serialised into summary.json's `metrics`.
//! A scene has up to two: one from its initial velocity field (a periodic decay) and one from its
//! `[reference]` table. [`for_scene`] is the one place where a scene's names become references.

pub mod channel;
pub mod disk;
pub mod periodic;
pub mod squeeze;

use crate::scene::schema::ReferenceName;
use crate::scene::{Initial, Scene, SphSetup};
use crate::sph::solver::Solver;
use serde_json::{Map, Value};

/// What a reference sees of a run at its end: its own history columns, in the order of
/// [`Reference::columns`], and the common series.
pub struct Columns<'a> {
    /// Simulated time of each row, s.
    pub time: &'a [f64],
    /// Kinetic energy of each row, J.
    pub kinetic_energy: &'a [f64],
    /// Largest particle speed of each row, m/s.
    pub max_speed: &'a [f64],
    /// The reference's own columns.
    pub own: &'a [Vec<f64>],
}

/// A reference solution a scene is checked against.
pub trait Reference: Send + Sync {
    /// Its history columns (names in history.csv).
    fn columns(&self) -> &'static [&'static str];
    /// The values of its columns now, appended to `out`.
    fn sample(&self, solver: &Solver, out: &mut Vec<f64>);
    /// Its metrics at the end of the run, as summary.json keys.
    fn metrics(&self, solver: &Solver, c: &Columns<'_>) -> Map<String, Value>;
}

/// The references of a particle scene, set up from its initial state.
pub fn for_scene(scene: &Scene, setup: &SphSetup, solver: &Solver) -> Vec<Box<dyn Reference>> {
    let mut refs: Vec<Box<dyn Reference>> = Vec::new();
    match setup.initial {
        Initial::ShearWave { .. } => {
            refs.push(Box::new(periodic::ShearWave::of(scene, setup, solver)))
        }
        Initial::TaylorGreen { .. } => {
            refs.push(Box::new(periodic::TaylorGreen::of(scene, setup, solver)))
        }
        Initial::Rest | Initial::Uniform(_) | Initial::Extension { .. } => {}
    }
    match setup.reference {
        Some(ReferenceName::Couette) => refs.push(Box::new(channel::Couette(
            channel::Channel::of(setup, solver),
        ))),
        Some(ReferenceName::Poiseuille) => refs.push(Box::new(channel::Poiseuille(
            channel::Channel::of(setup, solver),
        ))),
        Some(ReferenceName::Hydrostatic) => refs.push(Box::new(channel::Hydrostatic(
            channel::Channel::of(setup, solver),
        ))),
        Some(ReferenceName::DiskFill) => refs.push(Box::new(disk::DiskFill::of(scene, solver))),
        Some(ReferenceName::Squeeze) => refs.push(Box::new(squeeze::Squeeze::of(
            scene,
            setup,
            solver,
            squeeze::Kind::Lubricated,
        ))),
        Some(ReferenceName::Stefan) => refs.push(Box::new(squeeze::Squeeze::of(
            scene,
            setup,
            solver,
            squeeze::Kind::Stefan,
        ))),
        None => {}
    }
    refs
}

/// A typed metrics struct as summary.json keys.
pub(crate) fn to_map(metrics: impl serde::Serialize) -> Map<String, Value> {
    match serde_json::to_value(metrics).expect("metrics serialise") {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}

/// The last value of a column.
pub(crate) fn last(c: &[f64]) -> Option<f64> {
    c.last().copied()
}
