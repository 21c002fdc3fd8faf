//! The run loop of `fibersph run`: pre-flight report, stepping to the end time, history rows,
//! divergence checks, metrics, history.csv and summary.json.

use super::setup;
use super::solver::{DtLimits, Solver, StageSeconds};
use crate::analysis;
use crate::error::{Error, Result};
use crate::output::snapshot::{list_snapshots, snapshot_path, write_xdmf, Snapshot};
use crate::output::{num, write_atomic};
use crate::scene::{Scene, DEFAULT_SHIFTING};
use glam::DVec3;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A pair of particles closer than this (× dx) has collapsed: the pairing warning needs one.
const COLLAPSED_PAIR: f64 = 0.1;

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Output folder (history.csv, summary.json); `None` writes nothing.
    pub out: Option<PathBuf>,
    /// Print nothing but warnings and errors.
    pub quiet: bool,
    /// Worker threads (0 = all cores).
    pub threads: usize,
    /// Continue from this snapshot instead of starting at t = 0.
    pub restart: Option<PathBuf>,
}

/// Names of the binding limits, indexed by their code in the snapshot history.
const BINDINGS: [&str; 4] = ["acoustic", "viscous", "force", "fixed"];

impl HistoryRow {
    /// The row as numbers: step, time, dt, binding code, kinetic energy, viscous power, volume
    /// error, max volume strain, max speed, momentum (3), press force, leaks, wall forces (3 per
    /// wall), the scene's columns.
    fn to_values(&self) -> Vec<f64> {
        let code = BINDINGS
            .iter()
            .position(|b| *b == self.binding)
            .unwrap_or(0);
        let mut v = vec![
            self.step as f64,
            self.time,
            self.dt,
            code as f64,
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

    fn from_values(v: &[f64], walls: usize) -> HistoryRow {
        let f = &v[14..14 + 3 * walls];
        HistoryRow {
            step: v[0] as u64,
            time: v[1],
            dt: v[2],
            binding: BINDINGS[(v[3] as usize).min(BINDINGS.len() - 1)],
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
            extra: v[14 + 3 * walls..].to_vec(),
        }
    }
}

/// Writes snapshot `index` of the run now (with the history so far) and the XDMF index, then
/// resynchronises the solver so that a restart from this snapshot repeats the run bitwise.
fn write_snapshot(
    dir: &Path,
    scene: &Scene,
    solver: &mut Solver,
    index: u64,
    history: &[HistoryRow],
    written: &mut Vec<(u64, f64, usize, usize)>,
) -> Result<()> {
    let mut snap = solver.snapshot(index, &scene.resolved);
    let rows: Vec<Vec<f64>> = history.iter().map(HistoryRow::to_values).collect();
    snap.history_width = rows.first().map_or(0, Vec::len);
    snap.history = rows.concat();
    snap.write(&snapshot_path(dir, index))?;
    written.retain(|w| w.0 < index);
    written.push((
        index,
        solver.time,
        solver.particles.len(),
        solver.particles.np,
    ));
    write_xdmf(dir, written)?;
    solver.resync();
    Ok(())
}

/// What a scene will cost, before it runs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Preflight {
    pub particles: usize,
    pub fibers_per_particle: usize,
    pub neighbors_per_particle: f64,
    pub dt_limits: DtLimits,
    pub dt: f64,
    pub binding_limit: &'static str,
    pub predicted_steps: u64,
    pub memory_bytes: u64,
    pub h: f64,
    pub sound_speed: f64,
    pub warnings: Vec<String>,
}

/// Builds the solver and its pre-flight report.
pub fn preflight(scene: &Scene) -> Result<(Solver, Preflight)> {
    let s = setup::solver(scene)?;
    let info = s.next_dt();
    let end = setup::sph_setup(scene)?.end;
    let mut warnings = Vec::new();
    if s.config.fixed_dt.is_some() {
        let (name, lim) = info.limits.binding();
        if info.dt > lim {
            warnings.push(format!(
                "time.dt = {} s exceeds the {name} limit {lim:e} s by a factor {:.3}: the explicit step may be unstable",
                info.dt,
                info.dt / lim
            ));
        }
    }
    let nb = s.neighbors_in_support();
    let pf = Preflight {
        particles: s.particles.len(),
        fibers_per_particle: s.particles.np,
        neighbors_per_particle: nb,
        dt_limits: info.limits,
        dt: info.dt,
        binding_limit: info.binding,
        predicted_steps: (end / info.dt).ceil() as u64,
        memory_bytes: setup::memory_estimate(s.particles.len(), s.particles.np, s.lists.mean_len()),
        h: s.config.h,
        sound_speed: s.sound_speed(),
        warnings,
    };
    Ok((s, pf))
}

/// Prints the pre-flight report.
pub fn print_preflight(p: &Preflight) {
    println!(
        "particles: {} ({} fibers each), neighbours per particle: {:.1}, h = {:e} m",
        p.particles, p.fibers_per_particle, p.neighbors_per_particle, p.h
    );
    println!(
        "dt limits: acoustic {:e} s (c = {:.4e} m/s), viscous {:e} s, force {:e} s",
        p.dt_limits.acoustic, p.sound_speed, p.dt_limits.viscous, p.dt_limits.force
    );
    println!(
        "dt = {:e} s, binding: {}, predicted steps: {}, memory: {:.1} MB",
        p.dt,
        p.binding_limit,
        p.predicted_steps,
        p.memory_bytes as f64 / 1e6
    );
}

/// One history row.
#[derive(Debug, Clone)]
pub struct HistoryRow {
    pub step: u64,
    pub time: f64,
    pub dt: f64,
    pub binding: &'static str,
    pub kinetic_energy: f64,
    pub viscous_power: f64,
    pub volume_error: f64,
    pub max_volume_strain: f64,
    pub max_speed: f64,
    pub momentum: DVec3,
    /// Reaction force on every wall, N.
    pub wall_forces: Vec<DVec3>,
    /// Force resisting the moving tools' motion, N (sum over moving walls of −F·v̂).
    pub press_force: f64,
    /// Leaks so far.
    pub leaks: u64,
    pub extra: Vec<f64>,
}

/// The result of a run.
pub struct RunOutcome {
    pub solver: Solver,
    pub history: Vec<HistoryRow>,
    pub columns: Vec<&'static str>,
    pub summary: Value,
}

fn row(
    solver: &Solver,
    setup: &crate::scene::SphSetup,
    dt: f64,
    binding: &'static str,
) -> HistoryRow {
    let wall_forces = solver.wall_forces();
    HistoryRow {
        step: solver.step,
        time: solver.time,
        dt,
        binding,
        kinetic_energy: solver.kinetic_energy(),
        viscous_power: solver.viscous_power(),
        volume_error: solver.volume_error(),
        max_volume_strain: solver.max_volume_strain(),
        max_speed: solver
            .particles
            .v
            .iter()
            .map(|v| v.length())
            .fold(0.0, f64::max),
        momentum: solver.momentum(),
        press_force: solver.press_force(&wall_forces),
        wall_forces,
        leaks: solver.leaks,
        extra: analysis::sample(setup, solver),
    }
}

/// Runs a particle scene to its end time.
pub fn run(scene: &Scene, opts: &RunOptions) -> Result<RunOutcome> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| Error::Usage(format!("--threads {}: {e}", opts.threads)))?;
    pool.install(|| run_in_pool(scene, opts))
}

