//! The particle-throughput benchmark of `fibersph bench`: a periodic box with a shear wave
//! (so that every stage does real work), timed per stage.

use crate::error::Result;
use crate::material::{Anisotropic, FiberPopulation, FiberUpdate, Material, Newtonian, Viscosity};
use crate::scene::{Fill, Initial};
use crate::sph::config::{ShiftVolume, ShiftingRate, SolverConfig};
use crate::sph::domain::Domain;
use crate::sph::kernel::KernelName;
use crate::sph::particles::Particles;
use crate::sph::solver::Solver;
use glam::DVec3;
use rand::{Rng, SeedableRng};
use serde::Serialize;

/// Benchmark parameters.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub particles: usize,
    pub steps: u64,
    pub anisotropic: bool,
    pub fibers: usize,
    pub kernel: KernelName,
    pub h_factor: f64,
    pub threads: usize,
    /// The time integration: explicit (the step from its limits) or implicit (the fixed step
    /// `dt`).
    pub integrator: crate::config::Integrator,
    /// The implicit step, s.
    pub dt: f64,
}

/// The implicit benchmark's default step, s: about 30 times the box's explicit viscous limit
/// (2.9e-6 s at η11 = 1000 Pa·s), so that CG does the work of a real implicit step.
pub const IMPLICIT_DT: f64 = 1e-4;

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            particles: 50_000,
            steps: 20,
            anisotropic: true,
            fibers: 8,
            kernel: KernelName::WendlandC2,
            h_factor: 1.3,
            threads: 0,
            integrator: crate::config::Integrator::Explicit,
            dt: IMPLICIT_DT,
        }
    }
}

/// Per-stage cost, ns per particle-step.
#[derive(Debug, Clone, Serialize)]
pub struct StageNs {
    pub neighbors: f64,
    pub gradient: f64,
    pub material: f64,
    pub forces: f64,
    pub integrate: f64,
}

/// What `fibersph bench` reports.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub particles: usize,
    pub steps: u64,
    pub model: &'static str,
    pub fibers_per_particle: usize,
    pub kernel: &'static str,
    pub h_factor: f64,
    pub threads: usize,
    pub neighbors_per_particle: f64,
    pub pair_passes_per_step: u32,
    pub wall_seconds: f64,
    pub particle_steps_per_second: f64,
    pub pair_interactions_per_second: f64,
    pub ns_per_particle_step: f64,
    pub stage_ns_per_particle_step: StageNs,
    pub neighbor_rebuilds: u64,
    /// `"explicit"` or `"implicit"`.
    pub integrator: &'static str,
    /// The mean step, s.
    pub dt: f64,
    /// The explicit force pass's rate: ordered pairs within the support per second of its
    /// pass (for the implicit benchmark, measured on the same box with explicit steps).
    pub force_pass_pairs_per_second: f64,
    /// Implicit only: CG iterations per step (the accepted solve's).
    pub cg_iterations_per_step: Option<f64>,
    /// Implicit only: operator applications per step (CG's iterations and its initial
    /// residual, over every solve of the step, retried ones included).
    pub operator_applications_per_step: Option<f64>,
    /// Implicit only: ordered pairs within the support times operator applications, per
    /// second of the applications.
    pub operator_pairs_per_second: Option<f64>,
    /// Implicit only: `operator_pairs_per_second` over `force_pass_pairs_per_second`.
    pub operator_to_force_pass: Option<f64>,
}

