//! Deterministic parallel reductions: fixed chunks summed in order, so that results do not
//! depend on the number of threads.

use glam::DVec3;
use rayon::prelude::*;

/// Chunk size of the deterministic reductions (and of chunked parallel scans).
pub const REDUCE_CHUNK: usize = 4096;

/// Σ f(i) for i < n, with rounding that does not depend on the thread count: fixed chunks,
/// each summed in order, then the chunk sums in order.
pub fn det_sum_of<T>(n: usize, f: impl Fn(usize) -> T + Sync) -> T
where
    T: Send + Copy + std::iter::Sum<T>,
{
    let parts: Vec<T> = (0..n.div_ceil(REDUCE_CHUNK))
        .into_par_iter()
        .map(|c| {
            (c * REDUCE_CHUNK..((c + 1) * REDUCE_CHUNK).min(n))
                .map(&f)
                .sum::<T>()
        })
        .collect();
    parts.into_iter().sum()
}

/// [`det_sum_of`] for numbers.
pub fn det_sum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    det_sum_of(n, f)
}

/// [`det_sum_of`] for vectors.
pub fn det_sum_vec(n: usize, f: impl Fn(usize) -> DVec3 + Sync) -> DVec3 {
    det_sum_of(n, f)
}

/// The largest f(x) over a slice (0 for an empty one); max is exact, so any order gives the
/// same result.
pub fn par_max<T: Sync>(v: &[T], f: impl Fn(&T) -> f64 + Sync + Send) -> f64 {
    v.par_iter().map(f).reduce(|| 0.0, f64::max)
}
