//! Deterministic parallel reductions: fixed chunks summed in order, so that results do not
//! depend on the number of threads.

use glam::DVec3;
use rayon::prelude::*;

/// Chunk size of the deterministic reductions (and of chunked parallel scans).
pub const REDUCE_CHUNK: usize = 4096;

/// Σ f(i) for i < n, with rounding that does not depend on the thread count.
pub fn det_sum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let parts: Vec<f64> = (0..n.div_ceil(REDUCE_CHUNK))
        .into_par_iter()
        .map(|c| {
            (c * REDUCE_CHUNK..((c + 1) * REDUCE_CHUNK).min(n))
                .map(&f)
                .sum::<f64>()
        })
        .collect();
    parts.iter().sum()
}

/// The vector version of [`det_sum`].
pub fn det_sum_vec(n: usize, f: impl Fn(usize) -> DVec3 + Sync) -> DVec3 {
    let parts: Vec<DVec3> = (0..n.div_ceil(REDUCE_CHUNK))
        .into_par_iter()
        .map(|c| {
            (c * REDUCE_CHUNK..((c + 1) * REDUCE_CHUNK).min(n))
                .map(&f)
                .sum::<DVec3>()
        })
        .collect();
    parts.iter().copied().sum()
}

/// The largest f(x) over a slice (0 for an empty one); max is exact, so any order gives the
/// same result.
pub fn par_max<T: Sync>(v: &[T], f: impl Fn(&T) -> f64 + Sync + Send) -> f64 {
    v.par_iter().map(f).reduce(|| 0.0, f64::max)
}
