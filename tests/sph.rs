//! The particle engine against exact solutions: kernels, the shear-wave decay (against the
//! continuum and against the discrete operator's own prediction), the Taylor–Green vortex, a
//! box at rest, momentum conservation, thread-count independence, the optional stabilisers and
//! the time-step limits.

use crate::common::{metric, run_scene};
use fibersph::scene;
use fibersph::sim::run::{self, RunOptions};
use fibersph::sph::kernel::{lattice_sum, CubicSpline, Kernel, WendlandC2};
use fibersph::Error;
use serde_json::Value;

fn opts(threads: usize) -> RunOptions {
    RunOptions {
        out: None,
        threads,
        restart: None,
        stop: None,
    }
}

/// Overrides that put `n` particles per wavelength on the shear-wave box (6 across x and y).
fn resolution(n: usize) -> Vec<String> {
    let dx = 0.02 / n as f64;
    vec![
        format!("particles.dx={dx:e}"),
        format!("geometry.max=[{:e},{:e},0.02]", 6.0 * dx, 6.0 * dx),
    ]
}

fn check_kernel<K: Kernel>() {
    let h = 1.0;
    // Midpoint quadrature on a fine lattice offset from the origin: ∫W = 1 and ∫∇W = 0.
    let d = 0.05;
    let n = (2.0 * h / d) as i64 + 1;
    let off = [0.013, 0.007, 0.021];
    let (mut int_w, mut int_g) = (0.0, [0.0f64; 3]);
    for a in -n..=n {
        for b in -n..=n {
            for c in -n..=n {
                let x = [
                    (a as f64 + 0.5) * d + off[0],
                    (b as f64 + 0.5) * d + off[1],
                    (c as f64 + 0.5) * d + off[2],
                ];
                let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
                let w = K::w(r, h);
                assert!(w >= 0.0, "{} W < 0 at r = {r}", K::NAME);
                int_w += w * d * d * d;
                for k in 0..3 {
                    int_g[k] += x[k] * K::f(r, h) * d * d * d;
                }
            }
        }
    }
    // Midpoint quadrature of a C2 (Wendland) or C2-piecewise (cubic) kernel at d = h/20:
    // error O(d²) ≈ 1e-3 at most.
    assert!((int_w - 1.0).abs() < 2e-3, "{}: ∫W = {int_w}", K::NAME);
    for g in int_g {
        assert!(g.abs() < 2e-3, "{}: ∫∇W = {int_g:?}", K::NAME);
    }
    // The gradient against a central finite difference of W.
    for i in 1..40 {
        let r = i as f64 * 0.05;
        let e = 1e-6;
        let fd = (K::w(r + e, h) - K::w(r - e, h)) / (2.0 * e);
        let an = K::f(r, h) * r;
        // Central differences err by O(e²·W''') ~ 1e-12; round-off ~1e-16/e ~ 1e-10.
        assert!(
            (fd - an).abs() < 1e-8,
            "{} dW/dr at r = {r}: {fd} vs {an}",
            K::NAME
        );
    }
    assert_eq!(K::w(2.0 * h, h), 0.0);
    assert_eq!(K::f(2.0 * h, h), 0.0);
}

#[test]
fn kernels_are_normalised_positive_and_consistent() {
    check_kernel::<WendlandC2>();
    check_kernel::<CubicSpline>();
}

/// The volume sum on the initial lattice, χ₀ = Σ_j dx³ W(|x_j|) ([`lattice_sum`]), is the
/// lattice quadrature of the kernel's normalisation ∫W dV = 1: its error falls as the support
/// holds more lattice points (Wendland C2: 3.4%, 0.95%, 0.31%, 0.055% at h/dx = 1, 1.3, 1.5,
/// 2), within 1e-3 of 1 at h = 2 dx for both kernels. A periodic lattice at rest has the volume
/// sum of its own lattice: the summary's `volume_sum` is 1 to round-off.
#[test]
fn the_lattice_volume_sum_is_the_kernel_normalisation_and_a_lattice_at_rest_reads_one() {
    let err = |hf: f64| (lattice_sum::<WendlandC2>(hf, 1.0) - 1.0).abs();
    let errs: Vec<f64> = [1.0, 1.3, 1.5, 2.0].iter().map(|&hf| err(hf)).collect();
    assert!(errs.windows(2).all(|w| w[1] < w[0]), "{errs:?}");
    assert!(errs[3] < 1e-3, "{errs:?}");
    assert!((lattice_sum::<CubicSpline>(2.0, 1.0) - 1.0).abs() < 1e-3);
    // Scale-free: the same sum for any dx at the same h/dx.
    assert!(
        (lattice_sum::<WendlandC2>(1.3e-3, 1e-3) - lattice_sum::<WendlandC2>(1.3, 1.0)).abs()
            < 1e-12
    );
    let o = run_scene("at-rest", &["particles.jitter=0".to_string()]);
    let v = metric(&o, "volume_sum");
    assert!(
        (v - 1.0).abs() < 1e-12,
        "volume sum of a lattice at rest: {v}"
    );
}