fn run_in_pool(scene: &Scene, opts: &RunOptions) -> Result<RunOutcome> {
    let setup = setup::sph_setup(scene)?.clone();
    if let Some(dir) = &opts.out {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (mut solver, pf) = preflight(scene)?;
    let fragments_start = solver.fragments();
    if !opts.quiet {
        print_preflight(&pf);
    }
    for w in &pf.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(max) = setup.max_steps {
        if opts.restart.is_none() && pf.predicted_steps > max {
            return Err(Error::Limit(format!(
                "the run needs about {} steps (time.end = {:.4e} s at dt = {:.4e} s, bound by the {} limit), more than time.max_steps = {max}: raise the budget, coarsen particles.dx or raise time.mass_scaling",
                pf.predicted_steps, setup.end, pf.dt, pf.binding_limit
            )));
        }
    }
    let every = (pf.predicted_steps / setup.history_rows as u64).max(1);
    let columns = analysis::columns(&setup);
    let momentum_scale = crate::sph::solver::det_sum(solver.particles.len(), |i| {
        solver.particles.m[i] * solver.particles.v[i].length()
    });
    let mut history = vec![row(&solver, &setup, 0.0, pf.binding_limit)];
    // Snapshots: index 0 at the start, index k at the first step at or after k × interval, and
    // one more at the end.
    let mut written: Vec<(u64, f64, usize, usize)> = Vec::new();
    let mut next_index = 0u64;
    if let Some(path) = &opts.restart {
        let snap = Snapshot::read(path)?;
        solver.restore(&snap).map_err(|e| Error::Snapshot {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let nw = solver.walls.len();
        let width = 14 + 3 * nw + columns.len();
        if snap.history_width != width {
            return Err(Error::Snapshot {
                path: path.clone(),
                message: format!(
                    "its history has {} columns, this scene's {width}: restart with the scene the run used",
                    snap.history_width
                ),
            });
        }
        history = snap
            .history
            .chunks_exact(width)
            .map(|r| HistoryRow::from_values(r, nw))
            .collect();
        next_index = snap.index + 1;
        if let Some(dir) = &opts.out {
            for (k, p) in list_snapshots(dir) {
                if k <= snap.index {
                    if let Ok(s) = Snapshot::read(&p) {
                        written.push((k, s.time, s.particles.len(), s.particles.np));
                    }
                }
            }
        }
        if !opts.quiet {
            println!(
                "restarting from {} (t = {:e} s, step {})",
                path.display(),
                snap.time,
                snap.step
            );
        }
    } else if let Some(dir) = &opts.out {
        write_snapshot(dir, scene, &mut solver, 0, &history, &mut written)?;
        next_index = 1;
    }
    let interval = setup.snapshot_interval;
    let mut volume_warned = false;
    // A progress bar on a terminal: simulated time, ETA, the current dt and its binding limit.
    let bar = (!opts.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())).then(|| {
        let b = indicatif::ProgressBar::new(10_000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30.cyan/blue} {percent:>3}% [{elapsed_precise}, ETA {eta_precise}] {msg}",
            )
            .expect("a valid template"),
        );
        b.set_position((solver.time / setup.end * 1e4) as u64);
        b
    });
    let (mut dt_min, mut dt_max) = (f64::INFINITY, 0.0f64);
    let mut binding_counts: Vec<(&'static str, u64)> = Vec::new();
    let start = Instant::now();
    let mut last_report = Instant::now();
    let end = setup.end;
    // A run that stops early clears its progress bar and keeps its record up to the stop; the
    // snapshots written so far stay valid.
    let keep_record = |solver: &Solver, history: &[HistoryRow]| -> Result<()> {
        if let Some(b) = &bar {
            b.abandon();
        }
        match &opts.out {
            Some(dir) => save_history(dir, solver, &columns, history),
            None => Ok(()),
        }
    };
    while solver.time < end * (1.0 - 1e-12) {
        let info = solver.advance(end - solver.time);
        dt_min = dt_min.min(info.dt);
        dt_max = dt_max.max(info.dt);
        match binding_counts.iter_mut().find(|(n, _)| *n == info.binding) {
            Some((_, c)) => *c += 1,
            None => binding_counts.push((info.binding, 1)),
        }
        if let Some((i, what)) = solver.find_unphysical() {
            let (name, lim) = info.limits.binding();
            keep_record(&solver, &history)?;
            return Err(Error::Diverged {
                step: solver.step,
                time: solver.time,
                message: format!(
                    "particle {}: {what}; dt = {:e} s, binding limit {name} = {lim:e} s",
                    solver.particles.id[i], info.dt
                ),
            });
        }
        let last = solver.time >= end * (1.0 - 1e-12);
        if let Some(max) = setup.max_steps.filter(|&m| solver.step >= m && !last) {
            history.push(row(&solver, &setup, info.dt, info.binding));
            keep_record(&solver, &history)?;
            if let Some(dir) = &opts.out {
                write_snapshot(dir, scene, &mut solver, next_index, &history, &mut written)?;
            }
            return Err(Error::Limit(format!(
                "time.max_steps = {max} reached at t = {:.4e} s of time.end = {:.4e} s (dt = {:.4e} s, bound by the {} limit): raise the budget, or restart from the last snapshot with a larger one",
                solver.time, end, info.dt, info.binding
            )));
        }
        if solver.step % every == 0 || last {
            let r = row(&solver, &setup, info.dt, info.binding);
            let over = r.volume_error.abs() > setup.limits.volume_error;
            let text = format!(
                "volume error {:.2}% at t = {:e} s (step {}) exceeds limits.volume_error = {}%: the penalty bulk modulus is low for this stress level (raise material.bulk_modulus)",
                100.0 * r.volume_error,
                r.time,
                r.step,
                100.0 * setup.limits.volume_error
            );
            history.push(r);
            if over && setup.limits.error {
                keep_record(&solver, &history)?;
                return Err(Error::Limit(text));
            }
            if over && !volume_warned {
                volume_warned = true;
                match &bar {
                    Some(b) => b.suspend(|| eprintln!("warning: {text}")),
                    None => eprintln!("warning: {text}"),
                }
            }
        }
        if let Some(dir) = &opts.out {
            if last || (interval > 0.0 && solver.time >= next_index as f64 * interval) {
                write_snapshot(dir, scene, &mut solver, next_index, &history, &mut written)?;
                next_index += 1;
            }
        }
        if let Some(bar) = &bar {
            if last_report.elapsed().as_secs_f64() > 0.2 {
                last_report = Instant::now();
                bar.set_position((solver.time / end * 1e4) as u64);
                bar.set_message(format!(
                    "t = {:.4e} s, step {}, dt = {:.3e} s ({})",
                    solver.time, solver.step, info.dt, info.binding
                ));
            }
        } else if !opts.quiet && last_report.elapsed().as_secs_f64() > 5.0 {
            // Not a terminal (a log file): one line every 5 s.
            last_report = Instant::now();
            let frac = solver.time / end;
            let el = start.elapsed().as_secs_f64();
            eprintln!(
                "t = {:.4e} s ({:.1}%), step {}, dt = {:.3e} s ({}), elapsed {:.0} s, ETA {:.0} s",
                solver.time,
                100.0 * frac,
                solver.step,
                info.dt,
                info.binding,
                el,
                el * (1.0 - frac) / frac.max(1e-12)
            );
        }
    }
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let wall = start.elapsed().as_secs_f64();
    let time: Vec<f64> = history.iter().map(|r| r.time).collect();
    let ke: Vec<f64> = history.iter().map(|r| r.kinetic_energy).collect();
    let mom: Vec<DVec3> = history.iter().map(|r| r.momentum).collect();
    let extra = columns
        .iter()
        .enumerate()
        .map(|(k, n)| (*n, history.iter().map(|r| r.extra[k]).collect()))
        .collect();
    let vmax: Vec<f64> = history.iter().map(|r| r.max_speed).collect();
    let series = analysis::Series {
        time: &time,
        kinetic_energy: &ke,
        max_speed: &vmax,
        momentum: &mom,
        momentum_scale,
        extra,
    };
    let mut metrics = analysis::metrics(scene, &setup, &solver, &series);
    // The inertia monitor: kinetic energy against the viscous work done so far (trapezoid over
    // the history rows), the largest value after the first tenth of the run (before that the
    // work is still near zero); mass scaling is acceptable while this stays small.
    let mut work = 0.0;
    let mut ratio = 0.0f64;
    for w in history.windows(2) {
        work += 0.5 * (w[0].viscous_power + w[1].viscous_power) * (w[1].time - w[0].time);
        if work > 0.0 && w[1].time >= 0.1 * end {
            ratio = ratio.max(w[1].kinetic_energy / work);
        }
    }
    metrics.insert("viscous_work".into(), json!(work));
    metrics.insert("kinetic_to_viscous".into(), json!(ratio));
    let mut beyond = Vec::new();
    if ratio > setup.limits.kinetic_to_viscous && solver.config.mass_scaling > 1.0 {
        beyond.push(format!(
            "kinetic energy / viscous work = {ratio:.3} exceeds limits.kinetic_to_viscous = {}: the scaled inertia is not negligible with time.mass_scaling = {} (lower it)",
            setup.limits.kinetic_to_viscous, solver.config.mass_scaling
        ));
    }
    if solver.leaks as i64 > setup.limits.leaks {
        beyond.push(format!(
            "{} particles were found outside the mold or inside a tool (limits.leaks = {}): a tool moves too fast for the contact (lower its speed or refine particles.dx)",
            solver.leaks, setup.limits.leaks
        ));
    }
    // Pairing: many close pairs and at least one collapsed pair. Either alone is not enough: an
    // affine squeeze to h0/h = 2 brings half of the lattice to dx/2 without pairing it, and the
    // disk fill's clumping leaves a few coincident pairs among 8–9% close ones.
    let close = metrics["close_pair_fraction"].as_f64().unwrap_or(0.0);
    let closest = metrics["min_pair_distance_over_dx"]
        .as_f64()
        .unwrap_or(f64::INFINITY);
    if close > setup.limits.close_pairs && closest < COLLAPSED_PAIR {
        beyond.push(format!(
            "{:.1}% of the particles have a neighbour closer than dx/2 at the end (limits.close_pairs = {}) and the closest pair is {closest:.2e} dx (below {COLLAPSED_PAIR} dx): the particles have paired; raise sph.hourglass (1.0 keeps pairs apart at h = 2 dx) or lower sph.h_factor",
            100.0 * close,
            setup.limits.close_pairs,
        ));
    }
    let fragments = metrics["fragments"].as_u64().unwrap_or(0) as usize;
    if fragments > fragments_start {
        beyond.push(format!(
            "the fluid is in {fragments} pieces at the end ({fragments_start} at the start): groups of particles separated beyond the kernel support, the tensile instability of a stretching flow; this run has sph.shifting = {} (the default {DEFAULT_SHIFTING} keeps the free extension of a bar whole, 50 lets it tear)",
            solver.config.shifting
        ));
    }
    if !setup.limits.error {
        for b in &beyond {
            eprintln!("warning: {b}");
        }
    }
    let binding = binding_counts
        .iter()
        .max_by_key(|(_, c)| *c)
        .map_or(pf.binding_limit, |(n, _)| *n);
    let volume_error_max = history
        .iter()
        .map(|r| r.volume_error.abs())
        .fold(0.0, f64::max);
    let resolved: toml::Table =
        toml::from_str(&scene.resolved).map_err(|e| Error::invalid("(scene)", e.to_string()))?;
    let steps = solver.step;
    let summary = json!({
        "scene": scene.name,
        "particles": solver.particles.len(),
        "fibers_per_particle": solver.particles.np,
        "steps": steps,
        "simulated_time": solver.time,
        "wall_seconds": wall,
        "particle_steps_per_second": solver.particles.len() as f64 * steps as f64 / wall.max(1e-12),
        "neighbors_per_particle": pf.neighbors_per_particle,
        "threads": rayon::current_num_threads(),
        "dt_min": dt_min,
        "dt_max": dt_max,
        "binding_limit": binding,
        "binding_counts": binding_counts.iter().map(|(n, c)| (n.to_string(), json!(c))).collect::<serde_json::Map<_, _>>(),
        "predicted_steps": pf.predicted_steps,
        "volume_error_max": volume_error_max,
        "max_volume_strain_end": solver.max_volume_strain(),
        "neighbor_rebuilds": solver.rebuilds,
        "leaks": solver.leaks,
        "wall_corrections": solver.wall_corrections,
        "ghosts": solver.ghosts.len(),
        "wall_forces": solver.walls.iter().zip(solver.wall_forces()).map(|(w, f)| (w.name.clone(), json!(f.to_array()))).collect::<serde_json::Map<_, _>>(),
        "stage_seconds": stage_json(&solver.stage),
        "metrics": Value::Object(metrics),
        "resolved_scene": serde_json::to_value(&resolved).map_err(|e| Error::invalid("(scene)", e.to_string()))?,
    });
    if let Some(dir) = &opts.out {
        save_history(dir, &solver, &columns, &history)?;
        let text = serde_json::to_string_pretty(&summary).expect("a JSON value serialises");
        write_atomic(&dir.join("summary.json"), |w| w.write_all(text.as_bytes()))?;
    }
    if setup.limits.error && !beyond.is_empty() {
        return Err(Error::Limit(beyond.join("; ")));
    }
    if !opts.quiet {
        println!(
            "{}: {} steps to t = {:e} s in {:.2} s ({:.3e} particle-steps/s), volume error max {:.2e}",
            scene.name, steps, solver.time, wall, summary["particle_steps_per_second"].as_f64().unwrap_or(0.0), volume_error_max
        );
        if let Some(dir) = &opts.out {
            println!("wrote {}/history.csv and summary.json", dir.display());
        }
    }
    Ok(RunOutcome {
        solver,
        history,
        columns,
        summary,
    })
}

fn stage_json(s: &StageSeconds) -> Value {
    json!({
        "neighbors": s.neighbors,
        "gradient": s.gradient,
        "material": s.material,
        "forces": s.forces,
        "integrate": s.integrate,
        "walls": s.walls,
    })
}

/// Writes `dir/history.csv` with the solver's wall names.
fn save_history(dir: &Path, solver: &Solver, columns: &[&str], rows: &[HistoryRow]) -> Result<()> {
    let names: Vec<String> = solver.walls.iter().map(|w| w.name.clone()).collect();
    write_history(&dir.join("history.csv"), columns, &names, rows)
}

/// history.csv: `step, time, dt, binding_limit, kinetic_energy, viscous_power, volume_error,
/// max_volume_strain, max_speed, momentum_x, momentum_y, momentum_z`, then the scene's
/// columns. Units: s, J, W, m/s, kg·m/s.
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
