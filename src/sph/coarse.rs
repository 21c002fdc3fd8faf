//! The implicit step's two-level preconditioner: the 3×3 block-Jacobi smoother plus an
//! additive coarse correction on aggregates of a cell grid,
//!
//!   M⁻¹ = D⁻¹ + P A_c⁻¹ Pᵀ,  A_c = Pᵀ A P,
//!
//! where P is the plain (unsmoothed) aggregation prolongation: every particle takes the
//! translation u_I of its aggregate I, the particles within one cell of side
//! [`COARSE_CELL`] × h (Vaněk, Mandel & Brezina 1996 for aggregation; Notay 2010 for plain
//! aggregation; additive two-level Schwarz, Toselli & Widlund 2005, §3.2). The Galerkin product
//! is assembled exactly for the step's viscous and penalty part and its inertia,
//! A_c = Pᵀ (S M/Δt) P + Σ_i V_i Γ_iᵀ C_i Γ_i with Γ_i the velocity gradient at i of the
//! aggregates' translations ([`super::implicit::Pairs::aggregate_gradient_cols`], the walls'
//! ghost maps included), plus hourglass control's pairs, the Hessian of its energy over the
//! translations ([`super::implicit::Pairs::coarse_hourglass`]; the ghost pairs through their
//! velocity and gradient maps). The hourglass part matters: a piecewise-constant field's pair residual
//! is not zero across an aggregate's boundary, where the sensor raises the pair's viscosity up to
//! c_hg λ_max/2 at an unresolved pair, so an A_c without it under-estimates those modes and the
//! correction overshoots. On the disk at η11/η12 = 1e4 (README, "Implicit step") its fluid
//! pairs cut the median iterations a step from 516 to 447 (473 with the ghost pairs too, within
//! the run's noise); without it, aggregates of 2h, or linear fields on
//! every aggregate, took about 2.5 times the median iterations of the 4h translations. A_c is
//! symmetric positive definite (inertia plus a sum of positive semi-definite terms), so M⁻¹
//! is, and CG keeps its guarantees; it is factored once a step by
//! faer's sparse Cholesky.
//!
//! What it buys (README, "Implicit step"): on the center-gated disk it keeps CG's iterations
//! flat over the resolution (median 54, 57, 56 a step at 4, 6, 8 particles across the gap
//! with cells of 2h, 57 at 8 across with the 4h cells used, against block Jacobi's 54, 62,
//! 69), and 12% less solve time a step at 8 across; on the small
//! lubricated squeeze at η11/η12 = 1e3 it takes more iterations than block Jacobi (about 1300
//! against 1000 late in the squeeze, with 12 aggregates), so it is an option
//! (`time.preconditioner = "two-level"`), not the default. What it cannot reach: the modes
//! that the corrected gradient G does not see (the lattice's odd–even family with a smooth
//! envelope), whose only stiffness is the inertia S m/Δt and the hourglass energy while block
//! Jacobi scales them by the viscous diagonal; a coarse space of smooth translations does not
//! represent them. On a jittered periodic box (512 particles, η11/η12 = 1e3, Δt = 1e-3 s)
//! the preconditioned condition number drops from 1462 to 328 with hourglass control at the
//! resolved modes' viscosity (measured before its sensor entered the implicit step; 951
//! without), the translations and smooth modes removed, while the odd–even family stays at the
//! bottom of the spectrum.

use super::implicit::{Pairs, Rows};
use super::kernel::Kernel;
use faer::dyn_stack::{MemStack, StackReq};
use faer::linalg::solvers::Solve;
use faer::matrix_free::{LinOp, Precond};
use faer::sparse::{SparseColMat, Triplet};
use faer::{MatMut, MatRef, Par};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::implicit::{BlockJacobi, Mandel};
use crate::material::Sym3;

/// The side of an aggregate's cell, in smoothing lengths h. Measured on the disk at 8 across
/// the gap (30,856 particles, the first 0.03 s): 2h, 3h and 4h take 56, 56 and 57 CG
/// iterations a step (median), and the coarse set-up 0.50, 0.12 and 0.07 s a step.
pub const COARSE_CELL: f64 = 4.0;

/// Particles whose hourglass blocks are computed at once (in parallel) and then merged into A_c.
const HOURGLASS_CHUNK: usize = 4096;