/// With `sph.shift_volume = "follow"` a shifted particle's volume changes by the Jacobian of
/// the shift, det(I + ∇δr), by which its density is divided. For an affine shift δr = E x the
/// Jacobian is det(I + E) exactly, at every particle whose fluid neighbourhood is complete (the
/// corrected gradient is exact for linear fields; round-off allows 1e-12), here the interior
/// of a 12 mm lattice box; on its outermost layer the fade of the truncated neighbourhood is 0
/// and the volume stays (Jacobian 1).
#[test]
fn a_followed_shift_changes_each_interior_volume_by_the_jacobian_of_an_affine_shift() {
    use fibersph::sph::kernel::WendlandC2;
    use fibersph::sph::passes::shifting::shift_jacobian;
    use glam::{DMat3, DVec3};
    let s = scene::load(
        "at-rest",
        &[
            "geometry.max=[0.012,0.012,0.012]".into(),
            "geometry.periodic=[false,false,false]".into(),
            "particles.jitter=0".into(),
            "sph.kernel=\"wendland-c2\"".into(),
            "sph.shift_volume=\"follow\"".into(),
        ],
    )
    .unwrap();
    let mut solver = fibersph::sim::setup::solver(&s).unwrap();
    solver.stage_gradient();
    let p = &solver.state.particles;
    let e = DMat3::from_cols(
        DVec3::new(0.01, -0.004, 0.002),
        DVec3::new(0.006, -0.003, 0.001),
        DVec3::new(-0.002, 0.005, 0.008),
    );
    let exact = (DMat3::IDENTITY + e).determinant();
    let dr: Vec<DVec3> = p.x.iter().map(|x| e * *x).collect();
    let mut jac = Vec::new();
    shift_jacobian::<WendlandC2>(
        p,
        &dr,
        &solver.grad.fluid_minv,
        &solver.state.lists,
        &solver.domain,
        solver.config.h,
        &mut jac,
    );
    let reach = 2.0 * solver.config.h; // a complete kernel support, m
    let (mut interior, mut outer, mut worst) = (0, 0, 0.0f64);
    for (x, j) in p.x.iter().zip(&jac) {
        let depth = x
            .min_element()
            .min((DVec3::splat(0.012) - *x).min_element());
        if depth > reach {
            interior += 1;
            worst = worst.max((j - exact).abs());
        } else if depth < 1e-3 {
            outer += 1;
            assert_eq!(*j, 1.0, "outermost layer at {x}");
        }
    }
    eprintln!("{interior} interior particles: worst error {worst:.2e} of det(I + E) = {exact:.6}; {outer} on the outer layer");
    assert!(interior >= 64 && outer > 0, "{interior} {outer}");
    assert!(worst < 1e-12, "Jacobian off by {worst:e}");
}

