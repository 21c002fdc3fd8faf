//! The run loop of `fibersph run`: stepping to the end time, history rows, snapshots, the
//! guards, metrics, history.csv and summary.json.

use super::checkpoint::{self, write_snapshot, Written};
use super::history::{write_history, HistoryRow};
use super::monitors;
use super::preflight::preflight;
use super::reporter::{Event, Progress, Reporter};
use super::setup;
use crate::analysis;
use crate::config::Integrator;
use crate::error::{Error, Result};
use crate::output::snapshot::{list_snapshots, Snapshot};
use crate::output::write_atomic;
use crate::scene::{Scene, SphSetup};
use crate::sph::solver::{Solver, StageSeconds};
use crate::sph::timestep::Binding;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Output folder (history.csv, summary.json, snapshots); `None` writes nothing.
    pub out: Option<PathBuf>,
    /// Worker threads (0 = all cores).
    pub threads: usize,
    /// Continue from this snapshot instead of starting at t = 0.
    pub restart: Option<PathBuf>,
    /// A signal's number, set (by a signal handler) to ask the run to stop: it stops after
    /// the step under way, writing a snapshot from which a restart repeats the uninterrupted
    /// run bitwise, history.csv and summary.json, and returns [`Error::Interrupted`].
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicUsize>>,
}

/// The name of a stop signal.
fn signal_name(signo: i32) -> &'static str {
    match signo {
        #[cfg(unix)]
        libc::SIGINT => "SIGINT",
        #[cfg(unix)]
        libc::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// The result of a run.
pub struct RunOutcome {
    pub solver: Solver,
    pub history: Vec<HistoryRow>,
    /// The scene's history columns (its references', [`analysis::references`]).
    pub columns: Vec<&'static str>,
    pub summary: Value,
}

impl RunOutcome {
    /// A scene column of the history, by name.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.columns.iter().position(|c| *c == name)?;
        Some(self.history.iter().map(|r| r.extra[k]).collect())
    }
}

/// Runs a particle scene to its end time, silently.
/// The history columns of the implicit step: CG iterations, the final residual relative to the
/// right-hand side, the wall time of the step's solves (s) and the solves retried with a
/// quarter of the step.
pub const IMPLICIT_COLUMNS: [&str; 4] = [
    "cg_iterations",
    "cg_residual",
    "solve_seconds",
    "cg_retries",
];

pub fn run(scene: &Scene, opts: &RunOptions) -> Result<RunOutcome> {
    run_with(scene, opts, &())
}

/// Runs a particle scene to its end time, telling `reporter` what it does.
pub fn run_with(scene: &Scene, opts: &RunOptions, reporter: &dyn Reporter) -> Result<RunOutcome> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| Error::Usage(format!("{} worker threads: {e}", opts.threads)))?;
    pool.install(|| {
        use std::panic::{catch_unwind, AssertUnwindSafe};
        let internal = |what: String, payload: &(dyn std::any::Any + Send)| Error::Internal {
            message: format!("{what}: {}", crate::error::panic_message(payload)),
        };
        let mut run = match catch_unwind(AssertUnwindSafe(|| Run::start(scene, opts, reporter))) {
            Ok(run) => run?,
            Err(payload) => return Err(internal("setting up the run".into(), &*payload)),
        };
        // A panic between the steps (history, monitors, the snapshot writer; the step guards
        // its own) keeps the history so far as well.
        let stats = match catch_unwind(AssertUnwindSafe(|| run.step_to_end())) {
            Ok(stats) => stats?,
            Err(payload) => {
                let (step, time) = (run.solver.state.step, run.solver.state.time);
                // The message first: it claims the hook's record of this panic.
                let message = format!(
                    "at step {step} (t = {time} s), between steps: {}; the history so far is in history.csv and the snapshots written are kept",
                    crate::error::panic_message(&*payload)
                );
                let _ = run.keep_record();
                return Err(Error::Internal { message });
            }
        };
        // At the end (metrics, guards, summary): history.csv is written first.
        let (step, time) = (run.solver.state.step, run.solver.state.time);
        catch_unwind(AssertUnwindSafe(move || run.finish(stats))).unwrap_or_else(|payload| {
            Err(internal(
                format!("at the end of the run (step {step}, t = {time} s)"),
                &*payload,
            ))
        })
    })
}

