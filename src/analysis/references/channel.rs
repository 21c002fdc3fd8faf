//! Plane channels between plates (DESIGN §4): Couette and Poiseuille start-up flows against
//! their series solutions, and a column at rest under gravity.

use super::{last, to_map, Columns, Reference};
use crate::scene::SphSetup;
use crate::sph::solver::Solver;
use glam::DVec3;
use serde_json::{Map, Value};
use std::f64::consts::PI;

/// A plane channel between y = y0 and y = y0 + height (the fill box), with the series solutions
/// of its start-up flows (DESIGN §4).
pub struct Channel {
    pub y0: f64,
    pub height: f64,
    /// Kinematic viscosity μ/(Sρ), m²/s.
    pub nu: f64,
    /// Speed of the moving wall (Couette), m/s.
    pub u_wall: f64,
    /// Acceleration of the body force on the scaled inertia, g/S (Poiseuille), m/s²: with
    /// ν = μ/(Sρ) the steady profile g/(2ν)·y(H − y) is the unscaled one, ρg/(2μ)·y(H − y).
    pub g: DVec3,
    /// The body force per unit (physical) mass, m/s² (the hydrostatic column's ρg).
    pub gravity: DVec3,
    /// Area of the bottom wall, m².
    pub area: f64,
    pub rho: f64,
}

impl Channel {
    pub fn of(setup: &SphSetup, solver: &Solver) -> Channel {
        // Validation allows the channel references only with a box fill.
        let (min, max) = setup.fill.bounds();
        let mu = match solver.material.viscosity {
            crate::material::Viscosity::Newtonian(n) => n.viscosity,
            crate::material::Viscosity::Anisotropic(a) => a.eta12,
        };
        let rho = solver.material.density;
        let u_wall = solver
            .boundary
            .walls
            .iter()
            .map(|w| w.velocity(0.0).x)
            .fold(0.0, |a: f64, b| if b.abs() > a.abs() { b } else { a });
        Channel {
            y0: min.y,
            height: max.y - min.y,
            nu: mu / (rho * setup.solver.mass_scaling),
            u_wall,
            g: setup.solver.gravity / setup.solver.mass_scaling,
            gravity: setup.solver.gravity,
            area: (max.x - min.x) * (max.z - min.z),
            rho,
        }
    }

    /// Start-up Couette flow, wall at y0 + H moving at U:
    /// u = U η + Σ 2U(−1)ⁿ/(nπ) sin(nπη) exp(−ν(nπ/H)²t), η = (y − y0)/H.
    pub fn couette(&self, y: f64, t: f64) -> f64 {
        let eta = (y - self.y0) / self.height;
        let mut u = self.u_wall * eta;
        for n in 1..2000 {
            let k = n as f64 * PI;
            let decay = (-self.nu * (k / self.height).powi(2) * t).exp();
            if decay < 1e-17 {
                break;
            }
            let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
            u += 2.0 * self.u_wall * sign / k * (k * eta).sin() * decay;
        }
        u
    }

    /// Start-up Poiseuille flow driven by g_x between stick plates:
    /// u = (g/2ν) y'(H − y') − Σ_odd 4gH²/(ν(nπ)³) sin(nπη) exp(−ν(nπ/H)²t).
    pub fn poiseuille(&self, y: f64, t: f64) -> f64 {
        let yy = y - self.y0;
        let h = self.height;
        let g = self.g.x;
        let mut u = g / (2.0 * self.nu) * yy * (h - yy);
        for n in (1..4000).step_by(2) {
            let k = n as f64 * PI;
            let decay = (-self.nu * (k / h).powi(2) * t).exp();
            if decay < 1e-17 {
                break;
            }
            u -= 4.0 * g * h * h / (self.nu * k.powi(3)) * (k * yy / h).sin() * decay;
        }
        u
    }

    /// Steady centre-line velocity gH²/(8ν), m/s.
    pub fn poiseuille_centerline(&self) -> f64 {
        self.g.x * self.height * self.height / (8.0 * self.nu)
    }

    /// Largest |u_x − u_exact| over the particles, relative to the largest exact speed.
    pub fn profile_error(&self, solver: &Solver, exact: impl Fn(f64, f64) -> f64) -> f64 {
        let t = solver.state.time;
        let p = &solver.state.particles;
        let scale = (0..=64)
            .map(|k| exact(self.y0 + self.height * k as f64 / 64.0, t).abs())
            .fold(0.0, f64::max);
        if scale == 0.0 {
            return 0.0;
        }
        (0..p.len())
            .map(|i| (p.v[i].x - exact(p.x[i].y, t)).abs())
            .fold(0.0, f64::max)
            / scale
    }