/// The measured decay equals what the discrete operator predicts on the lattice, η*ĝ(k)²/ρ, to
/// the time error, and converges to η*k²/ρ at second order. The kernel's smoothing sets the gap
/// to the continuum: 16%, 4.3% and 1.1% at 10, 20 and 40 particles per wavelength for Wendland
/// C2 at h = 1.3 dx. To measure the spatial operator the test needs a step well below the
/// viscous limit: a stiff K (1e8 Pa) makes the acoustic limit bind, a step 1/4.6 of the viscous
/// limit at 10 per wavelength (6.3e-7 s against 2.9e-6 s): there the rate leads the discrete
/// prediction by 0.18%, and by 0.81% at the viscous limit with the scene's derived K (5e3 Pa;
/// both measured). The time error of the explicit step, not the operator, is that difference.
#[test]
fn shear_wave_decay_matches_the_discrete_operator_and_converges_at_second_order() {
    let mut errors = Vec::new();
    for n in [10, 20, 40] {
        let mut sets = resolution(n);
        sets.push("material.bulk_modulus=1e8".into());
        let o = run_scene("shear-wave", &sets);
        let (rate, discrete, exact) = (
            metric(&o, "decay_rate"),
            metric(&o, "decay_rate_discrete"),
            metric(&o, "decay_rate_expected"),
        );
        assert!(
            (rate / discrete - 1.0).abs() < 2e-3,
            "{n} per wavelength: {rate} vs discrete {discrete}"
        );
        errors.push((rate / exact - 1.0).abs());
        eprintln!(
            "{n} particles per wavelength: decay error {:.4}",
            rate / exact - 1.0
        );
    }
    let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
    eprintln!("observed orders {orders:?}");
    for q in orders {
        assert!(q >= 1.5, "observed order {q}");
    }
    assert!(errors[2] < 0.012, "40 per wavelength: {}", errors[2]);
}

#[test]
fn shear_wave_with_frozen_fibers_at_45_degrees_decays_with_a() {
    let mut sets = resolution(20);
    sets.extend(
        [
            "material.model=anisotropic",
            "material.eta11=1000",
            "material.eta22=30",
            "material.eta12=10",
            "material.bulk_modulus=1e9",
            "fibers.directions=[[1,0,1]]",
            "fibers.update=frozen",
        ]
        .map(String::from),
    );
    let o = run_scene("shear-wave", &sets);
    let a = 1000.0f64.powi(2) / (4000.0 - 30.0);
    assert!((metric(&o, "effective_viscosity") / a - 1.0).abs() < 1e-12);
    let (rate, discrete) = (metric(&o, "decay_rate"), metric(&o, "decay_rate_discrete"));
    // The fiber's normal stresses couple to a compression of order stress/K: with K = 1e9 Pa
    // that stays below the 0.2% time error.
    assert!((rate / discrete - 1.0).abs() < 3e-3, "{rate} vs {discrete}");
}

/// The η12 shear wave v1 = U sin(k x3) through fibers frozen along x1 (η22 = 50 η12, or 2η11
/// where that bound is lower), run with and without hourglass control.
fn eta12_shear_wave(ratio: f64, n: usize, hourglass: f64) -> run::RunOutcome {
    let eta12 = 100.0;
    let mut sets = resolution(n);
    // About 400 steps at every anisotropy (the viscous step ∝ h²/η11): the wave on a perfect
    // lattice is an eigenmode of the discrete operator, so its log-amplitude is a straight line
    // from the first step on and a short run measures its rate to round-off.
    let end = 1e-6 * (1e3 / ratio).min(10.0) * (20.0 / n as f64).powi(2);
    sets.extend([
        "material.model=anisotropic".to_string(),
        format!("material.eta11={:e}", ratio * eta12),
        format!("material.eta22={:e}", (50.0f64).min(2.0 * ratio) * eta12),
        format!("material.eta12={eta12:e}"),
        "fibers.directions=[[1,0,0]]".into(),
        "fibers.update=frozen".into(),
        format!("sph.hourglass={hourglass}"),
        format!("time.end={end:e}"),
    ]);
    run_scene("shear-wave", &sets)
}

/// Hourglass control leaves the η12 shear wave alone at every anisotropy: with fibers along x1
/// the wave is governed by η12 alone, and the stabiliser (scaled by the smallest modulus, 2η12
/// here) adds at most 1% to its decay at 20 and 40 particles per wavelength, at η11/η12 = 10,
/// 1e3 and 1e4 (the bound; scaled by λ_max it added +100% at 1e3 and 20 per wavelength,
/// ×11 at 1e4). The stabiliser-free run is the reference: it matches the lattice operator's
/// own decay η12 ĝ(k)²/ρ within the forward-Euler time error (λΔt/2 below 0.2%), which the
/// stabilised run is not compared with.
#[test]
fn hourglass_control_adds_under_one_percent_to_the_eta12_shear_wave_at_any_anisotropy() {
    for ratio in [10.0, 1e3, 1e4] {
        for n in [20, 40] {
            let on = eta12_shear_wave(ratio, n, fibersph::scene::DEFAULT_HOURGLASS);
            let off = eta12_shear_wave(ratio, n, 0.0);
            let (r_on, r_off) = (metric(&on, "decay_rate"), metric(&off, "decay_rate"));
            let eta12 = metric(&off, "effective_viscosity");
            assert!((eta12 / 100.0 - 1.0).abs() < 1e-12, "η* = {eta12}");
            let discrete = metric(&off, "decay_rate_discrete");
            eprintln!(
                "η11/η12 = {ratio:e}, {n} per wavelength: {r_on:.2}/s with hourglass control, {r_off:.2}/s without ({:+.3}%); lattice operator {discrete:.2}/s",
                100.0 * (r_on / r_off - 1.0)
            );
            assert!(
                (r_off / discrete - 1.0).abs() < 2e-3,
                "{r_off} vs {discrete}"
            );
            assert!(
                r_on >= r_off && r_on / r_off - 1.0 < 0.01,
                "η11/η12 = {ratio:e}, {n} per wavelength: {r_on} vs {r_off}"
            );
        }
    }
}

