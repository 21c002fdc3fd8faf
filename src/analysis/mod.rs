//! Scene metrics: what each verification scene measures, sampled into the history and reduced
//! to `metrics` in summary.json.

use crate::material::Sym3;
use crate::scene::schema::ReferenceName;
use crate::scene::{Initial, Scene, SphSetup};
use crate::sph::solver::{det_sum, Solver};
use glam::DVec3;
use serde_json::{json, Map, Value};
use std::f64::consts::PI;

/// Extra history columns of a scene.
pub fn columns(setup: &SphSetup) -> Vec<&'static str> {
    let mut c = match setup.initial {
        Initial::ShearWave { .. } => vec!["amplitude"],
        _ => vec![],
    };
    match setup.reference {
        Some(ReferenceName::Couette) => c.push("profile_error"),
        Some(ReferenceName::Poiseuille) => c.extend(["centerline_velocity", "profile_error"]),
        Some(ReferenceName::Hydrostatic) => c.push("bottom_pressure"),
        Some(ReferenceName::Squeeze | ReferenceName::Stefan) => {
            c.extend(["gap", "d1", "d2", "press_force_expected"])
        }
        Some(ReferenceName::DiskFill) => c.extend([
            "fill_fraction",
            "front_r1",
            "front_r2",
            "front_radius_expected",
            "gate_pressure",
            "gate_pressure_expected",
        ]),
        None => {}
    }
    c
}

/// The values of [`columns`] now.
pub fn sample(setup: &SphSetup, solver: &Solver) -> Vec<f64> {
    let mut v = match setup.initial {
        Initial::ShearWave { .. } => vec![shear_wave_amplitude(solver)],
        _ => vec![],
    };
    if let Some(r) = setup.reference {
        let ch = Channel::of(setup, solver);
        match r {
            ReferenceName::Couette => v.push(ch.profile_error(solver, |y, t| ch.couette(y, t))),
            ReferenceName::Poiseuille => {
                v.push(ch.centerline(solver));
                v.push(ch.profile_error(solver, |y, t| ch.poiseuille(y, t)));
            }
            ReferenceName::Hydrostatic => v.push(ch.bottom_pressure(solver)),
            ReferenceName::DiskFill => {
                let d = DiskFill::of(solver);
                let (fill, r1, r2, re) = d.sample(solver);
                let (pg, pge) = d.gate_pressure(solver, re);
                v.extend([fill, r1, r2, re, pg, pge]);
            }
            ReferenceName::Squeeze | ReferenceName::Stefan => {
                let sq = Squeeze::of(setup, solver);
                let (d1, d2) = sq.shape(solver);
                v.extend([
                    sq.gap(solver.time),
                    d1,
                    d2,
                    sq.force_expected(r, solver.time).unwrap_or(f64::NAN),
                ]);
            }
        }
    }
    v
}

/// A center-gated disk fill (DESIGN §4): the cavity of the disk-cavity wall.
pub struct DiskFill {
    pub radius: f64,
    pub gap: f64,
    pub gate: f64,
    pub floor: DVec3,
    pub dx: f64,
}

