//! Helpers shared by the integration tests: seeded random states and scene loading.
#![allow(dead_code)]

use fibersph::material::{FiberPopulation, Sym3};
use glam::{DMat3, DQuat, DVec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// A uniformly random unit vector.
pub fn unit(r: &mut StdRng) -> DVec3 {
    loop {
        let v = DVec3::new(
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
        );
        let n = v.length();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// A uniformly random rotation.
pub fn rotation(r: &mut StdRng) -> DMat3 {
    let q = DQuat::from_xyzw(
        r.random_range(-1.0..1.0),
        r.random_range(-1.0..1.0),
        r.random_range(-1.0..1.0),
        r.random_range(-1.0..1.0),
    )
    .normalize();
    DMat3::from_quat(q)
}

/// A random population of `n` fibers with random positive weights.
pub fn population(r: &mut StdRng, n: usize) -> FiberPopulation {
    let dirs = (0..n).map(|_| unit(r)).collect();
    let w = (0..n).map(|_| r.random_range(0.05..1.0)).collect();
    FiberPopulation::new(dirs, w)
}

/// A random symmetric strain rate (with a non-zero trace), 1/s.
pub fn strain_rate(r: &mut StdRng) -> Sym3 {
    let mut c = [0.0; 6];
    for x in c.iter_mut() {
        *x = r.random_range(-1.0..1.0);
    }
    Sym3::from_array(c)
}

/// Random valid viscosities (η11, η22, η12) spanning the model's whole range:
/// η11/η12 from 1e-2 to 1e6 and η22/η11 from 1e-4 to just below 4.
pub fn viscosities(r: &mut StdRng) -> (f64, f64, f64) {
    let eta12 = 10f64.powf(r.random_range(0.0..4.0));
    let eta11 = eta12 * 10f64.powf(r.random_range(-2.0..6.0));
    let eta22 = eta11 * 10f64.powf(r.random_range(-4.0..(3.99f64).log10()));
    (eta11, eta22, eta12)
}

/// Largest absolute difference of two tensors relative to a scale.
pub fn rel(a: Sym3, b: Sym3, scale: f64) -> f64 {
    (a - b).norm() / scale
}

/// Runs the fibersph binary with `args`.
pub fn fibersph(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args)
        .output()
        .expect("run fibersph")
}

/// A command's stderr as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs a scene (built-in name or path) with overrides, quietly, writing nothing; panics with
/// the scene's name on an error.
pub fn run_scene(name: &str, sets: &[String]) -> fibersph::sim::run::RunOutcome {
    let s = fibersph::scene::load(name, sets).unwrap_or_else(|e| panic!("{name}: {e}"));
    fibersph::sim::run::run(
        &s,
        &fibersph::sim::run::RunOptions {
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The whole isotropic disk fill with the shipped numerics (no snapshots), run once for the
/// long tests that read it: the isotropic fill's own test, the unshifted run of the volume
/// shift's and of the following volumes' tests (`sph.volume_shifting` defaults to 0), the
/// isotropic front at 17% of the fronts' order (`tests/walls.rs`), and the shifted run of the
/// disk's clumping test (`tests/stability.rs`), so the long tier pays for it once. The first
/// test to ask runs it and the others wait (each runs its own runs first). A panic in it
/// leaves it unset, and the next test to ask runs it again.
pub fn isotropic_disk() -> &'static fibersph::sim::run::RunOutcome {
    static RUN: std::sync::OnceLock<fibersph::sim::run::RunOutcome> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        run_scene(
            "center-gated-disk",
            &[
                "material.model=\"newtonian\"".to_string(),
                "material.viscosity=10.0".to_string(),
                "output.snapshot_interval=0".to_string(),
            ],
        )
    })
}

/// A metric of a run's summary.json, by name.
pub fn metric(o: &fibersph::sim::run::RunOutcome, key: &str) -> f64 {
    o.summary["metrics"][key]
        .as_f64()
        .unwrap_or_else(|| panic!("metric {key} in {}", o.summary["metrics"]))
}

/// `time.mass_scaling=S` with the S a particle scene derives for its whole run: a test that
/// runs only the start of it keeps the whole run's inertia (a shorter run derives a smaller S,
/// its scaled relaxation time bound by a tenth of the run, and takes more steps).
pub fn whole_run_mass_scaling(name: &str) -> String {
    let s = fibersph::scene::load(name, &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
    let fibersph::scene::SceneSetup::Sph(setup) = &s.setup else {
        panic!("{name}: a particle scene")
    };
    assert!(
        setup.numerics.mass_scaling.derived.is_some(),
        "{name} gives its S"
    );
    format!("time.mass_scaling={:e}", setup.solver.mass_scaling)
}

/// A particle scene's table with wall `index`'s prescribed velocity replaced by force control
/// pressing along −z (`target` N, top speed `max_speed` m/s) and the run ending at `end` s,
/// loaded.
pub fn in_force_control(
    mut t: toml::Table,
    index: usize,
    target: f64,
    max_speed: f64,
    end: f64,
) -> fibersph::scene::Scene {
    t["time"]
        .as_table_mut()
        .unwrap()
        .insert("end".into(), end.into());
    let wall = t["walls"].as_array_mut().unwrap()[index]
        .as_table_mut()
        .unwrap();
    wall.remove("velocity");
    wall.insert(
        "force".into(),
        toml::Value::Table(
            toml::from_str(&format!(
                "axis = [0.0, 0.0, -1.0]\ntarget = {target}\nmax_speed = {max_speed}"
            ))
            .unwrap(),
        ),
    );
    fibersph::scene::from_str(
        &toml::to_string(&t).unwrap(),
        "force",
        fibersph::scene::SceneSource::Builtin("force"),
        &[],
    )
    .unwrap()
}

/// The summary.json of a run folder.
pub fn summary(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    serde_json::from_str(&text).unwrap()
}

/// Restarts the run `args` (a `fibersph run … --out CUT` command line) from `cut`'s last
/// snapshot to its end, and asserts that it ends on the same snapshot index as the
/// uninterrupted run in `full`, in the same state to the bit (`what` names the case).
pub fn assert_restart_ends_as(
    args: &[String],
    cut: &std::path::Path,
    full: &std::path::Path,
    what: &str,
) {
    use fibersph::output::snapshot::{list_snapshots, Snapshot};
    let (_, last) = list_snapshots(cut)
        .pop()
        .expect("a snapshot to restart from");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args)
        .args(["--restart", last.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{what}: {}", stderr(&o));
    let (ka, pa) = list_snapshots(full).pop().unwrap();
    let (kb, pb) = list_snapshots(cut).pop().unwrap();
    assert_eq!(ka, kb, "{what}: the same snapshot schedule");
    let (x, y) = (Snapshot::read(&pa).unwrap(), Snapshot::read(&pb).unwrap());
    assert_same_state(&x, &y, what);
}

/// Asserts that two snapshots hold the same state to the bit: step, time, ids, positions,
/// velocities, densities, fibers, stresses and stick fractions (`what` names the case).
pub fn assert_same_state(
    x: &fibersph::output::snapshot::Snapshot,
    y: &fibersph::output::snapshot::Snapshot,
    what: &str,
) {
    assert_eq!(
        (x.step, x.time.to_bits()),
        (y.step, y.time.to_bits()),
        "{what}: step and time"
    );
    let bits3 = |v: &[DVec3]| -> Vec<[u64; 3]> {
        v.iter().map(|a| a.to_array().map(f64::to_bits)).collect()
    };
    let bits = |v: &[f64]| -> Vec<u64> { v.iter().map(|a| a.to_bits()).collect() };
    let tau = |p: &fibersph::sph::particles::Particles| -> Vec<u64> {
        p.tau
            .iter()
            .flat_map(|t| t.to_array().map(f64::to_bits))
            .collect()
    };
    let (p, q) = (&x.particles, &y.particles);
    assert_eq!(p.id, q.id, "{what}: ids");
    assert_eq!(bits3(&p.x), bits3(&q.x), "{what}: positions");
    assert_eq!(bits3(&p.v), bits3(&q.v), "{what}: velocities");
    assert_eq!(bits(&p.rho), bits(&q.rho), "{what}: densities");
    assert_eq!(bits3(&p.fiber_dir), bits3(&q.fiber_dir), "{what}: fibers");
    assert_eq!(tau(p), tau(q), "{what}: stresses");
    assert_eq!(
        bits(&p.wall_beta),
        bits(&q.wall_beta),
        "{what}: stick fractions"
    );
}