/// A run under way.
struct Run<'a> {
    scene: &'a Scene,
    setup: SphSetup,
    opts: &'a RunOptions,
    reporter: &'a dyn Reporter,
    solver: Solver,
    /// The scene's references and their history columns.
    refs: Vec<Box<dyn analysis::Reference>>,
    columns: Vec<&'static str>,
    history: Vec<HistoryRow>,
    written: Written,
    next_index: u64,
    fragments_start: usize,
    momentum_scale: f64,
    neighbors_per_particle: f64,
    first_binding: Binding,
    predicted_steps: u64,
}

impl<'a> Run<'a> {
    /// Sets the run up (pre-flight, step budget, restart or the first snapshot) and steps it to
    /// its end.
    fn start(
        scene: &'a Scene,
        opts: &'a RunOptions,
        reporter: &'a dyn Reporter,
    ) -> Result<Run<'a>> {
        let setup = setup::sph_setup(scene)?.clone();
        if let Some(dir) = &opts.out {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let (solver, pf) = preflight(scene)?;
        reporter.report(Event::Preflight(&pf));
        for w in &pf.warnings {
            reporter.report(Event::Warning(w));
        }
        if let Some(max) = setup.max_steps {
            if opts.restart.is_none() && pf.predicted_steps > max {
                return Err(Error::Limit(format!(
                    "the run needs about {} steps (time.end = {:.4e} s at dt = {:.4e} s, bound by the {} limit), more than time.max_steps = {max}: raise the budget, coarsen particles.dx or raise time.mass_scaling",
                    pf.predicted_steps, setup.end, pf.dt, pf.binding_limit
                )));
            }
        }
        let refs = analysis::references::for_scene(scene, &setup, &solver);
        let mut columns: Vec<&'static str> = refs
            .iter()
            .flat_map(|r| r.columns().iter().copied())
            .collect();
        if matches!(solver.config.integrator, Integrator::Implicit(_)) {
            columns.extend(IMPLICIT_COLUMNS);
        }
        let mut run = Run {
            refs,
            fragments_start: solver.fragments(),
            momentum_scale: solver.momentum_scale(),
            neighbors_per_particle: pf.neighbors_per_particle,
            first_binding: pf.binding_limit,
            predicted_steps: pf.predicted_steps,
            scene,
            opts,
            reporter,
            history: Vec::new(),
            written: Written::new(),
            next_index: 0,
            columns,
            setup,
            solver,
        };
        run.history = vec![run.row(0.0, pf.binding_limit)];
        if let Some(path) = &opts.restart {
            run.restart(path)?;
        } else if let Some(dir) = &opts.out {
            write_snapshot(
                dir,
                &scene.resolved,
                &mut run.solver,
                0,
                &run.history,
                &mut run.written,
            )?;
            run.next_index = 1;
        }
        Ok(run)
    }

    /// A history row of the state now.
    fn row(&self, dt: f64, binding: Binding) -> HistoryRow {
        let mut extra = Vec::with_capacity(self.columns.len());
        for r in &self.refs {
            r.sample(&self.solver, &mut extra);
        }
        if matches!(self.solver.config.integrator, Integrator::Implicit(_)) {
            let st = self.solver.implicit_stats;
            extra.extend([
                st.iterations as f64,
                st.residual,
                st.seconds,
                st.retries as f64,
            ]);
        }
        HistoryRow::of(&self.solver, dt, binding, extra)
    }

