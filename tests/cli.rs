//! The `fibersph` binary as a user runs it: exit codes, messages, files written.

use std::process::Command;

use crate::common::{fibersph, stderr, stdout, summary, whole_run_mass_scaling};
use glam::DVec3;

#[test]
fn scenes_lists_every_builtin_with_a_description() {
    let o = fibersph(&["scenes"]);
    assert!(o.status.success());
    let out = String::from_utf8(o.stdout).unwrap();
    for b in fibersph::scene::builtin::SCENES {
        let line = out
            .lines()
            .find(|l| l.starts_with(b.name))
            .unwrap_or_else(|| panic!("{} not listed", b.name));
        assert!(line.len() > b.name.len() + 20, "{line}");
    }
}

#[test]
fn element_writes_csv_and_png_with_overrides() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("shear.csv");
    let png = dir.path().join("shear.png");
    let o = fibersph(&[
        "element",
        "simple-shear",
        "--out",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
        "--set",
        "material.eta11=2000",
        "--set",
        "fibers.directions=[[1,0,0],[0,1,0]]",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.lines().next().unwrap().contains("fiber1_z"));
    assert_eq!(text.lines().count(), 2001, "header + one row per increment");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // No temporary files are left behind.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn bad_input_exits_2_with_a_named_error_and_no_panic() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "kind = \"element\"\n[material]\nmodel = \"anisotropic\"\n",
    )
    .unwrap();
    for args in [
        vec!["element", bad.to_str().unwrap()],
        vec!["element", "no-such-scene"],
        vec!["element", "simple-shear", "--set", "material.eta11"],
        vec!["element", "simple-shear", "--set", "material.eta11=[1,"],
        vec![
            "element",
            "simple-shear",
            "--set",
            "element.segment[9].steps=1",
        ],
        vec!["element", "simple-shear", "--set", "material.eta22=5000"],
        vec!["check", "simple-shear", "--set", "fibers.weights=[1, 2]"],
    ] {
        let o = fibersph(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(
            e.starts_with("error: ") && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
    let o = fibersph(&["element", bad.to_str().unwrap()]);
    assert!(
        stderr(&o).contains("missing key `material.density`"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_diverging_run_exits_1_and_leaves_existing_output_intact() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("out.csv");
    std::fs::write(&csv, "previous results\n").unwrap();
    // F11 = exp(5 t) overflows f64 after t ≈ 142 s.
    let o = fibersph(&[
        "element",
        "fiber-elongation",
        "--out",
        csv.to_str().unwrap(),
        "--set",
        "element.segment=[{velocity_gradient = [[5,0,0],[0,-2.5,0],[0,0,-2.5]], duration = 300.0, steps = 300}]",
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("run diverged at step") && e.contains("not finite"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), "previous results\n");
}

#[test]
fn check_validates_without_running() {
    let o = fibersph(&["check", "transverse-uniaxial-stress", "--resolved"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8(o.stdout).unwrap();
    assert!(
        out.contains("1000 increments") && out.contains("uniaxial_stress") && out.ends_with("ok\n"),
        "{out}"
    );
}

/// The squeeze scene, short (with the whole squeeze's mass scaling), with a snapshot every
/// 0.01 s (about 60 in all).
fn squeeze_short() -> Vec<String> {
    [
        "squeeze-flow",
        "--set",
        "squeeze.h0_over_h=1.2",
        "--set",
        "output.snapshot_interval=0.01",
        "--set",
        &whole_run_mass_scaling("squeeze-flow"),
    ]
    .map(String::from)
    .to_vec()
}

fn last_snapshot(dir: &std::path::Path) -> (u64, std::path::PathBuf) {
    fibersph::output::snapshot::list_snapshots(dir)
        .pop()
        .expect("at least one snapshot")
}

/// (Long tier since the signal stops' bitwise test joined the fast tier: the two are the
/// fast tier's slowest, 54 s and 40 s here.)
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn a_run_killed_at_an_arbitrary_moment_restarts_to_the_same_final_state_bitwise() {
    use fibersph::output::snapshot::Snapshot;
    let base = tempfile::tempdir().unwrap();
    let (full, cut) = (base.path().join("full"), base.path().join("cut"));
    let args = |out: &std::path::Path| -> Vec<String> {
        let mut a: Vec<String> = vec!["run".into()];
        a.extend(squeeze_short());
        a.extend(["--quiet", "--threads", "2", "--out"].map(String::from));
        a.push(out.to_str().unwrap().into());
        a
    };
    let o = Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args(&full))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));

    // Kill a second run with SIGKILL once a third of its snapshots exist, at a moment the test
    // does not choose (the snapshot writer may be mid-file).
    let total = last_snapshot(&full).0;
    let mut child = Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args(&cut))
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(600);
    while fibersph::output::snapshot::list_snapshots(&cut).len() < (total / 3) as usize {
        assert!(
            std::time::Instant::now() < deadline,
            "the run made no progress"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before the kill"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL on unix
    child.wait().unwrap();
    // Every snapshot written before the kill is complete and readable.
    let before = fibersph::output::snapshot::list_snapshots(&cut);
    assert!((before.len() as u64) < total, "killed before the end");
    for (_, p) in &before {
        Snapshot::read(p).unwrap_or_else(|e| panic!("{e}"));
    }
    crate::common::assert_restart_ends_as(&args(&cut), &cut, &full, "SIGKILL");
    // The restarted run's history continues the interrupted one's.
    assert_eq!(
        std::fs::read_to_string(full.join("history.csv")).unwrap(),
        std::fs::read_to_string(cut.join("history.csv")).unwrap()
    );
}

#[test]
fn snapshots_have_the_documented_layout_and_export_to_vtu() {
    use fibersph::output::snapshot::Snapshot;
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let s = whole_run_mass_scaling("squeeze-flow");
    let o = fibersph(&[
        "run",
        "squeeze-flow",
        "--set",
        "squeeze.h0_over_h=1.02",
        "--set",
        &s,
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let list = fibersph::output::snapshot::list_snapshots(&run);
    // Index 0 at t = 0, one per tenth of the run, one at the end.
    assert!((11..=12).contains(&list.len()), "{list:?}");
    let first = Snapshot::read(&list[0].1).unwrap();
    let last = Snapshot::read(&list.last().unwrap().1).unwrap();
    assert_eq!(first.time, 0.0);
    let summary = summary(&run);
    assert_eq!(last.time, summary["simulated_time"].as_f64().unwrap());
    assert_eq!(last.step, summary["steps"].as_u64().unwrap());
    assert_eq!(last.wall_names, ["bottom", "plunger"]);
    assert_eq!(last.particles.np, 8);
    // The scene attribute is the resolved scene, loadable as it is.
    let again = fibersph::scene::from_str(
        &last.scene,
        "(snapshot)",
        fibersph::scene::SceneSource::Builtin("squeeze-flow"),
        &[],
    );
    assert!(again.is_ok(), "{:?}", again.err());
    let xdmf = std::fs::read_to_string(run.join("fibersph.xdmf")).unwrap();
    assert_eq!(xdmf.matches("<Grid Name=\"step").count(), list.len());
    assert!(xdmf.contains("snapshots/000000.h5:/particles/position"));

    let o = fibersph(&["export", "vtk", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let vtu = run
        .join("vtk")
        .join(format!("{:06}.vtu", list.last().unwrap().0));
    let text = std::fs::read_to_string(&vtu).unwrap();
    for field in [
        "velocity",
        "pressure",
        "density",
        "stress",
        "a2",
        "id",
        "fiber_direction",
    ] {
        assert!(
            text.contains(&format!("Name=\"{field}\"")),
            "{field} missing"
        );
    }
    let pvd = std::fs::read_to_string(run.join("vtk").join("fibersph.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet ").count(), list.len());
    for field in ["a2_eigenvalues", "a2_principal_1"] {
        assert!(
            text.contains(&format!("Name=\"{field}\"")),
            "{field} missing"
        );
    }

    // The orientation for structural analysis. At t = 0 every particle carries the scene's
    // population, so a2 is the same everywhere: the interpolation (weights summing to one)
    // must return it at every point inside, and flag the points beyond the charge and in the
    // plunger's solid as outside.
    let a0 = first.particles.fibers(0).a2();
    let (lam0, e0) = a0.principal();
    let pts = dir.path().join("points.csv");
    let (lo, hi) = first
        .particles
        .x
        .iter()
        .fold((DVec3::splat(1.0), DVec3::splat(-1.0)), |(a, b), p| {
            (a.min(*p), b.max(*p))
        });
    let mid = 0.5 * (lo + hi);
    let inside = [mid, lo + 0.25 * (hi - lo), DVec3::new(hi.x, mid.y, mid.z)];
    let outside = [
        DVec3::new(hi.x + 0.01, mid.y, mid.z),
        DVec3::new(mid.x, mid.y, hi.z + 0.01),
    ];
    let mut csv = String::from("x, y, z\n");
    for p in inside.iter().chain(&outside) {
        csv.push_str(&format!("{:e}, {:e}, {:e}\n", p.x, p.y, p.z));
    }
    std::fs::write(&pts, csv).unwrap();
    let out = dir.path().join("at.csv");
    let o = fibersph(&[
        "export",
        "points",
        run.to_str().unwrap(),
        "--at",
        pts.to_str().unwrap(),
        "--snapshot",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("5 points, 3 inside"), "{}", stdout(&o));
    let mut rd = csv::Reader::from_path(&out).unwrap();
    let head: Vec<String> = rd.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(head, fibersph::output::export::POINT_COLUMNS);
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    for (k, rec) in rd.records().enumerate() {
        let rec = rec.unwrap();
        let v = |name: &str| rec[col(name)].parse::<f64>().unwrap();
        if k < inside.len() {
            assert_eq!(&rec[col("inside")], "1", "row {k}");
            // Round-off of a weighted sum of ~60 equal values (the CSV keeps 10 digits).
            for (name, want) in [
                ("a11", a0.xx),
                ("a22", a0.yy),
                ("a33", a0.zz),
                ("a12", a0.xy),
                ("a2_e1", lam0[0]),
                ("a2_e2", lam0[1]),
                ("p1_x", e0[0].x),
                ("p1_y", e0[0].y),
            ] {
                assert!(
                    (v(name) - want).abs() < 1e-8,
                    "row {k} {name} {} != {want}",
                    v(name)
                );
            }
            assert!(v("speed").abs() < 1e-12, "row {k}: at rest");
        } else {
            assert_eq!(&rec[col("inside")], "0", "row {k}");
            assert!(v("a11").is_nan() && v("pressure").is_nan(), "row {k}");
        }
    }
    // The grid: the particles' box grown by h, spacing dx/2; the points inside cover the
    // charge's volume (within the half-fill surface's offset, a layer of about dx/2 on each
    // face: 25% on a 2 mm charge at dx = 0.33 mm is not resolved, so the bound is loose).
    let vti = dir.path().join("grid.vti");
    let dx = 0.5 * (first.particles.m[0] / first.particles.rho[0]).cbrt();
    let o = fibersph(&[
        "export",
        "grid",
        run.to_str().unwrap(),
        "--spacing",
        &format!("{dx:e}"),
        "--snapshot",
        "0",
        "--out",
        vti.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&vti).unwrap();
    assert!(text.contains("<ImageData") && text.contains("Name=\"a2_eigenvalues\""));
    let msg = stdout(&o);
    let inside_points: f64 = msg
        .split(", ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{msg}"));
    let volume: f64 = first
        .particles
        .m
        .iter()
        .zip(&first.particles.rho)
        .map(|(m, r)| m / r)
        .sum();
    let ratio = inside_points * dx.powi(3) / volume;
    assert!(
        (0.75..1.5).contains(&ratio),
        "grid volume / charge volume {ratio}"
    );
}

#[test]
fn truncated_or_foreign_snapshots_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let o = fibersph(&["run", "at-rest", "--quiet", "--out", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (_, good) = last_snapshot(&run);
    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.path().join("truncated.h5");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let foreign = dir.path().join("foreign.h5");
    let mut b = hdf5_pure::FileBuilder::new();
    b.create_dataset("data").with_f64_data(&[1.0, 2.0]);
    b.write(&foreign).unwrap();
    let text = dir.path().join("text.h5");
    std::fs::write(&text, "not hdf5").unwrap();
    for (file, expect) in [
        (&truncated, "snapshot"),
        (&foreign, "not a fibersph snapshot"),
        (&text, "not a readable HDF5 file"),
    ] {
        let o = fibersph(&[
            "run",
            "at-rest",
            "--quiet",
            "--out",
            dir.path().join("again").to_str().unwrap(),
            "--restart",
            file.to_str().unwrap(),
        ]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(e.contains(expect) && !e.contains("panicked"), "{e}");
    }
    // A snapshot of another scene does not fit.
    let o = fibersph(&[
        "run",
        "squeeze-flow",
        "--quiet",
        "--out",
        dir.path().join("other").to_str().unwrap(),
        "--restart",
        good.to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("restart with the scene the run used"), "{e}");
    // Export of a folder with a broken snapshot names the file.
    let broken = dir.path().join("broken");
    std::fs::create_dir_all(broken.join("snapshots")).unwrap();
    std::fs::copy(&truncated, broken.join("snapshots").join("000000.h5")).unwrap();
    let o = fibersph(&["export", "vtk", broken.to_str().unwrap()]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("000000.h5") && !e.contains("panicked"), "{e}");
}

#[test]
fn report_draws_the_history_and_the_disk_bottom_views() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("disk");
    // A fill draws its report at the end of the run (no --report needed).
    let o = fibersph(&[
        "run",
        "center-gated-disk",
        "--set",
        "material.model=\"newtonian\"",
        "--set",
        "material.viscosity=10.0",
        "--set",
        "time.end=0.2",
        // The pictures need a fill to 17%, not its accuracy: the disk study's S = 60 point
        // takes a quarter of the steps of the scene's S = 15.
        "--set",
        "time.mass_scaling=60",
        // Six snapshots: enough for the 17% view and the fill-time contours.
        "--set",
        "output.snapshot_interval=0.04",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("pictures to"), "{}", stdout(&o));
    let png = |dir: &std::path::Path, name: &str| {
        let bytes = std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
    };
    for name in [
        "energy.png",
        "inertia.png",
        "dt.png",
        "press_force.png",
        "fill_fraction.png",
        "front_radius.png",
        "disk_speed_17.png",
        "disk_pressure_17.png",
        "view_bottom_speed.png",
        "view_bottom_pressure.png",
        "view_side_speed.png",
        "fill_time_bottom.png",
    ] {
        png(&run.join("report"), name);
    }
    // Two runs side by side (the same fill twice: the layout, not the physics).
    let other = dir.path().join("disk-again");
    std::fs::create_dir_all(other.join("snapshots")).unwrap();
    for (_, p) in fibersph::output::snapshot::list_snapshots(&run) {
        std::fs::copy(&p, other.join("snapshots").join(p.file_name().unwrap())).unwrap();
    }
    std::fs::copy(run.join("history.csv"), other.join("history.csv")).unwrap();
    let cmp = dir.path().join("compare");
    let o = fibersph(&[
        "report",
        "--compare",
        run.to_str().unwrap(),
        other.to_str().unwrap(),
        "--out",
        cmp.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    png(&cmp, "compare_speed.png");
    png(&cmp, "compare_pressure.png");
    // A folder without a run is a named error; so is --compare with one run.
    let o = fibersph(&["report", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no history.csv"), "{}", stderr(&o));
    let o = fibersph(&["report", "--compare", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("two or more"), "{}", stderr(&o));
}

#[test]
fn a_step_budget_refuses_a_run_that_predicts_more_and_stops_one_that_takes_more() {
    use fibersph::output::snapshot::Snapshot;
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let o = fibersph(&["run", "at-rest", "--quiet", "--out", full.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let predicted = summary(&full)["predicted_steps"].as_u64().unwrap();
    let (_, end) = last_snapshot(&full);
    let steps = Snapshot::read(&end).unwrap().step;
    assert!(steps > 4, "{steps} steps");

    // Predicted beyond the budget: refused before the first snapshot, exit status 1.
    let refused = dir.path().join("refused");
    let budget = format!("time.max_steps={}", predicted - 1);
    let o = fibersph(&[
        "run",
        "at-rest",
        "--quiet",
        "--out",
        refused.to_str().unwrap(),
        "--set",
        &budget,
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains(&format!("about {predicted} steps"))
            && e.contains(&format!("time.max_steps = {}", predicted - 1)),
        "{e}"
    );
    assert!(fibersph::output::snapshot::list_snapshots(&refused).is_empty());

    // Taken beyond the budget (a restart is not refused up front): the run stops at the budget
    // with its history and a readable last snapshot.
    let half = steps / 2;
    let budget = format!("time.max_steps={half}");
    let (_, first) = fibersph::output::snapshot::list_snapshots(&full)[0].clone();
    let cut = dir.path().join("cut");
    let o = fibersph(&[
        "run",
        "at-rest",
        "--quiet",
        "--out",
        cut.to_str().unwrap(),
        "--set",
        &budget,
        "--restart",
        first.to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains(&format!("time.max_steps = {half} reached")),
        "{e}"
    );
    let (_, last) = last_snapshot(&cut);
    assert_eq!(Snapshot::read(&last).unwrap().step, half);
    assert!(
        std::fs::read_to_string(cut.join("history.csv"))
            .unwrap()
            .lines()
            .count()
            > 2
    );
}

/// `fibersph bench --integrator implicit --json` reports the solve's cost: CG iterations a step,
/// operator applications a step (one per CG iteration and one for the initial residual, as
/// faer's CG applies it), and the operator's rate in ordered pairs within the support, with
/// its ratio to the explicit force pass's rate on the same box.
#[test]
fn bench_reports_the_implicit_solve_its_iterations_and_the_operator_pair_rate() {
    let o = fibersph(&[
        "bench",
        "--particles",
        "4096",
        "--steps",
        "2",
        "--integrator",
        "implicit",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["integrator"], "implicit");
    // The mean step: the run's time over its steps, the fixed step to round-off.
    let dt = r["dt"].as_f64().unwrap();
    assert!(
        (dt / fibersph::sim::bench::IMPLICIT_DT - 1.0).abs() < 1e-12,
        "{r}"
    );
    let it = r["cg_iterations_per_step"].as_f64().unwrap();
    let apps = r["operator_applications_per_step"].as_f64().unwrap();
    assert!(it >= 1.0, "{r}");
    assert_eq!(apps, it + 1.0, "{r}");
    let rate = r["operator_pairs_per_second"].as_f64().unwrap();
    let force = r["force_pass_pairs_per_second"].as_f64().unwrap();
    assert!(rate > 0.0 && force > 0.0, "{r}");
    assert!(
        (r["operator_to_force_pass"].as_f64().unwrap() - rate / force).abs() < 1e-9 * rate / force
    );
    // The explicit benchmark has no solve.
    let o = fibersph(&["bench", "--particles", "512", "--steps", "1", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["integrator"], "explicit");
    assert!(r["cg_iterations_per_step"].is_null(), "{r}");
    // A step that is not a step is a named error.
    let o = fibersph(&["bench", "--integrator", "implicit", "--dt", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--dt"), "{}", stderr(&o));
}
