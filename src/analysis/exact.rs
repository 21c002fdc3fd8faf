//! Exact and lattice references the metrics compare against: the exact homogeneous lubricated
//! squeeze, the effective shear stiffness of an orientation state, the SPH operators' symbols on
//! a perfect lattice, and a log-slope fit. A leaf: it imports nothing else of `analysis`.

use crate::material::Sym3;
use crate::scene::Scene;
use glam::DVec3;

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
