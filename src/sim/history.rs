//! The run history: one typed row per sampled step, its CSV form (history.csv) and its numeric
//! form stored in snapshots for restarts.

use crate::error::Result;
use crate::output::{num, write_atomic};
use crate::sph::solver::Solver;
use crate::sph::timestep::Binding;
use glam::DVec3;
use std::path::Path;

/// One history row.
#[derive(Debug, Clone)]
pub struct HistoryRow {
    pub step: u64,
    /// Simulated time, s.
    pub time: f64,
    /// The step taken, s.
    pub dt: f64,
    /// What bound it.
    pub binding: Binding,
    /// Kinetic energy, J (with the scaled inertia).
    pub kinetic_energy: f64,
    /// Viscous power, W.
    pub viscous_power: f64,
    /// Relative volume error.
    pub volume_error: f64,
    /// Largest |J − 1|.
    pub max_volume_strain: f64,
    /// Largest particle speed, m/s.
    pub max_speed: f64,
    /// Linear momentum, kg·m/s.
    pub momentum: DVec3,
    /// Reaction force on every wall, N.
    pub wall_forces: Vec<DVec3>,
    /// Force resisting the moving tools' motion, N (sum over moving walls of −F·v̂).
    pub press_force: f64,
    /// Leaks so far.
    pub leaks: u64,
    /// The scene's reference columns ([`crate::analysis::references`]).
    pub extra: Vec<f64>,
}

/// Columns of a row before the wall forces in its numeric form.
const FIXED: usize = 14;

impl HistoryRow {
    /// The row of the solver's state now, after a step of `dt` bound by `binding`; `extra` are
    /// the scene's columns.
    pub fn of(solver: &Solver, dt: f64, binding: Binding, extra: Vec<f64>) -> HistoryRow {
        let wall_forces = solver.wall_forces();
        HistoryRow {
            step: solver.state.step,
            time: solver.state.time,
            dt,
            binding,
            kinetic_energy: solver.kinetic_energy(),
            viscous_power: solver.viscous_power(),
            volume_error: solver.volume_error(),
            max_volume_strain: solver.max_volume_strain(),
            max_speed: solver.max_speed(),
            momentum: solver.momentum(),
            press_force: solver.press_force(&wall_forces),
            wall_forces,
            leaks: solver.boundary.leaks,
            extra,
        }
    }

    /// The width of the numeric form for `walls` walls and `extra` scene columns.
    pub fn width(walls: usize, extra: usize) -> usize {
        FIXED + 3 * walls + extra
    }

    /// The row as numbers: step, time, dt, binding code, kinetic energy, viscous power, volume
    /// error, max volume strain, max speed, momentum (3), press force, leaks, wall forces (3 per
    /// wall), the scene's columns.
    pub fn to_values(&self) -> Vec<f64> {
        let mut v = vec![
            self.step as f64,
            self.time,
            self.dt,
            self.binding.code() as f64,
            self.kinetic_energy,
            self.viscous_power,
            self.volume_error,
            self.max_volume_strain,
            self.max_speed,
            self.momentum.x,
            self.momentum.y,
            self.momentum.z,
            self.press_force,
            self.leaks as f64,
        ];
        v.extend(self.wall_forces.iter().flat_map(|f| f.to_array()));
        v.extend(&self.extra);
        v
    }

    /// The row of its numeric form ([`Self::to_values`]) with `walls` walls.
    pub fn from_values(v: &[f64], walls: usize) -> HistoryRow {
        let f = &v[FIXED..FIXED + 3 * walls];
        HistoryRow {
            step: v[0] as u64,
            time: v[1],
            dt: v[2],
            binding: Binding::from_code(v[3] as usize),
            kinetic_energy: v[4],
            viscous_power: v[5],
            volume_error: v[6],
            max_volume_strain: v[7],
            max_speed: v[8],
            momentum: DVec3::new(v[9], v[10], v[11]),
            press_force: v[12],
            leaks: v[13] as u64,
            wall_forces: f
                .chunks_exact(3)
                .map(|c| DVec3::new(c[0], c[1], c[2]))
                .collect(),
            extra: v[FIXED + 3 * walls..].to_vec(),
        }
    }
}

/// history.csv: `step, time, dt, binding_limit, kinetic_energy, viscous_power, volume_error,
/// max_volume_strain, max_speed, momentum_x, momentum_y, momentum_z`, with walls
/// `press_force, leaks` and three force columns per wall, then the scene's columns. Units: s,
/// J, W, m/s, kg·m/s, N.
pub fn write_history(
    path: &Path,
    columns: &[&str],
    walls: &[String],
    rows: &[HistoryRow],
) -> Result<()> {
    write_atomic(path, |w| {
        write!(w, "step,time,dt,binding_limit,kinetic_energy,viscous_power,volume_error,max_volume_strain,max_speed,momentum_x,momentum_y,momentum_z")?;
        if !walls.is_empty() {
            write!(w, ",press_force,leaks")?;
            for name in walls {
                write!(w, ",{name}_fx,{name}_fy,{name}_fz")?;
            }
        }
        for c in columns {
            write!(w, ",{c}")?;
        }
        writeln!(w)?;
        for r in rows {
            write!(w, "{},{},{},{}", r.step, num(r.time), num(r.dt), r.binding)?;
            for v in [
                r.kinetic_energy,
                r.viscous_power,
                r.volume_error,
                r.max_volume_strain,
                r.max_speed,
                r.momentum.x,
                r.momentum.y,
                r.momentum.z,
            ] {
                write!(w, ",{}", num(v))?;
            }
            if !walls.is_empty() {
                write!(w, ",{},{}", num(r.press_force), r.leaks)?;
                for f in &r.wall_forces {
                    write!(w, ",{},{},{}", num(f.x), num(f.y), num(f.z))?;
                }
            }
            for v in &r.extra {
                write!(w, ",{}", num(*v))?;
            }
            writeln!(w)?;
        }
        Ok(())
    })
}