/// A row of A_c: its columns (aggregates) and their 3 × 3 blocks, kg/s.
type CoarseRow = Vec<(u32, [[f64; 3]; 3])>;

/// The block of `row` at column `col`, added (zero) where the row does not hold it yet.
fn block(row: &mut CoarseRow, col: u32) -> &mut [[f64; 3]; 3] {
    let e = match row.iter().position(|(x, _)| *x == col) {
        Some(e) => e,
        None => {
            row.push((col, [[0.0; 3]; 3]));
            row.len() - 1
        }
    };
    &mut row[e].1
}

/// Block Jacobi plus the additive coarse correction P A_c⁻¹ Pᵀ.
pub struct TwoLevel {
    jacobi: BlockJacobi,
    /// Each particle's aggregate.
    agg: Vec<u32>,
    aggregates: usize,
    /// A_c's lower triangle, kg/s.
    matrix: SparseColMat<u32, f64>,
    llt: faer::sparse::linalg::solvers::Llt<u32, f64>,
}

impl std::fmt::Debug for TwoLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TwoLevel({} particles, {} aggregates)",
            self.agg.len(),
            self.aggregates
        )
    }
}

/// Each particle's aggregate: the cells of side `cell` (m) on the grid from the particles'
/// lower corner, numbered in the order of their first particle. Returns the map and the
/// number of aggregates.
pub fn aggregates(x: &[DVec3], cell: f64) -> (Vec<u32>, usize) {
    let lo = x.iter().fold(DVec3::splat(f64::INFINITY), |a, b| a.min(*b));
    let key = |p: DVec3| {
        let c = ((p - lo) / cell).floor();
        (c.x as i64, c.y as i64, c.z as i64)
    };
    let mut ids = std::collections::HashMap::new();
    let agg = x
        .iter()
        .map(|p| {
            let n = ids.len() as u32;
            *ids.entry(key(*p)).or_insert(n)
        })
        .collect();
    (agg, ids.len())
}

/// The capacity a `Vec` reaches by pushing `k` elements one at a time (amortised doubling from
/// four; the standard library's growth for elements of up to 1 kB).
fn grown(k: usize) -> usize {
    if k == 0 {
        0
    } else {
        k.next_power_of_two().max(4)
    }
}

