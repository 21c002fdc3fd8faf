//! Scene metrics: what each verification scene measures, sampled into the history and reduced
//! to `metrics` in summary.json.

use crate::material::Sym3;
use crate::scene::{Initial, Scene, SphSetup};
use crate::sph::solver::{det_sum, Solver};
use glam::DVec3;
use serde_json::{json, Map, Value};
use std::f64::consts::PI;

/// Extra history columns of a scene.
pub fn columns(setup: &SphSetup) -> Vec<&'static str> {
    match setup.initial {
        Initial::ShearWave { .. } => vec!["amplitude"],
        _ => vec![],
    }
}

/// The values of [`columns`] now.
pub fn sample(setup: &SphSetup, solver: &Solver) -> Vec<f64> {
    match setup.initial {
        Initial::ShearWave { .. } => vec![shear_wave_amplitude(solver)],
        _ => vec![],
    }
}

/// Wavenumber of the shear wave, 1/m (one wavelength across the periodic z length).
pub fn shear_wave_k(solver: &Solver) -> f64 {
    2.0 * PI / solver.domain.size().z
}

/// Amplitude of the sin(kz) mode of v1: A = 2 Σ m v1 sin(k z) / Σ m, m/s.
pub fn shear_wave_amplitude(solver: &Solver) -> f64 {
    let p = &solver.particles;
    let k = shear_wave_k(solver);
    let z0 = solver.domain.min.z;
    let num = det_sum(p.len(), |i| p.m[i] * p.v[i].x * (k * (p.x[i].z - z0)).sin());
    let den = det_sum(p.len(), |i| p.m[i]);
    2.0 * num / den
}

/// The effective shear stiffness η* = τ13/(∂v1/∂x3) of the scene's initial state, Pa·s: μ for a
/// Newtonian fluid; for fibers, the stress of the scene's population under L13 = 1.
pub fn effective_shear_viscosity(scene: &Scene) -> f64 {
    let d = Sym3::new(0.0, 0.0, 0.0, 0.0, 0.5, 0.0);
    let empty = crate::material::Fibers { directions: &[], weights: &[] };
    let f = scene.fibers.as_ref().map_or(empty, |f| f.population.view());
    scene.material.viscosity.stress(f, d).xz
}

/// The symbol ĝ(k) of the corrected SPH gradient for a sine wave along z on a perfect cubic
/// lattice of spacing dx: ĝ = Σ sin(k z_o) z_o f(r_o) / Σ z_o² f(r_o) over the lattice offsets o
/// inside the support (f = (dW/dr)/r). ĝ → k as kh → 0; ĝ < k measures the kernel's smoothing.
pub fn gradient_symbol(kernel: crate::sph::kernel::KernelName, h: f64, dx: f64, k: f64) -> f64 {
    use crate::sph::kernel::{CubicSpline, Kernel, KernelName, WendlandC2};
    let f = |r: f64| match kernel {
        KernelName::WendlandC2 => WendlandC2::f(r, h),
        KernelName::CubicSpline => CubicSpline::f(r, h),
    };
    let n = (2.0 * h / dx).ceil() as i64;
    let (mut num, mut den) = (0.0, 0.0);
    for a in -n..=n {
        for b in -n..=n {
            for c in -n..=n {
                let o = DVec3::new(a as f64, b as f64, c as f64) * dx;
                let r = o.length();
                if r == 0.0 || r >= 2.0 * h {
                    continue;
                }
                num += (k * o.z).sin() * o.z * f(r);
                den += o.z * o.z * f(r);
            }
        }
    }
    num / den
}

/// Least-squares slope of ln y against t over the points with y > 0.
pub fn log_slope(t: &[f64], y: &[f64]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = t.iter().zip(y).filter(|(_, y)| **y > 0.0 && y.is_finite()).map(|(t, y)| (*t, y.ln())).collect();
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
pub struct Series<'a> {
    pub time: &'a [f64],
    pub kinetic_energy: &'a [f64],
    pub momentum: &'a [DVec3],
    /// Σ m|v| at the start, kg·m/s (the scale of momentum round-off).
    pub momentum_scale: f64,
    /// Scene columns by name.
    pub extra: Vec<(&'static str, Vec<f64>)>,
}

/// The `metrics` object of summary.json.
pub fn metrics(scene: &Scene, setup: &SphSetup, solver: &Solver, s: &Series<'_>) -> Map<String, Value> {
    let mut m = Map::new();
    let rho_inertia = scene.material.density * setup.solver.mass_scaling;
    match setup.initial {
        Initial::ShearWave { .. } => {
            let k = shear_wave_k(solver);
            let eta = effective_shear_viscosity(scene);
            let expected = eta * k * k / rho_inertia;
            let amp = &s.extra.iter().find(|(n, _)| *n == "amplitude").expect("shear-wave column").1;
            let rate = log_slope(s.time, amp).map(|r| -r);
            m.insert("wavenumber".into(), json!(k));
            m.insert("effective_viscosity".into(), json!(eta));
            m.insert("decay_rate_expected".into(), json!(expected));
            m.insert("decay_rate".into(), json!(rate));
            m.insert("decay_rate_error".into(), json!(rate.map(|r| r / expected - 1.0)));
            // What the discretisation itself predicts on a perfect lattice: η* ĝ(k)²/(Sρ) (the
            // velocity gradient and the momentum divergence each contribute one ĝ).
            if setup.jitter == 0.0 {
                let g = gradient_symbol(setup.solver.kernel, setup.solver.h, setup.dx, k);
                m.insert("decay_rate_discrete".into(), json!(eta * g * g / rho_inertia));
            }
        }
        Initial::TaylorGreen { .. } => {
            let k = 2.0 * PI / solver.domain.size().x;
            let rate = log_slope(s.time, s.kinetic_energy).map(|r| -r);
            m.insert("wavenumber".into(), json!(k));
            m.insert("energy_decay_rate".into(), json!(rate));
            if let crate::material::Viscosity::Newtonian(n) = scene.material.viscosity {
                let expected = 4.0 * n.viscosity / rho_inertia * k * k;
                m.insert("energy_decay_rate_expected".into(), json!(expected));
                m.insert("energy_decay_rate_error".into(), json!(rate.map(|r| r / expected - 1.0)));
            }
        }
        Initial::Rest | Initial::Uniform(_) => {}
    }
    let c = solver.sound_speed();
    let vmax = solver.particles.v.iter().map(|v| v.length()).fold(0.0, f64::max);
    m.insert("max_speed".into(), json!(vmax));
    m.insert("max_speed_over_sound_speed".into(), json!(vmax / c));
    let p0 = s.momentum.first().copied().unwrap_or(DVec3::ZERO);
    let drift = s.momentum.iter().map(|p| (*p - p0).length()).fold(0.0, f64::max);
    m.insert("momentum_drift".into(), json!(drift));
    m.insert("momentum_scale".into(), json!(s.momentum_scale));
    m
}
