//! The `fibersph` command line: a thin layer over the library.

use clap::{Parser, Subcommand};
use fibersph::scene::{self, builtin, Scene, SceneSetup};
use fibersph::{element, output, Error, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "fibersph",
    version,
    about = "SPH flow simulation of fiber-filled polymers"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct SceneArgs {
    /// A built-in scene name (see `fibersph scenes`) or a path to a TOML scene file.
    scene: String,
    /// Override any scene key: KEY=VALUE, VALUE parsed as TOML (repeatable),
    /// e.g. --set material.eta11=2000 --set 'fibers.directions=[[1,0,0],[0,1,0]]'.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

#[derive(Subcommand)]
enum Command {
    /// List the built-in scenes with a one-line description.
    Scenes,
    /// Validate a scene and print what it sets up (particles, time-step limits, predicted
    /// steps, memory), without running it.
    Check {
        #[command(flatten)]
        scene: SceneArgs,
        /// Print the resolved scene (after defaults and overrides) as TOML.
        #[arg(long)]
        resolved: bool,
        /// Print the report as JSON (particle scenes).
        #[arg(long)]
        json: bool,
    },
    /// Run a particle scene (kind = "sph"): writes DIR/history.csv and DIR/summary.json.
    Run {
        #[command(flatten)]
        scene: SceneArgs,
        /// Output folder [default: runs/SCENE].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Worker threads [default: all cores].
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Print nothing but warnings and errors.
        #[arg(long)]
        quiet: bool,
        /// For squeeze scenes: draw D1/D2 against h0/h with the exact homogeneous solution and
        /// Ericsson's relation (PNG).
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
        /// Continue a run from one of its snapshots (DIR/snapshots/NNNNNN.h5).
        #[arg(long, value_name = "FILE.h5")]
        restart: Option<PathBuf>,
        /// Draw the run's pictures into DIR/report/ at the end (as `fibersph report DIR`); on
        /// by default for fills (reference.kind = "disk-fill").
        #[arg(long, conflicts_with = "no_report")]
        report: bool,
        /// Do not draw the pictures at the end of a fill.
        #[arg(long)]
        no_report: bool,
    },
    /// Draw a run's pictures into DIR/report/ (PNG): history curves; bottom and side views of
    /// the last snapshot's speed, pressure, |p2| (with orientation glyphs) and a11; the fill
    /// time; for disk fills the bottom views at 17% and 63% fill. With --compare, several runs'
    /// bottom views side by side on one colour scale.
    Report {
        /// The run folder (holding history.csv and snapshots/); with --compare, two or more.
        #[arg(required = true, value_name = "DIR")]
        dirs: Vec<PathBuf>,
        /// Put the runs side by side (at 63% fill for fills, else their last snapshots), one
        /// figure per field.
        #[arg(long)]
        compare: bool,
        /// Output folder of --compare [default: runs/compare].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// A further view of the last snapshot (repeatable): top, bottom, side, or a section
        /// plane x1=V, x2=V or x3=V (V in m), drawn as view_{top,section_x3_1.000mm,...}_FIELD.png.
        #[arg(long, value_name = "VIEW")]
        view: Vec<String>,
    },
    /// Run a sweep over scene overrides and chart error against cost (study.csv, study.png).
    Study {
        /// The study file (TOML; see scenes/studies/).
        study: PathBuf,
        /// Output folder [default: runs/studies/NAME].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Worker threads [default: all cores].
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Run only the first N points (in order, the last axis varying fastest).
        #[arg(long, value_name = "N")]
        max_points: Option<usize>,
        /// Run no point: redraw study.png from the study.csv in the output folder.
        #[arg(long, conflicts_with_all = ["threads", "max_points"])]
        chart_only: bool,
    },
    /// Convert a run's snapshots for other tools.
    Export {
        #[command(subcommand)]
        format: ExportFormat,
    },
    /// Particle-throughput benchmark on a periodic box.
    Bench {
        /// Number of particles (rounded to a cube).
        #[arg(long, default_value_t = 50_000)]
        particles: usize,
        /// Timed steps.
        #[arg(long, default_value_t = 20)]
        steps: u64,
        /// Material model.
        #[arg(long, value_enum, default_value_t = BenchModel::Anisotropic)]
        model: BenchModel,
        /// Fibers per particle (anisotropic).
        #[arg(long, default_value_t = 8)]
        fibers: usize,
        /// Kernel.
        #[arg(long, value_enum, default_value_t = BenchKernel::WendlandC2)]
        kernel: BenchKernel,
        /// h = h_factor × dx.
        #[arg(long, default_value_t = 1.3)]
        h_factor: f64,
        /// Worker threads [default: all cores].
        #[arg(long)]
        threads: Option<usize>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Time integration: explicit (its own step) or implicit (backward Euler, one CG
        /// solve a step at the fixed step --dt).
        #[arg(long, value_enum, default_value_t = BenchIntegrator::Explicit)]
        integrator: BenchIntegrator,
        /// The implicit step, s.
        #[arg(long, default_value_t = fibersph::sim::bench::IMPLICIT_DT)]
        dt: f64,
    },
    /// Run one material point through the scene's loading segments.
    Element {
        #[command(flatten)]
        scene: SceneArgs,
        /// Write one CSV row per increment to this file.
        #[arg(long, value_name = "FILE.csv")]
        out: Option<PathBuf>,
        /// Draw stress/strain-rate and orientation against strain as a PNG.
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
        /// Print nothing but errors.
        #[arg(long)]
        quiet: bool,
    },
}

#[derive(Subcommand)]
enum ExportFormat {
    /// One VTK XML unstructured grid (.vtu) per snapshot with every field as point data, and a
    /// ParaView series file fibersph.pvd.
    Vtk {
        /// The run folder (holding snapshots/).
        dir: PathBuf,
        /// Output folder [default: DIR/vtk].
        #[arg(long, value_name = "DIR2")]
        out: Option<PathBuf>,
    },
    /// The fields of one snapshot at your points (e.g. a structural mesh's nodes or
    /// integration points), by linearly corrected SPH interpolation: a2 (its components,
    /// eigenvalues and principal direction), velocity, speed and pressure, as CSV. Points
    /// outside the part get inside = 0 and nan fields.
    Points {
        /// The run folder (holding snapshots/).
        dir: PathBuf,
        /// CSV of points x, y, z in m, one a row (a header row is skipped).
        #[arg(long, value_name = "FILE.csv")]
        at: PathBuf,
        /// Snapshot number [default: the last].
        #[arg(long, value_name = "N")]
        snapshot: Option<u64>,
        /// Output file [default: DIR/export/points.csv].
        #[arg(long, value_name = "FILE.csv")]
        out: Option<PathBuf>,
    },
    /// The fields of one snapshot on a regular grid over the part (VTK image data, .vti, for
    /// ParaView), by linearly corrected SPH interpolation; points outside the part have
    /// inside = 0 and NaN fields.
    Grid {
        /// The run folder (holding snapshots/).
        dir: PathBuf,
        /// Grid spacing, m.
        #[arg(long, value_name = "H")]
        spacing: f64,
        /// Snapshot number [default: the last].
        #[arg(long, value_name = "N")]
        snapshot: Option<u64>,
        /// Output file [default: DIR/export/grid.vti].
        #[arg(long, value_name = "FILE.vti")]
        out: Option<PathBuf>,
    },
}

#[derive(clap::ValueEnum, Clone, Copy)]
enum BenchModel {
    Newtonian,
    Anisotropic,
}

#[derive(clap::ValueEnum, Clone, Copy)]
enum BenchIntegrator {
    Explicit,
    Implicit,
}

#[derive(clap::ValueEnum, Clone, Copy)]
enum BenchKernel {
    WendlandC2,
    CubicSpline,
}

fn main() -> ExitCode {
    // Behave like other command-line tools when the reader of stdout goes away (`| head`):
    // end quietly instead of failing on the broken pipe.
    #[cfg(unix)]
    // SAFETY: setting signal dispositions at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        // A file-size limit (ulimit -f) that a write would pass makes the write fail with
        // EFBIG, a named error like a full disk's, instead of ending the process.
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    let cli = Cli::parse();
    // A panic anywhere (a bug) is a named error with exit status 1, like one in a run's step,
    // and not the default hook's `thread 'main' panicked at …`.
    fibersph::error::quiet_panics();
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(cli)))
        .unwrap_or_else(|payload| {
            Err(Error::Internal {
                message: format!(
                    "outside a run: {}",
                    fibersph::error::panic_message(&*payload)
                ),
            })
        });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn load(args: &SceneArgs, quiet: bool) -> Result<Scene> {
    let s = scene::load(&args.scene, &args.set)?;
    if !quiet {
        for w in &s.warnings {
            eprintln!("warning: {w}");
        }
    }
    Ok(s)
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Scenes => {
            let width = builtin::SCENES
                .iter()
                .map(|s| s.name.len())
                .max()
                .unwrap_or(0);
            for s in builtin::SCENES {
                println!(
                    "{:width$}  {:8} {}",
                    s.name,
                    builtin::kind(s),
                    builtin::description(s)
                );
            }
            Ok(())
        }
        Command::Check {
            scene,
            resolved,
            json,
        } => {
            let s = load(&scene, json)?;
            if let SceneSetup::Sph(_) = &s.setup {
                let (_, pf) = fibersph::sim::preflight(&s)?;
                if json {
                    let mut v = serde_json::to_value(&pf).expect("serialisable");
                    v["scene"] = serde_json::json!(s.name);
                    println!(
                        "{}",
                        serde_json::to_string_pretty(&v).expect("serialisable")
                    );
                    return Ok(());
                }
                println!("scene: {}", s.name);
                if !s.description.is_empty() {
                    println!("description: {}", s.description);
                }
                println!("{pf}");
                for w in &pf.warnings {
                    eprintln!("warning: {w}");
                }
                if resolved {
                    println!("--- resolved scene ---\n{}", s.resolved);
                }
                println!("ok");
                return Ok(());
            }
            if json {
                return Err(Error::Usage(
                    "--json reports particle scenes (kind = \"sph\")".into(),
                ));
            }
            println!("scene: {}", s.name);
            if !s.description.is_empty() {
                println!("description: {}", s.description);
            }
            println!("material: {:?}", s.material.viscosity);
            println!(
                "density: {} kg/m^3, bulk modulus: {} Pa",
                s.material.density, s.material.bulk_modulus
            );
            if let Some(f) = &s.fibers {
                println!(
                    "fibers: {} directions, update {:?}",
                    f.population.len(),
                    f.update
                );
            }
            match &s.setup {
                SceneSetup::Element(e) => {
                    let steps: u64 = e.segments.iter().map(|s| s.steps).sum();
                    let time: f64 = e.segments.iter().map(|s| s.duration).sum();
                    println!(
                        "element: {} segments, {steps} increments over {time} s, update {:?}",
                        e.segments.len(),
                        e.update
                    );
                }
                SceneSetup::Sph(_) => unreachable!("particle scenes are reported above"),
            }
            if resolved {
                println!("--- resolved scene ---\n{}", s.resolved);
            }
            println!("ok");
            Ok(())
        }
        Command::Run {
            scene,
            out,
            threads,
            quiet,
            plot,
            restart,
            report,
            no_report,
        } => {
            let s = load(&scene, quiet)?;
            let setup = fibersph::sim::setup::sph_setup(&s)?;
            if plot.is_some()
                && setup.reference != Some(fibersph::scene::schema::ReferenceName::Squeeze)
            {
                return Err(Error::Usage(
                    "--plot draws squeeze scenes (reference.kind = \"squeeze\")".into(),
                ));
            }
            let out = out.unwrap_or_else(|| PathBuf::from("runs").join(sanitize(&s.name)));
            let fill = setup.reference == Some(fibersph::scene::schema::ReferenceName::DiskFill);
            let draw = report || (fill && !no_report);
            let opts = fibersph::sim::RunOptions {
                out: Some(out.clone()),
                threads: threads.unwrap_or(0),
                restart,
                stop: Some(stop_on_signals()?),
            };
            let o = fibersph::sim::run_with(&s, &opts, &Console::new(quiet))?;
            if let Some(path) = plot {
                let col = |name: &str| o.column(name).unwrap_or_default();
                fibersph::analysis::squeeze_chart(&s, &col("gap"), &col("d1"), &col("d2"), &path)?;
                if !quiet {
                    println!("wrote {}", path.display());
                }
            }
            if draw {
                // The run's results are written whatever happens to its pictures: say so, and
                // how to draw them again, before the report's error ends the process.
                let files = output::report::report(&out).inspect_err(|_| {
                    eprintln!(
                        "note: the run finished and its results are in {}; its report failed \
                         (below); draw it again with `fibersph report {}`",
                        out.display(),
                        out.display()
                    )
                })?;
                if !quiet {
                    println!(
                        "wrote {} pictures to {}",
                        files.len(),
                        out.join("report").display()
                    );
                }
            }
            Ok(())
        }
        Command::Study {
            study,
            out,
            threads,
            max_points,
            chart_only,
        } => {
            let out = out.unwrap_or_else(|| fibersph::study::default_out(&study));
            if chart_only {
                fibersph::study::redraw(&study, &out, &Console::new(false))?;
                return Ok(());
            }
            fibersph::study::run(
                &study,
                &out,
                threads.unwrap_or(0),
                max_points.unwrap_or(usize::MAX),
                &Console::new(false),
            )?;
            Ok(())
        }
        Command::Report {
            dirs,
            compare,
            out,
            view,
        } => {
            let looks = view
                .iter()
                .map(|v| {
                    output::views::Look::parse(v).map_err(|m| Error::Usage(format!("--view: {m}")))
                })
                .collect::<Result<Vec<_>>>()?;
            if compare && !looks.is_empty() {
                return Err(Error::Usage(
                    "report: --view draws one run's further views; --compare draws bottom views"
                        .into(),
                ));
            }
            let files = if compare {
                let out = out.unwrap_or_else(|| PathBuf::from("runs").join("compare"));
                output::report::compare(&dirs, &out)?
            } else {
                if dirs.len() > 1 || out.is_some() {
                    return Err(Error::Usage(
                        "report: one run folder (several, and --out, go with --compare)".into(),
                    ));
                }
                output::report::report_with(&dirs[0], &looks)?
            };
            for f in &files {
                println!("wrote {}", f.display());
            }
            Ok(())
        }
        Command::Export {
            format: ExportFormat::Vtk { dir, out },
        } => {
            let out = out.unwrap_or_else(|| dir.join("vtk"));
            let files = output::vtk::export(&dir, &out)?;
            println!("wrote {} files to {}", files.len(), out.display());
            Ok(())
        }
        Command::Export {
            format:
                ExportFormat::Points {
                    dir,
                    at,
                    snapshot,
                    out,
                },
        } => {
            let out = out.unwrap_or_else(|| dir.join("export").join("points.csv"));
            let (n, inside) = output::export::points(&dir, snapshot, &at, &out)?;
            println!(
                "wrote {} ({n} points, {inside} inside the part, {} outside)",
                out.display(),
                n - inside
            );
            Ok(())
        }
        Command::Export {
            format:
                ExportFormat::Grid {
                    dir,
                    spacing,
                    snapshot,
                    out,
                },
        } => {
            let out = out.unwrap_or_else(|| dir.join("export").join("grid.vti"));
            let (n, inside) = output::export::grid(&dir, snapshot, spacing, &out)?;
            println!(
                "wrote {} ({} x {} x {} points, {inside} inside the part)",
                out.display(),
                n[0],
                n[1],
                n[2]
            );
            Ok(())
        }
        Command::Bench {
            particles,
            steps,
            model,
            fibers,
            kernel,
            h_factor,
            threads,
            json,
            integrator,
            dt,
        } => {
            if !(dt > 0.0 && dt <= 1.0) {
                return Err(Error::range("--dt", dt, "0 < dt <= 1 s"));
            }
            if !(0.8..=3.0).contains(&h_factor) {
                return Err(Error::range("--h-factor", h_factor, "0.8 <= h_factor <= 3"));
            }
            if !(512..=50_000_000).contains(&particles) {
                return Err(Error::range(
                    "--particles",
                    particles as f64,
                    "512 <= particles <= 5e7",
                ));
            }
            if steps == 0 {
                return Err(Error::range("--steps", 0.0, "steps >= 1"));
            }
            let opts = fibersph::sim::bench::BenchOptions {
                particles,
                steps,
                anisotropic: matches!(model, BenchModel::Anisotropic),
                fibers,
                kernel: match kernel {
                    BenchKernel::WendlandC2 => fibersph::sph::kernel::KernelName::WendlandC2,
                    BenchKernel::CubicSpline => fibersph::sph::kernel::KernelName::CubicSpline,
                },
                h_factor,
                threads: threads.unwrap_or(0),
                integrator: match integrator {
                    BenchIntegrator::Explicit => fibersph::config::Integrator::Explicit,
                    BenchIntegrator::Implicit => fibersph::config::Integrator::Implicit(
                        fibersph::config::ImplicitSettings::DEFAULT,
                    ),
                },
                dt,
            };
            let r = fibersph::sim::bench::run(&opts)?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&r).expect("serialisable")
                );
            } else {
                println!("particles: {}, {} steps, model {} ({} fibers), kernel {} h_factor {}, threads {}", r.particles, r.steps, r.model, r.fibers_per_particle, r.kernel, r.h_factor, r.threads);
                println!(
                    "neighbours per particle: {:.1}, pair passes per step: {}",
                    r.neighbors_per_particle, r.pair_passes_per_step
                );
                println!("particle-steps/s: {:.4e}, pair interactions/s: {:.4e}, ns per particle-step: {:.1}", r.particle_steps_per_second, r.pair_interactions_per_second, r.ns_per_particle_step);
                let s = &r.stage_ns_per_particle_step;
                println!("stage ns per particle-step: neighbours {:.1}, gradient {:.1}, material {:.1}, forces {:.1}, integrate {:.1}", s.neighbors, s.gradient, s.material, s.forces, s.integrate);
                println!(
                    "integrator {}, dt {:.4e} s, explicit force pass: {:.4e} pairs/s",
                    r.integrator, r.dt, r.force_pass_pairs_per_second
                );
                if let (Some(it), Some(apps), Some(rate), Some(ratio)) = (
                    r.cg_iterations_per_step,
                    r.operator_applications_per_step,
                    r.operator_pairs_per_second,
                    r.operator_to_force_pass,
                ) {
                    println!("CG iterations per step: {it:.1}, operator applications per step: {apps:.1}, operator: {rate:.4e} pairs/s ({ratio:.3} of the force pass's rate)");
                }
            }
            Ok(())
        }
        Command::Element {
            scene,
            out,
            plot,
            quiet,
        } => {
            let s = load(&scene, quiet)?;
            if !matches!(s.setup, SceneSetup::Element(_)) {
                return Err(Error::Usage(format!(
                    "`{}` is not an element scene (kind = \"element\")",
                    s.name
                )));
            }
            let run = element::run(&s)?;
            if let Some(path) = &out {
                output::element_csv::write(path, &run)?;
            }
            if let Some(path) = &plot {
                output::plot::element(path, &run, &format!("fibersph element: {}", s.name))?;
            }
            if !quiet {
                let last = run
                    .rows
                    .last()
                    .expect("a validated scene has at least one increment");
                println!(
                    "{}: {} increments to t = {} s; final tau12 = {:.6e} Pa, pressure = {:.6e} Pa, J = {:.12}",
                    s.name, last.step, last.t, last.tau.xy, last.pressure, last.j
                );
                if let Some(p) = &out {
                    println!("wrote {}", p.display());
                }
                if let Some(p) = &plot {
                    println!("wrote {}", p.display());
                }
            }
            Ok(())
        }
    }
}

