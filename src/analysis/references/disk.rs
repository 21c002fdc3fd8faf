//! The center-gated disk fill (DESIGN §4): the flow front against volume conservation
//! R = √(r_g² + V_in/(πb)), the front's eccentricity, and the gate pressure against Hele-Shaw.

use super::{to_map, Columns, Reference};
use crate::analysis::lubrication::hele_shaw_gate_pressure;
use crate::scene::Scene;
use crate::sph::solver::Solver;
use glam::DVec3;
use serde_json::{Map, Value};
use std::f64::consts::PI;

/// The angular sectors of the mean front radius. The front is an extreme: the outermost
/// particle centre, which moves by up to dx from one particle arrangement to the next (dx/R =
/// 6% at 63% fill of the built-in disk). Measured on the isotropic disk at 4 across over ten
/// runs that differ only by a step 1–5% shorter, a 0.1% jitter or the shift clamp, the mean of
/// the two axes' fronts (each the largest |x| over both halves of a 3 dx band) reads +1.3% to
/// +5.3% at 63% fill; the sectors' mean, which takes the extreme of every particle column
/// around the front, +4.2% to +5.1%. (The lattice is symmetric about the gate's axis, so the
/// 16 sectors are not 16 independent samples; the spread is the measured one.)
pub const FRONT_SECTORS: usize = 16;

/// A center-gated disk fill (DESIGN §4): the cavity of the disk-cavity wall.
pub struct DiskFill {
    pub radius: f64,
    pub gap: f64,
    pub gate: f64,
    pub floor: DVec3,
    pub dx: f64,
    /// The inertia per volume the run integrates, Sρ, kg/m³.
    pub rho_inertia: f64,
    /// The smallest shear viscosity (μ, or min(η12, B) for fibers), Pa·s.
    pub mu_min: f64,
}

impl DiskFill {
    pub fn of(scene: &Scene, solver: &Solver) -> DiskFill {
        let (radius, gap, gate, floor) = solver
            .boundary
            .walls
            .iter()
            .find_map(|w| w.disk_cavity())
            .unwrap_or((1.0, 1.0, 0.5, DVec3::ZERO));
        DiskFill {
            radius,
            gap,
            gate,
            floor,
            dx: solver.config.dx,
            rho_inertia: scene.material.density * solver.config.mass_scaling,
            mu_min: match scene.material.viscosity {
                crate::material::Viscosity::Newtonian(n) => n.viscosity,
                crate::material::Viscosity::Anisotropic(a) => a.eta12.min(a.b()),
            },
        }
    }

    /// (fill fraction, front radius along x1, along x2, mean front radius, volume-conservation
    /// radius) now. The fill fraction is the particle volume below the lid outside the gate
    /// radius over the cavity volume π(R² − r_g²)b; a front radius along x1 (x2) is the largest
    /// |x1| (|x2|) of cavity particles within 1.5 dx of the x1 (x2) axis; the mean front radius
    /// is the mean over `FRONT_SECTORS` equal angular sectors of each sector's largest radius
    /// (r_g for a sector no particle has reached);
    /// the volume-conservation radius is √(r_g² + V_in/(πb)) with V_in that particle volume.
    pub fn sample_front(&self, solver: &Solver) -> (f64, f64, f64, f64, f64) {
        let p = &solver.state.particles;
        let (mut vol, mut r1, mut r2) = (0.0, self.gate, self.gate);
        let mut sectors = [self.gate; FRONT_SECTORS];
        let band = 1.5 * self.dx;
        for i in 0..p.len() {
            let d = p.x[i] - self.floor;
            let r = (d.x * d.x + d.y * d.y).sqrt();
            if d.z < self.gap && r > self.gate {
                vol += p.m[i] / p.rho[i];
                if d.y.abs() < band {
                    r1 = r1.max(d.x.abs());
                }
                if d.x.abs() < band {
                    r2 = r2.max(d.y.abs());
                }
                let a = d.y.atan2(d.x) + PI;
                let k = ((a / (2.0 * PI) * FRONT_SECTORS as f64) as usize).min(FRONT_SECTORS - 1);
                sectors[k] = sectors[k].max(r);
            }
        }
        let mean = sectors.iter().sum::<f64>() / FRONT_SECTORS as f64;
        let cavity = PI * (self.radius * self.radius - self.gate * self.gate) * self.gap;
        let expected = (self.gate * self.gate + vol / (PI * self.gap)).sqrt();
        (vol / cavity, r1, r2, mean, expected)
    }