impl DiskFill {
    pub fn of(solver: &Solver) -> DiskFill {
        let (radius, gap, gate, floor) = solver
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
        }
    }

    /// (fill fraction, front radius along x1, along x2, volume-conservation radius) now.
    /// The fill fraction is the particle volume below the lid outside the gate radius over the
    /// cavity volume π(R² − r_g²)b; a front radius is the largest |x1| (|x2|) of cavity particles
    /// within 1.5 dx of the x1 (x2) axis; the volume-conservation radius is
    /// √(r_g² + V_in/(πb)) with V_in that particle volume.
    pub fn sample(&self, solver: &Solver) -> (f64, f64, f64, f64) {
        let p = &solver.particles;
        let (mut vol, mut r1, mut r2) = (0.0, self.gate, self.gate);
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
            }
        }
        let cavity = PI * (self.radius * self.radius - self.gate * self.gate) * self.gap;
        let expected = (self.gate * self.gate + vol / (PI * self.gap)).sqrt();
        (vol / cavity, r1, r2, expected)
    }

    /// (gate pressure, its Hele-Shaw value) now, Pa. The gate pressure is the mean penalty
    /// pressure of the cavity particles (below the lid) in the ring r_g − dx < r ≤ r_g. Its
    /// Hele-Shaw value for a Newtonian fluid between stick walls is
    /// p(r_g) = 6μQ/(πb³) ln(R/r_g) (DESIGN §4, with p = 0 at the front), with the plunger's
    /// rate Q = |v_p| π r_g² and R the volume-conservation radius `front`; NaN for an
    /// anisotropic material.
    pub fn gate_pressure(&self, solver: &Solver, front: f64) -> (f64, f64) {
        let p = &solver.particles;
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
                    .walls
                    .iter()
                    .map(|w| w.velocity(solver.time).length())
                    .fold(0.0, f64::max);
                let q = speed * PI * self.gate * self.gate;
                6.0 * nw.viscosity * q / (PI * self.gap.powi(3)) * (front / self.gate).ln()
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

/// A disk squeezed between plates closing along z (DESIGN §4).
pub struct Squeeze {
    /// Initial gap (the fill height, twice it with a mid-plane symmetry wall), m.
    pub h0: f64,
    /// Initial radius, m.
    pub r0: f64,
    /// Closing speed |ḣ|, m/s.
    pub speed: f64,
    /// Initial spreads √⟨(x − x̄)²⟩ and √⟨(y − ȳ)²⟩ of the lattice, m.
    pub spread0: (f64, f64),
    /// Newtonian viscosity, if the material is Newtonian, Pa·s.
    pub mu: Option<f64>,
    /// The part of the plates the scene models: 1, or ½ per symmetry plane containing the
    /// closing axis.
    pub share: f64,
}

fn spreads(x: &[DVec3], m: Option<&[f64]>) -> (f64, f64) {
    let w = |i: usize| m.map_or(1.0, |m| m[i]);
    let total: f64 = (0..x.len()).map(w).sum();
    let mean = (0..x.len()).fold(DVec3::ZERO, |a, i| a + x[i] * w(i)) / total;
    let (mut sx, mut sy) = (0.0, 0.0);
    for (i, xi) in x.iter().enumerate() {
        let d = *xi - mean;
        sx += w(i) * d.x * d.x;
        sy += w(i) * d.y * d.y;
    }
    ((sx / total).sqrt(), (sy / total).sqrt())
}

impl Squeeze {
    pub fn of(setup: &SphSetup, solver: &Solver) -> Squeeze {
        let (h0, r0) = match setup.fill {
            crate::scene::Fill::Cylinder { radius, height, .. } => (height, radius),
            crate::scene::Fill::Box { min, max } => (max.z - min.z, 0.5 * (max.x - min.x)),
        };
        let plate_speed = solver
            .walls
            .iter()
            .map(|w| w.velocity(0.0).z.abs())
            .fold(0.0, f64::max);
        // A symmetry plane normal to z is the mid-plane: the fill is half the gap, and the
        // mirrored plate closes at the same speed.
        let (lo, hi) = setup.fill.bounds();
        let mid = 0.5 * (lo + hi);
        let normals: Vec<DVec3> = solver
            .walls
            .iter()
            .filter(|w| w.symmetry)
            .map(|w| w.probe(mid, 0.0).normal)
            .collect();
        let mirrored = normals.iter().any(|n| n.z.abs() > 0.99);
        // Each symmetry plane along the closing axis (a half or a quarter of the disk) halves
        // the modelled plate.
        let share = 0.5f64.powi(normals.iter().filter(|n| n.z.abs() < 1e-6).count() as i32);
        let (h0, speed) = if mirrored {
            (2.0 * h0, 2.0 * plate_speed)
        } else {
            (h0, plate_speed)
        };
        let lattice =
            crate::sph::setup::fill_lattice(&setup.fill, &setup.domain, setup.dx, &setup.walls);
        let mu = match solver.material.viscosity {
            crate::material::Viscosity::Newtonian(n) => Some(n.viscosity),
            crate::material::Viscosity::Anisotropic(_) => None,
        };
        Squeeze {
            h0,
            r0,
            speed,
            spread0: spreads(&lattice, None),
            mu,
            share,
        }
    }

    pub fn gap(&self, t: f64) -> f64 {
        self.h0 - self.speed * t
    }

    /// D1, D2 relative to their initial values (the homogeneous deformation scales the spreads
    /// exactly).
    pub fn shape(&self, solver: &Solver) -> (f64, f64) {
        let (sx, sy) = spreads(&solver.particles.x, Some(&solver.particles.m));
        (sx / self.spread0.0, sy / self.spread0.1)
    }

    /// The press force expected for a Newtonian fluid, N: lubricated 3μ(|ḣ|/h)πR², Stefan
    /// 3πμR⁴|ḣ|/(2h³), with R² = R0² h0/h (volume conservation).
    pub fn force_expected(&self, kind: ReferenceName, t: f64) -> Option<f64> {
        let mu = self.mu?;
        let h = self.gap(t);
        let r2 = self.r0 * self.r0 * self.h0 / h;
        Some(
            self.share
                * match kind {
                    ReferenceName::Stefan => {
                        3.0 * PI * mu * r2 * r2 * self.speed / (2.0 * h * h * h)
                    }
                    _ => 3.0 * mu * self.speed / h * PI * r2,
                },
        )
    }
}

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

/// A plane channel between y = y0 and y = y0 + height (the fill box), with the series solutions
/// of its start-up flows (DESIGN §4).
pub struct Channel {
    pub y0: f64,
    pub height: f64,
    /// Kinematic viscosity μ/(Sρ), m²/s.
    pub nu: f64,
    /// Speed of the moving wall (Couette), m/s.
    pub u_wall: f64,
    /// Body force along x (Poiseuille), m/s².
    pub g: DVec3,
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
            .walls
            .iter()
            .map(|w| w.velocity(0.0).x)
            .fold(0.0, |a: f64, b| if b.abs() > a.abs() { b } else { a });
        Channel {
            y0: min.y,
            height: max.y - min.y,
            nu: mu / (rho * setup.solver.mass_scaling),
            u_wall,
            g: setup.solver.gravity,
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
        let t = solver.time;
        let p = &solver.particles;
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
        let p = &solver.particles;
        let t = solver.time;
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
    use crate::sph::kernel::{CubicSpline, Kernel, KernelName, WendlandC2};
    let f = |r: f64| match kernel {
        KernelName::WendlandC2 => WendlandC2::f(r, h),
        KernelName::CubicSpline => CubicSpline::f(r, h),
    };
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
pub struct Series<'a> {
    pub time: &'a [f64],
    pub kinetic_energy: &'a [f64],
    /// Largest particle speed of each row, m/s.
    pub max_speed: &'a [f64],
    pub momentum: &'a [DVec3],
    /// Σ m|v| at the start, kg·m/s (the scale of momentum round-off).
    pub momentum_scale: f64,
    /// Scene columns by name.
    pub extra: Vec<(&'static str, Vec<f64>)>,
}

/// The `metrics` object of summary.json.
pub fn metrics(
    scene: &Scene,
    setup: &SphSetup,
    solver: &Solver,
    s: &Series<'_>,
) -> Map<String, Value> {
    let mut m = Map::new();
    let rho_inertia = scene.material.density * setup.solver.mass_scaling;
    match setup.initial {
        Initial::ShearWave { .. } => {
            let k = shear_wave_k(solver);
            let eta = effective_shear_viscosity(scene);
            let expected = eta * k * k / rho_inertia;
            let amp = &s
                .extra
                .iter()
                .find(|(n, _)| *n == "amplitude")
                .expect("shear-wave column")
                .1;
            let rate = log_slope(s.time, amp).map(|r| -r);
            m.insert("wavenumber".into(), json!(k));
            m.insert("effective_viscosity".into(), json!(eta));
            m.insert("decay_rate_expected".into(), json!(expected));
            m.insert("decay_rate".into(), json!(rate));
            m.insert(
                "decay_rate_error".into(),
                json!(rate.map(|r| r / expected - 1.0)),
            );
            // What the discretisation itself predicts on a perfect lattice: η* ĝ(k)²/(Sρ) (the
            // velocity gradient and the momentum divergence each contribute one ĝ).
            if setup.jitter == 0.0 {
                let g = gradient_symbol(setup.solver.kernel, setup.solver.h, setup.dx, k);
                // Hourglass control adds c_hg·μ_eq·(its symbol)/ρ, μ_eq = λ_max/2.
                let lam = solver.particles.lambda_max.first().copied().unwrap_or(0.0);
                let mu_hg = setup.solver.hourglass * 0.5 * lam;
                let hg = mu_hg * hourglass_symbol(setup.solver.kernel, setup.solver.h, setup.dx, k);
                m.insert(
                    "decay_rate_discrete".into(),
                    json!((eta * g * g + hg) / rho_inertia),
                );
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
                m.insert(
                    "energy_decay_rate_error".into(),
                    json!(rate.map(|r| r / expected - 1.0)),
                );
            }
        }
        Initial::Rest | Initial::Uniform(_) | Initial::Extension { .. } => {}
    }
    if let Some(r) = setup.reference {
        let ch = Channel::of(setup, solver);
        let last = |name: &str| {
            s.extra
                .iter()
                .find(|(n, _)| *n == name)
                .and_then(|(_, v)| v.last().copied())
        };
        match r {
            ReferenceName::Couette => {
                m.insert("profile_error".into(), json!(last("profile_error")));
            }
            ReferenceName::Poiseuille => {
                let expected = ch.poiseuille_centerline();
                let got = last("centerline_velocity");
                m.insert("centerline_velocity".into(), json!(got));
                m.insert("centerline_velocity_expected".into(), json!(expected));
                m.insert(
                    "centerline_velocity_error".into(),
                    json!(got.map(|u| u / expected - 1.0)),
                );
                m.insert("profile_error".into(), json!(last("profile_error")));
            }
            ReferenceName::DiskFill => {
                let col = |name: &str| {
                    s.extra
                        .iter()
                        .find(|(n, _)| *n == name)
                        .map(|(_, v)| v.clone())
                        .unwrap_or_default()
                };
                let (fill, r1, r2, re) = (
                    col("fill_fraction"),
                    col("front_r1"),
                    col("front_r2"),
                    col("front_radius_expected"),
                );
                let ecc: Vec<f64> = r1.iter().zip(&r2).map(|(a, b)| b / a).collect();
                m.insert("fill_fraction".into(), json!(fill.last()));
                m.insert("front_r1".into(), json!(r1.last()));
                m.insert("front_r2".into(), json!(r2.last()));
                m.insert("front_radius_expected".into(), json!(re.last()));
                m.insert(
                    "eccentricity_17".into(),
                    json!(at_crossing(&fill, &ecc, 0.17)),
                );
                m.insert(
                    "eccentricity_63".into(),
                    json!(at_crossing(&fill, &ecc, 0.63)),
                );
                let mean_r: Vec<f64> = r1.iter().zip(&r2).map(|(a, b)| 0.5 * (a + b)).collect();
                let err: Vec<f64> = mean_r.iter().zip(&re).map(|(a, b)| a / b - 1.0).collect();
                m.insert(
                    "front_radius_error_63".into(),
                    json!(at_crossing(&fill, &err, 0.63)),
                );
                let (pg, pge) = (col("gate_pressure"), col("gate_pressure_expected"));
                let perr: Vec<f64> = pg.iter().zip(&pge).map(|(a, b)| a / b - 1.0).collect();
                m.insert(
                    "gate_pressure_63".into(),
                    json!(at_crossing(&fill, &pg, 0.63)),
                );
                m.insert(
                    "gate_pressure_expected_63".into(),
                    json!(at_crossing(&fill, &pge, 0.63)),
                );
                m.insert(
                    "gate_pressure_error_63".into(),
                    json!(at_crossing(&fill, &perr, 0.63)),
                );
                let mu_min = match scene.material.viscosity {
                    crate::material::Viscosity::Newtonian(n) => n.viscosity,
                    crate::material::Viscosity::Anisotropic(a) => a.eta12.min(a.b()),
                };
                let d = DiskFill::of(solver);
                let vmax_run = s.max_speed.iter().copied().fold(0.0, f64::max);
                // With the scaled inertia the run integrates.
                m.insert(
                    "reynolds".into(),
                    json!(rho_inertia * vmax_run * d.gap / mu_min),
                );
            }
            ReferenceName::Squeeze | ReferenceName::Stefan => {
                let sq = Squeeze::of(setup, solver);
                let h0h = sq.h0 / sq.gap(solver.time);
                let (d1, d2) = (last("d1"), last("d2"));
                let ratio = d1.zip(d2).map(|(a, b)| a / b);
                m.insert("h0_over_h".into(), json!(h0h));
                m.insert("d1_over_d2".into(), json!(ratio));
                let mut fe = sq.force_expected(r, solver.time);
                if r == ReferenceName::Squeeze {
                    let pop = scene
                        .fibers
                        .as_ref()
                        .map(|f| f.population.clone())
                        .unwrap_or_else(|| crate::material::FiberPopulation::single(DVec3::X));
                    let (e1, e2, stiff) = squeeze_exact(&scene.material.viscosity, &pop, h0h);
                    m.insert("d1_over_d2_exact".into(), json!(e1 / e2));
                    m.insert(
                        "d1_over_d2_error".into(),
                        json!(ratio.map(|x| x / (e1 / e2) - 1.0)),
                    );
                    // The exact homogeneous plate stress over the area V/h = πR0²h0/h (for a
                    // Newtonian fluid the 3μ(|ḣ|/h)πR² of the history column).
                    let h = sq.gap(solver.time);
                    let area = PI * sq.r0 * sq.r0 * sq.h0 / h;
                    fe = Some(sq.share * stiff * sq.speed / h * area);
                }
                let f = solver.press_force(&solver.wall_forces());
                m.insert("press_force".into(), json!(f));
                m.insert("press_force_expected".into(), json!(fe));
                m.insert("press_force_error".into(), json!(fe.map(|e| f / e - 1.0)));
            }
            ReferenceName::Hydrostatic => {
                let g = -ch.g.y;
                let expected = ch.rho * g * ch.height;
                let got = last("bottom_pressure");
                m.insert("bottom_pressure".into(), json!(got));
                m.insert("bottom_pressure_expected".into(), json!(expected));
                m.insert(
                    "bottom_pressure_error".into(),
                    json!(got.map(|p| p / expected - 1.0)),
                );
                let vmax_run = s.max_speed.iter().copied().fold(0.0, f64::max);
                m.insert(
                    "max_speed_over_sqrt_gh".into(),
                    json!(vmax_run / (g * ch.height).sqrt()),
                );
            }
        }
    }
    m.insert("leaks".into(), json!(solver.leaks));
    let (dmin, spread, close) = solver.arrangement();
    m.insert("min_pair_distance_over_dx".into(), json!(dmin));
    m.insert("neighbor_count_spread".into(), json!(spread));
    m.insert("close_pair_fraction".into(), json!(close));
    m.insert("fragments".into(), json!(solver.fragments()));
    let c = solver.sound_speed();
    let vmax = solver
        .particles
        .v
        .iter()
        .map(|v| v.length())
        .fold(0.0, f64::max);
    m.insert("max_speed".into(), json!(vmax));
    m.insert("max_speed_over_sound_speed".into(), json!(vmax / c));
    let p0 = s.momentum.first().copied().unwrap_or(DVec3::ZERO);
    let drift = s
        .momentum
        .iter()
        .map(|p| (*p - p0).length())
        .fold(0.0, f64::max);
    m.insert("momentum_drift".into(), json!(drift));
    m.insert("momentum_scale".into(), json!(s.momentum_scale));
    m
}

/// Draws D1/D2 against h0/h for a squeeze run: the particles, the exact homogeneous solution
/// for the scene's viscosities, and Ericsson's relation (the limit η11 → ∞, taken at
/// η11 = 1e4·η12, where the shape has converged to the limit; DESIGN §4).
pub fn squeeze_chart(
    scene: &Scene,
    run: &crate::sph::run::RunOutcome,
    path: &std::path::Path,
) -> crate::Result<()> {
    use crate::output::plot::{xy_chart, Curve};
    use plotters::style::RGBColor;
    let col = |name: &str| run.columns.iter().position(|c| *c == name);
    let (Some(kg), Some(k1), Some(k2)) = (col("gap"), col("d1"), col("d2")) else {
        return Err(crate::Error::Usage("--plot needs a squeeze run".into()));
    };
    let h0 = run.history[0].extra[kg];
    let sph: Vec<(f64, f64)> = run
        .history
        .iter()
        .map(|r| (h0 / r.extra[kg], r.extra[k1] / r.extra[k2]))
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