/// The viscous step limit counts the largest hourglass viscosity c_hg λ_max/2 (its sensor gives
/// it to the unresolved modes): Δt_v = 2C_v ρh²/(λ_max (1 + c_hg)), with λ_max = 2η11/3 from the
/// single-fiber spectrum {2η11/3, 2B, 2η12} of DESIGN §2.
#[test]
fn the_viscous_step_limit_includes_the_hourglass_viscosity() {
    let mut sets = resolution(20);
    sets.extend(
        [
            "material.model=anisotropic",
            "material.eta11=1e5",
            "material.eta22=5000",
            "material.eta12=100",
            "fibers.directions=[[1,0,0]]",
            "sph.hourglass=0.5",
        ]
        .map(String::from),
    );
    let s = scene::load("shear-wave", &sets).unwrap();
    let solver = fibersph::sim::setup::solver(&s).unwrap();
    let cfg = &solver.config;
    let lmax = 2.0 * 1e5 / 3.0;
    let expected = 2.0 * fibersph::sph::timestep::C_VISCOUS * 1500.0 * cfg.h * cfg.h / (lmax * 1.5);
    let got = solver.limits().viscous;
    // The eigenvalues come from a 6×6 symmetric solve: accurate to ~1e-15 of λ_max.
    assert!((got / expected - 1.0).abs() < 1e-12, "{got} vs {expected}");
}

#[test]
fn shear_wave_accepts_any_material_and_fiber_override() {
    for sets in [
        vec!["material.viscosity=7.5"],
        vec![
            "material.model=anisotropic",
            "material.eta11=5e4",
            "material.eta22=100",
            "material.eta12=20",
            "fibers.directions=[[1,0,0],[0,1,1],[1,1,1]]",
            "fibers.weights=[1,2,3]",
        ],
        vec![
            "material.model=anisotropic",
            "material.eta11=50",
            "material.eta22=199",
            "material.eta12=50",
            "fibers.directions=[[0,0,1]]",
            "particles.jitter=0.1",
        ],
        vec![
            "sph.kernel=cubic-spline",
            "sph.h_factor=1.2",
            "time.mass_scaling=10",
        ],
    ] {
        let mut s: Vec<String> = sets.iter().map(|x| x.to_string()).collect();
        // A few hundred steps at the stiffest case's viscous limit: enough to run every pass
        // with the override (the physics is the other tests').
        s.push("time.end=3e-6".into());
        let o = run_scene("shear-wave", &s);
        assert!(metric(&o, "max_speed").is_finite());
        assert!(o.summary["steps"].as_u64().unwrap() > 0);
    }
}

#[test]
fn taylor_green_energy_decays_within_two_percent() {
    let o = run_scene("taylor-green", &[]);
    let err = metric(&o, "energy_decay_rate_error");
    // 48 particles per wavelength: the smoothing error of the operator is about 1.4%.
    assert!(err.abs() < 0.02, "energy decay error {err}");
}

/// Kinetic energy relative to the mean motion, ½ Σ m |v − v̄|², J.
fn relative_kinetic_energy(p: &fibersph::sph::particles::Particles) -> f64 {
    let mass: f64 = p.m.iter().sum();
    let mean =
        p.v.iter()
            .zip(&p.m)
            .map(|(v, m)| *v * *m)
            .sum::<glam::DVec3>()
            / mass;
    p.v.iter()
        .zip(&p.m)
        .map(|(v, m)| 0.5 * m * (*v - mean).length_squared())
        .sum()
}

