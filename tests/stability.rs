//! Where the explicit method fails, and what fibersph does about it: each test provokes the
//! failure and checks the guard (the message, the exit status, the files left behind); the
//! disk's clumping and the cubic spline's pairing provoke theirs in the extended tier.

use fibersph::output::snapshot::{list_snapshots, Snapshot};

use crate::common::{
    fibersph, isotropic_disk, metric, run_scene, stderr, summary, whole_run_mass_scaling,
};

#[test]
fn a_fixed_step_above_the_explicit_limit_diverges_and_stops_with_a_named_error() {
    let scene = fibersph::scene::load("shear-wave", &[]).unwrap();
    let (_, pf) = fibersph::sim::preflight(&scene).unwrap();
    let (name, limit) = pf.dt_limits.binding();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    // Twenty times the binding limit: the shortest mode is amplified at every step.
    let dt = format!("time.dt={:e}", 20.0 * limit);
    let o = fibersph(&[
        "run",
        "shear-wave",
        "--set",
        &dt,
        "--set",
        "time.end=1.0",
        "--set",
        &format!("output.snapshot_interval={:e}", 100.0 * limit),
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains(&format!("exceeds the {name} limit")),
        "the pre-flight warning: {e}"
    );
    for part in ["run diverged at step", "particle", "binding limit"] {
        assert!(e.contains(part), "`{part}` missing: {e}");
    }
    // Every snapshot written before the divergence is readable, and history.csv holds the
    // rows up to it.
    let snaps = list_snapshots(&run);
    assert!(snaps.len() >= 2, "{snaps:?}");
    for (_, p) in &snaps {
        let s = Snapshot::read(p).unwrap();
        assert!(s.particles.v.iter().all(|v| v.is_finite()));
    }
    assert!(
        std::fs::read_to_string(run.join("history.csv"))
            .unwrap()
            .lines()
            .count()
            >= 2
    );
}

#[test]
fn the_automatic_step_stays_stable_at_an_anisotropy_of_ten_thousand() {
    // A shear wave through a fiber suspension with eta11/eta12 = 1e4, fibers at 45 degrees in
    // the shear plane (the stiffest coupling); 3000 automatic steps.
    let sets: Vec<String> = [
        "material.model=\"anisotropic\"",
        "material.eta11=1.0e6",
        "material.eta22=100.0",
        "material.eta12=100.0",
        "fibers.directions=[[1.0, 0.0, 1.0]]",
    ]
    .map(String::from)
    .to_vec();
    let scene = fibersph::scene::load("shear-wave", &sets).unwrap();
    let (_, pf) = fibersph::sim::preflight(&scene).unwrap();
    assert_eq!(pf.binding_limit.as_str(), "viscous");
    let mut sets = sets;
    sets.push(format!("time.end={:e}", 3000.0 * pf.dt));
    let o = run_scene("shear-wave", &sets);
    assert!(o.summary["steps"].as_u64().unwrap() >= 2900);
    // The amplitude decays and never grows (a growing mode is the instability).
    let k = o.columns.iter().position(|c| *c == "amplitude").unwrap();
    let amp: Vec<f64> = o.history.iter().map(|r| r.extra[k]).collect();
    assert!(amp.iter().all(|a| a.is_finite()));
    assert!(
        amp.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-9)),
        "{amp:?}"
    );
    assert!(amp.last().unwrap() < &(0.99 * amp[0]));
}

#[test]
fn a_soft_bulk_modulus_is_reported_once_and_fails_when_the_scene_asks() {
    let dir = tempfile::tempdir().unwrap();
    let s = whole_run_mass_scaling("squeeze-flow");
    let base = [
        "run",
        "squeeze-flow",
        "--set",
        "squeeze.h0_over_h=1.2",
        "--set",
        &s,
        "--set",
        "material.bulk_modulus=10",
        "--quiet",
        "--out",
    ];
    let warn = dir.path().join("warn");
    let mut a = base.to_vec();
    a.push(warn.to_str().unwrap());
    let o = fibersph(&a);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert_eq!(e.matches("exceeds limits.volume_error").count(), 1, "{e}");
    assert!(summary(&warn)["volume_error_max"].as_f64().unwrap() > 0.05);

    let fail = dir.path().join("fail");
    let mut a = base.to_vec();
    a.push(fail.to_str().unwrap());
    a.extend(["--set", "limits.action=\"error\""]);
    let o = fibersph(&a);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("exceeds limits.volume_error = 5%") && e.contains("bulk_modulus"),
        "{e}"
    );
    assert!(fail.join("history.csv").exists());
}

