//! Neighbour search: a cell grid with cells at least one interaction radius wide, particles
//! counting-sorted by cell, and Verlet lists with a skin, rebuilt only when the largest
//! displacement since the last build exceeds skin/2.

use super::domain::Domain;
use glam::DVec3;
use rayon::prelude::*;

/// Compressed neighbour lists: the neighbours of i are `idx[start[i]..start[i + 1]]`, in a
/// deterministic order (cell scan order, then particle order), never including i.
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    pub start: Vec<u32>,
    pub idx: Vec<u32>,
    /// The radius the list was built with (support + skin), m.
    pub radius: f64,
    /// Positions at build time (fluid lists; empty for the fluid → ghost lists).
    pub x_build: Vec<DVec3>,
}

impl NeighborList {
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.idx[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Average list length.
    pub fn mean_len(&self) -> f64 {
        if self.start.len() <= 1 {
            0.0
        } else {
            self.idx.len() as f64 / (self.start.len() - 1) as f64
        }
    }
}

/// A uniform cell grid over the domain (periodic axes) or the particles' bounding box.
#[derive(Debug, Clone)]
pub struct CellGrid {
    pub origin: DVec3,
    pub cell: DVec3,
    pub dims: [usize; 3],
    pub periodic: [bool; 3],
    /// Particle indices sorted by cell; cell c holds `sorted[cell_start[c]..cell_start[c + 1]]`.
    pub cell_start: Vec<u32>,
    pub sorted: Vec<u32>,
}

impl CellGrid {
    /// Builds the grid with cells at least `radius` wide and counting-sorts the particles.
    pub fn build(x: &[DVec3], domain: &Domain, radius: f64) -> CellGrid {
        let (mut lo, mut hi) = (domain.min, domain.max);
        let mut dims = [1usize; 3];
        let mut cell = DVec3::ONE * radius;
        if !x.is_empty() {
            let (bmin, bmax) = x.iter().fold(
                (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
                |(a, b), p| (a.min(*p), b.max(*p)),
            );
            for a in 0..3 {
                if !domain.periodic[a] {
                    lo[a] = bmin[a] - 1e-9 * radius;
                    hi[a] = bmax[a] + 1e-9 * radius;
                }
            }
        }
        for a in 0..3 {
            let len = (hi[a] - lo[a]).max(radius);
            // Cells at least one radius wide; a periodic axis needs a whole number of cells.
            dims[a] = ((len / radius).floor() as usize).clamp(1, 1 << 20);
            cell[a] = len / dims[a] as f64;
        }
        // Widely scattered particles (a free jet, a diverging run) must not allocate more cells
        // than a few per particle: coarsen the open axes.
        let max_cells = (4 * x.len()).max(64);
        while dims.iter().product::<usize>() > max_cells
            && (0..3).any(|a| !domain.periodic[a] && dims[a] > 1)
        {
            for a in 0..3 {
                if !domain.periodic[a] && dims[a] > 1 {
                    dims[a] = dims[a].div_ceil(2);
                    cell[a] = (hi[a] - lo[a]).max(radius) / dims[a] as f64;
                }
            }
        }
        let n_cells = dims[0] * dims[1] * dims[2];
        let mut counts = vec![0u32; n_cells + 1];
        let mut keys = Vec::with_capacity(x.len());
        let grid = CellGrid {
            origin: lo,
            cell,
            dims,
            periodic: domain.periodic,
            cell_start: vec![],
            sorted: vec![],
        };
        for p in x {
            let c = grid.cell_index(grid.cell_of(*p));
            keys.push(c as u32);
            counts[c + 1] += 1;
        }
        for c in 0..n_cells {
            counts[c + 1] += counts[c];
        }
        let mut fill = counts.clone();
        let mut sorted = vec![0u32; x.len()];
        for (i, &k) in keys.iter().enumerate() {
            sorted[fill[k as usize] as usize] = i as u32;
            fill[k as usize] += 1;
        }
        CellGrid {
            cell_start: counts,
            sorted,
            ..grid
        }
    }

    #[inline]
    pub fn cell_of(&self, p: DVec3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let k = ((p[a] - self.origin[a]) / self.cell[a]).floor();
            c[a] = (k.max(0.0) as usize).min(self.dims[a] - 1);
        }
        c
    }

    /// The particles of cell `c`, in counting-sort order.
    #[inline]
    pub fn cell(&self, c: [usize; 3]) -> &[u32] {
        let k = self.cell_index(c);
        &self.sorted[self.cell_start[k] as usize..self.cell_start[k + 1] as usize]
    }