/// The same jittered anisotropic box, disturbed by a Taylor–Green velocity field, must come to
/// rest (relative to its mean motion, which momentum conservation keeps). No orientation
/// dissipates less than the smallest deviatoric Mandel eigenvalue 2μ_min of the stiffness
/// allows (τ:D ≥ 2μ_min D:D), here μ_min = B = η11η22/(4η11 − η22) = 7.56 Pa·s; and no
/// zero-mean field in the periodic box varies more slowly than its longest wave, k1 = 2π/L
/// (the jittered samples of the vortex hold some energy there). For the nearly incompressible
/// flow (Mach 4e-5) the energy therefore decays at least as exp(−2μ_min k1² t/ρ), with k1
/// replaced by the lattice operator's symbol ĝ(k1) at 8 particles per wavelength (the kernel's
/// smoothing: the continuum k1 is stricter than the discretisation can be).
#[test]
fn a_disturbed_jittered_box_comes_to_rest_at_least_as_fast_as_its_least_viscous_direction() {
    let sets = ["initial.velocity=taylor-green", "initial.amplitude=1e-3"].map(String::from);
    let s = scene::load("at-rest", &sets).unwrap();
    let start = fibersph::sim::setup::solver(&s).unwrap();
    let e0 = relative_kinetic_energy(start.particles());
    let o = run::run(&s, &opts(0)).unwrap();
    let e1 = relative_kinetic_energy(o.solver.particles());
    let (eta11, eta22, rho) = (1000.0, 30.0, 1500.0);
    let mu_min = eta11 * eta22 / (4.0 * eta11 - eta22);
    let cfg = &o.solver.config;
    let k = 2.0 * std::f64::consts::PI / 0.008;
    let g = fibersph::analysis::gradient_symbol(cfg.kernel, cfg.h, cfg.dx, k);
    let t = o.solver.time();
    let bound = (-2.0 * mu_min * g * g * t / rho).exp();
    eprintln!(
        "relative kinetic energy {e0:e} -> {e1:e}: ratio {:e}, bound {bound:e}",
        e1 / e0
    );
    assert!(
        e1 / e0 < bound,
        "ratio {:e} above the bound {bound:e}",
        e1 / e0
    );
}

/// Overrides for a short, non-trivial shear-wave run: jittered particles, two affine
/// anisotropic fibers, δ-SPH on, plus `extra`.
fn jittered_anisotropic_shear_wave(extra: &[&str]) -> Vec<String> {
    [
        "particles.jitter=0.2",
        "material.model=anisotropic",
        "material.eta11=2000",
        "material.eta22=40",
        "material.eta12=10",
        "fibers.directions=[[1,0,1],[0,1,0]]",
        "sph.density_diffusion=0.1",
        "time.end=1e-4",
    ]
    .iter()
    .chain(extra)
    .map(|s| s.to_string())
    .collect()
}

#[test]
fn linear_momentum_is_conserved_to_round_off() {
    // A non-trivial flow: jittered particles, affine anisotropic fibers, a shear wave, δ-SPH and
    // artificial viscosity on.
    let sets = jittered_anisotropic_shear_wave(&["sph.artificial_viscosity=0.5"]);
    for (name, sets) in [
        ("shear-wave", sets),
        ("taylor-green", vec!["time.end=1e-4".to_string()]),
        ("at-rest", vec![]),
    ] {
        let o = run_scene(name, &sets);
        let (drift, scale) = (metric(&o, "momentum_drift"), metric(&o, "momentum_scale"));
        // Antisymmetric pair forces cancel exactly but for the rounding of each sum.
        assert!(
            drift <= 1e-12 * scale.max(1e-12),
            "{name}: drift {drift:e} of {scale:e}"
        );
    }
}

#[test]
fn results_are_bitwise_identical_for_one_and_two_threads() {
    let sets = jittered_anisotropic_shear_wave(&[]);
    let s = scene::load("shear-wave", &sets).unwrap();
    let a = run::run(&s, &opts(1)).unwrap();
    let b = run::run(&s, &opts(2)).unwrap();
    assert_eq!(a.summary["threads"], 1);
    assert_eq!(b.summary["threads"], 2);
    let (pa, pb) = (&a.solver.state.particles, &b.solver.state.particles);
    assert_eq!(pa.x, pb.x);
    assert_eq!(pa.v, pb.v);
    assert_eq!(pa.rho, pb.rho);
    assert_eq!(pa.tau, pb.tau);
    assert_eq!(pa.fiber_dir, pb.fiber_dir);
    for (ra, rb) in a.history.iter().zip(&b.history) {
        assert_eq!(ra.kinetic_energy.to_bits(), rb.kinetic_energy.to_bits());
        assert_eq!(ra.momentum, rb.momentum);
    }
}

