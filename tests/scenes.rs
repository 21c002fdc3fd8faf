//! Scene files: every file in `tests/scenes/good/` loads and runs; every file in
//! `tests/scenes/bad/` fails with the exact message written in its first line
//! (`# error: MESSAGE`). Built-in scenes all load. Random corruption never panics.

use crate::common;

use fibersph::scene::overrides::{apply, parse_key_path, KeyPart};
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
                stop: None,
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
        // Bytes: a file of the corpus may not be UTF-8 past its first line.
        let text = String::from_utf8_lossy(&std::fs::read(&f).unwrap()).into_owned();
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

/// A particle scene without a bulk modulus or a mass scaling gets both from its own physics
/// (`scene::defaults`), worked out here by hand for the lubricated squeeze with both lines
/// removed: the plunger's 1 mm/s (U) across the disk's smallest extent, its 4 mm height (L),
/// over its 2 s run, which closes the gap to L/2 (h0/h = 2) and spreads the 8 mm radius to
/// R = 8√2 mm; the stiffest viscosity over every orientation μ_max = η11/3 = 33.3 Pa·s and the
/// softest μ_min = B = η11η22/(4η11 − η22) = 2.564 Pa·s (DESIGN §2). K = 1e3 × μ_max U/(L/2),
/// the viscous stress at the end's strain rate (it beats ρ|g|H = 0 and ρu² = 1.2e-2 Pa); S is
/// the smaller of 0.1/Re, Re = ρuL/μ_min with the homogeneous squeeze's edge speed at the end
/// u = UR/(2·L/2), and 0.1 × 2 s over ρL²/μ_min. A scene that gives them keeps them, and a
/// start-up flow keeps S = 1.
#[test]
fn bulk_modulus_and_mass_scaling_default_to_the_scene_s_physics_and_given_values_are_kept() {
    let b = fibersph::scene::builtin::find("squeeze-flow").unwrap();
    let text: String = b
        .text
        .lines()
        .filter(|l| !l.starts_with("bulk_modulus") && !l.starts_with("mass_scaling"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(!text.contains("bulk_modulus =") && !text.contains("mass_scaling ="));
    let load = |sets: &[String]| {
        fibersph::scene::from_str(
            &text,
            "squeeze-flow without K and S",
            fibersph::scene::SceneSource::Builtin("squeeze-flow"),
            sets,
        )
        .unwrap()
    };
    let sph = |s: &fibersph::scene::Scene| match &s.setup {
        fibersph::scene::SceneSetup::Sph(x) => (**x).clone(),
        _ => panic!("a particle scene"),
    };
    let s = load(&[]);
    let setup = sph(&s);
    assert_eq!(setup.end, 2.0);
    let (u, l, rho, end): (f64, f64, f64, f64) = (0.001, 0.004, 1500.0, 2.0);
    let (mu_max, mu_min): (f64, f64) = (100.0 / 3.0, 100.0 * 10.0 / (400.0 - 10.0));
    let k = 1e3 * mu_max * u / (0.5 * l);
    let edge = u * 0.008 * 2f64.sqrt() / (2.0 * 0.5 * l);
    let re = rho * edge * l / mu_min;
    let sc = (0.1 / re).min(0.1 * end / (rho * l * l / mu_min));
    let close = |a: f64, b: f64| (a / b - 1.0).abs() < 1e-12;
    assert!(
        close(s.material.bulk_modulus, k),
        "K = {}, by hand {k}",
        s.material.bulk_modulus
    );
    assert!(
        close(setup.solver.mass_scaling, sc),
        "S = {}, by hand {sc}",
        setup.solver.mass_scaling
    );
    let n = &setup.numerics;
    assert!(n
        .bulk_modulus
        .derived
        .as_deref()
        .unwrap()
        .contains("viscous stress scale"));
    assert!(n.mass_scaling.derived.is_some());
    // Given values are kept.
    let g = load(&[
        "material.bulk_modulus=7e4".into(),
        "time.mass_scaling=3".into(),
    ]);
    let gs = sph(&g);
    assert_eq!(g.material.bulk_modulus, 7e4);
    assert_eq!(gs.solver.mass_scaling, 3.0);
    assert!(
        gs.numerics.bulk_modulus.derived.is_none() && gs.numerics.mass_scaling.derived.is_none()
    );
    // A start-up flow, whose physics is its inertia, keeps S = 1: Couette's relaxation time
    // ρH²/μ = 6 ms, as long as the run.
    let c = fibersph::scene::load("couette", &[]).unwrap();
    assert_eq!(sph(&c).solver.mass_scaling, 1.0);
}

/// A built-in scene's text with its `bulk_modulus` and `mass_scaling` lines removed, loaded.
fn without_k_and_s(
    name: &'static str,
    sets: &[String],
) -> (fibersph::scene::Scene, fibersph::scene::SphSetup) {
    let b = fibersph::scene::builtin::find(name).unwrap();
    let text: String = b
        .text
        .lines()
        .filter(|l| !l.starts_with("bulk_modulus") && !l.starts_with("mass_scaling"))
        .map(|l| format!("{l}\n"))
        .collect();
    let s = fibersph::scene::from_str(&text, name, SceneSource::Builtin(name), sets).unwrap();
    let setup = match &s.setup {
        fibersph::scene::SceneSetup::Sph(x) => (**x).clone(),
        _ => panic!("a particle scene"),
    };
    (s, setup)
}

/// A film that the walls squeeze or feed builds a lubrication pressure (ℓ/L)² above the
/// viscous scale μU/L, and the derived bulk modulus holds the fluid against it. Worked out by
/// hand from the physical problems each scene models, not from the modelled part:
/// - `stefan-squeeze` without K and S: the whole disk, R0 = 8 mm, gap h0 = 2 mm, closing at
///   1 mm/s to h0/h = 2, where R² = R0²h0/h; Stefan's centre pressure 3μ|ḣ|R²/h³ = 3.84 kPa
///   (μ = 10 Pa·s), so K = 1e3 × 3.84 kPa. Its film speed at the edge, |ḣ|R/(2h) by volume
///   conservation, sets Re over the modelled half gap, 1 mm.
/// - `center-gated-disk` without K and S: Hele-Shaw 6μQ ln(R/r_g)/(πb³) with the plunger's
///   Q = 10 mm/s × π(4 mm)², b = 2 mm, filled to R = 10 mm, with the stiffest viscosity over
///   orientations μ_max = η11/3 (an upper bound: the derivation does not know the fibers' state).
/// - The lubricated `squeeze-flow` (slip plates: nothing to shear against) builds none: its K
///   stays at the viscous scale (the test above); nor does the Stefan plate retracting from the
///   film: K = 1e3 μU/L, U = 0.5 mm/s across the modelled 1 mm.
#[test]
fn the_derived_bulk_modulus_holds_the_lubrication_pressure_of_a_squeezed_or_fed_film() {
    let close = |a: f64, b: f64| (a / b - 1.0).abs() < 1e-12;
    let (s, setup) = without_k_and_s("stefan-squeeze", &[]);
    let (mu, closing, r0, h0, rho): (f64, f64, f64, f64, f64) = (10.0, 1e-3, 8e-3, 2e-3, 1500.0);
    let h = 0.5 * h0;
    let r2 = r0 * r0 * h0 / h;
    let p_centre = 3.0 * mu * closing * r2 / h.powi(3);
    assert!((p_centre - 3840.0).abs() < 1e-9, "{p_centre}");
    assert!(
        close(s.material.bulk_modulus, 1e3 * p_centre),
        "Stefan: K = {}, by hand {}",
        s.material.bulk_modulus,
        1e3 * p_centre
    );
    let why = setup.numerics.bulk_modulus.derived.as_deref().unwrap();
    assert!(
        why.contains("lubrication") && why.contains("Stefan"),
        "{why}"
    );
    let edge_speed = closing * r2.sqrt() / (2.0 * h);
    let re = rho * edge_speed * 1e-3 / mu;
    let by_time = 0.1 * 1.0 / (rho * 1e-6 / mu);
    assert!(
        close(setup.solver.mass_scaling, (0.1 / re).min(by_time)),
        "Stefan: S = {}, by hand {}",
        setup.solver.mass_scaling,
        (0.1 / re).min(by_time)
    );

    let (r, _) = without_k_and_s("stefan-squeeze", &["walls[3].velocity=[0,0,0.0005]".into()]);
    assert!(
        close(r.material.bulk_modulus, 1e3 * mu * 0.5 * closing / 1e-3),
        "a retracting plate: K = {}",
        r.material.bulk_modulus
    );

    let (d, _) = without_k_and_s("center-gated-disk", &[]);
    let (mu_max, q, b, gate, radius) = (
        100.0 / 3.0,
        0.01 * std::f64::consts::PI * 0.004f64.powi(2),
        0.002f64,
        0.004f64,
        0.010f64,
    );
    let p_gate = 6.0 * mu_max * q * (radius / gate).ln() / (std::f64::consts::PI * b.powi(3));
    assert!(
        close(d.material.bulk_modulus, 1e3 * p_gate),
        "disk: K = {}, by hand {}",
        d.material.bulk_modulus,
        1e3 * p_gate
    );
}

/// The squeeze's closing speed and thickness count every wall that presses, and a motion table
/// as deep as it goes. Worked by hand on the lubricated `squeeze-flow` (h0 = 4 mm, η11 = 100,
/// so μ_max = η11/3; slip plates, so K is 1e3 × the viscous scale μ_max U/L at the run's end):
/// - the plunger at −1 mm/s and the bottom plate at +1 mm/s close the gap at U = 2 mm/s, so
///   h0/h = 2 takes 1 s (not 2 s), and L = 4 − 2 × 1 = 2 mm: K = 1e3 μ_max (2 mm/s)/(2 mm);
///   one plate alone would have given U = 1 mm/s over L = 3 mm, 3 times lower;
/// - a plunger table down 2 mm in 1 s and back up to 1 mm at 2 s (time.end = 2 s) has squeezed
///   the fill to L = 2 mm at 2 mm/s, not to the 3 mm of its net travel:
///   K = 1e3 μ_max (2 mm/s)/(2 mm).
#[test]
fn the_squeeze_counts_both_closing_plates_and_a_motion_table_at_its_deepest() {
    let close = |a: f64, b: f64| (a / b - 1.0).abs() < 1e-12;
    let mu_max = 100.0 / 3.0;
    let (two, setup) = without_k_and_s("squeeze-flow", &["walls[0].velocity=[0,0,0.001]".into()]);
    assert!(close(setup.end, 1.0), "end {}", setup.end);
    assert!(
        close(two.material.bulk_modulus, 1e3 * mu_max * 2e-3 / 2e-3),
        "two plates: K = {}",
        two.material.bulk_modulus
    );
    let why = setup.numerics.bulk_modulus.derived.as_deref().unwrap();
    assert!(
        why.contains("walls bottom and plunger closing at U = 2.0000e-3 m/s"),
        "{why}"
    );

    let b = fibersph::scene::builtin::find("squeeze-flow").unwrap();
    let text: String = b
        .text
        .lines()
        .filter(|l| {
            !l.starts_with("bulk_modulus")
                && !l.starts_with("mass_scaling")
                && !l.starts_with("velocity = [0.0, 0.0, -0.001]")
                && !l.starts_with("[squeeze]")
                && !l.starts_with("h0_over_h")
                && !l.starts_with("[reference]")
                && !l.starts_with("kind = \"squeeze\"")
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let table = fibersph::scene::from_str(
        &text,
        "squeeze-flow",
        SceneSource::Builtin("squeeze-flow"),
        &[
            "walls[1].motion=[[0.0,0.0,0.0,0.0],[1.0,0.0,0.0,-0.002],[2.0,0.0,0.0,-0.001]]".into(),
            "time.end=2.0".into(),
        ],
    )
    .unwrap();
    assert!(
        close(table.material.bulk_modulus, 1e3 * mu_max * 2e-3 / 2e-3),
        "a table: K = {}",
        table.material.bulk_modulus
    );
}

/// A plunger in force control squeezes no harder than its force: the lubricated squeeze with
/// the plunger pressing 3 mN (top speed 5 mm/s) derives K from 2F/A, the largest pressure the
/// force holds over the disk's footprint A = π(8 mm)² (twice the mean, as Stefan's centre
/// pressure is), and not from the top speed, whose viscous scale μU/(L/4) = 50 Pa would give
/// K = 5e4 Pa. The Newtonian disk (η = 10 Pa·s) as in the force-control test of tests/walls.rs.
/// Where symmetry planes cut the part, the force acts on the modelled part's footprint.
#[test]
fn a_force_controlled_plunger_bounds_the_derived_bulk_modulus_by_its_force() {
    let b = builtin::find("squeeze-flow").unwrap();
    let mut t: toml::Table = toml::from_str(b.text).unwrap();
    t.remove("squeeze");
    t.remove("reference");
    t.remove("fibers");
    let mut mat = toml::Table::new();
    mat.insert("model".into(), "newtonian".into());
    mat.insert("viscosity".into(), 10.0.into());
    mat.insert("density".into(), 1500.0.into());
    t.insert("material".into(), toml::Value::Table(mat));
    let target = 3e-3;
    let s = common::in_force_control(t, 1, target, 0.005, 1.0);
    let by_hand = 1e3 * 2.0 * target / (std::f64::consts::PI * 0.008f64.powi(2));
    assert!(
        (s.material.bulk_modulus / by_hand - 1.0).abs() < 1e-12,
        "K = {}, by hand {by_hand}",
        s.material.bulk_modulus
    );
    let scene::SceneSetup::Sph(setup) = &s.setup else {
        panic!("a particle scene")
    };
    let why = setup.numerics.bulk_modulus.derived.as_deref().unwrap();
    assert!(why.contains("2F/A") && why.contains("plunger"), "{why}");

    // The Stefan squeeze's eighth model (symmetry planes x = 0, y = 0 and the mid-plane) with
    // its plunger pressing 1 mN on the modelled quarter disk: A = π(8 mm)²/4, so the bound is
    // 8F/(πR²) = 39.8 Pa, below the film's Stefan pressure at the top speed (1/4 x 3μUℓ²/L³
    // with U = 0.5 mm/s over the half gap: kPa).
    let b = builtin::find("stefan-squeeze").unwrap();
    let mut t: toml::Table = toml::from_str(b.text).unwrap();
    t.remove("squeeze");
    t.remove("reference");
    t["material"].as_table_mut().unwrap().remove("bulk_modulus");
    t["time"].as_table_mut().unwrap().remove("mass_scaling");
    assert_eq!(t["walls"][3]["name"].as_str(), Some("plunger"));
    let target = 1e-3;
    let s = common::in_force_control(t, 3, target, 0.0005, 1.0);
    let by_hand = 1e3 * 2.0 * target / (0.25 * std::f64::consts::PI * 0.008f64.powi(2));
    assert!(
        (s.material.bulk_modulus / by_hand - 1.0).abs() < 1e-12,
        "K = {}, by hand {by_hand}",
        s.material.bulk_modulus
    );
}

// `--set` key paths and values (moved from the library's unit tests: one test binary).
#[test]
fn set_key_paths_parse_names_and_indices() {
    assert_eq!(
        parse_key_path("element.segment[1].duration").unwrap(),
        vec![
            KeyPart::Key("element".into()),
            KeyPart::Key("segment".into()),
            KeyPart::Index(1),
            KeyPart::Key("duration".into())
        ]
    );
    assert!(parse_key_path("a..b").is_err());
    assert!(parse_key_path("a[x]").is_err());
}

#[test]
fn set_values_apply_to_the_scene_table() {
    let mut t: toml::Table =
        toml::from_str("[material]\neta11 = 1.0\n[[element.segment]]\nduration = 1.0\n").unwrap();
    apply(&mut t, "material.eta11=2000").unwrap();
    apply(&mut t, "material.model=newtonian").unwrap();
    apply(&mut t, "fibers.directions=[[1,0,0],[0,1,0]]").unwrap();
    apply(&mut t, "element.segment[0].duration=3.5").unwrap();
    assert_eq!(t["material"]["eta11"].as_integer(), Some(2000));
    assert_eq!(t["material"]["model"].as_str(), Some("newtonian"));
    assert_eq!(t["fibers"]["directions"].as_array().unwrap().len(), 2);
    assert_eq!(t["element"]["segment"][0]["duration"].as_float(), Some(3.5));
    assert!(apply(&mut t, "element.segment[3].duration=1").is_err());
    assert!(apply(&mut t, "material.eta11").is_err());
    assert!(apply(&mut t, "material.eta11=[1,").is_err());
}
