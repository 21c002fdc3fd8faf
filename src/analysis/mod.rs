//! Scene metrics: what each verification scene measures, sampled into the history and reduced
//! to `metrics` in summary.json.

pub mod references;

pub use references::Reference;

use crate::material::Sym3;
use crate::scene::Scene;
use crate::sph::solver::Solver;
use glam::DVec3;
use serde_json::{Map, Value};

/// The exact homogeneous lubricated squeeze (DESIGN §4): D = diag(r1, r2, −(r1 + r2)) with
/// τ11 = τ22 at every instant, fibers moved affinely, integrated in s = ln(h0/h) with the
/// midpoint rule. Returns (D1/D1₀, D2/D2₀) at h0/h. The stress is the material module's.
pub fn squeeze_shape(
    law: &crate::material::Viscosity,
    population: &crate::material::FiberPopulation,
    h0_over_h: f64,
) -> (f64, f64) {
    let (d1, d2, _) = squeeze_exact(law, population, h0_over_h);
    (d1, d2)
}

/// [`squeeze_shape`] and the plate stress per unit closing rate at h0/h: with
/// D = (|ḣ|/h) diag(r1, r2, −1), r1 + r2 = 1, and σ11 = σ22 = 0, the plates carry
/// −σ33 = (τ11 − τ33)·(|ḣ|/h), so the lubricated press force is that times the disk's area
/// V/h (Pa·s; 3μ for a Newtonian fluid, the 3μ(|ḣ|/h)πR² of DESIGN §4).
pub fn squeeze_exact(
    law: &crate::material::Viscosity,
    population: &crate::material::FiberPopulation,
    h0_over_h: f64,
) -> (f64, f64, f64) {
    let steps = 4000;
    let ds = h0_over_h.ln() / steps as f64;
    let mut pop = population.clone();
    let (mut l1, mut l2) = (0.0, 0.0);
    let rates = |p: &crate::material::FiberPopulation| -> (f64, f64) {
        // τ11 − τ22 is linear in (r1, r2): α r1 + β r2 = 0 with r1 + r2 = 1.
        let diff = |d: Sym3| {
            let t = law.stress(p.view(), d);
            t.xx - t.yy
        };
        let a = diff(Sym3::new(1.0, 0.0, -1.0, 0.0, 0.0, 0.0));
        let b = diff(Sym3::new(0.0, 1.0, -1.0, 0.0, 0.0, 0.0));
        if (b - a).abs() < 1e-300 {
            (0.5, 0.5)
        } else {
            (b / (b - a), -a / (b - a))
        }
    };
    for _ in 0..steps {
        let (r1, r2) = rates(&pop);
        let mut mid = pop.clone();
        mid.apply_affine(&glam::DMat3::from_diagonal(DVec3::new(
            (r1 * ds / 2.0).exp(),
            (r2 * ds / 2.0).exp(),
            (-ds / 2.0).exp(),
        )));
        let (m1, m2) = rates(&mid);
        l1 += m1 * ds;
        l2 += m2 * ds;
        pop.apply_affine(&glam::DMat3::from_diagonal(DVec3::new(
            (m1 * ds).exp(),
            (m2 * ds).exp(),
            (-ds).exp(),
        )));
    }
    let (r1, r2) = rates(&pop);
    let t = law.stress(pop.view(), Sym3::new(r1, r2, -1.0, 0.0, 0.0, 0.0));
    (l1.exp(), l2.exp(), t.xx - t.zz)
}

/// The effective shear stiffness η* = τ13/(∂v1/∂x3) of the scene's initial state, Pa·s: μ for a
/// Newtonian fluid; for fibers, the stress of the scene's population under L13 = 1.
pub fn effective_shear_viscosity(scene: &Scene) -> f64 {
    let d = Sym3::new(0.0, 0.0, 0.0, 0.0, 0.5, 0.0);
    let empty = crate::material::Fibers {
        directions: &[],
        weights: &[],
    };
    let f = scene.fibers.as_ref().map_or(empty, |f| f.population.view());
    scene.material.viscosity.stress(f, d).xz
}

/// The symbol ĝ(k) of the corrected SPH gradient for a sine wave along z on a perfect cubic
/// lattice of spacing dx: ĝ = Σ sin(k z_o) z_o f(r_o) / Σ z_o² f(r_o) over the lattice offsets o
/// inside the support (f = (dW/dr)/r). ĝ → k as kh → 0; ĝ < k measures the kernel's smoothing.
pub fn gradient_symbol(kernel: crate::sph::kernel::KernelName, h: f64, dx: f64, k: f64) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for_lattice_offsets(kernel, h, dx, |o, f| {
        num += (k * o.z).sin() * o.z * f;
        den += o.z * o.z * f;
    });
    num / den
}

/// Calls `g(offset, f(|offset|))` for every non-zero offset of a cubic lattice of spacing dx
/// inside the kernel support 2h (f = (dW/dr)/r).
fn for_lattice_offsets(
    kernel: crate::sph::kernel::KernelName,
    h: f64,
    dx: f64,
    mut g: impl FnMut(DVec3, f64),
) {
    use crate::sph::kernel::{with_kernel, Kernel};
    let f = |r: f64| with_kernel!(kernel, K => K::f(r, h));
    let n = (2.0 * h / dx).ceil() as i64;
    for a in -n..=n {
        for b in -n..=n {
            for c in -n..=n {
                let o = DVec3::new(a as f64, b as f64, c as f64) * dx;
                let r = o.length();
                if r > 0.0 && r < 2.0 * h {
                    g(o, f(r));
                }
            }
        }
    }
}

/// The decay rate that hourglass control adds to a sine wave along z on a perfect lattice,
/// per unit μ_hg/ρ: −Σ 2|f| V [cos(k o_z) − 1 + ½ ĝ o_z sin(k o_z)] over the lattice offsets
/// (zero at order k², so the term is consistent). `dx³` is the particle volume.
pub fn hourglass_symbol(kernel: crate::sph::kernel::KernelName, h: f64, dx: f64, k: f64) -> f64 {
    let g = gradient_symbol(kernel, h, dx, k);
    let vol = dx * dx * dx;
    let mut sum = 0.0;
    for_lattice_offsets(kernel, h, dx, |o, f| {
        sum += 2.0 * f.abs() * vol * ((k * o.z).cos() - 1.0 + 0.5 * g * o.z * (k * o.z).sin());
    });
    -sum
}

/// Least-squares slope of ln y against t over the points with y > 0.
pub fn log_slope(t: &[f64], y: &[f64]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = t
        .iter()
        .zip(y)
        .filter(|(_, y)| **y > 0.0 && y.is_finite())
        .map(|(t, y)| (*t, y.ln()))
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (st, sy) = pts.iter().fold((0.0, 0.0), |(a, b), (t, y)| (a + t, b + y));
    let (mt, my) = (st / n, sy / n);
    let (mut num, mut den) = (0.0, 0.0);
    for (t, y) in &pts {
        num += (t - mt) * (y - my);
        den += (t - mt) * (t - mt);
    }
    (den > 0.0).then(|| num / den)
}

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
}

impl Arrangement {
    pub fn of(solver: &Solver) -> Arrangement {
        let (dmin, spread, close) = solver.arrangement();
        Arrangement {
            min_pair_distance_over_dx: dmin,
            neighbor_count_spread: spread,
            close_pair_fraction: close,
            fragments: solver.fragments(),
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