#[test]
fn too_much_mass_scaling_is_reported_by_the_inertia_monitor() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let o = fibersph(&[
        "run",
        "squeeze-flow",
        "--set",
        "squeeze.h0_over_h=1.2",
        "--set",
        "time.mass_scaling=1e6",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("exceeds limits.kinetic_to_viscous"), "{e}");
    let ratio = summary(&run)["metrics"]["kinetic_to_viscous"]
        .as_f64()
        .unwrap();
    assert!(ratio > 1.0, "{ratio}");
    // The mass scaling the whole squeeze derives (S = 0.1/Re) stays below the limit.
    let ok = dir.path().join("ok");
    let s = whole_run_mass_scaling("squeeze-flow");
    let o = fibersph(&[
        "run",
        "squeeze-flow",
        "--set",
        "squeeze.h0_over_h=1.2",
        "--set",
        &s,
        "--quiet",
        "--out",
        ok.to_str().unwrap(),
    ]);
    assert!(!stderr(&o).contains("kinetic_to_viscous"), "{}", stderr(&o));
}

/// A plunger closing at 3 m/s: with a soft K and a large S (2.5e4 Pa and 10, the lubricated
/// squeeze's values at 1 mm/s) the acoustic step lets the plunger pass the particles' contact
/// layer within a step, and the run reports the leak (and stops with `limits.action =
/// "error"`). The guard is the derived numerics, which follow the plunger's speed: K = 3.25e7 Pa
/// and S = 1 here, whose acoustic step holds the contact, no particle leaks.
#[test]
fn a_plunger_too_fast_for_the_contact_leaks_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let args = |extra: &[&str]| {
        let mut a = vec![
            "run",
            "squeeze-flow",
            "--set",
            "squeeze.h0_over_h=1.3",
            "--set",
            "walls[1].velocity=[0, 0, -3.0]",
            "--quiet",
            "--out",
            run.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let soft = [
        "--set",
        "material.bulk_modulus=2.5e4",
        "--set",
        "time.mass_scaling=10",
    ];
    let a = args(&soft);
    let o = fibersph(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(
        e.contains("particles were found outside the mold or inside a tool"),
        "{e}"
    );
    assert!(summary(&run)["leaks"].as_u64().unwrap() > 0);
    let a = args(&[&soft[..], &["--set", "limits.action=\"error\""]].concat());
    let o = fibersph(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    // On the derived K and S.
    let a = args(&[]);
    let o = fibersph(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&run)["leaks"].as_u64().unwrap(), 0);
}

/// The isotropic disk fill: the radially stretching flow behind the front pulls particles into
/// pairs and clumps (tensile instability), measured as the fraction of particles whose nearest
/// neighbour is closer than dx/2 (0 on the initial lattice) and the closest pair. Without
/// shifting, to 40% fill (t = 0.4 s): 16.8% and coincident pairs (2e-11 dx). With the scene's
/// shifting (A = 10 at the speed rate), to 0.4 s: 1.0%, closest 0.41 dx; the same shifting
/// without its free-surface rule (no shift where tr M <= 2.7) left 7.2% and coincident pairs.
/// With shifting the fraction is a count of a few pairs behind the front, in groups of eight
/// (the charge lattice's symmetry about the gate axis), and it comes and goes: sampled every
/// 0.02 s from 0.2 to 0.44 s it is 0.4% to 1.2% (16 to 48 particles). The shifted run read
/// here is the whole fill to 73% (t = 0.72 s), which the isotropic disk tests share
/// ([`isotropic_disk`]): the guard holds over a longer stretch than the failure needs to show.
/// Returns its (close fraction, closest pair / dx).
fn shifted_disk_pairs() -> (f64, f64) {
    let shipped = pairs(isotropic_disk());
    // No pair closer than 0.1 dx (the `limits.close_pairs` criterion) and under a tenth of the
    // unshifted run's measured 16.8% (the extended test below holds the tenth against that
    // run itself): the largest value sampled to 0.44 s, 1.2%, is a fourteenth of it; measured
    // at the whole fill's end, 0.25% and 0.32 dx.
    assert!(shipped.1 > 0.1, "paired with shifting: {shipped:?}");
    assert!(
        shipped.0 < 0.1 * 0.168,
        "clumped with shifting: {shipped:?}"
    );
    shipped
}

/// A run's close-pair fraction (a neighbour within dx/2) and closest pair / dx.
fn pairs(o: &fibersph::sim::run::RunOutcome) -> (f64, f64) {
    (
        metric(o, "close_pair_fraction"),
        metric(o, "min_pair_distance_over_dx"),
    )
}

/// The shifted fill does not clump ([`shifted_disk_pairs`]); it reads the shared fill only.
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn particle_shifting_keeps_the_disk_s_radial_stretching_from_clumping() {
    let shipped = shifted_disk_pairs();
    eprintln!("disk clumping (close fraction, closest pair / dx) with the scene's shifting to 0.72 s: {shipped:?}");
}

/// The failure itself: without shifting the fill clumps, over 5% of the particles with a
/// neighbour closer than dx/2 and a pair within 0.1 dx, and the shifted fill has under a tenth
/// of its close fraction. The extended tier: the unshifted run to 0.4 s (about 190 s beside
/// another test here) shows the failure the long tier's guard above is for.
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn without_particle_shifting_the_disk_s_radial_stretching_clumps() {
    let unshifted = run_scene(
        "center-gated-disk",
        &[
            "material.model=\"newtonian\"".to_string(),
            "material.viscosity=10.0".to_string(),
            "time.end=0.4".to_string(),
            "sph.shifting=0".to_string(),
        ],
    );
    let (without, shipped) = (pairs(&unshifted), shifted_disk_pairs());
    eprintln!("disk clumping (close fraction, closest pair / dx): without shifting to 0.4 s {without:?}, with the scene's to 0.72 s {shipped:?}");
    assert!(without.0 > 0.05, "clumping without shifting: {without:?}");
    assert!(without.1 < 0.1, "no pairs without shifting: {without:?}");
    assert!(
        shipped.0 < 0.1 * without.0,
        "with shifting {shipped:?}, without {without:?}"
    );
}

/// Pairing at a high neighbour count: the Newtonian lubricated squeeze to h0/h = 1.5 at
/// h = 2 dx (about 270 neighbours in the support, against 75 at the default 1.3 dx). With the
/// default hourglass control both kernels pair: measured, closest pair 0.0022 dx (cubic spline)
/// and 0.019 dx (Wendland C2), 28% and 24% of the particles with a neighbour closer than dx/2
/// (1% and 3% at h = 1.3 dx). In fibersph's formulation (corrected gradients, continuity
/// density) the pairs are the zero-energy modes that the corrected gradient cannot see, so the
/// Wendland kernel's positive spectrum does not prevent them; hourglass control 1.0 keeps both
/// kernels apart (0.63 and 0.66 dx, no close pairs). The run warns when more than
/// `limits.close_pairs` (0.15) of the particles have a neighbour closer than dx/2 and the closest
/// pair is below 0.1 dx; no shipped scene meets both. All at the scene's earlier K = 2.5e4 Pa
/// and S = 10, where this was measured: on the Newtonian variant's derived K = 3.75e3 and S = 55
/// (576 steps) the cubic spline still pairs (closest 0.023 dx) but 13% of the particles have
/// a close neighbour, under the warning's 15%.
/// `kernel` (a `sph.kernel` override) pairs with the default control, and the run warns;
/// hourglass control 1.0 keeps it apart.
fn pairing_at_h_2dx(kernel: &str) {
    let base = [
        "material.model=\"newtonian\"",
        "material.viscosity=10",
        "material.bulk_modulus=2.5e4",
        "time.mass_scaling=10",
        "squeeze.h0_over_h=1.5",
        "sph.h_factor=2.0",
    ];
    let run = |extra: &[&str]| {
        let sets: Vec<String> = base.iter().chain(extra).map(|s| s.to_string()).collect();
        let o = run_scene("squeeze-flow", &sets);
        let m = &o.summary["metrics"];
        (
            m["min_pair_distance_over_dx"].as_f64().unwrap(),
            m["close_pair_fraction"].as_f64().unwrap(),
        )
    };
    // A pair closer than dx/10 is a collapse: the initial lattice's closest pair is dx, and
    // the squeeze's affine compression to h0/h = 1.5 brings it to 2/3 dx.
    // With the default control, through the CLI: the run warns.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut args = vec![
        "run",
        "squeeze-flow",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    for s in base.iter().chain([&kernel]) {
        args.extend(["--set", s]);
    }
    let o = fibersph(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("have paired"), "{}", stderr(&o));
    let m = &summary(&out)["metrics"];
    let paired = m["min_pair_distance_over_dx"].as_f64().unwrap();
    let close = m["close_pair_fraction"].as_f64().unwrap();
    assert!(paired < 0.1, "{kernel}: closest pair {paired} dx");
    assert!(close > 0.15, "{kernel}: close pairs {close}");
    let (apart, close) = run(&[kernel, "sph.hourglass=1.0"]);
    assert!(
        apart > 0.4,
        "{kernel} with control: closest pair {apart} dx"
    );
    assert!(close < 0.01, "{kernel} with control: close pairs {close}");
}

/// The default kernel, Wendland C2 ([`pairing_at_h_2dx`]).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn at_a_high_neighbour_count_particles_pair_and_hourglass_control_keeps_them_apart() {
    pairing_at_h_2dx("sph.kernel=\"wendland-c2\"");
}

/// The cubic spline ([`pairing_at_h_2dx`]). The extended tier: its two runs at about 270
/// neighbours are half of the test above's 337 s beside another test here, when it held both
/// kernels.
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn at_a_high_neighbour_count_the_cubic_spline_pairs_too_and_hourglass_control_keeps_it_apart() {
    pairing_at_h_2dx("sph.kernel=\"cubic-spline\"");
}

/// Tensile instability in the free extension of a bar (`tests/scenes/bar-extension.toml`): a
/// continuum bar coasts, its middle's stretch rate decaying from 10/(1 + 10 t) (free coasting)
/// only by the viscous stress, and it thins but stays whole.
///
/// Without particle shifting the particle bar does so at first (its middle at 0.99 of free
/// coasting at t = 0.03 s), then the layers across it, 1.45 dx apart, pull into pairs: the
/// middle's stretch rate falls to zero by t = 0.06 s and the bar tears into slabs that fly apart
/// (measured: 12 pieces at t = 0.3 s). The run reports it: every summary counts the fluid's
/// pieces (`fragments`, groups connected within the kernel support), and a run that ends in
/// more pieces than it started with warns, or fails with `limits.action = "error"`.
///
/// With the default shifting (A = 100, diffusivity A h² |D| Δt) the bar stays in one piece to
/// t = 0.3 s, 2.8 times its length, and its middle keeps stretching: measured 0.99, 0.96, 0.93,
/// 0.91, 0.86, 0.82 of free coasting at t = 0.03, 0.06, 0.12, 0.18, 0.21, 0.3 s, width 1.75 →
/// 0.95 mm; 1.8% of the particles closer than dx/2 at the end, closest 0.19 dx.
#[test]
fn a_stretching_bar_stays_whole_with_the_default_shifting_and_tears_without_it() {
    let scene = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/scenes/bar-extension.toml"
    );
    let dir = tempfile::tempdir().unwrap();
    let run = |sets: &[&str], name: &str| {
        let out = dir.path().join(name);
        let mut args = vec!["run", scene, "--quiet", "--out", out.to_str().unwrap()];
        for s in sets {
            args.extend(["--set", s]);
        }
        let o = fibersph(&args);
        (o, out)
    };
    // The middle's stretch rate (mean ∂v_x/∂x within 1 mm of the centre) over free coasting, at
    // every snapshot after the first step.
    let coasting = |out: &std::path::Path| -> Vec<(f64, f64)> {
        list_snapshots(out)
            .iter()
            .map(|(_, p)| Snapshot::read(p).unwrap())
            .filter(|s| s.time > 0.0)
            .map(|s| {
                let p = &s.particles;
                let xc = p.x.iter().map(|x| x.x).sum::<f64>() / p.x.len() as f64;
                let mid: Vec<f64> = (0..p.x.len())
                    .filter(|&i| (p.x[i].x - xc).abs() < 1e-3)
                    .map(|i| p.l[i].x_axis.x)
                    .collect();
                let rate = mid.iter().sum::<f64>() / mid.len() as f64;
                (s.time, rate * (1.0 + 10.0 * s.time) / 10.0)
            })
            .collect()
    };

    let (o, out) = run(&[], "default");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let m = &summary(&out)["metrics"];
    assert_eq!(m["fragments"].as_u64(), Some(1), "{}", stderr(&o));
    // Not paired: below the `limits.close_pairs` criterion (a pair under 0.1 dx).
    assert!(
        m["min_pair_distance_over_dx"].as_f64().unwrap() > 0.1,
        "{m}"
    );
    let ratios = coasting(&out);
    assert!(ratios.len() >= 9, "{ratios:?}");
    for (t, r) in &ratios {
        // The viscous stress only slows the coasting (a little above 1 is the corrected
        // gradient's error on the stretched packing); a torn middle falls to 0.
        assert!(*r > 0.7 && *r < 1.02, "t = {t}: {r} of free coasting");
    }

    let (o, out) = run(&["sph.shifting=0"], "unshifted");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let torn = summary(&out)["metrics"]["fragments"].as_u64().unwrap();
    assert!(torn >= 4, "pieces without shifting: {torn}");
    assert!(
        stderr(&o).contains("pieces at the end (1 at the start)"),
        "{}",
        stderr(&o)
    );
    let last = *coasting(&out).last().unwrap();
    assert!(last.1.abs() < 0.1, "torn middle still stretching: {last:?}");
    let (o, _) = run(&["sph.shifting=0", "limits.action=\"error\""], "strict");
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
}
