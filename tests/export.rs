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

/// The report's field pictures against the part they show: a slab of particles, periodic in x1
/// and free in x2 and x3 (so its outline is straight, without corners, whose rounding by the
/// kernel has no simple closed form), seen from below and from the side. Each image column's
/// run of part pixels is the slab's width L (the lattice's volume boundary, n·dx: independent
/// of the interpolation), and a pressure linear in x2 is drawn exactly (bilinear infill of
/// samples of a linear field is exact) where the pixel's four coarse samples are inside, and to
/// within one coarse pixel's change of it at the part's edge, where the nearest sample is drawn.
#[test]
fn field_pictures_show_the_part_where_it_is_and_its_fields_as_they_are() {
    use fibersph::output::interp::SnapshotFields;
    use fibersph::output::views::{field_panels, window, Look, Picture, Quantity};
    let dir = tempfile::tempdir().unwrap();
    // 8 × 8 × 8 particles of dx = 1 mm on the lattice (no jitter), at rest.
    let scene = fibersph::scene::load(
        "at-rest",
        &[
            "geometry.periodic=[true, false, false]".into(),
            "particles.jitter=0.0".into(),
            "time.end=1e-6".into(),
        ],
    )
    .unwrap();
    fibersph::sim::run(
        &scene,
        &fibersph::sim::RunOptions {
            out: Some(dir.path().to_path_buf()),
            ..Default::default()
        },
    )
    .unwrap();
    let (_, path) = fibersph::output::snapshot::list_snapshots(dir.path())[0].clone();
    let mut snap = fibersph::output::snapshot::Snapshot::read(&path).unwrap();
    let (l, dx) = (8e-3, 1e-3);
    // 10 kPa + 1 kPa/mm across the slab: pictured in kPa.
    let p = |y: f64| 1e4 + 1e6 * y;
    for i in 0..snap.particles.len() {
        let y = snap.particles.x[i].y;
        snap.particles.p[i] = p(y);
    }
    let f = SnapshotFields::new(&snap, &path).unwrap();
    let (lo, hi) = f.interp.bounds();
    assert!((lo.y - 0.5 * dx).abs() < 1e-12 && (hi.y - (l - 0.5 * dx)).abs() < 1e-12);
    for (look, v_axis) in [(Look::Bottom, 1), (Look::Side, 2)] {
        let pics = [Picture {
            title: String::new(),
            look,
            quantity: Quantity::Pressure,
            glyphs: false,
            fields: &f,
        }];
        let (nu, nv) = (60, 480);
        let img = (field_panels(&pics, 1e3)[0].image)(nu, nv).unwrap();
        let win = window(&f, look);
        let (du, dv) = (
            (win.0 .1 - win.0 .0) / nu as f64,
            (win.1 .1 - win.1 .0) / nv as f64,
        );
        // The mask reads the nearest of the samples taken every second pixel: each edge is
        // placed to within half a coarse pixel (dv), plus where the Shepard sum crosses 1/2 on
        // a lattice face, within 0.1 dx of the volume boundary (the continuous kernel's
        // crossing is on it).
        let tol = 2.0 * dv + 2.0 * 0.1 * dx;
        let mut exact = 0.0_f64;
        let mut edge = 0.0_f64;
        let mut widest = 0.0_f64;
        for i in 0..nu {
            let u = win.0 .0 + (i as f64 + 0.5) * du;
            // Periodic in x1: every column but those past the box in x3 (the side view's u is
            // x1 too) shows the slab.
            let width = (0..nv).filter(|&j| img.part[j * nu + i]).count() as f64 * dv;
            widest = widest.max((width - l).abs());
            assert!(
                (width - l).abs() <= tol,
                "{look:?}: column at u = {u:.5} m: width {width:e} m, slab {l:e} m, tol {tol:e}"
            );
            for j in 0..nv {
                let k = j * nu + i;
                if !img.part[k] {
                    assert!(img.values[k].is_nan());
                    continue;
                }
                let y = if v_axis == 1 {
                    win.1 .0 + (j as f64 + 0.5) * dv
                } else {
                    // The side view's v is x3; the field is uniform in it, and the ray enters
                    // at the slab's low x2 face: the sample is half a spacing inside it.
                    0.5 * dx
                };
                let err = (img.values[k] - p(y) / 1e3).abs();
                let inner = if v_axis == 1 {
                    (2..nv - 2).contains(&j)
                        && img.part[(j - 2) * nu + i]
                        && img.part[(j + 2) * nu + i]
                } else {
                    // Within a kernel support of the slab's x3 faces a ray meets the Shepard
                    // sum's 1/2 deeper (it is below 1/2 on the edge between two faces), and
                    // samples deeper: there the value is only within the slab's range.
                    let z = win.1 .0 + (j as f64 + 0.5) * dv;
                    let inside = img.values[k] >= p(0.0) / 1e3 && img.values[k] <= p(l) / 1e3;
                    assert!(inside, "{look:?}: {} kPa at x3 = {z:e}", img.values[k]);
                    z > 2.0 * f.interp.h() && z < l - 2.0 * f.interp.h()
                };
                if inner {
                    exact = exact.max(err);
                } else {
                    edge = edge.max(err);
                }
            }
        }
        eprintln!("{look:?}: width error {widest:e} m (tol {tol:e}), interior {exact:e} kPa, edge {edge:e} kPa");
        if v_axis == 1 {
            // Round-off of the linear fit over ~60 neighbours, in kPa of size ~20.
            assert!(exact < 1e-9, "{look:?}: interior error {exact:e} kPa");
            // At the edge the nearest coarse sample, at most a coarse pixel's diagonal away:
            // 1 kPa/mm × 2√2 pixels.
            let bound = 1e3 * 2.0 * (du * du + dv * dv).sqrt() * 1.0001;
            assert!(
                edge <= bound,
                "{look:?}: edge error {edge:e} kPa > {bound:e}"
            );
        } else {
            // Seen from the low-x2 side, every pixel samples half a spacing in from where the
            // ray enters, and the entry is the Shepard sum's 1/2 crossing (within 0.1 dx of
            // the face, as above) found to dx/16 (a march of dx/2, three bisections).
            let bound = 1.0 * (0.1 + 1.0 / 16.0) * (dx * 1e3);
            assert!(exact <= bound, "{look:?}: error {exact:e} kPa > {bound:e}");
        }
    }
}