/// The heap that [`TwoLevel::new`] takes at its peak, bytes, for `pairs` and aggregates of
/// cells `cell` (m) wide (`hourglass`: with hourglass control's pairs), for `fibersph check`'s
/// memory estimate. It follows the set-up's phases, each counted from what it holds:
/// - the gradients Γ (the aggregates each particle's gradient sees, its own and its sources':
///   their ids, columns and Mandel vectors), A_c's block rows and, with hourglass control, one
///   chunk's blocks and each thread's dense work matrix (the pairs' aggregates taken as all of
///   their gradients', so that pairs without weight count too);
/// - A_c's rows and its lower triangle's triplets, then the triplets and the compressed matrix
///   (twice, for its construction);
/// - the compressed matrix, the block-Jacobi inverses, and faer's symbolic Cholesky
///   factorisation of the pattern (AMD's scratch while ordered, its index arrays counted as
///   one 4-byte index a factor entry) with the factor's values and the numeric scratch that
///   faer asks for.
///
/// A_c's pattern is the set-up's own: row I holds every aggregate that a particle's pairs
/// couple with I.
pub fn memory_bytes<K: Kernel>(pairs: &Pairs<'_, K>, hourglass: bool, cell: f64) -> usize {
    use std::mem::size_of;
    let n = pairs.len();
    let (agg, na) = aggregates(pairs.positions(), cell);
    let sorted = |mut s: Vec<u32>| {
        s.sort_unstable();
        s.dedup();
        s
    };
    // The aggregates each particle's gradient Γ sees: its own and its sources'.
    let sets: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut s = vec![agg[i]];
            pairs.each_source(i, |j| s.push(agg[j]));
            sorted(s)
        })
        .collect();
    // The aggregates each particle's pairs couple: its gradient's and, with hourglass control,
    // its sources' gradients'.
    let unions: Vec<Vec<u32>>;
    let local: &[Vec<u32>] = if hourglass {
        unions = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut u = sets[i].clone();
                pairs.each_source(i, |j| u.extend_from_slice(&sets[j]));
                sorted(u)
            })
            .collect();
        &unions
    } else {
        &sets
    };
    let mut pattern: Vec<Vec<u32>> = (0..na as u32).map(|r| vec![r]).collect();
    for l in local {
        for &r in l {
            pattern[r as usize].extend_from_slice(l);
        }
    }
    let pattern: Vec<Vec<u32>> = pattern.into_par_iter().map(sorted).collect();
    // Γ's ids and columns (grown by pushes), its Mandel vectors (collected), each particle's
    // entries in their transpose and the headers.
    let column = size_of::<u32>() + size_of::<[DMat3; 3]>();
    let mandel = size_of::<[[f64; 6]; 3]>() + size_of::<u32>();
    let header = size_of::<(Vec<u32>, Vec<[DMat3; 3]>)>() + size_of::<Vec<[[f64; 6]; 3]>>();
    let gradients: usize = sets
        .iter()
        .map(|s| grown(s.len()) * column + s.len() * mandel + header)
        .sum::<usize>()
        + size_of::<u32>() * (na + 1);
    // A_c's rows (grown by pushes from their diagonal block; a stable sort's buffer of half
    // the longest) and the inertia per aggregate.
    let entry = size_of::<(u32, [[f64; 3]; 3])>();
    let longest = pattern.iter().map(Vec::len).max().unwrap_or(0);
    let rows = pattern
        .iter()
        .map(|r| size_of::<CoarseRow>() + grown(r.len()) * entry)
        .sum::<usize>()
        + size_of::<f64>() * na
        + entry * longest.div_ceil(2);
    // One chunk's hourglass blocks, and each thread's work: the dense blocks (the old and the
    // grown matrix at once), its aggregates and its pair's Jacobian.
    let chunk = if hourglass {
        let block = size_of::<(u32, u32, [[f64; 3]; 3])>();
        let outer = size_of::<Vec<(u32, u32, [[f64; 3]; 3])>>();
        let blocks = local
            .chunks(HOURGLASS_CHUNK)
            .map(|c| {
                c.iter()
                    .map(|l| block * l.len() * l.len() + outer)
                    .sum::<usize>()
            })
            .max()
            .unwrap_or(0);
        let widest = local.iter().map(Vec::len).max().unwrap_or(0);
        let jac = size_of::<u32>() + size_of::<(usize, [DVec3; 3])>();
        let work = 2 * widest * widest * size_of::<[[f64; 3]; 3]>() + grown(widest) * jac;
        blocks + work * rayon::current_num_threads()
    } else {
        0
    };
    // The lower triangle's scalars: nine a block below the diagonal, six a diagonal block.
    let lower: usize = pattern
        .iter()
        .enumerate()
        .map(|(r, cols)| cols.iter().filter(|c| (**c as usize) < r).count() * 9 + 6)
        .sum();
    let dim = 3 * na;
    let triplets = grown(lower) * size_of::<Triplet<u32, u32, f64>>();
    let csc = size_of::<u32>() * (dim + 1) + (size_of::<u32>() + size_of::<f64>()) * lower;
    let factor = factor_bytes(&pattern, dim, lower);
    let jacobi = size_of::<DMat3>() * n;
    let set_up = (gradients + rows + chunk).max(rows + triplets);
    let assembly = triplets + 2 * csc;
    size_of::<u32>() * n + set_up.max(assembly).max(csc + jacobi + factor)
}