    /// Continues from the snapshot at `path`: its state, its history and the snapshots written
    /// before it.
    fn restart(&mut self, path: &Path) -> Result<()> {
        let snap = checkpoint::read_for_restart(path, &mut self.solver)?;
        let nw = self.solver.boundary.walls.len();
        let width = HistoryRow::width(nw, self.columns.len());
        if snap.history_width != width {
            return Err(Error::Snapshot {
                path: path.to_path_buf(),
                message: format!(
                    "its history has {} columns, this scene's {width}: restart with the scene the run used",
                    snap.history_width
                ),
            });
        }
        self.history = snap
            .history
            .chunks_exact(width)
            .map(|r| HistoryRow::from_values(r, nw))
            .collect();
        // A snapshot a signal stopped the run at is off the schedule: the next scheduled one
        // takes its index.
        self.next_index = snap.index + u64::from(snap.build.is_none());
        if let Some(dir) = &self.opts.out {
            for (k, p) in list_snapshots(dir) {
                if k <= snap.index {
                    if let Ok(s) = Snapshot::read(&p) {
                        self.written
                            .push((k, s.time, s.particles.len(), s.particles.np));
                    }
                }
            }
        }
        self.reporter.report(Event::Restart {
            path,
            time: snap.time,
            step: snap.step,
        });
        Ok(())
    }

    /// Writes the next snapshot (when the run writes files). A snapshot that cannot be written
    /// (a full disk, a file-size limit, a folder made read-only) ends the run with that error,
    /// after an attempt to write history.csv with the rows so far; the files written before
    /// stay as they were (each is written to a temporary name and renamed).
    fn snapshot(&mut self) -> Result<()> {
        if let Some(dir) = &self.opts.out {
            let written = write_snapshot(
                dir,
                &self.scene.resolved,
                &mut self.solver,
                self.next_index,
                &self.history,
                &mut self.written,
            );
            if let Err(e) = written {
                let _ = self.keep_record();
                return Err(e);
            }
            self.next_index += 1;
        }
        Ok(())
    }

    /// Keeps the record of a run that stops early: the history so far (the snapshots written
    /// so far stay valid).
    fn keep_record(&self) -> Result<()> {
        self.reporter.report(Event::Stopped);
        match &self.opts.out {
            Some(dir) => self.save_history(dir),
            None => Ok(()),
        }
    }

    fn save_history(&self, dir: &Path) -> Result<()> {
        let names: Vec<String> = self.solver.walls().iter().map(|w| w.name.clone()).collect();
        write_history(
            &dir.join("history.csv"),
            &self.columns,
            &names,
            &self.history,
        )
    }

    /// The signal that asks the run to stop, if one came.
    fn stop_signal(&self) -> Option<i32> {
        let flag = self.opts.stop.as_ref()?;
        let signo = flag.load(std::sync::atomic::Ordering::SeqCst);
        (signo != 0).then_some(signo as i32)
    }

    /// Stops the run after this step: the snapshot just written on schedule (`scheduled`),
    /// or a snapshot with what the lists were built from, either of which a restart continues
    /// bitwise; then history.csv and summary.json. Returns the error to end with.
    fn stop_now(&mut self, signo: i32, scheduled: bool, start: Instant) -> Result<Error> {
        let snapshot = match &self.opts.out {
            None => PathBuf::new(),
            Some(dir) if scheduled => {
                crate::output::snapshot::snapshot_path(dir, self.next_index - 1)
            }
            Some(dir) => {
                let written = checkpoint::write_stop_snapshot(
                    dir,
                    &self.scene.resolved,
                    &self.solver,
                    self.next_index,
                    &self.history,
                    &mut self.written,
                );
                match written {
                    Ok(path) => path,
                    Err(e) => {
                        let _ = self.keep_record();
                        return Err(e);
                    }
                }
            }
        };
        self.keep_record()?;
        let (step, time) = (self.solver.state.step, self.solver.state.time);
        let signal = signal_name(signo);
        if let Some(dir) = &self.opts.out {
            let summary = json!({
                "scene": self.scene.name,
                "stopped_by": signal,
                "steps": step,
                "simulated_time": time,
                "end_time": self.setup.end,
                "wall_seconds": start.elapsed().as_secs_f64(),
                "last_snapshot": snapshot,
            });
            let text = serde_json::to_string_pretty(&summary).expect("a JSON value serialises");
            write_atomic(&dir.join("summary.json"), |w| w.write_all(text.as_bytes()))?;
        }
        Ok(Error::Interrupted {
            signal,
            signo,
            step,
            time,
            snapshot,
        })
    }

