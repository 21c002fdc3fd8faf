//! Mutation fuzzing of every reader on stable Rust: proptest draws a seed file (the shipped
//! scenes, studies, STL meshes, a snapshot, a points CSV) and a list of mutations (bit flips,
//! byte writes, insertions, deletions, repeated and cut ranges, and for text a number replaced
//! by an awkward value), applies them and reads the result. Every outcome is a value or a named
//! error with exit status 2; a panic fails the test, and proptest shrinks it to the fewest
//! mutations. 500 cases a reader here; the long tier runs 20,000.

use fibersph::output::snapshot::Snapshot;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::path::{Path, PathBuf};

/// One mutation: what, where (a fraction of the length, in 1/2³²), a byte and a length.
type Op = (u8, u32, u8, u8);

const AWKWARD: [&str; 14] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e300",
    "-1e300",
    "1e-300",
    "99999999999999999999999",
    "\"x\"",
    "[]",
    "{}",
    "[1, 2, 3, 4]",
    "true",
];

fn mutate(seed: &[u8], ops: &[Op]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for &(kind, at, byte, len) in ops {
        let n = b.len();
        let i = if n == 0 {
            0
        } else {
            ((at as u64 * n as u64) >> 32) as usize
        };
        let len = len as usize;
        match kind % 7 {
            0 if n > 0 => b[i] ^= 1 << (byte % 8),
            1 if n > 0 => b[i] = byte,
            2 => b.insert(i.min(n), byte),
            3 => {
                let end = (i + len).min(n);
                b.drain(i.min(n)..end);
            }
            4 => {
                let end = (i + len).min(n);
                let piece = b[i.min(n)..end].to_vec();
                let at = end;
                b.splice(at..at, piece);
            }
            5 => b.truncate(i),
            _ => {
                // The number (or word) at i replaced by an awkward value.
                let is_num = |c: u8| c.is_ascii_alphanumeric() || b"+-.".contains(&c);
                let (mut s, mut e) = (i.min(n), i.min(n));
                while s > 0 && is_num(b[s - 1]) {
                    s -= 1;
                }
                while e < n && is_num(b[e]) {
                    e += 1;
                }
                let w = AWKWARD[byte as usize % AWKWARD.len()].as_bytes().to_vec();
                b.splice(s..e, w);
            }
        }
    }
    b
}

fn ops() -> impl Strategy<Value = Vec<Op>> {
    prop::collection::vec(any::<Op>(), 1..6)
}

/// Runs `cases` cases of `read` over mutations of `seeds`; `read` returns the reader's error,
/// if any, whose exit status must be 2.
fn fuzz(
    what: &str,
    seeds: &[(PathBuf, Vec<u8>)],
    cases: u32,
    read: impl Fn(&Path, &[u8]) -> Option<fibersph::error::Error>,
) {
    assert!(!seeds.is_empty(), "{what}: no seed files");
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let result = runner.run(&(0..seeds.len(), ops()), |(k, ops)| {
        let (path, seed) = &seeds[k];
        let bytes = mutate(seed, &ops);
        if let Some(e) = read(path, &bytes) {
            prop_assert_eq!(
                e.exit_code(),
                2,
                "{}: {} after {:?}: exit {} for `{}`",
                what,
                path.display(),
                ops,
                e.exit_code(),
                e
            );
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{what}: {e}");
    }
}

fn files(dir: &str, ext: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut out = Vec::new();
    let mut stack = vec![root.join(dir)];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == ext) {
                let bytes = std::fs::read(&p).unwrap();
                out.push((p, bytes));
            }
        }
    }
    out.sort();
    out
}

/// Scene TOML, read as a file (UTF-8 or not) beside the seed, so that its relative paths (the
/// plate mold's STL) still resolve, with a mutated `--set` override too.
fn scenes(cases: u32) {
    let dir = tempfile::tempdir().unwrap();
    let mut seeds = files("scenes", "toml");
    seeds.retain(|(p, _)| !p.to_string_lossy().contains("studies"));
    let overrides = [
        "time.end=0.1",
        "material.eta11=1000.0",
        "particles.dx=0.001",
    ];
    fuzz("scene", &seeds, cases, |seed, bytes| {
        let path = dir.path().join(seed.file_name().unwrap());
        std::fs::write(&path, bytes).unwrap();
        let k = bytes.len() % overrides.len();
        let set = mutate(
            overrides[k].as_bytes(),
            &[(
                6,
                (bytes.len() as u32).wrapping_mul(2654435761),
                bytes.len() as u8,
                0,
            )],
        );
        let set = String::from_utf8_lossy(&set).into_owned();
        let a = fibersph::scene::load(path.to_str().unwrap(), &[]).err();
        let b = fibersph::scene::load(path.to_str().unwrap(), &[set]).err();
        a.or(b)
    });
}