/// A folder name from a scene name or path.
fn sanitize(name: &str) -> String {
    let stem = std::path::Path::new(name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    stem.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// SIGINT and SIGTERM ask the run to stop (it writes a snapshot to restart from, its history
/// and summary, and exits with 128 + the signal); a second one ends the process at once, with
/// the same status.
fn stop_on_signals() -> Result<std::sync::Arc<std::sync::atomic::AtomicUsize>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize};
    use std::sync::Arc;
    let stop = Arc::new(AtomicUsize::new(0));
    #[cfg(unix)]
    {
        use signal_hook::{consts, flag};
        let armed = Arc::new(AtomicBool::new(false));
        for sig in [consts::SIGINT, consts::SIGTERM] {
            let registered = flag::register_conditional_shutdown(sig, 128 + sig, armed.clone())
                .and_then(|_| flag::register(sig, armed.clone()))
                .and_then(|_| flag::register_usize(sig, stop.clone(), sig as usize));
            registered.map_err(|e| Error::Usage(format!("cannot handle signal {sig}: {e}")))?;
        }
    }
    #[cfg(not(unix))]
    let _ = AtomicBool::new(false);
    Ok(stop)
}

/// The binary's reporter: the pre-flight report and the end of a run on stdout (unless quiet),
/// warnings on stderr, and progress as a bar on a terminal or a line every 5 s in a log.
struct Console {
    quiet: bool,
    /// The progress bar (on a terminal) and when progress was last shown.
    bar: std::sync::Mutex<(Option<indicatif::ProgressBar>, std::time::Instant)>,
}

