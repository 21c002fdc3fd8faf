//! The step allocates nothing that grows with the particle count: every pass keeps its scratch
//! between steps. A counting global allocator (this test binary's only) measures the bytes
//! allocated by steps that do not rebuild the neighbour lists (a rebuild makes new lists, and
//! happens every few dozen steps in these flows).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static BYTES: AtomicUsize = AtomicUsize::new(0);

// SAFETY: defers to the system allocator and only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        BYTES.fetch_add(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        BYTES.fetch_add(new_size, Ordering::Relaxed);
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