    /// The centre-line velocity, m/s: the mean u_x of the particles within one spacing of the
    /// centre plane, scaled by the exact profile's centre value over its mean at those heights
    /// (so the layers on both sides of the centre estimate the centre without bias).
    pub fn centerline(&self, solver: &Solver) -> f64 {
        let p = &solver.state.particles;
        let t = solver.state.time;
        let yc = self.y0 + 0.5 * self.height;
        let band = solver.config.dx;
        let (mut s, mut e, mut n) = (0.0, 0.0, 0usize);
        for i in 0..p.len() {
            if (p.x[i].y - yc).abs() < band {
                s += p.v[i].x;
                e += self.poiseuille(p.x[i].y, t);
                n += 1;
            }
        }
        if n == 0 || e == 0.0 {
            f64::NAN
        } else {
            s / e * self.poiseuille(yc, t)
        }
    }

    /// The bottom wall's normal reaction divided by its area, Pa.
    pub fn bottom_pressure(&self, solver: &Solver) -> f64 {
        let forces = solver.wall_forces();
        // The first wall is the bottom in the hydrostatic scene; its reaction pushes along +y.
        forces.first().map_or(f64::NAN, |f| -f.y / self.area)
    }
}

/// Start-up Couette flow: the largest profile error against the series solution.
pub struct Couette(pub Channel);

#[derive(serde::Serialize)]
struct CouetteMetrics {
    /// Largest |u − u_exact| relative to the largest exact speed, at the end.
    profile_error: Option<f64>,
}

impl Reference for Couette {
    fn columns(&self) -> &'static [&'static str] {
        &["profile_error"]
    }

    fn sample(&self, solver: &Solver, out: &mut Vec<f64>) {
        let ch = &self.0;
        out.push(ch.profile_error(solver, |y, t| ch.couette(y, t)));
    }

    fn metrics(&self, _: &Solver, c: &Columns<'_>) -> Map<String, Value> {
        to_map(CouetteMetrics {
            profile_error: last(&c.own[0]),
        })
    }
}

/// Start-up Poiseuille flow: the centre-line velocity against gH²/(8ν) and the profile error.
pub struct Poiseuille(pub Channel);

#[derive(serde::Serialize)]
struct PoiseuilleMetrics {
    /// m/s.
    centerline_velocity: Option<f64>,
    centerline_velocity_expected: f64,
    centerline_velocity_error: Option<f64>,
    profile_error: Option<f64>,
}

impl Reference for Poiseuille {
    fn columns(&self) -> &'static [&'static str] {
        &["centerline_velocity", "profile_error"]
    }

    fn sample(&self, solver: &Solver, out: &mut Vec<f64>) {
        let ch = &self.0;
        out.push(ch.centerline(solver));
        out.push(ch.profile_error(solver, |y, t| ch.poiseuille(y, t)));
    }

    fn metrics(&self, _: &Solver, c: &Columns<'_>) -> Map<String, Value> {
        let expected = self.0.poiseuille_centerline();
        let got = last(&c.own[0]);
        to_map(PoiseuilleMetrics {
            centerline_velocity: got,
            centerline_velocity_expected: expected,
            centerline_velocity_error: got.map(|u| u / expected - 1.0),
            profile_error: last(&c.own[1]),
        })
    }
}

/// A column at rest under gravity: the bottom wall's pressure against ρgH and the spurious
/// speed.
pub struct Hydrostatic(pub Channel);

#[derive(serde::Serialize)]
struct HydrostaticMetrics {
    /// Pa.
    bottom_pressure: Option<f64>,
    bottom_pressure_expected: f64,
    bottom_pressure_error: Option<f64>,
    /// The largest speed over the run against √(gH).
    max_speed_over_sqrt_gh: f64,
}

impl Reference for Hydrostatic {
    fn columns(&self) -> &'static [&'static str] {
        &["bottom_pressure"]
    }

    fn sample(&self, solver: &Solver, out: &mut Vec<f64>) {
        out.push(self.0.bottom_pressure(solver));
    }

    fn metrics(&self, _: &Solver, c: &Columns<'_>) -> Map<String, Value> {
        let ch = &self.0;
        // The column's weight is on its physical mass whatever the mass scaling.
        let g = -ch.gravity.y;
        let expected = ch.rho * g * ch.height;
        let got = last(&c.own[0]);
        let vmax_run = c.max_speed.iter().copied().fold(0.0, f64::max);
        to_map(HydrostaticMetrics {
            bottom_pressure: got,
            bottom_pressure_expected: expected,
            bottom_pressure_error: got.map(|p| p / expected - 1.0),
            max_speed_over_sqrt_gh: vmax_run / (g * ch.height).sqrt(),
        })
    }
}