/// A periodic cube of about `n` particles (side rounded) with a shear wave, ready to step.
pub fn solver(opts: &BenchOptions) -> Solver {
    let side = (opts.particles as f64).cbrt().round().max(8.0) as usize;
    let dx = 1e-3;
    let l = side as f64 * dx;
    let domain = Domain {
        min: DVec3::ZERO,
        max: DVec3::splat(l),
        periodic: [true; 3],
    };
    let fill = Fill::Box {
        min: domain.min,
        max: domain.max,
    };
    let x = crate::scene::lattice::lattice(&fill, &domain, dx);
    let n = x.len();
    let rho0 = 1500.0;
    let (viscosity, np) = if opts.anisotropic {
        (
            Viscosity::Anisotropic(
                Anisotropic::new(1000.0, 30.0, 10.0).expect("valid viscosities"),
            ),
            opts.fibers.max(1),
        )
    } else {
        (
            Viscosity::Newtonian(Newtonian::new(100.0).expect("valid viscosity")),
            0,
        )
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut dirs = Vec::with_capacity(n * np);
    let mut w = Vec::with_capacity(n * np);
    for _ in 0..n {
        let mut d = Vec::with_capacity(np);
        for _ in 0..np {
            let t: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            d.push(DVec3::new(
                t.cos(),
                t.sin(),
                0.1 * rng.random_range(-1.0..1.0),
            ));
        }
        let pop = FiberPopulation::new(d, vec![1.0; np]);
        dirs.extend_from_slice(&pop.directions);
        w.extend_from_slice(&pop.weights);
    }
    let init = Initial::ShearWave { amplitude: 1e-3 };
    let v = x
        .iter()
        .map(|p| crate::scene::lattice::initial_velocity(&init, &domain, DVec3::ZERO, *p))
        .collect();
    let particles = Particles::new(x, v, rho0 * dx * dx * dx, rho0, vec![rho0; n], np, dirs, w);
    let material = Material {
        viscosity,
        density: rho0,
        bulk_modulus: 1e6,
    };
    let config = SolverConfig {
        kernel: opts.kernel,
        dx,
        h: opts.h_factor * dx,
        skin: 0.25 * opts.h_factor * dx,
        reorder_every: 20,
        density_diffusion: 0.0,
        artificial_viscosity: 0.0,
        hourglass: crate::scene::DEFAULT_HOURGLASS,
        shifting: 0.0,
        shifting_rate: ShiftingRate::Strain,
        volume_shifting: 0.0,
        shift_volume: ShiftVolume::Keep,
        gravity: DVec3::ZERO,
        mass_scaling: 1.0,
        safety: 1.0,
        fixed_dt: match opts.integrator {
            crate::config::Integrator::Explicit => None,
            crate::config::Integrator::Implicit(_) => Some(opts.dt),
        },
        fiber_update: FiberUpdate::Affine,
        integrator: opts.integrator,
    };
    Solver::new(particles, domain, material, config)
}

/// What one timed run of the box did.
struct Timed {
    solver: Solver,
    wall: f64,
    rebuilds: u64,
    time: f64,
    iterations: usize,
    applications: usize,
    apply_seconds: f64,
}

/// The named error of a failed implicit solve (the benchmark's box at its step).
fn failed(s: &Solver) -> Result<()> {
    match &s.failure {
        Some(f) => Err(crate::Error::SolveFailed {
            step: s.state.step,
            time: s.state.time,
            message: format!("{f} (fibersph bench: try a smaller --dt)"),
        }),
        None => Ok(()),
    }
}

/// Builds the box, takes one warm-up step outside the timing (first-touch of every array),
/// then times `opts.steps` steps.
fn timed(opts: &BenchOptions) -> Result<Timed> {
    let mut s = solver(opts);
    s.advance(f64::INFINITY);
    failed(&s)?;
    s.stage = Default::default();
    let rebuilds = s.state.rebuilds;
    let time = s.state.time;
    let (mut iterations, mut applications, mut apply_seconds) = (0, 0, 0.0);
    let t0 = std::time::Instant::now();
    for _ in 0..opts.steps {
        s.advance(f64::INFINITY);
        failed(&s)?;
        let st = s.implicit_stats;
        iterations += st.iterations;
        applications += st.applications;
        apply_seconds += st.apply_seconds;
    }
    Ok(Timed {
        wall: t0.elapsed().as_secs_f64(),
        rebuilds: s.state.rebuilds - rebuilds,
        time: s.state.time - time,
        iterations,
        applications,
        apply_seconds,
        solver: s,
    })
}

/// Runs the benchmark.
pub fn run(opts: &BenchOptions) -> Result<BenchReport> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| crate::Error::Usage(format!("{} worker threads: {e}", opts.threads)))?;
    pool.install(|| {
        let run = timed(opts)?;
        let implicit = matches!(opts.integrator, crate::config::Integrator::Implicit(_));
        let s = &run.solver;
        let wall = run.wall;
        let n = s.state.particles.len();
        let steps = opts.steps as f64;
        let ps = n as f64 * steps;
        let nb = s.neighbors_in_support();
        let pairs = n as f64 * nb;
        let passes = 2;
        let st = s.stage;
        let ns = |x: f64| x * 1e9 / ps;
        // The explicit force pass's pair rate, on this run or on explicit steps of the box.
        let force_seconds = if implicit {
            let explicit = BenchOptions {
                integrator: crate::config::Integrator::Explicit,
                ..opts.clone()
            };
            timed(&explicit)?.solver.stage.forces
        } else {
            st.forces
        };
        let force_rate = pairs * steps / force_seconds;
        let operator_rate = (implicit && run.apply_seconds > 0.0)
            .then(|| pairs * run.applications as f64 / run.apply_seconds);
        Ok(BenchReport {
            particles: n,
            steps: opts.steps,
            model: if opts.anisotropic {
                "anisotropic"
            } else {
                "newtonian"
            },
            fibers_per_particle: s.state.particles.np,
            kernel: opts.kernel.as_str(),
            h_factor: opts.h_factor,
            threads: rayon::current_num_threads(),
            neighbors_per_particle: nb,
            pair_passes_per_step: passes,
            wall_seconds: wall,
            particle_steps_per_second: ps / wall,
            pair_interactions_per_second: ps * nb * passes as f64 / wall,
            ns_per_particle_step: wall * 1e9 / ps,
            stage_ns_per_particle_step: StageNs {
                neighbors: ns(st.neighbors),
                gradient: ns(st.gradient),
                material: ns(st.material),
                forces: ns(st.forces),
                integrate: ns(st.integrate),
            },
            neighbor_rebuilds: run.rebuilds,
            integrator: if implicit { "implicit" } else { "explicit" },
            dt: run.time / steps,
            force_pass_pairs_per_second: force_rate,
            cg_iterations_per_step: implicit.then(|| run.iterations as f64 / steps),
            operator_applications_per_step: implicit.then(|| run.applications as f64 / steps),
            operator_pairs_per_second: operator_rate,
            operator_to_force_pass: operator_rate.map(|r| r / force_rate),
        })
    })
}
