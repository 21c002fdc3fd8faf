//! The `fibersph` binary as a user runs it: exit codes, messages, files written.

use std::process::{Command, Output};

fn fibersph(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args)
        .output()
        .expect("run fibersph")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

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
