//! Checkpoints: the solver's state as a snapshot and back. A run continued from a snapshot
//! repeats the uninterrupted run bitwise, because writing a snapshot resynchronises the solver
//! exactly as a restart does ([`Solver::resync`]).

use super::history::HistoryRow;
use crate::error::{Error, Result};
use crate::output::snapshot::{snapshot_path, write_xdmf, Snapshot};
use crate::sph::solver::{Resume, Solver};
use std::path::Path;

/// The state of the run now, as snapshot `index` of the scene whose resolved text is `scene`,
/// with the history so far.
pub fn snapshot(solver: &Solver, index: u64, scene: &str, history: &[HistoryRow]) -> Snapshot {
    let st = &solver.state;
    let b = &solver.boundary;
    let rows: Vec<Vec<f64>> = history.iter().map(HistoryRow::to_values).collect();
    Snapshot {
        time: st.time,
        step: st.step,
        index,
        scene: scene.to_string(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        particles: st.particles.clone(),
        wall_names: b.walls.iter().map(|w| w.name.clone()).collect(),
        wall_displacement: b.walls.iter().map(|w| w.displacement(st.time)).collect(),
        wall_force_state: b.walls.iter().map(|w| w.force_state).collect(),
        leaks: b.leaks,
        wall_corrections: b.wall_corrections,
        rebuilds: st.rebuilds,
        history_width: rows.first().map_or(0, Vec::len),
        history: rows.concat(),
        build: None,
    }
}

/// Continues the solver from a snapshot of a run of the same scene ([`Solver::resume`]); a
/// snapshot of another scene (its walls or fibers per particle differ) is an error.
pub fn restore(solver: &mut Solver, snap: &Snapshot) -> std::result::Result<(), String> {
    let walls = solver.boundary.walls.len();
    if snap.wall_names.len() != walls {
        return Err(format!(
            "the snapshot has {} walls, the scene {walls}: restart with the scene the run used",
            snap.wall_names.len(),
        ));
    }
    if snap.particles.np != solver.state.particles.np {
        return Err(format!(
            "the snapshot has {} fibers per particle, the scene {}: restart with the scene the run used",
            snap.particles.np, solver.state.particles.np
        ));
    }
    solver.resume(Resume {
        particles: snap.particles.clone(),
        time: snap.time,
        step: snap.step,
        rebuilds: snap.rebuilds,
        leaks: snap.leaks,
        wall_corrections: snap.wall_corrections,
        wall_force_state: snap.wall_force_state.clone(),
        build: snap.build.clone(),
    });
    Ok(())
}

/// The snapshots a run has written: (index, time, particles, fibers per particle).
pub type Written = Vec<(u64, f64, usize, usize)>;

/// Writes snapshot `index` of the run now (with the history so far) and the XDMF index, then
/// resynchronises the solver so that a restart from this snapshot repeats the run bitwise.
pub fn write_snapshot(
    dir: &Path,
    scene: &str,
    solver: &mut Solver,
    index: u64,
    history: &[HistoryRow],
    written: &mut Written,
) -> Result<()> {
    let snap = snapshot(solver, index, scene, history);
    snap.write(&snapshot_path(dir, index))?;
    written.retain(|w| w.0 < index);
    let p = &solver.state.particles;
    written.push((index, solver.state.time, p.len(), p.np));
    write_xdmf(dir, written)?;
    solver.resync();
    Ok(())
}

/// Writes snapshot `index` of a run stopped between steps, off its schedule, with what its
/// lists were built from ([`Solver::build_state`]): the solver is not resynchronised, and a
/// restart from the file rebuilds the very same lists, so that it continues as this run would
/// have, bitwise. Returns the file's path.
pub fn write_stop_snapshot(
    dir: &Path,
    scene: &str,
    solver: &Solver,
    index: u64,
    history: &[HistoryRow],
    written: &mut Written,
) -> Result<std::path::PathBuf> {
    let mut snap = snapshot(solver, index, scene, history);
    snap.build = Some(solver.build_state());
    let path = snapshot_path(dir, index);
    snap.write(&path)?;
    written.retain(|w| w.0 < index);
    let p = &solver.state.particles;
    written.push((index, solver.state.time, p.len(), p.np));
    write_xdmf(dir, written)?;
    Ok(path)
}

/// Reads a snapshot for a restart and checks it against the solver's scene.
pub fn read_for_restart(path: &Path, solver: &mut Solver) -> Result<Snapshot> {
    let snap = Snapshot::read(path)?;
    restore(solver, &snap).map_err(|message| Error::Snapshot {
        path: path.to_path_buf(),
        message,
    })?;
    Ok(snap)
}