/// The heap of faer's sparse Cholesky factorisation of A_c, bytes, for its block `pattern`
/// (every row's aggregates, sorted), `dim` = 3 × aggregates unknowns and `lower` scalars in the
/// lower triangle: the symbolic factorisation of that pattern (as `sp_cholesky` makes it) read
/// for the factor's length, its index arrays bounded by one 4-byte index an entry and five a
/// row, and the larger of AMD's ordering scratch and the factor's values with faer's numeric
/// scratch.
fn factor_bytes(pattern: &[Vec<u32>], dim: usize, lower: usize) -> usize {
    use faer::sparse::linalg::{amd, cholesky};
    let mut col_ptr = Vec::with_capacity(dim + 1);
    let mut row_idx: Vec<u32> = Vec::with_capacity(lower);
    col_ptr.push(0u32);
    for (c, cols) in pattern.iter().enumerate() {
        for b in 0..3 {
            for &r in cols.iter().filter(|r| **r as usize >= c) {
                for a in 0..3 {
                    let row = 3 * r as usize + a;
                    if row >= 3 * c + b {
                        row_idx.push(row as u32);
                    }
                }
            }
            col_ptr.push(row_idx.len() as u32);
        }
    }
    let sym =
        faer::sparse::SymbolicSparseColMatRef::new_checked(dim, dim, &col_ptr, None, &row_idx);
    let ordering = amd::order_maybe_unsorted_scratch::<u32>(dim, lower).size_bytes()
        + std::mem::size_of::<u32>() * (4 * dim + lower);
    match cholesky::factorize_symbolic_cholesky(
        sym,
        faer::Side::Lower,
        Default::default(),
        Default::default(),
    ) {
        Ok(symbolic) => {
            let len = symbolic.len_val();
            let indices = std::mem::size_of::<u32>() * (len + 5 * dim);
            let numeric = symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .size_bytes();
            indices + ordering.max(std::mem::size_of::<f64>() * len + numeric)
        }
        // No symbolic factorisation of the pattern: the dense triangle, twice.
        Err(_) => {
            2 * (std::mem::size_of::<f64>() + std::mem::size_of::<u32>()) * dim * (dim + 1) / 2
        }
    }
}

impl TwoLevel {
    /// Builds the preconditioner of A = S M/Δt + Gᵀ V C G (+ hourglass) with its diagonal
    /// blocks `diag` (kg/s), the tangents `c` (Pa·s), `inertia` = S/Δt (1/s) and the
    /// aggregates of cells `cell` (m) wide. `None` when the coarse matrix does not factor
    /// (round-off on a near-singular A_c): the step then uses block Jacobi alone.
    pub fn new<K: Kernel>(
        pairs: &Pairs<'_, K>,
        diag: &[DMat3],
        c: &[Mandel],
        mu: &[f64],
        inertia: f64,
        cell: f64,
    ) -> Option<TwoLevel> {
        let n = pairs.len();
        let (agg, na) = aggregates(pairs.positions(), cell);
        // Γ of every particle: the aggregates its gradient sees, the gradients and the Mandel
        // vectors of their symmetric parts.
        let full: Vec<(Vec<u32>, Vec<[DMat3; 3]>)> = (0..n)
            .into_par_iter()
            .map(|i| pairs.aggregate_gradient_cols(i, &agg))
            .collect();
        let mandel: Vec<Vec<[[f64; 6]; 3]>> = full
            .par_iter()
            .map(|(_, cols)| {
                let m = cols.iter().map(|c| c.map(|m| Sym3::sym(&m).to_mandel()));
                m.collect()
            })
            .collect();
        // Row I of A_c sums over the particles whose Γ sees I (a deterministic transpose).
        let seen = Rows::transpose(n, na, |i| &full[i].0);
        let vol = pairs.volumes();
        let m = pairs.masses();
        let mut mass = vec![0.0; na];
        for (i, a) in agg.iter().enumerate() {
            mass[*a as usize] += m[i] * inertia;
        }
        let mut rows: Vec<CoarseRow> = (0..na)
            .into_par_iter()
            .map(|row| {
                let mut out: CoarseRow = vec![(row as u32, [[0.0; 3]; 3])];
                for a in 0..3 {
                    out[0].1[a][a] = mass[row];
                }
                for &i in seen.of(row) {
                    let i = i as usize;
                    let (ids, mv) = (&full[i].0, &mandel[i]);
                    let k = ids.iter().position(|&x| x as usize == row).expect("seen");
                    // C_i sym(Γ_{row,a}), Pa·s/m.
                    let ci: [[f64; 6]; 3] = std::array::from_fn(|a| {
                        std::array::from_fn(|r| (0..6).map(|s| c[i][r][s] * mv[k][a][s]).sum())
                    });
                    for (col, mj) in ids.iter().zip(mv) {
                        for (blk_row, ca) in block(&mut out, *col).iter_mut().zip(&ci) {
                            for (x, mb) in blk_row.iter_mut().zip(mj) {
                                let d: f64 = ca.iter().zip(mb).map(|(p, q)| p * q).sum();
                                *x += vol[i] * d;
                            }
                        }
                    }
                }
                out
            })
            .collect();
        // Hourglass control's fluid and ghost pairs (none without it), particle by particle in
        // chunks of HOURGLASS_CHUNK (a deterministic order; a particle's blocks are up to 27² of
        // 80 bytes).
        let chunks = if mu.is_empty() {
            0
        } else {
            n.div_ceil(HOURGLASS_CHUNK)
        };
        for k in 0..chunks {
            let range = k * HOURGLASS_CHUNK..((k + 1) * HOURGLASS_CHUNK).min(n);
            let blocks = pairs.coarse_hourglass(mu, &agg, &full, range);
            for (r, col, blk) in blocks.iter().flatten() {
                for (o, b) in block(&mut rows[*r as usize], *col).iter_mut().zip(blk) {
                    for (o, b) in o.iter_mut().zip(b) {
                        *o += b;
                    }
                }
            }
        }
        // The gradients are not needed past here.
        drop((full, mandel, seen));
        for row in rows.iter_mut() {
            row.sort_by_key(|(col, _)| *col);
        }
        let mut trip = Vec::new();
        for (row, entries) in rows.iter().enumerate() {
            for (col, blk) in entries {
                let col = *col as usize;
                if col > row {
                    continue;
                }
                for (a, blk_row) in blk.iter().enumerate() {
                    for (b, v) in blk_row.iter().enumerate() {
                        let (r, cc) = (3 * row + a, 3 * col + b);
                        if cc <= r {
                            trip.push(Triplet::new(r as u32, cc as u32, *v));
                        }
                    }
                }
            }
        }
        drop(rows);
        let a = SparseColMat::<u32, f64>::try_new_from_triplets(3 * na, 3 * na, &trip).ok()?;
        drop(trip);
        // The coarse factorisation runs on one thread, so that the step does not depend on
        // the thread count (faer reads its parallelism from a global: set for the call, then
        // restored).
        let par = faer::get_global_parallelism();
        faer::set_global_parallelism(Par::Seq);
        let llt = a.sp_cholesky(faer::Side::Lower);
        faer::set_global_parallelism(par);
        let llt = llt.ok()?;
        Some(TwoLevel {
            jacobi: BlockJacobi::new(diag),
            agg,
            aggregates: na,
            matrix: a,
            llt,
        })
    }