/// Mass scaling multiplies the inertia by S: the shear wave then decays S times slower, at the
/// lattice operator's η*ĝ(k)²/(Sρ) within the forward-Euler time error. At the scene's derived
/// K the viscous limit binds, and the step grows with S as the decay time does, so the error is
/// the unscaled wave's: 0.23% at 20 per wavelength with S = 1 and S = 4 (measured; at K = 1e8,
/// where the acoustic limit binds, 0.10% and 0.05%).
#[test]
fn mass_scaling_slows_the_shear_wave_s_times() {
    let o = run_scene("shear-wave", &["time.mass_scaling=4".into()]);
    assert!((metric(&o, "decay_rate") / metric(&o, "decay_rate_discrete") - 1.0).abs() < 3e-3);
}

/// A stiff K (1e8 Pa, the acoustic step 1.3e-6 s here) makes the acoustic limit the binding
/// one; the fixed step is 16 times above it.
#[test]
fn a_fixed_step_above_the_limit_is_warned_about_and_its_divergence_is_caught() {
    let s = scene::load(
        "shear-wave",
        &[
            "material.bulk_modulus=1e8".into(),
            "time.dt=2e-5".into(),
            "time.end=2e-3".into(),
        ],
    )
    .unwrap();
    let (_, pf) = fibersph::sim::preflight(&s).unwrap();
    assert!(
        pf.warnings
            .iter()
            .any(|w| w.contains("exceeds the acoustic limit")),
        "{:?}",
        pf.warnings
    );
    match run::run(&s, &opts(0)) {
        Err(Error::Diverged { step, message, .. }) => {
            assert!(
                step > 0 && message.contains("particle") && message.contains("binding limit"),
                "{message}"
            );
        }
        Err(e) => panic!("expected a divergence, got {e}"),
        Ok(_) => panic!("a step 16x above the acoustic limit must diverge"),
    }
}

/// δ-SPH diffuses density noise; without it the noise persists (it only rings acoustically).
/// K = 1e6 Pa keeps the 200 steps viscous-bound, a fraction of an acoustic period per step
/// (with the at-rest scene's derived K, whose acoustic step equals the viscous one, the 200
/// steps span enough acoustic periods for the viscosity alone to take the noise to a third).
#[test]
fn density_diffusion_smooths_density_noise() {
    let spread = |delta: f64| -> (f64, f64) {
        let s = scene::load(
            "at-rest",
            &[
                format!("sph.density_diffusion={delta}"),
                "particles.jitter=0".into(),
                "material.bulk_modulus=1e6".into(),
            ],
        )
        .unwrap();
        let mut solver = fibersph::sim::setup::solver(&s).unwrap();
        let n = solver.state.particles.len();
        for i in 0..n {
            // A deterministic ±0.1% checkerboard-like perturbation.
            let f = if (i * 7919) % 13 < 6 { 1.001 } else { 0.999 };
            solver.state.particles.rho[i] *= f;
        }
        solver.refresh_stress_state();
        let std = |s: &fibersph::sph::solver::Solver| {
            let p = &s.state.particles.rho;
            let mean = p.iter().sum::<f64>() / p.len() as f64;
            (p.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / p.len() as f64).sqrt() / mean
        };
        let before = std(&solver);
        for _ in 0..200 {
            solver.advance(f64::INFINITY);
        }
        (before, std(&solver))
    };
    let (b0, a0) = spread(0.0);
    let (b1, a1) = spread(0.1);
    assert_eq!(b0, b1);
    assert!(
        a1 < 0.3 * b1,
        "with delta = 0.1 the noise must shrink: {b1:e} -> {a1:e}"
    );
    assert!(
        a0 > 0.5 * b0,
        "without diffusion the noise stays: {b0:e} -> {a0:e}"
    );
}

