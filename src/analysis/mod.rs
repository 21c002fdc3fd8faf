//! Scene metrics: what each verification scene measures, sampled into the history and reduced
//! to `metrics` in summary.json.

pub mod exact;
pub mod lubrication;
pub mod references;

pub use exact::{
    effective_shear_viscosity, gradient_symbol, hourglass_symbol, log_slope, squeeze_exact,
    squeeze_shape,
};
pub use references::Reference;

use crate::scene::Scene;
use crate::sph::solver::Solver;
use glam::DVec3;
use serde_json::{Map, Value};

/// The history columns the metrics read.
pub struct Series {
    /// Simulated time of each row, s.
    pub time: Vec<f64>,
    /// Kinetic energy of each row, J.
    pub kinetic_energy: Vec<f64>,
    /// Largest particle speed of each row, m/s.
    pub max_speed: Vec<f64>,
    /// Linear momentum of each row, kg·m/s.
    pub momentum: Vec<DVec3>,
    /// Σ m|v| at the start, kg·m/s (the scale of momentum round-off).
    pub momentum_scale: f64,
    /// The references' columns, in the order of their [`Reference::columns`].
    pub extra: Vec<Vec<f64>>,
}

/// The particle arrangement at the end of a run ([`Solver::arrangement`],
/// [`Solver::fragments`]).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Arrangement {
    /// The closest pair, × dx.
    pub min_pair_distance_over_dx: f64,
    /// Spread std/mean of the neighbour counts over complete neighbourhoods.
    pub neighbor_count_spread: f64,
    /// Fraction of particles with a neighbour closer than dx/2.
    pub close_pair_fraction: f64,
    /// Pieces the fluid is in.
    pub fragments: usize,
    /// The interior's mean volume sum χ/χ₀ ([`Solver::volume_sum`]): 1 when the particles'
    /// volumes tile the space they fill.
    pub volume_sum: f64,
}

impl Arrangement {
    pub fn of(solver: &Solver) -> Arrangement {
        let (dmin, spread, close) = solver.arrangement();
        Arrangement {
            min_pair_distance_over_dx: dmin,
            neighbor_count_spread: spread,
            close_pair_fraction: close,
            fragments: solver.fragments(),
            volume_sum: solver.volume_sum(),
        }
    }
}

/// The metrics every particle run reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Common {
    /// Particles found outside the mold or inside a tool, over the run.
    pub leaks: u64,
    #[serde(flatten)]
    pub arrangement: Arrangement,
    /// Largest speed at the end, m/s.
    pub max_speed: f64,
    pub max_speed_over_sound_speed: f64,
    /// Largest |Σ m v − (Σ m v)₀| over the history, kg·m/s.
    pub momentum_drift: f64,
    /// Σ m |v| at the start, kg·m/s.
    pub momentum_scale: f64,
    /// Viscous work over the run, J.
    pub viscous_work: f64,
    /// The largest kinetic energy / viscous work after the first tenth of the run.
    pub kinetic_to_viscous: f64,
}

/// The `metrics` object of summary.json: the scene reference's and the common ones.
pub struct Metrics {
    pub reference: Map<String, Value>,
    pub common: Common,
}

impl Metrics {
    /// The object written to summary.json.
    pub fn to_json(&self) -> Value {
        let mut m = self.reference.clone();
        if let Value::Object(c) = serde_json::to_value(&self.common).expect("metrics serialise") {
            m.extend(c);
        }
        Value::Object(m)
    }
}

/// The `metrics` object of summary.json: every reference's (see [`references`]) and the
/// common ones.
pub fn metrics(
    refs: &[Box<dyn Reference>],
    solver: &Solver,
    s: &Series,
    viscous_work: f64,
    kinetic_to_viscous: f64,
) -> Metrics {
    let mut m = Map::new();
    let mut offset = 0;
    for r in refs {
        let n = r.columns().len();
        let c = references::Columns {
            time: &s.time,
            kinetic_energy: &s.kinetic_energy,
            max_speed: &s.max_speed,
            own: &s.extra[offset..offset + n],
        };
        offset += n;
        m.extend(r.metrics(solver, &c));
    }
    let c = solver.sound_speed();
    let vmax = solver.max_speed();
    let p0 = s.momentum.first().copied().unwrap_or(DVec3::ZERO);
    let drift = s
        .momentum
        .iter()
        .map(|p| (*p - p0).length())
        .fold(0.0, f64::max);
    Metrics {
        reference: m,
        common: Common {
            leaks: solver.boundary.leaks,
            arrangement: Arrangement::of(solver),
            max_speed: vmax,
            max_speed_over_sound_speed: vmax / c,
            momentum_drift: drift,
            momentum_scale: s.momentum_scale,
            viscous_work,
            kinetic_to_viscous,
        },
    }
}

/// Draws D1/D2 against h0/h for a squeeze run: the particles, the exact homogeneous solution
/// for the scene's viscosities, and Ericsson's relation (the limit η11 → ∞, taken at
/// η11 = 1e4·η12, where the shape has converged to the limit; DESIGN §4).
/// `gap`, `d1` and `d2` are the run's history columns of those names.
pub fn squeeze_chart(
    scene: &Scene,
    gap: &[f64],
    d1: &[f64],
    d2: &[f64],
    path: &std::path::Path,
) -> crate::Result<()> {
    use crate::output::plot::{xy_chart, Curve};
    use plotters::style::RGBColor;
    let h0 = gap.first().copied().unwrap_or(1.0);
    let sph: Vec<(f64, f64)> = gap
        .iter()
        .zip(d1.iter().zip(d2))
        .map(|(g, (a, b))| (h0 / g, a / b))
        .collect();
    let pop = scene
        .fibers
        .as_ref()
        .map(|f| f.population.clone())
        .unwrap_or_else(|| crate::material::FiberPopulation::single(DVec3::X));
    let end = sph.last().map_or(2.0, |p| p.0);
    let grid: Vec<f64> = (0..=40)
        .map(|k| 1.0 + (end - 1.0) * k as f64 / 40.0)
        .collect();
    let curve = |law: &crate::material::Viscosity| -> Vec<(f64, f64)> {
        grid.iter()
            .map(|&r| {
                let (a, b) = squeeze_shape(law, &pop, r);
                (r, a / b)
            })
            .collect()
    };
    let mut curves = vec![
        Curve {
            label: "fibersph (SPH)".into(),
            color: RGBColor(0, 0, 200),
            points: sph,
            markers: true,
        },
        Curve {
            label: "exact homogeneous solution".into(),
            color: RGBColor(200, 0, 0),
            points: curve(&scene.material.viscosity),
            markers: false,
        },
    ];
    if let crate::material::Viscosity::Anisotropic(a) = scene.material.viscosity {
        if let Ok(stiff) =
            crate::material::Anisotropic::new(1e4 * a.eta12, a.eta22.min(3.9e4 * a.eta12), a.eta12)
        {
            curves.push(Curve {
                label: "Ericsson (η11 → ∞)".into(),
                color: RGBColor(0, 140, 0),
                points: curve(&crate::material::Viscosity::Anisotropic(stiff)),
                markers: false,
            });
        }
    }
    let title = format!("lubricated squeeze: {}", scene.name);
    xy_chart(path, &title, "h0/h", "D1/D2", &curves)
}
