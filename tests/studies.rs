//! `fibersph study`: the sweep, its records, its chart, and the shipped studies' quick versions
//! (the first two points of the shear-wave and squeeze studies; none of the disk study's or the
//! disk integrators study's, whose every point is a whole disk fill, the isotropic disk tests of
//! `tests/walls.rs` running the disk study's S = 15 point; none of the squeeze integrators
//! study's, whose first point is the default explicit squeeze that `tests/walls.rs` runs and
//! whose override machinery the other two hold; every study's points load; the full studies and
//! their timings are in the README), one test a study so that the long tier runs two at once.

use fibersph::study;
use std::path::Path;

fn run_quick(file: &str, points: usize) -> (tempfile::TempDir, study::StudyOutcome) {
    let dir = tempfile::tempdir().unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    let o = study::run(&path, dir.path(), 0, points, &()).unwrap_or_else(|e| panic!("{file}: {e}"));
    (dir, o)
}

fn rows(dir: &Path) -> Vec<csv::StringRecord> {
    let mut r = csv::Reader::from_path(dir.join("study.csv")).unwrap();
    r.records().map(|x| x.unwrap()).collect()
}

#[test]
fn the_pareto_front_keeps_the_points_no_other_point_beats_on_both() {
    // (cost, error)
    let pts = [(1.0, 0.5), (2.0, 0.6), (3.0, 0.1), (4.0, 0.2), (5.0, 0.01)];
    assert_eq!(study::pareto(&pts), vec![0, 2, 4]);
}

/// The metric of one run of `scene` with `sets`, from the library directly (not the study).
fn direct(scene: &str, sets: &[&str], metric: &str) -> f64 {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let s = fibersph::scene::load(scene, &sets).unwrap();
    let o = fibersph::sim::run(&s, &fibersph::sim::RunOptions::default()).unwrap();
    o.summary["metrics"][metric].as_f64().unwrap()
}

/// Runs a shipped study's first `expected.len()` points and checks each point's error against
/// the metric of a direct run of the same scene with the same overrides, to the bit (the study
/// applies its axes' overrides and reads the named metric), where `expected` gives one, its
/// record and its chart. A point without a direct run (None: a whole disk fill, or overrides
/// that are the scene's defaults) is checked for a finite error; the override machinery is the
/// same code for every study and is held by the others. The studies chart accuracy and do not
/// hold it: the disk's front at 4 across is the isotropic disk tests' business
/// (`tests/walls.rs`).
fn check_quick(file: &str, expected: &[Option<f64>]) {
    let (dir, o) = run_quick(file, expected.len());
    assert_eq!(o.points.len(), expected.len(), "{file}");
    for (k, p) in o.points.iter().enumerate() {
        let (e, wall, psteps, steps) = p
            .outcome
            .clone()
            .unwrap_or_else(|why| panic!("{file}: {:?} failed: {why}", p.labels));
        assert!(wall > 0.0 && psteps > 0.0 && steps > 0, "{file}");
        assert!(e.is_finite(), "{file}: point {k}: error {e}");
        if let Some(direct) = expected[k] {
            assert_eq!(e.to_bits(), direct.to_bits(), "{file}: {e} vs {direct}");
        }
    }
    let r = rows(dir.path());
    assert_eq!(r.len(), expected.len());
    assert!(r.iter().all(|x| x.iter().any(|f| f == "ok")));
    let png = std::fs::read(dir.path().join("study.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

/// The shear-wave study's first two points (h = 1.3 and 1.6 dx).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn the_shear_wave_study_runs_its_quick_version() {
    let shear = |hf: &str| {
        direct(
            "shear-wave",
            &[
                "particles.dx=0.002",
                "geometry.max=[0.016, 0.016, 0.02]",
                "sph.kernel=wendland-c2",
                "material.bulk_modulus=1e8",
                hf,
            ],
            "decay_rate_error",
        )
    };
    check_quick(
        "scenes/studies/shear-wave.toml",
        &[
            Some(shear("sph.h_factor=1.3")),
            Some(shear("sph.h_factor=1.6")),
        ],
    );
}

/// The squeeze study's first two points (dx = 1 mm and 0.67 mm, at η11 = 100 Pa s and S = 1000).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn the_squeeze_study_runs_its_quick_version() {
    let squeeze = |dx: &str| {
        direct(
            "squeeze-flow",
            &[
                "squeeze.h0_over_h=1.5",
                "time.max_steps=500000",
                "material.bulk_modulus=2.5e4",
                "material.eta11=100.0",
                "time.mass_scaling=1000.0",
                dx,
            ],
            "d1_over_d2_error",
        )
    };
    check_quick(
        "scenes/studies/squeeze.toml",
        &[
            Some(squeeze("particles.dx=0.001")),
            Some(squeeze("particles.dx=0.000666666666666667")),
        ],
    );
}

/// Every shipped study reads, and every point's scene loads with its overrides
/// ([`study::validate`]; a point that does not load would be recorded as failed when it runs).
/// The integrators study on the disk has no quick version: each of its points is a whole
/// anisotropic disk fill (12 minutes each here), whose start, to 17% fill, `tests/walls.rs` and
/// `tests/implicit.rs` run with each integrator at η11/η12 = 10 (and the implicit one at 100).
#[test]
fn every_shipped_study_s_points_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/studies");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_some_and(|x| x == "toml") {
            let points =
                study::validate(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(points >= 2, "{}: {points} points", path.display());
            n += 1;
        }
    }
    assert!(n >= 5, "{n} studies in {}", dir.display());
}