fn studies(cases: u32) {
    let seeds = files("scenes/studies", "toml");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/studies");
    let tmp = tempfile::tempdir_in(&dir).unwrap();
    fuzz("study", &seeds, cases, |seed, bytes| {
        let path = tmp.path().join(seed.file_name().unwrap());
        std::fs::write(&path, bytes).unwrap();
        fibersph::study::validate(&path).err()
    });
}

fn stl(cases: u32) {
    let mut seeds = files("scenes/molds", "stl");
    seeds.extend(files("tests/scenes/meshes", "stl"));
    // A binary copy of the plate mold too.
    let ascii = &seeds[0].1;
    let mesh = stl_io::read_stl(&mut std::io::Cursor::new(ascii)).unwrap();
    let tris: Vec<stl_io::Triangle> = mesh
        .faces
        .iter()
        .map(|f| stl_io::Triangle {
            normal: f.normal,
            vertices: f.vertices.map(|v| mesh.vertices[v]),
        })
        .collect();
    let mut bin = Vec::new();
    stl_io::write_stl(&mut bin, tris.iter()).unwrap();
    seeds.push((PathBuf::from("plate-step-binary.stl"), bin));
    let dir = tempfile::tempdir().unwrap();
    fuzz("stl", &seeds, cases, |seed, bytes| {
        let path = dir.path().join(seed.file_name().unwrap());
        std::fs::write(&path, bytes).unwrap();
        fibersph::walls::mesh_from_stl(&path, "walls[0].file", "mesh.stl").err()
    });
}

/// Snapshots for `--restart`, `export` and `report`: read, then the fields the exports and
/// pictures interpolate, then a restart into the squeeze's solver.
fn snapshots(cases: u32) {
    let dir = tempfile::tempdir().unwrap();
    let sets = [
        "squeeze.h0_over_h=1.001".to_string(),
        "time.mass_scaling=1000.0".to_string(),
    ];
    let scene = fibersph::scene::load("squeeze-flow", &sets).unwrap();
    fibersph::sim::run(
        &scene,
        &fibersph::sim::RunOptions {
            out: Some(dir.path().join("run")),
            ..Default::default()
        },
    )
    .unwrap();
    let seeds: Vec<(PathBuf, Vec<u8>)> =
        fibersph::output::snapshot::list_snapshots(&dir.path().join("run"))
            .into_iter()
            .map(|(_, p)| {
                let b = std::fs::read(&p).unwrap();
                (p, b)
            })
            .collect();
    let solver = std::cell::RefCell::new(fibersph::sim::preflight::preflight(&scene).unwrap().0);
    let path = dir.path().join("mutated.h5");
    fuzz("snapshot", &seeds, cases, |_, bytes| {
        std::fs::write(&path, bytes).unwrap();
        let snap = match Snapshot::read(&path) {
            Ok(s) => s,
            Err(e) => return Some(e),
        };
        if let Err(e) = fibersph::output::interp::SnapshotFields::new(&snap, &path) {
            return Some(e);
        }
        fibersph::sim::checkpoint::read_for_restart(&path, &mut solver.borrow_mut()).err()
    });
}

fn points(cases: u32) {
    let seeds = files("scenes/molds", "csv");
    let dir = tempfile::tempdir().unwrap();
    fuzz("points csv", &seeds, cases, |seed, bytes| {
        let path = dir.path().join(seed.file_name().unwrap());
        std::fs::write(&path, bytes).unwrap();
        fibersph::output::export::read_points(&path).err()
    });
}

#[test]
fn fuzzed_scenes_are_values_or_named_errors() {
    scenes(500);
}

#[test]
fn fuzzed_studies_are_values_or_named_errors() {
    studies(500);
}

#[test]
fn fuzzed_stl_meshes_are_values_or_named_errors() {
    stl(500);
}

#[test]
fn fuzzed_snapshots_are_values_or_named_errors() {
    snapshots(500);
}

#[test]
fn fuzzed_point_files_are_values_or_named_errors() {
    points(500);
}

#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn fuzzed_readers_long() {
    scenes(20_000);
    studies(20_000);
    stl(20_000);
    snapshots(20_000);
    points(20_000);
}