    /// Each particle's aggregate.
    pub fn aggregate_of(&self) -> &[u32] {
        &self.agg
    }

    /// A_c as a dense symmetric matrix (3 × aggregates square, kg/s), for checks.
    pub fn coarse_dense(&self) -> faer::Mat<f64> {
        let n = 3 * self.aggregates;
        let mut d = faer::Mat::<f64>::zeros(n, n);
        let m = self.matrix.as_ref();
        for col in 0..n {
            for (row, v) in m.row_idx_of_col(col).zip(m.val_of_col(col)) {
                d[(row, col)] = *v;
                d[(col, row)] = *v;
            }
        }
        d
    }

    /// The number of aggregates (the coarse space has three times as many unknowns).
    pub fn aggregates(&self) -> usize {
        self.aggregates
    }
}

impl LinOp<f64> for TwoLevel {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn nrows(&self) -> usize {
        3 * self.agg.len()
    }
    fn ncols(&self) -> usize {
        3 * self.agg.len()
    }
    fn apply(
        &self,
        mut out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        self.jacobi.apply(
            faer::reborrow::ReborrowMut::rb_mut(&mut out),
            rhs,
            par,
            stack,
        );
        let nc = 3 * self.aggregates;
        for c in 0..rhs.ncols() {
            let mut rc = faer::Mat::<f64>::zeros(nc, 1);
            for (k, a) in self.agg.iter().enumerate() {
                for d in 0..3 {
                    rc[(3 * *a as usize + d, 0)] += rhs[(3 * k + d, c)];
                }
            }
            self.llt.solve_in_place(rc.as_mut());
            for (k, a) in self.agg.iter().enumerate() {
                for d in 0..3 {
                    out[(3 * k + d, c)] += rc[(3 * *a as usize + d, 0)];
                }
            }
        }
    }
    fn conj_apply(
        &self,
        out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        self.apply(out, rhs, par, stack);
    }
}

impl Precond<f64> for TwoLevel {}
