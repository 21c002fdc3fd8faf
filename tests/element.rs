//! The element driver against the closed forms of DESIGN §3 and the acceptance checks.

use crate::common::*;
use fibersph::element::{self, exp3, explicit_stress, ElementRun};
use fibersph::material::{Anisotropic, FiberPopulation, Sym3};
use fibersph::scene::{self, SceneSource};
use glam::{DMat3, DVec3};
use rand::Rng;

fn run(name: &str, sets: &[String]) -> ElementRun {
    let s = scene::load(name, sets).unwrap_or_else(|e| panic!("{name}: {e}"));
    element::run(&s).unwrap()
}

fn sets(eta: (f64, f64, f64)) -> Vec<String> {
    vec![
        format!("material.eta11={:e}", eta.0),
        format!("material.eta22={:e}", eta.1),
        format!("material.eta12={:e}", eta.2),
    ]
}

fn ab(eta: (f64, f64, f64)) -> (f64, f64) {
    let a = Anisotropic::new(eta.0, eta.1, eta.2).unwrap();
    (a.a(), a.b())
}

/// Viscosity sets spanning the valid range: η11/η12 from 1 to 1e6, η22 from 1e-3·η11 to
/// 3.9·η11.
fn sweep() -> Vec<(f64, f64, f64)> {
    let mut v = Vec::new();
    for ratio in [1.0, 10.0, 1e3, 1e6] {
        for t in [1e-3, 0.1, 1.0, 3.9] {
            v.push((10.0 * ratio, 10.0 * ratio * t, 10.0));
        }
    }
    v
}

/// One-segment scene with a constant velocity gradient (rows of L) and one fiber.
fn custom(l: [[f64; 3]; 3], fiber: [f64; 3], eta: (f64, f64, f64), extra: &str) -> ElementRun {
    let text = format!(
        "kind = \"element\"\n[material]\nmodel = \"anisotropic\"\neta11 = {:e}\neta22 = {:e}\neta12 = {:e}\n\
         density = 1500.0\nbulk_modulus = 1e5\n[fibers]\ndirections = [{fiber:?}]\n{extra}\n\
         [[element.segment]]\nvelocity_gradient = {l:?}\nduration = 1.0\nsteps = 200\n",
        eta.0, eta.1, eta.2
    );
    let s = scene::from_str(&text, "test", SceneSource::Builtin("test"), &[]).unwrap();
    element::run(&s).unwrap()
}

#[test]
fn extension_along_the_fiber_gives_eta11_at_every_rate() {
    for eta in sweep() {
        let r = run("fiber-elongation", &sets(eta));
        for row in &r.rows {
            let ratio = (row.tau.xx - row.tau.yy) / row.d.xx;
            // The fiber stays exactly on x1, so only round-off separates the ratio from η11.
            assert!(
                (ratio / eta.0 - 1.0).abs() < 1e-12,
                "{ratio} vs {} at t = {}",
                eta.0,
                row.t
            );
        }
        let rates: Vec<f64> = r.rows.iter().map(|row| row.d.xx).collect();
        assert!(rates.contains(&0.1) && rates.contains(&1.0) && rates.contains(&10.0));
    }
}

