//! The step allocates nothing that grows with the particle count: every pass keeps its scratch
//! between steps. A counting global allocator (this test binary's only) measures the bytes
//! allocated by steps that do not rebuild the neighbour lists (a rebuild makes new lists, and
//! happens every few dozen steps in these flows). The same allocator measures the heap's peak
//! against `fibersph check`'s memory estimate.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static BYTES: AtomicUsize = AtomicUsize::new(0);
/// Bytes live now, and the most live since the last reset.
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
/// The tests measure the one global allocator: one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn grow(by: usize) {
    let live = LIVE.fetch_add(by, Ordering::Relaxed) + by;
    PEAK.fetch_max(live, Ordering::Relaxed);
}

// SAFETY: defers to the system allocator and only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        BYTES.fetch_add(layout.size(), Ordering::Relaxed);
        grow(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        BYTES.fetch_add(new_size, Ordering::Relaxed);
        if new_size >= layout.size() {
            grow(new_size - layout.size());
        } else {
            LIVE.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The most bytes allocated per step that did not rebuild, over steps 3 to 40 of `scene`.
fn bytes_per_step(scene: &str, sets: &[&str]) -> (usize, usize) {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let s = fibersph::scene::load(scene, &sets).unwrap();
    let mut solver = fibersph::sim::setup::solver(&s).unwrap();
    let n = solver.particles().len();
    let mut worst = 0;
    for step in 0..40 {
        let rebuilds = solver.state.rebuilds;
        let before = BYTES.load(Ordering::Relaxed);
        solver.advance(f64::INFINITY);
        let bytes = BYTES.load(Ordering::Relaxed) - before;
        if step >= 3 && solver.state.rebuilds == rebuilds {
            worst = worst.max(bytes);
        }
    }
    (worst, n)
}

#[test]
fn a_step_allocates_nothing_that_grows_with_the_particle_count() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // A periodic box, and a squeeze with walls (ghosts, contact, the stick extension), each at
    // two resolutions.
    for (scene, coarse, fine) in [
        (
            "shear-wave",
            vec!["particles.dx=0.001"],
            vec!["particles.dx=0.0005", "geometry.max=[0.004, 0.004, 0.02]"],
        ),
        (
            "squeeze-flow",
            vec!["particles.dx=0.001"],
            vec!["particles.dx=0.0005"],
        ),
    ] {
        let (small, n0) = bytes_per_step(scene, &coarse);
        let (large, n1) = bytes_per_step(scene, &fine);
        eprintln!("{scene}: at most {small} bytes per step for {n0} particles, {large} for {n1}");
        assert!(n1 > 2 * n0);
        // One f64 per particle would add 8 bytes for each of the n1 − n0 more particles; what
        // remains is a few small vectors per step (one entry per wall, per reduction chunk of
        // 4096 particles, and rayon's own), much the same at both sizes.
        assert!(
            large <= small + (n1 - n0) / 2,
            "{scene}: {small} bytes per step for {n0} particles, {large} for {n1}"
        );
    }
}

/// `fibersph check`'s memory estimate against the heap's peak that this allocator measures over
/// a run's first steps and a snapshot write (the writer and the resync after it are the peak),
/// on the center-gated disk with both integrators (the implicit one with each preconditioner):
/// the estimate is to hold the run (no less than the measured peak), and to be no more than
/// twice it, so that a user can size a machine by it. What the process holds besides (the scene, the fill lattice, the binary) is
/// outside both, and so are the matrix kernels' buffers that faer's first Krylov solve reserves
/// once per process (67 MB of heap here, sized by the cache, not by the particles, and mostly
/// never touched): a one-step implicit run on a small scene takes them first.
#[test]
fn the_memory_estimate_holds_the_measured_peak_heap() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let warm = vec!["time.integrator=\"implicit\"".to_string()];
    let mut w =
        fibersph::sim::setup::solver(&fibersph::scene::load("couette", &warm).unwrap()).unwrap();
    w.advance(f64::INFINITY);
    drop(w);
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("snapshots")).unwrap();
    for (integrator, preconditioner) in [
        ("explicit", "none"),
        ("implicit", "jacobi"),
        ("implicit", "two-level"),
    ] {
        let mut sets = vec![
            format!("time.integrator=\"{integrator}\""),
            "time.mass_scaling=1".to_string(),
        ];
        if integrator == "implicit" {
            sets.push(format!("time.preconditioner=\"{preconditioner}\""));
        }
        let scene = fibersph::scene::load("center-gated-disk", &sets).unwrap();
        let base = LIVE.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        let (mut solver, pf) = fibersph::sim::preflight::preflight(&scene).unwrap();
        for _ in 0..4 {
            solver.advance(f64::INFINITY);
        }
        let mut written = Vec::new();
        fibersph::sim::checkpoint::write_snapshot(
            dir.path(),
            "center-gated-disk",
            &mut solver,
            0,
            &[],
            &mut written,
        )
        .unwrap();
        let peak = PEAK.load(Ordering::Relaxed) - base;
        let estimate = pf.memory_bytes as usize;
        eprintln!(
            "{integrator} ({preconditioner}): estimate {:.1} MB, measured peak {:.1} MB ({} particles)",
            estimate as f64 / 1e6,
            peak as f64 / 1e6,
            pf.particles
        );
        assert!(
            peak <= estimate && estimate <= 2 * peak,
            "{integrator} ({preconditioner}): estimate {estimate} bytes against a measured peak of {peak}"
        );
    }
}

