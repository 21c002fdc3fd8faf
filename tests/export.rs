//! The interpolation behind `export points`, `export grid` and the report's field pictures,
//! against exact fields: linear fields are reproduced to round-off everywhere inside the part
//! (also at its surface), a smooth orientation field converges at second order, and points
//! beyond the particles are flagged outside.

use crate::common::rng;
use fibersph::config::Domain;
use fibersph::material::Sym3;
use fibersph::output::interp::{Interpolator, INSIDE_FILL};
use fibersph::sph::kernel::KernelName;
use glam::DVec3;
use rand::Rng;

const L: f64 = 1e-3;

/// A cube of side L filled with `n`³ particles on a lattice jittered by 0.2 dx (seeded), each
/// with volume dx³; h = 1.3 dx, Wendland C2, open domain.
fn cube(n: usize) -> (Interpolator, f64) {
    let dx = L / n as f64;
    let mut r = rng(7);
    let mut x = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let jitter = DVec3::new(
                    r.random_range(-0.2..0.2),
                    r.random_range(-0.2..0.2),
                    r.random_range(-0.2..0.2),
                );
                x.push((DVec3::new(i as f64, j as f64, k as f64) + 0.5 + jitter) * dx);
            }
        }
    }
    let vol = vec![dx * dx * dx; x.len()];
    let domain = Domain {
        min: DVec3::splat(-L),
        max: DVec3::splat(2.0 * L),
        periodic: [false; 3],
    };
    (
        Interpolator::new(x, vol, 1.3 * dx, KernelName::WendlandC2, domain),
        dx,
    )
}

/// Σ w_j f(j) at `at`, or None where the point is outside.
fn eval(ip: &Interpolator, at: DVec3, f: impl Fn(usize) -> f64) -> Option<f64> {
    let mut w = Vec::new();
    ip.weights(at, &mut w);
    (!w.is_empty()).then(|| w.iter().map(|&(j, wj)| wj * f(j as usize)).sum())
}

#[test]
fn linear_fields_are_reproduced_to_round_off_inside_the_part_and_outside_is_flagged() {
    let n = 10;
    let (ip, dx) = cube(n);
    let xs = ip.positions().to_vec();
    let lin = |p: DVec3| 2.0 + (3.0 * p.x - 1.0 * p.y + 0.5 * p.z) / L;
    let mut r = rng(11);
    let (mut inside, mut worst) = (0, 0.0_f64);
    for _ in 0..400 {
        // Points over the cube grown by dx/2: the part's surface region is sampled too.
        let at = DVec3::new(
            r.random_range(-0.5 * dx..L + 0.5 * dx),
            r.random_range(-0.5 * dx..L + 0.5 * dx),
            r.random_range(-0.5 * dx..L + 0.5 * dx),
        );
        if let Some(v) = eval(&ip, at, |j| lin(xs[j])) {
            inside += 1;
            worst = worst.max((v - lin(at)).abs());
        }
    }
    // Round-off of a sum of about 60 weighted values of size ≤ 5 (linear fields are in the
    // fit's span exactly).
    assert!(worst < 1e-12, "worst linear error {worst:e}");
    // The cube is (10/11)³ = 75% of the sampled region: about 300 of the 400 points.
    assert!(
        (270..330).contains(&inside),
        "{inside} of 400 points inside"
    );
    // Every point a dx inside the cube is inside; every point 2h beyond it (no particle in
    // reach) is outside, as is the region past a face by more than the kernel's half-fill.
    for p in [
        DVec3::splat(0.5 * L),
        DVec3::new(dx, 0.5 * L, 0.5 * L),
        DVec3::new(L - dx, L - dx, 0.5 * L),
    ] {
        assert!(ip.fill(p) >= INSIDE_FILL, "{p} fill {}", ip.fill(p));
    }
    for p in [
        DVec3::new(L + 3.0 * dx, 0.5 * L, 0.5 * L),
        DVec3::new(0.5 * L, -3.0 * dx, 0.5 * L),
        DVec3::splat(2.0 * L),
    ] {
        assert!(ip.fill(p) < INSIDE_FILL, "{p} fill {}", ip.fill(p));
        assert!(eval(&ip, p, |_| 1.0).is_none(), "{p} not flagged outside");
    }
    // The part's surface: the half-fill level lies within a particle spacing of the face
    // (the lattice's last centres are dx/2 inside it).
    let face = |d: f64| ip.fill(DVec3::new(L + d, 0.5 * L, 0.5 * L));
    assert!(face(-0.5 * dx) >= INSIDE_FILL && face(dx) < INSIDE_FILL);
}