/// Artificial viscosity damps an acoustic wave that the physical viscosity barely touches.
#[test]
fn artificial_viscosity_damps_acoustic_waves() {
    let energy = |alpha: f64| -> f64 {
        let s = scene::load(
            "shear-wave",
            &[
                "material.viscosity=1e-3".into(),
                "material.bulk_modulus=1e6".into(),
                format!("sph.artificial_viscosity={alpha}"),
                "time.end=2e-3".into(),
                "time.safety=1".into(),
            ],
        )
        .unwrap();
        let mut solver = fibersph::sim::setup::solver(&s).unwrap();
        // Turn the shear wave into a longitudinal one: v3 = U sin(kz).
        for v in solver.state.particles.v.iter_mut() {
            *v = glam::DVec3::new(0.0, 0.0, v.x);
        }
        let e0 = solver.kinetic_energy();
        // About 16 acoustic periods.
        while solver.state.time < 2e-3 {
            solver.advance(2e-3 - solver.state.time);
        }
        // Kinetic plus elastic energy would be conserved without dissipation; the kinetic part
        // alone oscillates, so compare the mean over the last steps instead.
        let mut acc = 0.0;
        for _ in 0..50 {
            solver.advance(f64::INFINITY);
            acc += solver.kinetic_energy();
        }
        acc / 50.0 / e0
    };
    let without = energy(0.0);
    let with = energy(1.0);
    assert!(
        without > 0.3,
        "the physical viscosity barely damps the wave: {without}"
    );
    assert!(
        with < 0.6 * without,
        "artificial viscosity must damp it: {with} vs {without}"
    );
}

#[test]
fn run_writes_history_and_summary_with_the_documented_keys() {
    let dir = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args([
            "run",
            "shear-wave",
            "--quiet",
            "--threads",
            "2",
            "--out",
            dir.path().to_str().unwrap(),
            "--set",
            "time.end=5e-5",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    for key in [
        "scene",
        "particles",
        "steps",
        "simulated_time",
        "wall_seconds",
        "particle_steps_per_second",
        "neighbors_per_particle",
        "threads",
        "dt_min",
        "dt_max",
        "binding_limit",
        "volume_error_max",
        "stage_seconds",
        "metrics",
        "resolved_scene",
    ] {
        assert!(!summary[key].is_null(), "summary.json lacks {key}");
    }
    for stage in ["neighbors", "gradient", "material", "forces", "integrate"] {
        assert!(summary["stage_seconds"][stage].as_f64().unwrap() >= 0.0);
    }
    assert_eq!(summary["threads"], 2);
    assert_eq!(summary["resolved_scene"]["time"]["end"], 5e-5);
    for key in ["decay_rate", "wavenumber", "decay_rate_expected"] {
        assert!(summary["metrics"][key].is_number(), "metrics lacks {key}");
    }
    let hist = std::fs::read_to_string(dir.path().join("history.csv")).unwrap();
    let header = hist.lines().next().unwrap();
    for col in [
        "time",
        "kinetic_energy",
        "viscous_power",
        "volume_error",
        "dt",
        "binding_limit",
        "amplitude",
    ] {
        assert!(
            header.split(',').any(|c| c == col),
            "history lacks {col}: {header}"
        );
    }
    assert!(hist.lines().count() > 3);

    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(["check", "taylor-green", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let check: Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "particles",
        "dt_limits",
        "dt",
        "binding_limit",
        "predicted_steps",
        "memory_bytes",
    ] {
        assert!(!check[key].is_null(), "check --json lacks {key}");
    }
    assert_eq!(check["particles"], 48 * 48 * 6);
    // The box starts at rest with no acceleration: the force limit is infinite, which JSON
    // writes as null; the two finite limits are positive, the report names the smaller as
    // binding, and the step it reports does not exceed it.
    assert!(check["dt_limits"]["force"].is_null());
    let (ac, vi) = (
        check["dt_limits"]["acoustic"].as_f64().unwrap(),
        check["dt_limits"]["viscous"].as_f64().unwrap(),
    );
    assert!(ac > 0.0 && vi > 0.0);
    let dt = check["dt"].as_f64().unwrap();
    assert!(dt > 0.0 && dt <= ac.min(vi), "dt {dt} against {ac}, {vi}");
    assert_eq!(
        check["binding_limit"],
        if ac < vi { "acoustic" } else { "viscous" }
    );
}

/// The solver and its parts can move between threads (rayon workers, a future async front end).
#[test]
fn the_solver_is_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<fibersph::sph::solver::Solver>();
    check::<fibersph::scene::Scene>();
    check::<fibersph::walls::Wall>();
}