/// The two-level preconditioner's set-up ([`fibersph::sph::coarse::TwoLevel::new`]) against
/// its memory estimate ([`fibersph::sph::coarse::memory_bytes`], part of `fibersph check`'s):
/// on the center-gated disk after a step (its hourglass control's pairs, the ghosts of its
/// plates), with and without hourglass control, the heap's peak while the coarse matrix is built
/// and factored is no more than the estimate and no less than half of it.
#[test]
fn the_two_level_set_up_takes_no_more_heap_than_its_estimate() {
    use fibersph::sph::coarse::{memory_bytes, TwoLevel, COARSE_CELL};
    use fibersph::sph::implicit::{add_bulk, Pairs};
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let sets = vec![
        "time.integrator=\"implicit\"".to_string(),
        "time.preconditioner=\"two-level\"".to_string(),
        "time.mass_scaling=1".to_string(),
    ];
    let scene = fibersph::scene::load("center-gated-disk", &sets).unwrap();
    let mut solver = fibersph::sim::setup::solver(&scene).unwrap();
    solver.advance(f64::INFINITY);
    solver.stage_gradient();
    let dt = 1e-3;
    let s = &solver;
    let p = &s.state.particles;
    let b = &s.boundary;
    assert!(s.config.hourglass > 0.0 && !b.ghosts.is_empty());
    let pairs = Pairs::<fibersph::sph::kernel::WendlandC2>::new(
        p,
        &s.grad.b,
        &s.state.lists,
        &b.ghosts,
        &b.ghost_lists,
        &s.domain,
        s.config.h,
    );
    let law = s.material.viscosity;
    let c: Vec<_> = (0..p.len())
        .map(|i| {
            let mut c = law.mandel_stiffness(p.fibers(i));
            add_bulk(&mut c, s.material.bulk_modulus, p.j(i), dt);
            c
        })
        .collect();
    // With hourglass control its blocks are the peak; without it, the factorisation.
    for hourglass in [true, false] {
        let mu = if hourglass {
            pairs.hourglass_weights(s.config.hourglass, &p.v, &p.l, &p.lambda_min, &p.lambda_max)
        } else {
            Vec::new()
        };
        let mut d = vec![glam::DMat3::ZERO; p.len()];
        pairs.diagonal(&c, &mu, 1.0 / dt, &mut d);
        let cell = COARSE_CELL * s.config.h;
        let estimate = memory_bytes(&pairs, hourglass, cell);
        let base = LIVE.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        let tl = TwoLevel::new(&pairs, &d, &c, &mu, 1.0 / dt, cell).expect("A_c factors");
        let peak = PEAK.load(Ordering::Relaxed) - base;
        eprintln!(
            "two-level set-up ({} particles, {} aggregates, hourglass {hourglass}): estimate {:.3} MB, measured peak {:.3} MB",
            p.len(),
            tl.aggregates(),
            estimate as f64 / 1e6,
            peak as f64 / 1e6
        );
        assert!(
            peak <= estimate && estimate <= 2 * peak,
            "hourglass {hourglass}: estimate {estimate} bytes against a measured peak of {peak}"
        );
    }
}