impl Console {
    fn new(quiet: bool) -> Console {
        let bar = (!quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())).then(|| {
            let b = indicatif::ProgressBar::new(10_000);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30.cyan/blue} {percent:>3}% [{elapsed_precise}, ETA {eta_precise}] {msg}",
                )
                .expect("a valid template"),
            );
            b
        });
        Console {
            quiet,
            bar: std::sync::Mutex::new((bar, std::time::Instant::now())),
        }
    }
}

impl fibersph::sim::Reporter for Console {
    fn report(&self, event: fibersph::sim::Event<'_>) {
        use fibersph::sim::Event;
        let mut guard = self.bar.lock().unwrap_or_else(|e| e.into_inner());
        let (bar, last) = &mut *guard;
        match event {
            Event::Preflight(pf) if !self.quiet => println!("{pf}"),
            Event::Restart { path, time, step } if !self.quiet => println!(
                "restarting from {} (t = {time:e} s, step {step})",
                path.display()
            ),
            Event::Warning(w) => match bar {
                Some(b) => b.suspend(|| eprintln!("warning: {w}")),
                None => eprintln!("warning: {w}"),
            },
            Event::Progress(p) => match bar {
                Some(b) if last.elapsed().as_secs_f64() > 0.2 => {
                    *last = std::time::Instant::now();
                    b.set_position((p.time / p.end * 1e4) as u64);
                    b.set_message(format!(
                        "t = {:.4e} s, step {}, dt = {:.3e} s ({})",
                        p.time, p.step, p.dt, p.binding
                    ));
                }
                Some(_) => {}
                None if !self.quiet && last.elapsed().as_secs_f64() > 5.0 => {
                    // Not a terminal (a log file): one line every 5 s.
                    *last = std::time::Instant::now();
                    let frac = p.time / p.end;
                    eprintln!(
                        "t = {:.4e} s ({:.1}%), step {}, dt = {:.3e} s ({}), elapsed {:.0} s, ETA {:.0} s",
                        p.time,
                        100.0 * frac,
                        p.step,
                        p.dt,
                        p.binding,
                        p.elapsed,
                        p.elapsed * (1.0 - frac) / frac.max(1e-12)
                    );
                }
                None => {}
            },
            Event::Stopped => {
                if let Some(b) = bar.take() {
                    b.finish_and_clear();
                }
            }
            Event::Finished {
                scene,
                steps,
                time,
                wall,
                particle_steps_per_second,
                volume_error_max,
                out,
            } if !self.quiet => {
                println!(
                    "{scene}: {steps} steps to t = {time:e} s in {wall:.2} s ({particle_steps_per_second:.3e} particle-steps/s), volume error max {volume_error_max:.2e}"
                );
                if let Some(dir) = out {
                    println!("wrote {}/history.csv and summary.json", dir.display());
                }
            }
            Event::Line(l) if !self.quiet => println!("{l}"),
            _ => {}
        }
    }
}
