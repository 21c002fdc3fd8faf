//! The `fibersph` command line: a thin layer over the library.

use clap::{Parser, Subcommand};
use fibersph::scene::{self, builtin, Scene, SceneSetup};
use fibersph::{element, output, Error, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "fibersph", version, about = "SPH flow simulation of fiber-filled polymers")]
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
    /// Validate a scene and print what it sets up, without running it.
    Check {
        #[command(flatten)]
        scene: SceneArgs,
        /// Print the resolved scene (after defaults and overrides) as TOML.
        #[arg(long)]
        resolved: bool,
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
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
            let width = builtin::SCENES.iter().map(|s| s.name.len()).max().unwrap_or(0);
            for s in builtin::SCENES {
                println!("{:width$}  {:8} {}", s.name, builtin::kind(s), builtin::description(s));
            }
            Ok(())
        }
        Command::Check { scene, resolved } => {
            let s = load(&scene, false)?;
            println!("scene: {}", s.name);
            if !s.description.is_empty() {
                println!("description: {}", s.description);
            }
            println!("material: {:?}", s.material.viscosity);
            println!("density: {} kg/m^3, bulk modulus: {} Pa", s.material.density, s.material.bulk_modulus);
            if let Some(f) = &s.fibers {
                println!("fibers: {} directions, update {:?}", f.population.len(), f.update);
            }
            match &s.setup {
                SceneSetup::Element(e) => {
                    let steps: u64 = e.segments.iter().map(|s| s.steps).sum();
                    let time: f64 = e.segments.iter().map(|s| s.duration).sum();
                    println!("element: {} segments, {steps} increments over {time} s, update {:?}", e.segments.len(), e.update);
                }
            }
            if resolved {
                println!("--- resolved scene ---\n{}", s.resolved);
            }
            println!("ok");
            Ok(())
        }
        Command::Element { scene, out, plot, quiet } => {
            let s = load(&scene, quiet)?;
            if !matches!(s.setup, SceneSetup::Element(_)) {
                return Err(Error::Usage(format!("`{}` is not an element scene (kind = \"element\")", s.name)));
            }
            let run = element::run(&s)?;
            if let Some(path) = &out {
                output::element_csv::write(path, &run)?;
            }
            if let Some(path) = &plot {
                output::plot::element(path, &run, &format!("fibersph element: {}", s.name))?;
            }
            if !quiet {
                let last = run.rows.last().expect("a validated scene has at least one increment");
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