/// A study of the at-rest box over the bulk modulus `values` (a TOML list; a negative one is
/// refused by the scene), with `extra` lines; its file in `dir`.
fn bulk_modulus_study(dir: &Path, extra: &str, values: &str) -> std::path::PathBuf {
    let file = dir.join("s.toml");
    let text = format!(
        "scene = \"at-rest\"\nmetric = \"max_speed_over_sound_speed\"\ntarget_error = 1e-6\n\
         set = [\"time.end=1e-5\"]\n{extra}\n[[axis]]\nname = \"bulk modulus\"\n\
         key = \"material.bulk_modulus\"\nvalues = {values}\n"
    );
    std::fs::write(&file, text).unwrap();
    file
}

#[test]
fn a_failed_point_is_recorded_with_its_reason_and_the_study_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let file = bulk_modulus_study(dir.path(), "", "[-1.0, 1.0e6]");
    let out = dir.path().join("out");
    let o = study::run(&file, &out, 0, usize::MAX, &()).unwrap();
    let why = o.points[0].outcome.clone().unwrap_err();
    assert!(why.contains("material.bulk_modulus"), "{why}");
    let (e, ..) = o.points[1].outcome.clone().unwrap();
    assert!(e.abs() <= 1e-6);
    assert_eq!(o.recommended, Some(1));
    let r = rows(&out);
    assert_eq!(&r[0][1], "failed");
    assert!(r[0][7].contains("material.bulk_modulus"));
}

/// `--chart-only` reads back what the study wrote: the same points, errors (to the CSV's ten
/// significant digits), failures with their reasons and the same recommendation, and a chart;
/// a CSV that is not this study's is a named error naming the file, the row and the field.
#[test]
fn a_chart_is_redrawn_from_the_study_csv_alone() {
    let dir = tempfile::tempdir().unwrap();
    let file = bulk_modulus_study(
        dir.path(),
        "record = [\"max_speed\"]",
        "[-1.0, 1.0e6, 2.0e6]",
    );
    let out = dir.path().join("out");
    let missing = study::redraw(&file, &out, &()).err().expect("no csv yet");
    assert!(
        missing.to_string().contains("study.csv does not exist"),
        "{missing}"
    );
    assert_eq!(missing.exit_code(), 2);
    let ran = study::run(&file, &out, 0, usize::MAX, &()).unwrap();
    std::fs::remove_file(out.join("study.png")).unwrap();
    let back = study::redraw(&file, &out, &()).unwrap();
    assert_eq!(back.recommended, ran.recommended);
    assert_eq!(back.points.len(), 3);
    for (a, b) in ran.points.iter().zip(&back.points) {
        assert_eq!(a.labels, b.labels);
        match (&a.outcome, &b.outcome) {
            (Ok(x), Ok(y)) => {
                // The CSV holds the error with ten significant digits.
                assert!((x.0 - y.0).abs() <= 1e-9 * x.0.abs(), "{} vs {}", x.0, y.0);
                // Wall seconds with three decimals.
                assert!((x.1 - y.1).abs() <= 5e-4, "{} vs {}", x.1, y.1);
                assert_eq!((x.2, x.3), (y.2, y.3));
            }
            (Err(x), Err(y)) => assert_eq!(x, y),
            other => panic!("{other:?}"),
        }
        assert_eq!(a.extra.len(), b.extra.len());
        for (x, y) in a.extra.iter().zip(&b.extra) {
            match (x, y) {
                (Some(x), Some(y)) => assert!((x - y).abs() <= 1e-9 * x.abs(), "{x} vs {y}"),
                (None, None) => {}
                other => panic!("recorded metric {other:?}"),
            }
        }
    }
    let png = std::fs::read(out.join("study.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let good = std::fs::read_to_string(out.join("study.csv")).unwrap();
    for (mangle, expect) in [
        (good.replacen("bulk modulus", "bulk", 1), "row 1"),
        (good.replacen(",ok,", ",fine,", 1), "`status` = `fine`"),
        (
            good.replacen("1000000", "7", 1),
            "not a value of axis `bulk modulus`",
        ),
        (good.lines().next().unwrap().to_string(), "no points"),
    ] {
        std::fs::write(out.join("study.csv"), &mangle).unwrap();
        let e = study::redraw(&file, &out, &()).err().expect("an error");
        assert!(e.to_string().contains(expect), "{expect}: {e}");
        assert!(e.to_string().contains("study.csv"), "{e}");
        assert_eq!(e.exit_code(), 2);
    }
}

#[test]
fn bad_study_files_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    for (text, expect) in [
        ("scene = \"at-rest\"\nmetric = \"x\"\ncolour = 1\n[[axis]]\nname = \"a\"\nkey = \"time.end\"\nvalues = [1.0]\n", "colour"),
        ("scene = \"at-rest\"\n[[axis]]\nname = \"a\"\nkey = \"time.end\"\nvalues = [1.0]\n", "metric"),
        ("scene = \"at-rest\"\nmetric = \"x\"\naxis = []\n", "at least one [[axis]]"),
        ("scene = \"at-rest\"\nmetric = \"x\"\n[[axis]]\nname = \"a\"\nvalues = [1.0]\n", "axis[0].values[0]"),
    ] {
        let file = dir.path().join("bad.toml");
        std::fs::write(&file, text).unwrap();
        let e = study::run(&file, &dir.path().join("o"), 0, 1, &()).err().expect("an error");
        assert!(e.to_string().contains(expect), "{e}");
    }
}