    #[inline]
    pub fn cell_index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Calls `f(j)` for every particle j in the 27 (distinct) cells around the cell of `x`, in a
    /// fixed order. A point outside the grid maps to the nearest edge cell.
    #[inline]
    pub fn for_each_near(&self, x: DVec3, mut f: impl FnMut(u32)) {
        let ci = self.cell_of(x);
        let (zs, nz) = self.adjacent(2, ci[2]);
        let (ys, ny) = self.adjacent(1, ci[1]);
        let (xs, nx) = self.adjacent(0, ci[0]);
        for &cz in &zs[..nz] {
            for &cy in &ys[..ny] {
                for &cx in &xs[..nx] {
                    for &j in self.cell([cx, cy, cz]) {
                        f(j);
                    }
                }
            }
        }
    }

    /// The distinct cells along one axis adjacent to coordinate k (wrapping when periodic).
    pub fn adjacent(&self, a: usize, k: usize) -> ([usize; 3], usize) {
        let n = self.dims[a];
        let mut out = [0usize; 3];
        let mut len = 0;
        for d in [-1i64, 0, 1] {
            let mut j = k as i64 + d;
            if self.periodic[a] {
                j = j.rem_euclid(n as i64);
            } else if j < 0 || j >= n as i64 {
                continue;
            }
            let j = j as usize;
            if !out[..len].contains(&j) {
                out[len] = j;
                len += 1;
            }
        }
        (out, len)
    }
}

/// Builds Verlet lists of every particle within `radius` (minimum image on periodic axes).
pub fn build_lists(x: &[DVec3], domain: &Domain, radius: f64) -> NeighborList {
    let mut list = lists_within(x, x, domain, radius, true);
    list.x_build = x.to_vec();
    list
}

/// For every query point, the targets within `radius` (minimum image on periodic axes), in the
/// cell-scan order; `exclude_self` drops target i from query i (query and targets the same).
/// A query point outside the targets' box maps to the nearest edge cell; the distance test
/// keeps the result exact. `x_build` is left empty.
fn lists_within(
    query: &[DVec3],
    targets: &[DVec3],
    domain: &Domain,
    radius: f64,
    exclude_self: bool,
) -> NeighborList {
    let mut start = Vec::with_capacity(query.len() + 1);
    start.push(0u32);
    if targets.is_empty() {
        start.resize(query.len() + 1, 0);
        return NeighborList {
            start,
            idx: Vec::new(),
            radius,
            x_build: Vec::new(),
        };
    }
    let grid = CellGrid::build(targets, domain, radius);
    let r2 = radius * radius;
    const CHUNK: usize = 2048;
    let chunks: Vec<(Vec<u32>, Vec<u32>)> = (0..query.len().div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(query.len());
            let mut counts = Vec::with_capacity(range.len());
            let mut list = Vec::with_capacity(range.len() * 64);
            for i in range {
                let xi = query[i];
                let before = list.len();
                grid.for_each_near(xi, |j| {
                    let own = exclude_self && j as usize == i;
                    if !own && domain.separation(xi, targets[j as usize]).length_squared() < r2 {
                        list.push(j);
                    }
                });
                counts.push((list.len() - before) as u32);
            }
            (counts, list)
        })
        .collect();
    let total: usize = chunks.iter().map(|c| c.1.len()).sum();
    let mut idx = Vec::with_capacity(total);
    for (counts, list) in chunks {
        for c in counts {
            let last = *start.last().expect("start has an entry");
            start.push(last + c);
        }
        idx.extend_from_slice(&list);
    }
    NeighborList {
        start,
        idx,
        radius,
        x_build: Vec::new(),
    }
}

/// The largest displacement since the lists were built (minimum image), m.
pub fn max_displacement(list: &NeighborList, x: &[DVec3], domain: &Domain) -> f64 {
    x.par_iter()
        .zip(list.x_build.par_iter())
        .map(|(a, b)| domain.separation(*a, *b).length())
        .reduce(|| 0.0, f64::max)
}

/// The permutation that orders particles by cell (for memory locality).
pub fn locality_order(grid: &CellGrid) -> Vec<u32> {
    grid.sorted.clone()
}

/// Lists, for every query point, the targets within `radius`; used for the fluid → ghost lists
/// (ghosts move with their sources, so the rebuild criterion reads only the fluid lists).
pub fn build_cross_lists(
    query: &[DVec3],
    targets: &[DVec3],
    domain: &Domain,
    radius: f64,
) -> NeighborList {
    lists_within(query, targets, domain, radius, false)
}
