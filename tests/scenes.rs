//! Scene files: every file in `tests/scenes/good/` loads and runs; every file in
//! `tests/scenes/bad/` fails with the exact message written in its first line
//! (`# error: MESSAGE`). Built-in scenes all load. Random corruption never panics.

use fibersph::scene::{self, builtin, SceneSource};
use fibersph::{element, Error};
use std::path::{Path, PathBuf};

fn files(dir: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenes")
        .join(dir);
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn good_scenes_load_and_run() {
    let good = files("good");
    assert!(good.len() >= 3);
    for f in good {
        let s = scene::load(f.to_str().unwrap(), &[])
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        if let scene::SceneSetup::Sph(_) = &s.setup {
            let opts = fibersph::sim::run::RunOptions {
                out: None,
                threads: 0,
                restart: None,
            };
            let run = fibersph::sim::run::run(&s, &opts)
                .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            assert!(run.summary["steps"].as_u64().unwrap() > 0);
            continue;
        }
        let run = element::run(&s).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(!run.rows.is_empty());
    }
}

#[test]
fn bad_scenes_fail_with_the_message_in_their_first_line() {
    let bad = files("bad");
    assert!(
        bad.len() >= 15,
        "at least 15 bad files, found {}",
        bad.len()
    );
    for f in bad {
        let text = std::fs::read_to_string(&f).unwrap();
        let expected = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# error: "))
            .unwrap_or_else(|| panic!("{} must start with `# error: MESSAGE`", f.display()));
        let display = f.to_str().unwrap();
        let err = scene::load(display, &[]).expect_err(&format!("{display} must fail"));
        let msg = err.to_string();
        // A syntax error names the file first; the rest is the expected text.
        let msg = msg.strip_prefix(&format!("{display}: ")).unwrap_or(&msg);
        assert_eq!(msg, expected, "{}", f.display());
        assert_eq!(err.exit_code(), 2, "bad input exits with status 2");
    }
}

#[test]
fn every_builtin_scene_loads_and_names_are_unique() {
    let mut names = builtin::names();
    assert!(names.len() >= 7);
    for n in &names {
        let s = scene::load(n, &[]).unwrap_or_else(|e| panic!("{n}: {e}"));
        assert!(!s.description.is_empty(), "{n} needs a description");
    }
    names.sort();
    names.dedup();
    assert_eq!(names.len(), builtin::SCENES.len());
}

#[test]
fn overrides_change_the_scene_and_are_recorded() {
    let s = scene::load(
        "simple-shear",
        &[
            "material.eta11=2000".into(),
            "fibers.directions=[[1,0,0],[0,1,0]]".into(),
        ],
    )
    .unwrap();
    let fibers = s.fibers.as_ref().unwrap();
    assert_eq!(fibers.population.len(), 2);
    assert!(
        (fibers.population.weights[0] - 0.5).abs() < 1e-15,
        "weights default to equal"
    );
    assert!(s.resolved.contains("eta11 = 2000"));
    // Overrides are validated like file values.
    let e = scene::load("simple-shear", &["material.eta22=1e9".into()]).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("`material.eta22` = 1000000000 is out of range"),
        "{e}"
    );
    let e = scene::load("simple-shear", &["material.colour=1".into()]).unwrap_err();
    assert!(matches!(e, Error::UnknownKey { .. }), "{e}");
    // A Newtonian override keeps the fibers table but warns that it is unused.
    let s = scene::load(
        "simple-shear",
        &[
            "material.model=newtonian".into(),
            "material.viscosity=50".into(),
        ],
    )
    .unwrap();
    assert!(s.fibers.is_none());
    assert!(s.warnings.iter().any(|w| w.contains("[fibers] is ignored")));
}

#[test]
fn unknown_scene_names_list_the_builtins() {
    let e = scene::load("no-such-scene", &[]).unwrap_err().to_string();
    assert!(
        e.contains("no built-in scene or file named `no-such-scene`") && e.contains("simple-shear"),
        "{e}"
    );
}

/// Corrupts built-in scenes at random (values replaced by hostile ones, lines dropped or
/// duplicated) and checks that loading and running return errors, never panic.
#[test]
fn corrupted_scenes_never_panic() {
    use rand::{Rng, SeedableRng};
    let hostile = [
        "-1",
        "0",
        "1e308",
        "-1e308",
        "1e-320",
        "nan",
        "inf",
        "\"x\"",
        "[]",
        "[1, 2]",
        "[[1]]",
        "true",
        "9223372036854775807",
        "-9223372036854775808",
        "{ a = 1 }",
        "[[1,2,3],[4,5,6],[7,8]]",
    ];
    let mut r = rand::rngs::StdRng::seed_from_u64(7);
    let mut errors = 0;
    for i in 0..3000 {
        let b = &builtin::SCENES[i % builtin::SCENES.len()];
        let mut lines: Vec<String> = b.text.lines().map(str::to_string).collect();
        for _ in 0..r.random_range(1..4) {
            let k = r.random_range(0..lines.len());
            match r.random_range(0..3) {
                0 => {
                    if let Some((key, _)) = lines[k].split_once('=') {
                        lines[k] = format!("{key}= {}", hostile[r.random_range(0..hostile.len())]);
                    }
                }
                1 => {
                    lines.remove(k);
                }
                _ => {
                    let l = lines[k].clone();
                    lines.insert(k, l);
                }
            }
        }
        let text = lines.join("\n");
        let result = std::panic::catch_unwind(|| {
            match scene::from_str(&text, "fuzz", SceneSource::Builtin("fuzz"), &[]) {
                Ok(s) => match &s.setup {
                    scene::SceneSetup::Element(e) => {
                        if e.segments.iter().map(|s| s.steps).sum::<u64>() <= 20_000 {
                            element::run(&s).map(|_| ()).map_err(|e| e.to_string())
                        } else {
                            Ok(())
                        }
                    }
                    scene::SceneSetup::Sph(sph) => {
                        let size = sph.domain.size() / sph.dx;
                        if size.x * size.y * size.z <= 5000.0 {
                            let mut solver =
                                fibersph::sim::setup::solver(&s).map_err(|e| e.to_string())?;
                            for _ in 0..3 {
                                solver.advance(sph.end);
                            }
                            let _ = solver.find_unphysical();
                        }
                        Ok(())
                    }
                },
                Err(e) => Err(e.to_string()),
            }
        });
        match result {
            Ok(Err(_)) => errors += 1,
            Ok(Ok(())) => {}
            Err(_) => panic!("panic on scene:\n{text}"),
        }
    }
    assert!(
        errors > 500,
        "the corruption must actually produce errors ({errors})"
    );
}