    /// (gate pressure, its Hele-Shaw value) now, Pa. The gate pressure is the mean penalty
    /// pressure of the cavity particles (below the lid) in the ring r_g − dx < r ≤ r_g. Its
    /// Hele-Shaw value for a Newtonian fluid between stick walls is
    /// p(r_g) = 6μQ/(πb³) ln(R/r_g) (DESIGN §4, with p = 0 at the front), with the plunger's
    /// rate Q = |v_p| π r_g² and R the volume-conservation radius `front`; NaN for an
    /// anisotropic material.
    pub fn gate_pressure(&self, solver: &Solver, front: f64) -> (f64, f64) {
        let p = &solver.state.particles;
        let (mut sum, mut n) = (0.0, 0usize);
        for i in 0..p.len() {
            let d = p.x[i] - self.floor;
            let r = (d.x * d.x + d.y * d.y).sqrt();
            if d.z < self.gap && r <= self.gate && r > self.gate - self.dx {
                sum += p.p[i];
                n += 1;
            }
        }
        let got = if n > 0 { sum / n as f64 } else { f64::NAN };
        let expected = match solver.material.viscosity {
            crate::material::Viscosity::Newtonian(nw) => {
                let speed = solver
                    .boundary
                    .walls
                    .iter()
                    .map(|w| w.velocity(solver.state.time).length())
                    .fold(0.0, f64::max);
                let q = speed * PI * self.gate * self.gate;
                hele_shaw_gate_pressure(nw.viscosity, q, self.gap, self.gate, front)
            }
            crate::material::Viscosity::Anisotropic(_) => f64::NAN,
        };
        (got, expected)
    }
}

/// Linear interpolation of y at the first crossing of x = x0 in a series (NaN if never).
fn at_crossing(x: &[f64], y: &[f64], x0: f64) -> f64 {
    for k in 1..x.len() {
        if x[k - 1] < x0 && x[k] >= x0 {
            let s = (x0 - x[k - 1]) / (x[k] - x[k - 1]);
            return y[k - 1] + s * (y[k] - y[k - 1]);
        }
    }
    f64::NAN
}

#[derive(serde::Serialize)]
struct DiskMetrics {
    fill_fraction: Option<f64>,
    /// Front radius along x1 at the end, m.
    front_r1: Option<f64>,
    /// Front radius along x2 at the end, m.
    front_r2: Option<f64>,
    /// The mean front radius over the sectors at the end, m.
    front_mean: Option<f64>,
    /// The volume-conservation radius at the end, m.
    front_radius_expected: Option<f64>,
    /// r2/r1 at 17% and 63% fill.
    eccentricity_17: f64,
    eccentricity_63: f64,
    /// The mean front radius over the sectors against volume conservation at 63% fill.
    front_radius_error_63: f64,
    /// The mean of the two axes' front radii against volume conservation at 63% fill.
    front_axes_error_63: f64,
    /// Pa.
    gate_pressure_63: f64,
    gate_pressure_expected_63: f64,
    gate_pressure_error_63: f64,
    /// Sρ |v|max b / μ_min over the run.
    reynolds: f64,
}

impl Reference for DiskFill {
    fn columns(&self) -> &'static [&'static str] {
        &[
            "fill_fraction",
            "front_r1",
            "front_r2",
            "front_mean",
            "front_radius_expected",
            "gate_pressure",
            "gate_pressure_expected",
        ]
    }

    fn sample(&self, solver: &Solver, out: &mut Vec<f64>) {
        let (fill, r1, r2, mean, re) = self.sample_front(solver);
        let (pg, pge) = self.gate_pressure(solver, re);
        out.extend([fill, r1, r2, mean, re, pg, pge]);
    }

    fn metrics(&self, _: &Solver, c: &Columns<'_>) -> Map<String, Value> {
        let [fill, r1, r2, mean, re, pg, pge] = c.own else {
            return Map::new();
        };
        let ecc: Vec<f64> = r1.iter().zip(r2).map(|(a, b)| b / a).collect();
        let axes_err: Vec<f64> = r1
            .iter()
            .zip(r2)
            .zip(re)
            .map(|((a, b), e)| 0.5 * (a + b) / e - 1.0)
            .collect();
        let err: Vec<f64> = mean.iter().zip(re).map(|(a, b)| a / b - 1.0).collect();
        let perr: Vec<f64> = pg.iter().zip(pge).map(|(a, b)| a / b - 1.0).collect();
        let vmax_run = c.max_speed.iter().copied().fold(0.0, f64::max);
        to_map(DiskMetrics {
            fill_fraction: fill.last().copied(),
            front_r1: r1.last().copied(),
            front_r2: r2.last().copied(),
            front_mean: mean.last().copied(),
            front_radius_expected: re.last().copied(),
            eccentricity_17: at_crossing(fill, &ecc, 0.17),
            eccentricity_63: at_crossing(fill, &ecc, 0.63),
            front_radius_error_63: at_crossing(fill, &err, 0.63),
            front_axes_error_63: at_crossing(fill, &axes_err, 0.63),
            gate_pressure_63: at_crossing(fill, pg, 0.63),
            gate_pressure_expected_63: at_crossing(fill, pge, 0.63),
            gate_pressure_error_63: at_crossing(fill, &perr, 0.63),
            // With the scaled inertia the run integrates.
            reynolds: self.rho_inertia * vmax_run * self.gap / self.mu_min,
        })
    }
}