#[test]
fn a_rotating_fiber_field_converges_at_second_order() {
    // a2 = p⊗p with p = (cos kx, sin kx, 0), k = π/L: a11 = cos² kx, a12 = sin kx cos kx, a
    // smooth field the linear fit misses at second order. In the bulk the leading error is
    // ½ ∂²a/∂x² ⟨x²⟩ with the kernel's second moment ⟨x²⟩ = ∫x² W dV = 0.2667 h² (Wendland C2:
    // ∫r² W dV = 0.8 h²), so ‖δa2‖ ≈ √2 k² ⟨x²⟩ (Frobenius, the components' second derivatives
    // 2k²(cos, cos, √2 sin)). Halving dx must cut the error by about 4 (3 allows for the
    // jitter's draw); in the bulk it stays within 1.5 times the leading term (the jitter and
    // the next order), and at the surface, where the fit is one-sided, within 4 times.
    let k = std::f64::consts::PI / L;
    let exact = |p: DVec3| {
        let (s, c) = (k * p.x).sin_cos();
        Sym3::new(c * c, s * s, 0.0, 0.0, 0.0, s * c)
    };
    let error = |n: usize| {
        let (ip, dx) = cube(n);
        let h = 1.3 * dx;
        let xs = ip.positions().to_vec();
        let a: Vec<Sym3> = xs.iter().map(|p| exact(*p)).collect();
        let mut r = rng(3);
        let (mut all, mut bulk) = (0.0_f64, 0.0_f64);
        let mut w = Vec::new();
        for _ in 0..300 {
            let at = DVec3::new(
                r.random_range(0.0..L),
                r.random_range(0.0..L),
                r.random_range(0.0..L),
            );
            ip.weights(at, &mut w);
            if w.is_empty() {
                continue;
            }
            let mut s = Sym3::ZERO;
            for &(j, wj) in &w {
                s += a[j as usize] * wj;
            }
            let e = (s - exact(at)).norm();
            all = all.max(e);
            if at.min_element() > 2.0 * h && at.max_element() < L - 2.0 * h {
                bulk = bulk.max(e);
            }
        }
        let lead = 2f64.sqrt() * k * k * 0.2667 * h * h;
        (all, bulk, lead)
    };
    let (e10, b10, lead10) = error(10);
    let (e20, b20, lead20) = error(20);
    assert!(
        b10 < 1.5 * lead10 && b20 < 1.5 * lead20,
        "bulk {b10:.3e} {b20:.3e}, leading term {lead10:.3e} {lead20:.3e}"
    );
    assert!(
        e10 < 4.0 * lead10 && e20 < 4.0 * lead20,
        "all {e10:.3e} {e20:.3e}, leading term {lead10:.3e} {lead20:.3e}"
    );
    assert!(
        e10 / e20 > 3.0,
        "a2 error {e10:.3e} -> {e20:.3e}: not second order"
    );
}

#[test]
fn report_views_parse_with_named_errors() {
    use fibersph::output::views::Look;
    assert_eq!(Look::parse("top"), Ok(Look::Top));
    assert_eq!(
        Look::parse("x3 = 1e-3"),
        Ok(Look::Section {
            axis: 2,
            offset: 1e-3
        })
    );
    for (bad, says) in [
        ("front", "`front` is not a view"),
        ("x4=1", "`x4` is not an axis"),
        ("x1=nan", "`nan` is not a finite number"),
    ] {
        let e = Look::parse(bad).unwrap_err();
        assert!(
            e.contains(says) && e.contains("allowed: bottom, top, side"),
            "{e}"
        );
    }
}