#[test]
fn uniaxial_stress_across_the_fiber_gives_eta22() {
    for eta in sweep() {
        let r = run("transverse-uniaxial-stress", &sets(eta));
        for row in &r.rows {
            let sigma = row.tau - Sym3::IDENTITY * row.pressure;
            let s22 = sigma.yy;
            // A 4×4 linear solve per increment: round-off relative to the condition of the
            // stiffness (up to ~1e6 here).
            assert!(
                (s22 / row.d.yy / eta.1 - 1.0).abs() < 1e-9,
                "sigma22/D22 = {} vs {}",
                s22 / row.d.yy,
                eta.1
            );
            for other in [sigma.xx, sigma.zz, sigma.yz, sigma.xz, sigma.xy] {
                assert!(
                    other.abs() < 1e-9 * s22.abs(),
                    "free components must vanish: {sigma:?}"
                );
            }
            assert!((row.j - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn prescribed_transverse_kinematics_is_not_uniaxial_stress() {
    // The classic mistake: D = diag(-r/2, r, -r/2) gives (η11 + 3B) r / 2, not η22.
    for eta in sweep() {
        let (_, b) = ab(eta);
        let r = custom(
            [[-0.5, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -0.5]],
            [1.0, 0.0, 0.0],
            eta,
            "",
        );
        let row = &r.rows[100];
        let expected = (eta.0 + 3.0 * b) / 2.0;
        assert!(((row.tau.yy - row.tau.xx) / expected - 1.0).abs() < 1e-12);
    }
}

#[test]
fn axial_and_transverse_shear_give_eta12_and_b() {
    for eta in sweep() {
        let (_, b) = ab(eta);
        // v1 = γ̇ x2: L12 = γ̇; the fiber on x1 does not rotate (L e1 = 0).
        let r = custom(
            [[0.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
            [1.0, 0.0, 0.0],
            eta,
            "",
        );
        for row in &r.rows {
            assert!((row.tau.xy / 2.0 / eta.2 - 1.0).abs() < 1e-12);
        }
        // v2 = γ̇ x3: L23 = γ̇.
        let r = custom(
            [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, 0.0]],
            [1.0, 0.0, 0.0],
            eta,
            "",
        );
        for row in &r.rows {
            assert!((row.tau.yz / 2.0 / b - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn simple_shear_follows_the_affine_rotation_and_effective_viscosity() {
    for eta in sweep() {
        let (a, _) = ab(eta);
        let r = run("simple-shear", &sets(eta));
        let gdot = 1.0;
        let dt = 10.0 / 2000.0;
        let eta_eff = |g: f64| eta.2 + 4.0 * (a - eta.2) * g * g / ((1.0 + g * g) * (1.0 + g * g));
        let mut peak = (0.0, 0.0);
        for row in &r.rows {
            let g = gdot * row.t;
            let p = row.fibers[0];
            let exact = DVec3::new(1.0, g, 0.0) / (1.0 + g * g).sqrt();
            assert!(
                (p - exact).length() < 1e-12,
                "fiber {p} vs {exact} at gamma {g}"
            );
            // The explicit update lags one increment: its stress is the exact one at γ − Δγ.
            let lagged = eta_eff(g - gdot * dt);
            assert!((row.tau.xy / gdot / lagged - 1.0).abs() < 1e-10);
            if row.tau.xy > peak.0 {
                peak = (row.tau.xy, g - gdot * dt);
            }
        }
        if a > eta.2 * 1.01 {
            // Peak A at γ = 1 (to the nearest increment).
            assert!((peak.1 - 1.0).abs() <= dt, "peak at gamma {}", peak.1);
            assert!((peak.0 / a - 1.0).abs() < 1e-4);
        }
    }
}

#[test]
fn plane_strain_rotates_fibers_and_starts_at_the_planar_isotropic_value() {
    for eta in sweep() {
        let (a, _) = ab(eta);
        let r = run("plane-strain-elongation", &sets(eta));
        let phi0 = 60f64.to_radians();
        for row in &r.rows {
            let lambda = row.t.exp();
            for (k, sign) in [(1usize, 1.0), (2, -1.0)] {
                let p = row.fibers[k];
                let expected = (phi0.tan() / (lambda * lambda)).atan() * sign;
                assert!((p.y.atan2(p.x) - expected).abs() < 1e-12);
            }
            assert!((row.fibers[0] - DVec3::X).length() < 1e-15);
        }
        let first = &r.rows[0];
        let planar = 2.0 * a + 2.0 * eta.2;
        assert!(((first.tau.xx - first.tau.yy) / first.d.xx / planar - 1.0).abs() < 1e-12);
    }
    // Non-monotonic in λ (seed Fig. 4): for planar fibers (τ11 − τ22)/D11 =
    // 4(A − η12)⟨cos² 2φ⟩ + 4η12, which falls from 2A + 2η12 at λ = 1 to 4(A − η12)/3 + 4η12 when
    // the ±60° fibers pass 45° (λ = 3^(1/4)) and then rises toward 4A as all fibers align.
    let eta = (1000.0, 30.0, 10.0);
    let (a, _) = ab(eta);
    let r = run("plane-strain-elongation", &[]);
    let ratios: Vec<f64> = r.rows.iter().map(|row| row.apparent_viscosity).collect();
    let (imin, min) =
        ratios
            .iter()
            .enumerate()
            .fold((0, f64::MAX), |b, (i, &v)| if v < b.1 { (i, v) } else { b });
    assert!(
        imin > 0 && imin < ratios.len() - 1,
        "minimum at row {imin} of {}",
        ratios.len()
    );
    let expected_min = 4.0 * (a - eta.2) / 3.0 + 4.0 * eta.2;
    // The minimum is flat (zero slope), so sampling it every increment errs by O(Δt²).
    assert!(
        (min / expected_min - 1.0).abs() < 1e-6,
        "{min} vs {expected_min}"
    );
    let t_min = 0.25 * 3f64.ln();
    assert!(
        (r.rows[imin].t - t_min).abs() < 2.0 * 1.5 / 3000.0,
        "minimum at t = {}",
        r.rows[imin].t
    );
    assert!(ratios[ratios.len() - 1] > ratios[0]);
}

/// Error of (τ11 − τ22)/D11 against η11 for every row of the second segment.
fn jump_errors(name: &str) -> Vec<f64> {
    let r = run(name, &[]);
    r.rows
        .iter()
        .filter(|row| row.segment == 1)
        .map(|row| row.apparent_viscosity - 1000.0)
        .collect()
}

#[test]
fn midpoint_rule_oscillates_after_a_rate_jump_and_regularisation_damps_it() {
    // Before the jump both updates are exact from the first increment (first-increment rule).
    for name in ["regularization-midpoint", "regularization-damped"] {
        let r = run(name, &[]);
        for row in r.rows.iter().filter(|row| row.segment == 0) {
            assert!((row.apparent_viscosity / 1000.0 - 1.0).abs() < 1e-12);
        }
    }
    // ξ = 0.5: the error alternates in sign and never decays.
    let e = jump_errors("regularization-midpoint");
    assert!(
        e[0].abs() > 100.0,
        "a visible overshoot after the jump: {}",
        e[0]
    );
    for w in e.windows(2) {
        assert!(
            w[0] * w[1] < 0.0 && (w[1].abs() / w[0].abs() - 1.0).abs() < 1e-9,
            "{w:?}"
        );
    }
    // ξ = 0.4: the error shrinks by ξ/(1 − ξ) = 2/3 each increment, alternating in sign.
    let e = jump_errors("regularization-damped");
    for w in e.windows(2).take_while(|w| w[1].abs() > 1e-6) {
        assert!((w[1] / w[0] + 2.0 / 3.0).abs() < 1e-6, "{w:?}");
    }
    assert!(e.last().unwrap().abs() < 1e-6 * e[0].abs());
}

#[test]
fn penalty_pressure_is_linear_in_the_bulk_modulus() {
    for k in [1e3, 1e5, 1e7, 1e9] {
        let r = run("bulk-modulus", &[format!("material.bulk_modulus={k:e}")]);
        for row in &r.rows {
            assert!((row.pressure - (-k * (row.j - 1.0))).abs() <= 1e-12 * k);
            assert!(
                row.tau.norm() < 1e-9,
                "isotropic compression has no deviatoric stress"
            );
        }
        let last = r.rows.last().unwrap();
        assert!((last.j - 0.97).abs() < 1e-12, "det F = {}", last.j);
        assert!((last.pressure / (0.03 * k) - 1.0).abs() < 1e-9);
    }
}

/// The acceptance check of the issue for any constant L, fibers, weights and viscosities:
/// fibers match exp(Lt)p0/|exp(Lt)p0| within 1e-4 after 2000 steps, and every row's stress is the
/// DESIGN §2 stress of the previous row's fibers within 1e-9 relative.
#[test]
fn random_velocity_gradients_fibers_and_viscosities() {
    let mut r = rng(11);
    for case in 0..20 {
        let eta = viscosities(&mut r);
        let l: [[f64; 3]; 3] =
            std::array::from_fn(|_| std::array::from_fn(|_| r.random_range(-1.0..1.0)));
        let n = 1 + r.random_range(0..6usize);
        let pop = population(&mut r, n);
        let dirs: Vec<[f64; 3]> = pop
            .directions
            .iter()
            .map(|p| (*p * r.random_range(0.5..3.0)).to_array())
            .collect();
        let w: Vec<f64> = (0..n).map(|_| r.random_range(0.1..2.0)).collect();
        let text = format!(
            "kind = \"element\"\n[material]\nmodel = \"anisotropic\"\neta11 = {:e}\neta22 = {:e}\neta12 = {:e}\n\
             density = 1200.0\nbulk_modulus = 1e6\n[fibers]\ndirections = {dirs:?}\nweights = {w:?}\n\
             [[element.segment]]\nvelocity_gradient = {l:?}\nduration = 1.5\nsteps = 2000\n",
            eta.0, eta.1, eta.2
        );
        let s = scene::from_str(&text, "random", SceneSource::Builtin("random"), &[]).unwrap();
        let run = element::run(&s).unwrap();
        assert_eq!(run.rows.len(), 2000);
        let lm = DMat3::from_cols_array_2d(&l).transpose();
        let p0 = FiberPopulation::new(
            dirs.iter().map(|d| DVec3::from_array(*d)).collect(),
            w.clone(),
        );
        let last = run.rows.last().unwrap();
        let e = exp3(&(lm * last.t));
        for (p, q0) in last.fibers.iter().zip(&p0.directions) {
            let exact = (e * *q0).normalize();
            assert!((*p - exact).length() < 1e-4, "case {case}: {p} vs {exact}");
        }
        let mut previous = p0.clone();
        for row in &run.rows {
            let expected = explicit_stress(&s.material, previous.view(), row.d);
            let scale = expected.norm().max(1e-300);
            assert!(
                rel(row.tau, expected, scale) < 1e-9,
                "case {case} step {}",
                row.step
            );
            previous.directions.clone_from(&row.fibers);
        }
    }
}

#[test]
fn csv_has_the_columns_and_round_trips_every_number() {
    let r = run("plane-strain-elongation", &[]);
    let mut buf = Vec::new();
    fibersph::output::element_csv::write_to(&mut buf, &r).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "t", "F11", "F12", "F13", "F21", "F22", "F23", "F31", "F32", "F33", "J", "pressure",
        "tau11", "tau22", "tau33", "tau23", "tau13", "tau12", "a11", "a22", "a33", "a23", "a13",
        "a12", "fiber0_x", "fiber0_y", "fiber0_z", "fiber2_x", "fiber2_y", "fiber2_z",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), r.rows.len(), "one row per increment");
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (line, row) in rows.iter().zip(&r.rows) {
        let cells: Vec<&str> = line.split(',').collect();
        for c in &cells[2..] {
            // At least 12 significant digits: a mantissa with 17 digits.
            let mantissa = c
                .split('e')
                .next()
                .unwrap()
                .trim_start_matches('-')
                .replace('.', "");
            assert!(mantissa.len() >= 12, "cell {c}");
        }
        assert_eq!(cells[col("tau12")].parse::<f64>().unwrap(), row.tau.xy);
        assert_eq!(cells[col("F21")].parse::<f64>().unwrap(), row.f.col(0)[1]);
        assert_eq!(
            cells[col("fiber1_y")].parse::<f64>().unwrap(),
            row.fibers[1].y
        );
    }
}