    /// Steps to the end time: a history row every few steps (and at the end), snapshots at
    /// the scene's interval, the divergence check and the step budget after every step.
    fn step_to_end(&mut self) -> Result<Stats> {
        let setup = &self.setup;
        let end = setup.end;
        let every = (self.predicted_steps / setup.history_rows as u64).max(1);
        let interval = setup.snapshot_interval;
        let limits = setup.limits;
        let max_steps = setup.max_steps;
        let mut volume_warned = false;
        let (mut fallback_steps, mut unsettled_steps, mut friction_passes) = (0u64, 0u64, 0u64);
        let (mut dt_min, mut dt_max) = (f64::INFINITY, 0.0f64);
        let mut binding_counts: Vec<(Binding, u64)> = Vec::new();
        let start = Instant::now();
        while self.solver.state.time < end * (1.0 - 1e-12) {
            let remaining = end - self.solver.state.time;
            // A panic in the step (in a worker thread or this one) stops the run with a named
            // error; the state it leaves is not written, the snapshots so far stay as they are.
            let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.solver.advance(remaining)
            }));
            let info = match stepped {
                Ok(info) => info,
                Err(payload) => {
                    let message = crate::error::panic_message(&*payload);
                    // The panic is the error to report, even if the history cannot be written.
                    let _ = self.keep_record();
                    return Err(Error::Panicked {
                        step: self.solver.state.step + 1,
                        time: self.solver.state.time,
                        pass: self.solver.pass,
                        message,
                    });
                }
            };
            if let Some(why) = self.solver.failure.take() {
                let (step, time) = (self.solver.state.step, self.solver.state.time);
                self.history.push(self.row(info.dt, info.binding));
                self.keep_record()?;
                self.snapshot()?;
                return Err(Error::SolveFailed {
                    step: step + 1,
                    time,
                    message: why,
                });
            }
            // A step that fell back from the two-level preconditioner, or whose Coulomb walls'
            // active set did not settle: warned of once, counted.
            let st = self.solver.implicit_stats;
            if matches!(self.solver.config.integrator, Integrator::Implicit(_)) {
                let step = self.solver.state.step;
                friction_passes += u64::from(st.friction_passes);
                if !st.friction_settled {
                    unsettled_steps += 1;
                    if unsettled_steps == 1 {
                        self.reporter.report(Event::Warning(&format!(
                            "step {step}: the Coulomb walls' sliding and sticking particles did not settle within the step's friction passes, or a re-solve did not converge (the step keeps its last solved set; the wall shear may stand off the friction limit there); further such steps are counted in summary.json's `friction_unsettled_steps`"
                        )));
                    }
                }
                if st.coarse_fallback {
                    fallback_steps += 1;
                    if fallback_steps == 1 {
                        self.reporter.report(Event::Warning(&format!(
                            "step {step}: the two-level preconditioner's coarse matrix did not factor; the step was solved with block Jacobi alone (slower, same tolerance); further such steps are counted in summary.json's `coarse_fallback_steps`"
                        )));
                    }
                }
            }
            dt_min = dt_min.min(info.dt);
            dt_max = dt_max.max(info.dt);
            match binding_counts.iter_mut().find(|(n, _)| *n == info.binding) {
                Some((_, c)) => *c += 1,
                None => binding_counts.push((info.binding, 1)),
            }
            let (step, time) = (self.solver.state.step, self.solver.state.time);
            if let Some((i, what)) = self.solver.find_unphysical() {
                let (name, lim) = info.limits.binding();
                self.keep_record()?;
                return Err(Error::Diverged {
                    step,
                    time,
                    message: format!(
                        "particle {}: {what}; dt = {:e} s, binding limit {name} = {lim:e} s",
                        self.solver.particles().id[i],
                        info.dt
                    ),
                });
            }
            let last = time >= end * (1.0 - 1e-12);
            if let Some(max) = max_steps.filter(|&m| step >= m && !last) {
                self.history.push(self.row(info.dt, info.binding));
                self.keep_record()?;
                self.snapshot()?;
                return Err(Error::Limit(format!(
                    "time.max_steps = {max} reached at t = {time:.4e} s of time.end = {end:.4e} s (dt = {:.4e} s, bound by the {} limit): raise the budget, or restart from the last snapshot with a larger one",
                    info.dt, info.binding
                )));
            }
            if step % every == 0 || last {
                let r = self.row(info.dt, info.binding);
                let over = monitors::volume(&r, &limits);
                self.history.push(r);
                if let Some(text) = over {
                    if limits.error {
                        self.keep_record()?;
                        return Err(Error::Limit(text));
                    }
                    if !volume_warned {
                        volume_warned = true;
                        self.reporter.report(Event::Warning(&text));
                    }
                }
            }
            let scheduled = last || (interval > 0.0 && time >= self.next_index as f64 * interval);
            if scheduled {
                self.snapshot()?;
            }
            if let Some(signo) = self.stop_signal().filter(|_| !last) {
                return Err(self.stop_now(signo, scheduled, start)?);
            }
            self.reporter.report(Event::Progress(Progress {
                time,
                end,
                step,
                dt: info.dt,
                binding: info.binding,
                elapsed: start.elapsed().as_secs_f64(),
            }));
        }
        self.reporter.report(Event::Stopped);
        Ok(Stats {
            wall: start.elapsed().as_secs_f64(),
            dt_min,
            dt_max,
            binding_counts,
            coarse_fallback_steps: fallback_steps,
            friction_unsettled_steps: unsettled_steps,
            friction_passes,
        })
    }

    /// The end of a run that reached its end time: metrics, the end-of-run guards,
    /// history.csv and summary.json.
    fn finish(self, stats: Stats) -> Result<RunOutcome> {
        // The history first: what follows reads it, and it stays if anything after fails.
        if let Some(dir) = &self.opts.out {
            self.save_history(dir)?;
        }
        if let Some(fault) = crate::error::injected_fault("finish", self.solver.state.step) {
            panic!("{fault}");
        }
        let (scene, setup, solver, history) =
            (self.scene, &self.setup, &self.solver, &self.history);
        let series = series(history, self.columns.len(), self.momentum_scale);
        let (viscous_work, kinetic_to_viscous) = monitors::inertia(history, setup.end);
        let metrics = analysis::metrics(
            &self.refs,
            solver,
            &series,
            viscous_work,
            kinetic_to_viscous,
        );
        let beyond = monitors::at_end(
            &monitors::EndState {
                kinetic_to_viscous,
                mass_scaling: solver.config.mass_scaling,
                leaks: solver.boundary.leaks,
                arrangement: metrics.common.arrangement,
                fragments_start: self.fragments_start,
                shifting: solver.config.shifting,
            },
            &setup.limits,
        );
        if !setup.limits.error {
            for b in &beyond {
                self.reporter.report(Event::Warning(b));
            }
        }
        let binding = stats
            .binding_counts
            .iter()
            .max_by_key(|(_, c)| *c)
            .map_or(self.first_binding, |(n, _)| *n);
        let volume_error_max = history
            .iter()
            .map(|r| r.volume_error.abs())
            .fold(0.0, f64::max);
        let resolved: toml::Table = toml::from_str(&scene.resolved)
            .map_err(|e| Error::invalid("(scene)", e.to_string()))?;
        let p = solver.particles();
        let steps = solver.state.step;
        let wall = stats.wall;
        let rate = p.len() as f64 * steps as f64 / wall.max(1e-12);
        let mut summary = json!({
            "scene": scene.name,
            "particles": p.len(),
            "fibers_per_particle": p.np,
            "steps": steps,
            "simulated_time": solver.state.time,
            "wall_seconds": wall,
            "particle_steps_per_second": rate,
            "neighbors_per_particle": self.neighbors_per_particle,
            "threads": rayon::current_num_threads(),
            "dt_min": stats.dt_min,
            "dt_max": stats.dt_max,
            "binding_limit": binding,
            "binding_counts": stats.binding_counts.iter().map(|(n, c)| (n.to_string(), json!(c))).collect::<serde_json::Map<_, _>>(),
            "predicted_steps": self.predicted_steps,
            "volume_error_max": volume_error_max,
            "max_volume_strain_end": solver.max_volume_strain(),
            "neighbor_rebuilds": solver.state.rebuilds,
            "leaks": solver.boundary.leaks,
            "wall_corrections": solver.boundary.wall_corrections,
            "ghosts": solver.boundary.ghosts.len(),
            "wall_forces": solver.walls().iter().zip(solver.wall_forces()).map(|(w, f)| (w.name.clone(), json!(f.to_array()))).collect::<serde_json::Map<_, _>>(),
            "stage_seconds": stage_json(&solver.stage),
            "metrics": metrics.to_json(),
            "resolved_scene": serde_json::to_value(&resolved).map_err(|e| Error::invalid("(scene)", e.to_string()))?,
        });
        if matches!(solver.config.integrator, Integrator::Implicit(_)) {
            summary["coarse_fallback_steps"] = json!(stats.coarse_fallback_steps);
            summary["friction_unsettled_steps"] = json!(stats.friction_unsettled_steps);
            summary["friction_passes"] = json!(stats.friction_passes);
        }
        if let Some(dir) = &self.opts.out {
            let text = serde_json::to_string_pretty(&summary).expect("a JSON value serialises");
            write_atomic(&dir.join("summary.json"), |w| w.write_all(text.as_bytes()))?;
        }
        if setup.limits.error && !beyond.is_empty() {
            return Err(Error::Limit(beyond.join("; ")));
        }
        self.reporter.report(Event::Finished {
            scene: &scene.name,
            steps,
            time: solver.state.time,
            wall,
            particle_steps_per_second: rate,
            volume_error_max,
            out: self.opts.out.as_deref(),
        });
        Ok(RunOutcome {
            solver: self.solver,
            history: self.history,
            columns: self.columns,
            summary,
        })
    }
}

/// What the step loop measured.
struct Stats {
    /// Wall-clock seconds of the loop.
    wall: f64,
    dt_min: f64,
    dt_max: f64,
    /// Steps bound by each limit, in the order first met.
    binding_counts: Vec<(Binding, u64)>,
    /// Implicit steps solved with block Jacobi alone (the coarse matrix did not factor), and
    /// steps whose Coulomb walls' active set did not settle.
    coarse_fallback_steps: u64,
    friction_unsettled_steps: u64,
    /// The Coulomb walls' active-set passes (solves after each step's first) in all.
    friction_passes: u64,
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

/// The columns of a run's history rows that the metrics read, with its `columns` reference
/// columns.
fn series(history: &[HistoryRow], columns: usize, momentum_scale: f64) -> analysis::Series {
    analysis::Series {
        time: history.iter().map(|r| r.time).collect(),
        kinetic_energy: history.iter().map(|r| r.kinetic_energy).collect(),
        max_speed: history.iter().map(|r| r.max_speed).collect(),
        momentum: history.iter().map(|r| r.momentum).collect(),
        momentum_scale,
        extra: (0..columns)
            .map(|k| history.iter().map(|r| r.extra[k]).collect())
            .collect(),
    }
}
