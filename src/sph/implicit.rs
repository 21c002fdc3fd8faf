//! The implicit velocity operator: backward Euler in velocity over the particle set (DESIGN §6,
//! "Implicit integration"), the particle form of the seed's Abaqus/Standard update (seed Eqs.
//! 7–8).
//!
//! With G the corrected velocity gradient, (G v)_i = L_i = Σ_j V_j (v_j − v_i) ⊗ g_ij,
//! g_ij = B_i ∇_i W_ij (Bonet & Lok 1999, as the gradient pass), and the internal force of a
//! stress field S written as the exact negative adjoint of G,
//! f(S) = −Gᵀ V S, f_k = V_k Σ_j V_j (S_j B_j + S_k B_k) ∇_k W_kj
//! (the derivative of −Σ_i V_i S_i : L_i with respect to v_k: the pair form of the variationally
//! consistent corrected SPH of Bonet & Lok 1999, antisymmetric in each pair, so Σ_k f_k = 0 for
//! every S), the step's momentum balance M (v¹ − v⁰)/Δt = f(C : D¹ + σ_h) + M g, with D¹ =
//! sym(G v¹), C_i the tangent (the seed's Eq. 8 viscous tangent plus the penalty term K J Δt I⊗I
//! of P¹ = P⁰ − K J Δt tr D¹) and σ_h the part of the end-of-step stress that does not depend
//! on v¹, is the linear system
//!
//!   A v¹ = (M/Δt + Gᵀ V C G) v¹ = M v⁰/Δt + M g + f(σ_h).
//!
//! A is symmetric for any C with major symmetry, and positive definite where every C_i is
//! positive semi-definite on symmetric tensors (M/Δt > 0 covers the null space of G, the
//! lattice's odd–even modes). [`ViscousOperator`] applies it without assembling it (a faer
//! [`faer::matrix_free::LinOp`]); [`BlockJacobi`] is its 3×3 block-diagonal preconditioner
//! (A's exact diagonal blocks without hourglass control, [`Pairs::diagonal`]).
//!
//! The wall ghosts enter G as affine maps of their sources' velocities, v_g = A_g v_src + c_g
//! (stick and slip mirrors and their corner and symmetry images; the explicit step's quadratic
//! first-layer stick term enters c_g with its value at the step's start, lagged, as taking it
//! into A_g made the adjoint carry three times the ghost's share back to the first layer (README,
//! "Implicit step"); a Coulomb wall's stick fraction enters the same map, 0 or 1 in the step's
//! active set, whose sliding particles carry the friction traction as a load,
//! [`crate::sph::boundary::Boundary::coulomb_pass`]): A_g in the operator, whose adjoint carries each ghost's
//! share back to its source, and the walls' motion c_g in the right-hand side. The adjoint
//! carries the stress into the ghosts at zero order; at stick walls the ghosts also carry the
//! explicit step's linear continuation of the deviatoric stress ([`Continuation`]), whose wall
//! rows are not symmetric, so that those steps are solved by BiCGSTAB (the operator above,
//! without the continuation, is symmetric, and the preconditioners are built from it). The walls' reaction is the
//! adjoint's plus the continuation's.

use crate::material::Sym3;
use crate::sph::boundary::ghosts::{
    continued_increment, hydrostatic_increment, GhostSource, Ghosts, StressGradientSums, NO_WALL,
};
use crate::sph::domain::Domain;
use crate::sph::kernel::Kernel;
use crate::sph::neighbors::NeighborList;
use crate::sph::pairs::{for_each_pair, outer, Fluid, NeighborSource};
use crate::sph::particles::Particles;
use crate::sph::passes::forces::{
    ghost_hourglass_viscosity, hourglass_residual, hourglass_term, hourglass_viscosity,
};
use crate::walls::NO_PLANE;
use faer::dyn_stack::{MemStack, StackReq};
use faer::matrix_free::{LinOp, Precond};
use faer::{MatMut, MatRef, Par};
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use std::marker::PhantomData;
use std::sync::Mutex;

/// A 6×6 stiffness in Mandel form (row-major), Pa·s: mandel(S) = C · mandel(D).
pub type Mandel = [[f64; 6]; 6];

/// C : D for a Mandel stiffness `c` and a symmetric `d`.
#[inline(always)]
pub fn mandel_apply(c: &Mandel, d: Sym3) -> Sym3 {
    let m = d.to_mandel();
    let mut out = [0.0; 6];
    for (o, row) in out.iter_mut().zip(c) {
        *o = row.iter().zip(&m).map(|(a, b)| a * b).sum();
    }
    Sym3::from_mandel(out)
}

/// The penalty pressure's tangent K J Δt I⊗I (Pa·s) added to `c`: P¹ = P⁰ − K J Δt tr D¹.
pub fn add_bulk(c: &mut Mandel, bulk_modulus: f64, j: f64, dt: f64) {
    let k = bulk_modulus * j * dt;
    for row in c.iter_mut().take(3) {
        for x in row.iter_mut().take(3) {
            *x += k;
        }
    }
}

/// The block D_a : C : D_b (Pa·s/m²) of the velocity increments whose velocity-gradient
/// increments are `cols` (δL = cols[a] for δv = e_a, 1/m), D = sym(δL).
fn block_cols(c: &Mandel, cols: &[DMat3; 3]) -> DMat3 {
    let d = cols.map(|m| Sym3::sym(&m).to_mandel());
    let mut q = [[0.0; 3]; 3];
    for a in 0..3 {
        let mut cd = [0.0; 6];
        for (r, x) in cd.iter_mut().enumerate() {
            *x = (0..6).map(|s| c[r][s] * d[a][s]).sum();
        }
        for b in 0..3 {
            q[b][a] = (0..6).map(|r| cd[r] * d[b][r]).sum();
        }
    }
    DMat3::from_cols_array_2d(&q)
}

/// A compressed-row index: the entries `idx[start[r]..start[r + 1]]` of row r.
#[derive(Debug, Clone, Default)]
pub(crate) struct Rows {
    start: Vec<u32>,
    idx: Vec<u32>,
}

impl Rows {
    /// Heap bytes held.
    fn heap_bytes(&self) -> usize {
        4 * (self.start.len() + self.idx.len())
    }

    pub(crate) fn of(&self, r: usize) -> &[u32] {
        &self.idx[self.start[r] as usize..self.start[r + 1] as usize]
    }

    /// Row `to` lists every `from` whose entries (`entries(from)`) hold it, in the order of
    /// `from` (a counting sort: deterministic).
    pub(crate) fn transpose<'e>(
        nfrom: usize,
        nto: usize,
        entries: impl Fn(usize) -> &'e [u32],
    ) -> Rows {
        let mut start = vec![0u32; nto + 1];
        for f in 0..nfrom {
            for &t in entries(f) {
                start[t as usize + 1] += 1;
            }
        }
        for r in 0..nto {
            start[r + 1] += start[r];
        }
        let mut fill = start.clone();
        let mut idx = vec![0u32; start[nto] as usize];
        for f in 0..nfrom {
            for &t in entries(f) {
                idx[fill[t as usize] as usize] = f as u32;
                fill[t as usize] += 1;
            }
        }
        Rows { start, idx }
    }
}

/// Every pair within the kernel support, row by row, with r (m) and (dW/dr)/r (1/m⁵ for a
/// 3-D kernel): the positions do not move during a solve, so the operator's loops read them
/// instead of evaluating the kernel at every application.
#[derive(Debug, Default)]
struct PairCache {
    start: Vec<usize>,
    k: Vec<u32>,
    r: Vec<DVec3>,
    f: Vec<f64>,
}

impl PairCache {
    /// Heap bytes held: the row starts and 36 bytes a pair (index, r, (dW/dr)/r).
    fn heap_bytes(&self) -> usize {
        8 * self.start.len() + (4 + 24 + 8) * self.k.len()
    }

    /// The largest transient of [`Self::build`], bytes: its per-row lists of (u32, DVec3, f64)
    /// tuples, 40 bytes a pair, beside the finished arrays (their capacity beyond their length
    /// is not counted: measured on the seed-resolution disk, README "Implicit step").
    fn build_transient_bytes(&self) -> usize {
        40 * self.k.len()
    }

    /// The rows of `rows` entries, each the pairs that `row(i, push)` pushes (deterministic:
    /// rows are concatenated in order).
    fn build(rows: usize, row: impl Fn(usize, &mut Vec<(u32, DVec3, f64)>) + Sync) -> Self {
        let per: Vec<Vec<(u32, DVec3, f64)>> = (0..rows)
            .into_par_iter()
            .map(|i| {
                let mut v = Vec::new();
                row(i, &mut v);
                v
            })
            .collect();
        let total = per.iter().map(Vec::len).sum();
        let mut c = PairCache {
            start: Vec::with_capacity(rows + 1),
            k: Vec::with_capacity(total),
            r: Vec::with_capacity(total),
            f: Vec::with_capacity(total),
        };
        c.start.push(0);
        for v in per {
            for (k, r, f) in v {
                c.k.push(k);
                c.r.push(r);
                c.f.push(f);
            }
            c.start.push(c.k.len());
        }
        c
    }

    /// `g(k, r, (dW/dr)/r)` for every pair of row `i`.
    #[inline(always)]
    fn each(&self, i: usize, mut g: impl FnMut(usize, DVec3, f64)) {
        for e in self.start[i]..self.start[i + 1] {
            g(self.k[e] as usize, self.r[e], self.f[e]);
        }
    }
}

/// Appends `weight(i, k, r)` for every pair of `cache`, row by row, to `out` (the rows computed
/// in parallel, concatenated in order: deterministic).
fn weight_rows(
    cache: &PairCache,
    out: &mut Vec<f64>,
    weight: impl Fn(usize, usize, DVec3) -> f64 + Sync,
) {
    let rows: Vec<Vec<f64>> = (0..cache.start.len().saturating_sub(1))
        .into_par_iter()
        .map(|i| {
            let mut row = Vec::with_capacity(cache.start[i + 1] - cache.start[i]);
            cache.each(i, |k, r, _| row.push(weight(i, k, r)));
            row
        })
        .collect();
    for row in rows {
        out.extend_from_slice(&row);
    }
}

/// The wall ghosts as the operator sees them: their velocities affine maps of their sources'
/// (v_g = A_g v_src + c_g, [`Ghosts::va`], [`Ghosts::vc`]), their volumes, and the two index
/// maps the adjoint needs: which fluid particles see each ghost, and each particle's ghosts.
struct WallPairs<'a> {
    g: &'a Ghosts,
    vol: Vec<f64>,
    own: Rows,
    /// Σ_g V_g ∇_k W_kg over each particle's ghost neighbours, 1/m (it does not depend on the
    /// velocities: computed once, not at every application).
    grad: Vec<DVec3>,
    /// Each particle's ghost pairs (r = x_i − x_g).
    pairs: PairCache,
    /// Each ghost's fluid pairs, the particles that see it (r = x_i − x_g).
    seen_pairs: PairCache,
    /// Each ghost's entries in `pairs` (hourglass control's pair viscosities are per entry), and
    /// the fluid particle (row) of every entry.
    pair_index: Rows,
    pair_row: Vec<u32>,
    /// The stick walls' stress continuation (None: no continued ghost, or not asked for).
    cont: Option<Continuation>,
}

/// The stick walls' stress continuation in the implicit step (the explicit step's ghost stress,
/// [`Ghosts::update_stress`]): each stick (or Coulomb) ghost g of a source s whose fluid
/// neighbourhood can be inverted carries the increment δ_g = β ∇τ_s · (x_g − x_s) of the
/// source's deviatoric stress (reflected as the ghost is: its symmetry images, a concave
/// crease's second face), with ∇τ_s = M_s⁻ᵀ Σ_j V_j (τ_j − τ_s) ⊗ ∇W_sj over the fluid
/// neighbours and the symmetry images (Bonet & Lok 1999, the truncated neighbourhood's first-order
/// correction), and every fluid particle k that sees g takes its pair share V_k V_g δ_g B_g ∇_k W_kg.
/// The adjoint's wall rows alone continue the stress at zero order (even about the wall, what
/// the explicit step falls back to where M cannot be inverted): inconsistent where the shear
/// stress has a normal gradient, so that the first layer at a stick wall slips (the body-force
/// Poiseuille flow at 4 across: the first layer at 2.07 times the series velocity; README,
/// "Implicit step"). The continuation is linear in the velocities but not symmetric: with it the
/// step is solved by BiCGSTAB ([`solve`]). The zero order it adds to is the adjoint's, which is
/// the explicit step's τ_s where the ghosts mirror their sources in a plane (a flat wall); at
/// creases and curved walls the two zero orders differ. The sources are those of the gradient
/// pass at the step's start: a Coulomb particle the active set turns from sliding to sticking
/// within the step keeps the zero order until the next.
struct Continuation {
    /// The sources whose stress gradient a continued ghost reads, and their M⁻ᵀ (1/m³·m³: the
    /// gradient pass's `stick_mt`).
    sources: Vec<u32>,
    mt: Vec<DMat3>,
    /// Each particle's index in `sources` (u32::MAX: none).
    slot: Vec<u32>,
    /// Per ghost: β (times 1 − 2β₂ for a crease's second face; 0: not continued), the ghost's
    /// further reflection R_s and its kernel correction R_s R B_s R R_sᵀ (the offset is
    /// [`Ghosts::stick_offset`]).
    coef: Vec<f64>,
    rs: Vec<DMat3>,
    bg: Vec<DMat3>,
}

impl Continuation {
    /// The continued ghosts of `ghosts` over the particles' `b` and the gradient pass's
    /// `stick_mt` (zero where M is not inverted); None when no ghost is continued.
    fn new(ghosts: &Ghosts, b: &[DMat3], stick_mt: &[DMat3]) -> Option<Continuation> {
        let ng = ghosts.len();
        let mut c = Continuation {
            sources: Vec::new(),
            mt: Vec::new(),
            slot: vec![u32::MAX; b.len()],
            coef: vec![0.0; ng],
            rs: vec![DMat3::IDENTITY; ng],
            bg: vec![DMat3::ZERO; ng],
        };
        for k in 0..ng {
            let i = ghosts.src[k] as usize;
            let beta = ghosts.beta[k];
            if beta <= 0.0 || stick_mt.get(i).is_none_or(|m| *m == DMat3::ZERO) {
                continue;
            }
            let rs = ghosts.reflect[k];
            let double = ghosts.via[k][1] != NO_PLANE || ghosts.other[k] != NO_WALL;
            c.coef[k] = if ghosts.images[k] == 0 && double {
                beta * (1.0 - 2.0 * ghosts.beta2[k])
            } else {
                beta
            };
            c.rs[k] = rs;
            c.bg[k] = ghosts.kernel_correction(k, b[i]);
            if c.slot[i] == u32::MAX {
                c.slot[i] = c.sources.len() as u32;
                c.sources.push(i as u32);
                c.mt.push(stick_mt[i]);
            }
        }
        (!c.sources.is_empty()).then_some(c)
    }
}

/// What the operator reads of the particle set: positions, masses, volumes, the kernel
/// correction B (from the gradient pass), the pairs within the support and the wall ghosts.
pub struct Pairs<'a, K: Kernel> {
    fluid: Fluid<'a>,
    x: &'a [DVec3],
    m: &'a [f64],
    vol: Vec<f64>,
    b: &'a [DMat3],
    /// The fluid pairs within the support.
    pairs: PairCache,
    walls: Option<WallPairs<'a>>,
    kernel: PhantomData<K>,
}

impl<'a, K: Kernel> Pairs<'a, K> {
    /// The pairs of the particles `p` with the kernel corrections `b` (B_i = M_i⁻ᵀ, the
    /// gradient pass's, ghosts included) over `lists`, and the wall `ghosts` over
    /// `ghost_lists` (fluid → ghost), smoothing length `h` (m).
    pub fn new(
        p: &'a Particles,
        b: &'a [DMat3],
        lists: &'a NeighborList,
        ghosts: &'a Ghosts,
        ghost_lists: &'a NeighborList,
        domain: &'a Domain,
        h: f64,
    ) -> Self {
        let fluid = Fluid::new(p, &[], &[]);
        let vol = (0..p.len()).map(|i| fluid.vol(i)).collect();
        let walls = (!ghosts.is_empty()).then(|| {
            let src = GhostSource::new(ghosts, p);
            let n = p.len();
            let gvol: Vec<f64> = (0..ghosts.len()).map(|k| src.vol(k)).collect();
            let seen_by = Rows::transpose(n, ghosts.len(), |i| ghost_lists.of(i));
            let pairs = PairCache::build(n, |k, out| {
                for_each_pair::<K, _>(&src, ghost_lists.of(k), p.x[k], domain, h, |g, r, _, f| {
                    out.push((g as u32, r, f))
                })
            });
            let grad = (0..n)
                .into_par_iter()
                .map(|k| {
                    let mut grad = DVec3::ZERO;
                    pairs.each(k, |g, r, f| grad += r * (f * gvol[g]));
                    grad
                })
                .collect();
            let r2max = K::support(h) * K::support(h);
            let seen_pairs = PairCache::build(ghosts.len(), |g, out| {
                for &i in seen_by.of(g) {
                    let r = domain.separation(p.x[i as usize], ghosts.x[g]);
                    let r2 = r.length_squared();
                    if r2 < r2max {
                        out.push((i, r, K::f(r2.sqrt(), h)));
                    }
                }
            });
            let pair_index = Rows::transpose(pairs.k.len(), ghosts.len(), |e| {
                std::slice::from_ref(&pairs.k[e])
            });
            let mut pair_row = Vec::with_capacity(pairs.k.len());
            for i in 0..n {
                pair_row.extend(std::iter::repeat_n(
                    i as u32,
                    pairs.start[i + 1] - pairs.start[i],
                ));
            }
            WallPairs {
                grad,
                vol: gvol,
                pairs,
                seen_pairs,
                pair_index,
                pair_row,
                own: Rows::transpose(ghosts.len(), n, |k| std::slice::from_ref(&ghosts.src[k])),
                g: ghosts,
                cont: None,
            }
        });
        let pairs = PairCache::build(p.len(), |i, out| {
            for_each_pair::<K, _>(&fluid, lists.of(i), p.x[i], domain, h, |j, r, _, f| {
                out.push((j as u32, r, f))
            })
        });
        Pairs {
            fluid,
            x: &p.x,
            m: &p.m,
            vol,
            b,
            pairs,
            walls,
            kernel: PhantomData,
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// The heap bytes of the pair lists and their per-particle and per-ghost data, and the
    /// largest transient while they are built (bytes): what a step holds beside its scratch.
    pub fn heap_bytes(&self) -> (usize, usize) {
        let mut held = self.pairs.heap_bytes() + 8 * self.vol.len();
        let mut transient = self.pairs.build_transient_bytes();
        if let Some(w) = &self.walls {
            held += w.pairs.heap_bytes()
                + w.seen_pairs.heap_bytes()
                + w.own.heap_bytes()
                + w.pair_index.heap_bytes()
                + 4 * w.pair_row.len()
                + 8 * w.vol.len()
                + 24 * w.grad.len();
            transient = transient
                .max(w.pairs.build_transient_bytes())
                .max(w.seen_pairs.build_transient_bytes());
            if let Some(c) = &w.cont {
                // Its per-ghost data, and an application's increments δ_g and δ_g B_g (held
                // while the solve runs) and the sources' gradients.
                held += c.sources.len() * (4 + 72 + 144)
                    + 4 * c.slot.len()
                    + c.coef.len() * (8 + 72 + 72 + 2 * 72);
            }
        }
        (held, transient)
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// The number of fluid pairs (ordered, within the support).
    pub fn pair_count(&self) -> usize {
        self.pairs.k.len()
    }

    /// The number of hourglass control's pairs, the length of [`Self::hourglass_weights`]: the
    /// fluid pairs, then each particle's ghost pairs.
    pub fn hourglass_pair_count(&self) -> usize {
        self.pairs.k.len() + self.walls.as_ref().map_or(0, |w| w.pairs.k.len())
    }

    /// The stick walls' stress continuation ([`Continuation`]) with the gradient pass's
    /// `stick_mt` (M⁻ᵀ of each stick source's fluid neighbourhood, zero where not inverted).
    pub fn with_stick_continuation(mut self, stick_mt: &[DMat3]) -> Self {
        if let Some(w) = &mut self.walls {
            w.cont = Continuation::new(w.g, self.b, stick_mt);
        }
        self
    }

    /// Whether any ghost carries the stick continuation (the operator is then not symmetric).
    pub fn has_continuation(&self) -> bool {
        self.walls.as_ref().is_some_and(|w| w.cont.is_some())
    }

    /// Each continued ghost's stress increment δ_g (Pa) for the stresses `s` (Pa, their
    /// deviatoric parts continued), zero for the others.
    fn continued_deltas(&self, w: &WallPairs<'_>, c: &Continuation, s: &[DMat3]) -> Vec<DMat3> {
        let dev = |m: &DMat3| Sym3::sym(m).dev();
        let g = w.g;
        let grads: Vec<[DVec3; 6]> = c
            .sources
            .par_iter()
            .zip(&c.mt)
            .map(|(&i, mt)| {
                let i = i as usize;
                let ti = dev(&s[i]);
                let mut sums = StressGradientSums::default();
                self.pairs.each(i, |j, r, f| {
                    sums.add(r * (f * self.vol[j]), dev(&s[j]) - ti)
                });
                w.pairs.each(i, |k, r, f| {
                    if g.fluid[k] {
                        let rm = g.image_reflection(k);
                        let tau = dev(&(rm * s[g.src[k] as usize] * rm.transpose()));
                        sums.add(r * (f * w.vol[k]), tau - ti);
                    }
                });
                sums.finish(*mt)
            })
            .collect();
        (0..g.len())
            .into_par_iter()
            .map(|k| {
                if c.coef[k] == 0.0 {
                    return DMat3::ZERO;
                }
                let gr = &grads[c.slot[g.src[k] as usize] as usize];
                let d = (continued_increment(gr, g.stick_offset(k)) * c.coef[k]).to_mat3();
                c.rs[k] * d * c.rs[k].transpose()
            })
            .collect()
    }

    /// δ_g B_g of every ghost (Pa, zero for those not continued) for the stresses `s` (Pa).
    fn continued_shares(&self, w: &WallPairs<'_>, c: &Continuation, s: &[DMat3]) -> Vec<DMat3> {
        self.continued_deltas(w, c, s)
            .iter()
            .zip(&c.bg)
            .map(|(d, b)| *d * *b)
            .collect()
    }

    /// The stick continuation's force on the fluid (N) for the stresses `s` (Pa), into `out`
    /// (zero without continued ghosts): V_k Σ_g V_g δ_g B_g ∇_k W_kg over each particle's ghost pairs.
    pub fn continuation_force(&self, s: &[DMat3], out: &mut [DVec3]) {
        let Some((w, c)) = self
            .walls
            .as_ref()
            .and_then(|w| w.cont.as_ref().map(|c| (w, c)))
        else {
            out.fill(DVec3::ZERO);
            return;
        };
        let db = self.continued_shares(w, c, s);
        out.fill(DVec3::ZERO);
        self.share_force(w, &db, |g| c.coef[g] != 0.0, out);
    }

    /// Adds the force of per-ghost stress shares `db` (δ_g B_g, Pa) on the fluid into `out`
    /// (N): V_k Σ_g V_g δ_g B_g ∇_k W_kg over each particle's pairs with the ghosts `active`.
    fn share_force(
        &self,
        w: &WallPairs<'_>,
        db: &[DMat3],
        active: impl Fn(usize) -> bool + Sync,
        out: &mut [DVec3],
    ) {
        out.par_iter_mut().enumerate().for_each(|(k, o)| {
            let mut f = DVec3::ZERO;
            w.pairs.each(k, |g, r, fr| {
                if active(g) {
                    f += db[g] * (r * (fr * w.vol[g]));
                }
            });
            *o += f * self.vol[k];
        });
    }

    /// Adds the walls' reaction to [`Self::share_force`] into `out` (N, particle-major,
    /// `walls` per particle, as [`Self::wall_reactions`]): the opposite of the pair shares
    /// ghost g gives the fluid particles that see it, on g's wall, in the row of g's source
    /// (the slot the Coulomb walls' normal push is read from).
    fn share_reactions(
        &self,
        w: &WallPairs<'_>,
        db: &[DMat3],
        active: impl Fn(usize) -> bool + Sync,
        walls: usize,
        out: &mut [DVec3],
    ) {
        out.par_chunks_mut(walls.max(1))
            .enumerate()
            .for_each(|(k, row)| {
                for &g in w.own.of(k) {
                    let g = g as usize;
                    if !active(g) {
                        continue;
                    }
                    let mut on_fluid = DVec3::ZERO;
                    w.seen_pairs.each(g, |i, r, fr| {
                        on_fluid += db[g] * (r * (fr * w.vol[g])) * self.vol[i];
                    });
                    row[w.g.wall[g] as usize] -= on_fluid;
                }
            });
    }

    /// Per ghost g of source s: −P_g ΔP_g B_g, the ghost's hydrostatic pressure ΔP_g = ρ_s
    /// g·(x_g − x_s) (Pa; Adami et al. 2012, Eq. 27, for a wall at rest or moving uniformly,
    /// as the explicit step's ghost pressure has it; `gravity` in m/s²) as a stress times the
    /// ghost's kernel correction B_g = R_s R B_s R R_sᵀ, its pair shares projected by
    /// P_g = β I + (1 − β) n_g n_gᵀ (n_g = R_s n, β the stick fraction) so that a slip wall
    /// takes no tangential reaction from it, as from the adjoint's terms. Empty without
    /// gravity or ghosts.
    fn hydrostatic_shares(&self, gravity: DVec3) -> Vec<DMat3> {
        let Some(w) = self.walls.as_ref().filter(|_| gravity != DVec3::ZERO) else {
            return Vec::new();
        };
        (0..w.g.len())
            .into_par_iter()
            .map(|g| {
                let s = w.g.src[g] as usize;
                let dp =
                    hydrostatic_increment(self.m[s] / self.vol[s], gravity, w.g.x[g] - self.x[s]);
                let (ng, beta) = (w.g.reflect[g] * w.g.n[g], w.g.beta[g]);
                let project = DMat3::IDENTITY * beta + outer(ng, ng) * (1.0 - beta);
                project * w.g.kernel_correction(g, self.b[s]) * -dp
            })
            .collect()
    }

    /// The wall ghosts' hydrostatic pressure's force on the fluid (N), added to `out`: each
    /// fluid particle k takes V_k Σ_g V_g (−ΔP_g B_g) ∇_k W_kg over its ghost pairs
    /// ([`Self::hydrostatic_shares`]). The ghosts' pressure otherwise continues their sources'
    /// at zero order (the adjoint's), which leaves a column at rest under gravity an odd–even
    /// pressure mode of ±3% of ρgH (README, "Implicit step"); with it the ghosts carry the
    /// explicit step's hydrostatic term (at a slip wall its normal part only). It does not
    /// depend on the velocities: a right-hand side term.
    pub fn hydrostatic_force(&self, gravity: DVec3, out: &mut [DVec3]) {
        let hp = self.hydrostatic_shares(gravity);
        if let Some(w) = self.walls.as_ref().filter(|_| !hp.is_empty()) {
            self.share_force(w, &hp, |_| true, out);
        }
    }

    /// Adds the walls' reaction to [`Self::hydrostatic_force`] into `out` (N, particle-major,
    /// `walls` per particle, as [`Self::wall_reactions`]): the opposite of ghost g's pair shares,
    /// on g's wall, in the row of g's source.
    pub fn hydrostatic_reactions(&self, gravity: DVec3, walls: usize, out: &mut [DVec3]) {
        let hp = self.hydrostatic_shares(gravity);
        if let Some(w) = self.walls.as_ref().filter(|_| !hp.is_empty()) {
            self.share_reactions(w, &hp, |_| true, walls, out);
        }
    }

    /// Adds the walls' reaction to the stick continuation's force for the stresses `s` (Pa)
    /// into `out` (N, particle-major, `walls` per particle, as [`Self::wall_reactions`]): the
    /// opposite of the pair shares ghost g gives the fluid particles that see it, on g's wall,
    /// in the row of g's source (the slot the Coulomb walls' normal push is read from).
    pub fn continuation_reactions(&self, s: &[DMat3], walls: usize, out: &mut [DVec3]) {
        let Some((w, c)) = self
            .walls
            .as_ref()
            .and_then(|w| w.cont.as_ref().map(|c| (w, c)))
        else {
            return;
        };
        let db = self.continued_shares(w, c, s);
        self.share_reactions(w, &db, |g| c.coef[g] != 0.0, walls, out);
    }

    /// The linear part of the corrected velocity gradients L = G v (1/s) of the velocities `v`
    /// (m/s): the ghosts at A_g v_src (their walls' motion c_g is [`Self::wall_gradient`]).
    pub fn gradient(&self, v: &[DVec3], out: &mut [DMat3]) {
        out.par_iter_mut().enumerate().for_each(|(i, l)| {
            let mut g = DMat3::ZERO;
            self.pairs.each(i, |j, r, f| {
                g += outer((v[j] - v[i]) * self.vol[j], r * f);
            });
            if let Some(w) = &self.walls {
                w.pairs.each(i, |k, r, f| {
                    let vg = w.g.va[k] * v[w.g.src[k] as usize];
                    g += outer((vg - v[i]) * w.vol[k], r * f);
                });
            }
            *l = g * self.b[i].transpose();
        });
    }

    /// The part of L that the walls' motion gives, Σ_g V_g c_g ⊗ B_i ∇W_ig (1/s), into `out`.
    pub fn wall_gradient(&self, out: &mut [DMat3]) {
        out.par_iter_mut().enumerate().for_each(|(i, l)| {
            let mut g = DMat3::ZERO;
            if let Some(w) = &self.walls {
                w.pairs.each(i, |k, r, f| {
                    g += outer(w.g.vc[k] * w.vol[k], r * f);
                });
            }
            *l = g * self.b[i].transpose();
        });
    }

    /// The internal force f(S) = −Gᵀ V S (N) of the stresses `s` (Pa; any 3×3 field, the
    /// hourglass term's is not symmetric), G the linear
    /// part of the gradient: the pairs' terms, and through each ghost g of a source k
    /// −V_g A_gᵀ Σ_i V_i S_i B_i ∇_i W_ig over the particles i that see it.
    pub fn force(&self, s: &[DMat3], out: &mut [DVec3]) {
        let q: Vec<DVec3> = match &self.walls {
            None => Vec::new(),
            Some(w) => (0..w.g.len())
                .into_par_iter()
                .map(|g| self.ghost_q(w, s, g))
                .collect(),
        };
        // S_j B_j once per particle, not once per pair.
        let sb: Vec<DMat3> = s
            .par_iter()
            .zip(self.b.par_iter())
            .map(|(s, b)| *s * *b)
            .collect();
        out.par_iter_mut().enumerate().for_each(|(k, fk)| {
            let sb_k = sb[k];
            let mut f = DVec3::ZERO;
            self.pairs.each(k, |j, r, w| {
                f += (sb[j] + sb_k) * (r * (w * self.vol[j]));
            });
            let mut scatter = DVec3::ZERO;
            if let Some(w) = &self.walls {
                f += sb_k * w.grad[k];
                for &g in w.own.of(k) {
                    let g = g as usize;
                    scatter += w.g.va[g].transpose() * q[g] * w.vol[g];
                }
            }
            *fk = f * self.vol[k] - scatter;
        });
    }

    /// The walls' reaction to the stresses `s` (Pa): the force the fluid exerts on each wall
    /// through each particle's ghosts, added to `out` (N, particle-major, `walls` per
    /// particle; nothing for particles without ghosts). The fluid's force from ghost g is
    /// V_g (I − A_gᵀ) q_g, q_g = Σ_i V_i S_i B_i ∇_i W_ig (the own-ghost and the adjoint's terms
    /// of [`Self::force`]): twice q_g for a stick mirror, its normal part twice for a slip one.
    pub fn wall_reactions(&self, s: &[DMat3], walls: usize, out: &mut [DVec3]) {
        let Some(w) = &self.walls else {
            return;
        };
        out.par_chunks_mut(walls.max(1))
            .enumerate()
            .for_each(|(k, row)| {
                for &g in w.own.of(k) {
                    let g = g as usize;
                    let q = self.ghost_q(w, s, g);
                    let on_fluid = (q - w.g.va[g].transpose() * q) * w.vol[g];
                    row[w.g.wall[g] as usize] -= on_fluid;
                }
            });
    }

    /// q_g = Σ_i V_i S_i B_i ∇_i W_ig (Pa·m², the stresses `s`) over the fluid particles that
    /// see ghost `g`: the share of its source's force that the ghost carries back.
    fn ghost_q(&self, w: &WallPairs<'_>, s: &[DMat3], g: usize) -> DVec3 {
        let mut q = DVec3::ZERO;
        w.seen_pairs.each(g, |i, r, f| {
            q += s[i] * (self.b[i] * (r * f)) * self.vol[i];
        });
        q
    }

    /// Hourglass control's viscosity per pair, Pa·s, in the order of the pairs' rows (`mu` of
    /// [`Self::hourglass`], [`Self::diagonal`] and [`ViscousOperator::new`]): the explicit
    /// step's mode-scaled viscosity ([`crate::sph::passes::forces::hourglass_viscosity`],
    /// coefficient `c_hg`, the particles' `lam_min` and `lam_max`, Pa·s) with its sensor read
    /// from the step's start, the velocities `v` (m/s) and gradients `l` (1/s): a Picard
    /// linearisation, the nonlinear coefficient lagged by one step so that the step's system
    /// stays linear and symmetric (the sensor is symmetric in the pair). The fluid pairs come
    /// first, then each particle's ghost pairs (a ghost at its map's velocity A_g v_src + c_g and
    /// its mirrored gradient, [`Ghosts::gradient_map`], with its source's stiffness range) at
    /// the sensor's stiff part alone ([`ghost_hourglass_viscosity`]: zero for an isotropic
    /// fluid). With `v` and `l` zero every fluid pair reads the resolved modes'
    /// c_hg (λ_min,i + λ_min,j)/4.
    pub fn hourglass_weights(
        &self,
        c_hg: f64,
        v: &[DVec3],
        l: &[DMat3],
        lam_min: &[f64],
        lam_max: &[f64],
    ) -> Vec<f64> {
        let mut mu = Vec::with_capacity(self.hourglass_pair_count());
        weight_rows(&self.pairs, &mut mu, |i, j, r| {
            let (resid, resolved) = hourglass_residual(v[j] - v[i], l[i] + l[j], r);
            hourglass_viscosity(
                c_hg,
                resid,
                resolved,
                (lam_min[i], lam_min[j]),
                (lam_max[i], lam_max[j]),
            )
        });
        if let Some(w) = &self.walls {
            let ghost = self.ghost_states(v, l, true);
            weight_rows(&w.pairs, &mut mu, |i, k, r| {
                let s = w.g.src[k] as usize;
                let (vg, lg) = ghost[k];
                let (resid, resolved) = hourglass_residual(vg - v[i], l[i] + lg, r);
                ghost_hourglass_viscosity(
                    c_hg,
                    resid,
                    resolved,
                    (lam_min[i], lam_min[s]),
                    (lam_max[i], lam_max[s]),
                )
            });
        }
        mu
    }

    /// Hourglass control in the implicit step's variational form: the energy
    /// E = ¼ Σ_i Σ_j w_ij |e_ij|² of the pairs' residuals e_ij = (v_j − v_i) + ½(L_i + L_j)
    /// (x_i − x_j) (the explicit term's, [`crate::sph::passes::forces::hourglass_term`], zero for
    /// linear fields), w_ij = −2 μ_ij V_i V_j (dW/dr)/r with μ_ij the pair's viscosity (Pa·s,
    /// `mu`, [`Self::hourglass_weights`]: the explicit step's mode-scaled one, its sensor lagged
    /// to the step's start). Its force −∂E/∂v = d + f(T/V), with d_i = Σ_j w_ij e_ij (N, the
    /// explicit term's pair sum) and T_i = ½ Σ_j w_ij e_ij ⊗ (x_i − x_j) (N·m) carried through L
    /// by the adjoint, is linear in v (for given L) and its operator symmetric positive
    /// semi-definite: it holds the odd–even mode that G cannot see.
    ///
    /// The wall ghosts' pairs enter with the explicit step's pair residual, each (i, g) once:
    /// E gains ½ Σ_i Σ_g w_ig |e_ig|², the ghost at v_g = A_g v_s (+ c_g) and L_g = 𝓛_g(L_s) of
    /// its source s ([`Ghosts::gradient_map`]), so that the first layers at a wall are held
    /// against their mirror images too. A pair's force w_ig e_ig acts on i, as the explicit
    /// term does; being the energy's gradient, its source also takes −A_gᵀ w_ig e_ig (which the
    /// explicit step leaves to the wall: at a stick particle's own mirror, A_g = −I, the fluid
    /// takes twice the explicit pair force), and ½ w_ig e_ig ⊗ r goes into T_i and, through
    /// 𝓛_gᵀ, into T_s; the wall takes the rest ([`Self::hourglass_wall_reactions`]: normal to a
    /// slip wall, where I − A_gᵀ = 2nn). `affine`: the ghosts' velocities
    /// include their walls' motion c_g (the full residual; off for the operator's linear part).
    /// Writes d into `d` and T/V (Pa) into `t` for the velocities `v` and gradients `l`.
    pub fn hourglass(
        &self,
        mu: &[f64],
        v: &[DVec3],
        l: &[DMat3],
        affine: bool,
        d: &mut [DVec3],
        t: &mut [DMat3],
    ) {
        let terms = self.ghost_pair_terms(mu, v, l, affine);
        d.par_iter_mut()
            .zip(t.par_iter_mut())
            .enumerate()
            .for_each(|(i, (d, t))| {
                let (mut di, mut ti) = (DVec3::ZERO, DMat3::ZERO);
                let mut e = self.pairs.start[i];
                self.pairs.each(i, |j, r, f| {
                    let (res, _) = hourglass_residual(v[j] - v[i], l[i] + l[j], r);
                    let we = self.fluid_pair_term(res, mu[e], i, j, f);
                    e += 1;
                    di += we;
                    ti += outer(we * 0.5, r);
                });
                if let Some(w) = &self.walls {
                    // i's own pairs with the ghosts it sees.
                    let mut e = w.pairs.start[i];
                    w.pairs.each(i, |_, r, _| {
                        let we = terms[e];
                        e += 1;
                        di += we;
                        ti += outer(we * 0.5, r);
                    });
                    // Its ghosts' pairs, through their maps.
                    for &g in w.own.of(i) {
                        let (sum, x) = ghost_hourglass_sums(w, &terms, g as usize);
                        di -= w.g.va[g as usize].transpose() * sum;
                        ti += w.g.gradient_map_adjoint(g as usize, x);
                    }
                }
                *d = di;
                *t = ti * (1.0 / self.vol[i]);
            });
    }

    /// Hourglass control's term w_ij e_ij of the fluid pair (i, j) (N): the explicit step's
    /// pair term ([`hourglass_term`], per unit mass of i) for the residual `res` (m/s), the pair
    /// viscosity `mu` (Pa·s) and `f` = (dW/dr)/r, times m_i.
    fn fluid_pair_term(&self, res: DVec3, mu: f64, i: usize, j: usize, f: f64) -> DVec3 {
        let (rho_i, rho_j) = (self.fluid.rho(i), self.fluid.rho(j));
        hourglass_term(res, mu, self.m[j], rho_i, rho_j, f) * self.m[i]
    }

    /// As [`Self::fluid_pair_term`] for the ghost pair (i, g): the ghost at its source's
    /// density and its mass times the ghost's volume ratio.
    fn ghost_pair_term(
        &self,
        w: &WallPairs<'_>,
        res: DVec3,
        mu: f64,
        i: usize,
        g: usize,
        f: f64,
    ) -> DVec3 {
        let s = w.g.src[g] as usize;
        let mass = self.m[s] * w.g.jac[g];
        let (rho_i, rho_s) = (self.fluid.rho(i), self.fluid.rho(s));
        hourglass_term(res, mu, mass, rho_i, rho_s, f) * self.m[i]
    }

    /// Every ghost's velocity A_g v_s (+ c_g when `affine`) and gradient 𝓛_g(L_s) for the
    /// velocities `v` and gradients `l` (empty without walls).
    fn ghost_states(&self, v: &[DVec3], l: &[DMat3], affine: bool) -> Vec<(DVec3, DMat3)> {
        let Some(w) = &self.walls else {
            return Vec::new();
        };
        let g = w.g;
        (0..g.len())
            .into_par_iter()
            .map(|k| {
                let s = g.src[k] as usize;
                let mut vg = g.va[k] * v[s];
                if affine {
                    vg += g.vc[k];
                }
                (vg, g.gradient_map(k, l[s]))
            })
            .collect()
    }

    /// Every ghost pair's w_ig e_ig (N: the explicit step's ghost pair term, times m_i) in the
    /// order of the particles' ghost pairs, each computed once for its fluid particle's row and
    /// its source's (empty without walls); `affine` as in [`Self::hourglass`].
    fn ghost_pair_terms(&self, mu: &[f64], v: &[DVec3], l: &[DMat3], affine: bool) -> Vec<DVec3> {
        let Some(w) = &self.walls else {
            return Vec::new();
        };
        let ghost = self.ghost_states(v, l, affine);
        let nf = self.pairs.k.len();
        (0..w.pairs.k.len())
            .into_par_iter()
            .map(|e| {
                let (i, g) = (w.pair_row[e] as usize, w.pairs.k[e] as usize);
                let (vg, lg) = ghost[g];
                let (res, _) = hourglass_residual(vg - v[i], l[i] + lg, w.pairs.r[e]);
                self.ghost_pair_term(w, res, mu[nf + e], i, g, w.pairs.f[e])
            })
            .collect()
    }

    /// Adds the walls' reaction to hourglass control's ghost pairs (N) into `out` (particle-major,
    /// `walls` per particle, in the row of each ghost's source, as [`Self::wall_reactions`]):
    /// the fluid takes (I − A_gᵀ) Σ_i w_ig e_ig of ghost g's pairs directly, and its wall the
    /// opposite. (Their share through L, ½ w e ⊗ r, is in the T/V that
    /// [`Self::wall_reactions`] reads.) The full residuals (c_g included) of `v` and `l`.
    pub fn hourglass_wall_reactions(
        &self,
        mu: &[f64],
        v: &[DVec3],
        l: &[DMat3],
        walls: usize,
        out: &mut [DVec3],
    ) {
        let Some(w) = &self.walls else {
            return;
        };
        if mu.is_empty() {
            return;
        }
        let terms = self.ghost_pair_terms(mu, v, l, true);
        out.par_chunks_mut(walls.max(1))
            .enumerate()
            .for_each(|(k, row)| {
                for &g in w.own.of(k) {
                    let g = g as usize;
                    let (sum, _) = ghost_hourglass_sums(w, &terms, g);
                    row[w.g.wall[g] as usize] -= sum - w.g.va[g].transpose() * sum;
                }
            });
    }

    /// The exact 3×3 diagonal blocks of M/Δt + Gᵀ V C G for the tangents `c`, kg/s;
    /// `inertia` = S/Δt (1/s, S the mass scaling), so that the inertia term is m S/Δt. A
    /// particle that sees a ghost of k sees k itself wherever the ghost is k's mirror in a
    /// plane; behind a curved wall, or through a ghost's image in a symmetry plane, it may see
    /// the ghost alone, and that term is in the block too. With hourglass control (`mu` not empty: its pair viscosities, [`Self::hourglass_weights`])
    /// the blocks gain its direct part only, Σ_j w_kj I and the ghost pairs' (the preconditioner
    /// is then approximate).
    pub fn diagonal(&self, c: &[Mandel], mu: &[f64], inertia: f64, out: &mut [DMat3]) {
        out.par_iter_mut().enumerate().for_each(|(k, d)| {
            let mut sum = DMat3::ZERO;
            let mut hg = 0.0;
            // L_k's own columns: −δv ⊗ Σ V g over every neighbour, plus A_g δv ⊗ V_g g_kg for
            // its own ghosts.
            let mut total = DVec3::ZERO;
            let mut own = [DMat3::ZERO; 3];
            // A neighbour i's: δv ⊗ V_k g_ik, plus A_g δv ⊗ V_g g_ig for the ghosts of k it sees.
            let mut e = self.pairs.start[k];
            self.pairs.each(k, |i, r, w| {
                total += self.b[k] * (r * w) * self.vol[i];
                if !mu.is_empty() {
                    hg -= 2.0 * mu[e] * self.vol[i] * self.vol[k] * w;
                }
                e += 1;
                let gik = self.b[i] * (r * w) * -self.vol[k];
                let mut cols = [
                    outer(DVec3::X, gik),
                    outer(DVec3::Y, gik),
                    outer(DVec3::Z, gik),
                ];
                if let Some(wp) = &self.walls {
                    wp.pairs.each(i, |g, rg, fg| {
                        if wp.g.src[g] as usize == k {
                            add_ghost_cols(
                                &mut cols,
                                wp.g.va[g],
                                self.b[i] * (rg * fg) * wp.vol[g],
                            );
                        }
                    });
                }
                sum += block_cols(&c[i], &cols) * self.vol[i];
            });
            if let Some(wp) = &self.walls {
                // The particles that see a ghost of k but not k itself (behind a curved wall,
                // or by a ghost's image in a symmetry plane): their L holds v_k through their
                // pairs with k's ghosts alone, A_g δv ⊗ V_g g_ig summed over those ghosts.
                let mut far: Vec<(u32, u32)> = Vec::new();
                if !wp.own.of(k).is_empty() {
                    let mut near =
                        self.pairs.k[self.pairs.start[k]..self.pairs.start[k + 1]].to_vec();
                    near.sort_unstable();
                    for &g in wp.own.of(k) {
                        for &e in wp.pair_index.of(g as usize) {
                            let i = wp.pair_row[e as usize];
                            if i as usize != k && near.binary_search(&i).is_err() {
                                far.push((i, e));
                            }
                        }
                    }
                }
                far.sort_unstable();
                for run in far.chunk_by(|a, b| a.0 == b.0) {
                    let i = run[0].0 as usize;
                    let mut cols = [DMat3::ZERO; 3];
                    for &(_, e) in run {
                        let (e, g) = (e as usize, wp.pairs.k[e as usize] as usize);
                        let gig = self.b[i] * (wp.pairs.r[e] * wp.pairs.f[e]) * wp.vol[g];
                        add_ghost_cols(&mut cols, wp.g.va[g], gig);
                    }
                    sum += block_cols(&c[i], &cols) * self.vol[i];
                }
                wp.pairs.each(k, |g, r, f| {
                    let gkg = self.b[k] * (r * f) * wp.vol[g];
                    total += gkg;
                    if wp.g.src[g] as usize == k {
                        add_ghost_cols(&mut own, wp.g.va[g], gkg);
                    }
                });
            }
            for (a, col) in own.iter_mut().enumerate() {
                *col -= outer(DVec3::AXES[a], total);
            }
            if let (false, Some(wp)) = (mu.is_empty(), &self.walls) {
                // Hourglass control's ghost pairs, their direct part w_ig BᵀB with
                // B = ∂e_ig/∂v_k: for k's own pairs A_g [k is g's source] − I, for the pairs of
                // k's ghosts with the other particles that see them A_g.
                let nf = self.pairs.k.len();
                let weight = |e: usize, i: usize, g: usize, f: f64| {
                    -2.0 * mu[nf + e] * self.vol[i] * wp.vol[g] * f
                };
                let mut e = wp.pairs.start[k];
                wp.pairs.each(k, |g, _, f| {
                    let b = if wp.g.src[g] as usize == k {
                        wp.g.va[g] - DMat3::IDENTITY
                    } else {
                        -DMat3::IDENTITY
                    };
                    sum += b.transpose() * b * weight(e, k, g, f);
                    e += 1;
                });
                for &g in wp.own.of(k) {
                    let (g, a) = (g as usize, wp.g.va[g as usize]);
                    for &e in wp.pair_index.of(g) {
                        let e = e as usize;
                        let i = wp.pair_row[e] as usize;
                        if i != k {
                            sum += a.transpose() * a * weight(e, i, g, wp.pairs.f[e]);
                        }
                    }
                }
            }
            *d = DMat3::from_diagonal(DVec3::splat(self.m[k] * inertia + hg))
                + sum
                + block_cols(&c[k], &own) * self.vol[k];
        });
    }
}

impl<K: Kernel> Pairs<'_, K> {
    /// Calls `f` with every fluid neighbour j of particle `i` and the source of every ghost
    /// it sees: the particles whose velocities its gradient and its hourglass pairs read.
    pub fn each_source(&self, i: usize, mut f: impl FnMut(usize)) {
        self.pairs.each(i, |j, _, _| f(j));
        if let Some(wp) = &self.walls {
            wp.pairs.each(i, |g, _, _| f(wp.g.src[g] as usize));
        }
    }

    /// The velocity gradient at particle `i` of each aggregate's translations: for the
    /// velocities v_j = u_{agg(j)} (piecewise constant over the aggregates `agg`, the ghosts at
    /// A_g u_{agg(src)}), L_i = Σ_I Σ_a u_{I,a} Γ_{I,a}; returns the aggregates I whose Γ_I is
    /// not zero and the gradients Γ_{I,a} (1/m · m/s per m/s: 1/m), whose symmetric parts are
    /// the rows of the coarse operator's Galerkin product Pᵀ Gᵀ V C G P and which the hourglass
    /// residuals read ([`crate::sph::coarse`], [`Self::coarse_hourglass`]).
    pub fn aggregate_gradient_cols(&self, i: usize, agg: &[u32]) -> (Vec<u32>, Vec<[DMat3; 3]>) {
        let mut ids: Vec<u32> = Vec::new();
        let mut cols: Vec<[DMat3; 3]> = Vec::new();
        let mut add = |id: u32, c: [DMat3; 3], sign: f64| {
            let k = slot(&mut ids, id);
            if k == cols.len() {
                cols.push([DMat3::ZERO; 3]);
            }
            for (a, m) in c.iter().enumerate() {
                cols[k][a] += *m * sign;
            }
        };
        let axes = |w: DVec3| [outer(DVec3::X, w), outer(DVec3::Y, w), outer(DVec3::Z, w)];
        // L_i = Σ_j v_j ⊗ w_ij − v_i ⊗ Σ_j w_ij, w_ij = V_j B_i ∇W_ij.
        let mut sum = DVec3::ZERO;
        self.pairs.each(i, |j, r, f| {
            let w = self.b[i] * (r * f) * self.vol[j];
            sum += w;
            let c = axes(w);
            add(agg[j], c, 1.0);
        });
        if let Some(wp) = &self.walls {
            wp.pairs.each(i, |g, r, f| {
                let w = self.b[i] * (r * f) * wp.vol[g];
                sum += w;
                let mut c = [DMat3::ZERO; 3];
                add_ghost_cols(&mut c, wp.g.va[g], w);
                add(agg[wp.g.src[g] as usize], c, 1.0);
            });
        }
        add(agg[i], axes(sum), -1.0);
        (ids, cols)
    }

    /// Hourglass control's pairs in the coarse Galerkin product Pᵀ A_hg P: the Hessian of its
    /// energy ([`Self::hourglass`]) over the aggregates' translations u, ½ Σ_i Σ_j w_ij J_ijᵀ J_ij
    /// over the fluid pairs and Σ_i Σ_g w_ig J_igᵀ J_ig over the ghost pairs, J = ∂e/∂u. A fluid
    /// pair's residual is e_ij = Σ_{I,a} u_{I,a} [([agg(j) = I] − [agg(i) = I]) e_a +
    /// ½(Γ_{I,a}(i) + Γ_{I,a}(j))(x_i − x_j)] (the residual of a piecewise-constant field is not
    /// zero where the pair or the gradients cross an aggregate's boundary); a ghost pair's reads
    /// the ghost's velocity map A_g u_{agg(s)} and its mirrored gradient 𝓛_g(Γ(s)) of its source
    /// s in place of j's (the walls' motion c_g is not in the operator). With the pair
    /// viscosities `mu` (Pa·s), the aggregates `agg` and every particle's gradients `grads`
    /// ([`Self::aggregate_gradient_cols`]). Returns, for each of the `particles`, the (row
    /// aggregate, column aggregate, 3 × 3 block in kg/s) of its pairs.
    #[allow(clippy::type_complexity)]
    pub fn coarse_hourglass(
        &self,
        mu: &[f64],
        agg: &[u32],
        grads: &[(Vec<u32>, Vec<[DMat3; 3]>)],
        particles: std::ops::Range<usize>,
    ) -> Vec<Vec<(u32, u32, [[f64; 3]; 3])>> {
        let unit = [DVec3::X, DVec3::Y, DVec3::Z];
        let nf = self.pairs.k.len();
        particles
            .into_par_iter()
            .map(|i| {
                let mut hess = LocalHessian::default();
                let mut e = self.pairs.start[i];
                self.pairs.each(i, |j, r, f| {
                    // w_ij, kg/s: the pair term per unit residual.
                    let w = self.fluid_pair_term(DVec3::X, mu[e], i, j, f).x;
                    e += 1;
                    if w == 0.0 {
                        return;
                    }
                    hess.start();
                    hess.push(agg[j], unit);
                    hess.push(agg[i], unit.map(|u| -u));
                    for k in [i, j] {
                        let (ids, cols) = &grads[k];
                        for (n, c) in ids.iter().zip(cols) {
                            hess.push(*n, c.map(|g| g * (r * 0.5)));
                        }
                    }
                    hess.add(0.5 * w);
                });
                if let Some(wp) = &self.walls {
                    let mut e = wp.pairs.start[i];
                    wp.pairs.each(i, |g, r, f| {
                        let s = wp.g.src[g] as usize;
                        let w = self.ghost_pair_term(wp, DVec3::X, mu[nf + e], i, g, f).x;
                        e += 1;
                        if w == 0.0 {
                            return;
                        }
                        let a = wp.g.va[g];
                        hess.start();
                        hess.push(agg[s], [a.x_axis, a.y_axis, a.z_axis]);
                        hess.push(agg[i], unit.map(|u| -u));
                        let (ids, cols) = &grads[i];
                        for (n, c) in ids.iter().zip(cols) {
                            hess.push(*n, c.map(|l| l * (r * 0.5)));
                        }
                        let (ids, cols) = &grads[s];
                        for (n, c) in ids.iter().zip(cols) {
                            hess.push(*n, c.map(|l| wp.g.gradient_map(g, l) * (r * 0.5)));
                        }
                        hess.add(w);
                    });
                }
                hess.blocks()
            })
            .collect()
    }

    /// The particles' masses, kg.
    pub fn masses(&self) -> &[f64] {
        self.m
    }

    /// The particles' volumes, m³.
    pub fn volumes(&self) -> &[f64] {
        &self.vol
    }

    /// The particles' positions, m.
    pub fn positions(&self) -> &[DVec3] {
        self.x
    }
}

/// The position of `id` in `ids`, appended where it is not there yet.
fn slot(ids: &mut Vec<u32>, id: u32) -> usize {
    match ids.iter().position(|&x| x == id) {
        Some(k) => k,
        None => {
            ids.push(id);
            ids.len() - 1
        }
    }
}

/// One particle's pairs' share of the coarse hourglass Hessian: the aggregates its pairs touch
/// (a local numbering) and the dense blocks between them, kg/s.
#[derive(Default)]
struct LocalHessian {
    local: Vec<u32>,
    /// Blocks (row, col) of the local nodes at acc[row * size + col].
    acc: Vec<[[f64; 3]; 3]>,
    size: usize,
    /// The pair's Jacobian: per local node, ∂e/∂u_a (a = 0, 1, 2).
    jac: Vec<(usize, [DVec3; 3])>,
}

impl LocalHessian {
    /// Starts a pair's Jacobian.
    fn start(&mut self) {
        self.jac.clear();
    }

    /// Adds `d` (∂e/∂u_a of aggregate `n`) to the pair's Jacobian.
    fn push(&mut self, n: u32, d: [DVec3; 3]) {
        let k = slot(&mut self.local, n);
        match self.jac.iter_mut().find(|(x, _)| *x == k) {
            Some((_, c)) => {
                for (c, d) in c.iter_mut().zip(d) {
                    *c += d;
                }
            }
            None => self.jac.push((k, d)),
        }
    }

    /// Adds the pair's w JᵀJ (`w` in kg/s).
    fn add(&mut self, w: f64) {
        let kk = self.local.len();
        if kk > self.size {
            // Grow the dense block matrix, keeping its entries at their (row, col).
            let (size, mut next) = (self.size, vec![[[0.0; 3]; 3]; kk * kk]);
            for r in 0..size {
                next[r * kk..r * kk + size].copy_from_slice(&self.acc[r * size..(r + 1) * size]);
            }
            (self.acc, self.size) = (next, kk);
        }
        let size = self.size;
        for (rk, rj) in &self.jac {
            for (ck, cj) in &self.jac {
                let o = &mut self.acc[rk * size + ck];
                for (a, o) in o.iter_mut().enumerate() {
                    for (b, o) in o.iter_mut().enumerate() {
                        *o += w * rj[a].dot(cj[b]);
                    }
                }
            }
        }
    }

    /// The (row aggregate, column aggregate, block) list.
    fn blocks(self) -> Vec<(u32, u32, [[f64; 3]; 3])> {
        let mut out = Vec::with_capacity(self.size * self.size);
        for (r, rn) in self.local.iter().enumerate() {
            for (c, cn) in self.local.iter().enumerate() {
                out.push((*rn, *cn, self.acc[r * self.size + c]));
            }
        }
        out
    }
}

/// Adds the columns (A e_a) ⊗ g of a ghost with the velocity map A seen through g (1/m).
#[inline(always)]
fn add_ghost_cols(cols: &mut [DMat3; 3], a: DMat3, g: DVec3) {
    for (col, e) in cols.iter_mut().zip([a.x_axis, a.y_axis, a.z_axis]) {
        *col += outer(e, g);
    }
}

/// Ghost `g`'s pair sums over the fluid particles that see it, of the ghost pairs' terms
/// `terms` ([`Pairs::ghost_pair_terms`]): Σ_i w_ig e_ig (N) and Σ_i ½ w_ig e_ig ⊗ r (N·m).
fn ghost_hourglass_sums(w: &WallPairs<'_>, terms: &[DVec3], g: usize) -> (DVec3, DMat3) {
    let (mut sum, mut x) = (DVec3::ZERO, DMat3::ZERO);
    for &e in w.pair_index.of(g) {
        let we = terms[e as usize];
        sum += we;
        x += outer(we * 0.5, w.pairs.r[e as usize]);
    }
    (sum, x)
}

/// The implicit step's operator A = M/Δt + Gᵀ V C G on the 3N velocity components (particle
/// k's x, y, z at rows 3k, 3k+1, 3k+2), kg/s.
pub struct ViscousOperator<'a, K: Kernel> {
    pub pairs: &'a Pairs<'a, K>,
    /// The tangents C_i, Pa·s.
    pub c: &'a [Mandel],
    /// S/Δt, 1/s (S the mass scaling, Δt the step): the inertia term is m S/Δt.
    pub inertia: f64,
    /// Hourglass control's viscosity per pair, Pa·s (empty: no hourglass control;
    /// [`Pairs::hourglass_weights`]).
    pub mu: &'a [f64],
    /// Whether the stick continuation's force enters ([`Pairs::continuation_force`]; the
    /// operator is then not symmetric). On wherever the pairs carry it.
    pub continued: bool,
    scratch: Mutex<ApplyScratch>,
}

/// One application's buffers: the velocities in, L, C : D (plus the hourglass T/V), the
/// hourglass pair sums d and T/V, and the result.
#[derive(Default)]
struct ApplyScratch {
    v: Vec<DVec3>,
    l: Vec<DMat3>,
    s: Vec<DMat3>,
    d: Vec<DVec3>,
    t: Vec<DMat3>,
    out: Vec<DVec3>,
    corr: Vec<DVec3>,
    /// Applications through faer's [`LinOp::apply`] and their wall time, s.
    applications: usize,
    seconds: f64,
}

impl<'a, K: Kernel> ViscousOperator<'a, K> {
    pub fn new(pairs: &'a Pairs<'a, K>, c: &'a [Mandel], mu: &'a [f64], inertia: f64) -> Self {
        ViscousOperator {
            pairs,
            c,
            inertia,
            mu,
            continued: pairs.has_continuation(),
            scratch: Mutex::new(Default::default()),
        }
    }

    /// A v (N·s/m · m/s = kg/s · m/s) of the velocities `v`.
    pub fn apply_vec(&self, v: &[DVec3], out: &mut [DVec3]) {
        let mut sc = ApplyScratch::default();
        self.apply_with(v, out, &mut sc);
    }

    fn apply_with(&self, v: &[DVec3], out: &mut [DVec3], sc: &mut ApplyScratch) {
        let n = v.len();
        sc.l.resize(n, DMat3::ZERO);
        sc.s.resize(n, DMat3::ZERO);
        self.pairs.gradient(v, &mut sc.l);
        sc.s.par_iter_mut()
            .zip(sc.l.par_iter())
            .zip(self.c.par_iter())
            .for_each(|((s, l), c)| *s = mandel_apply(c, Sym3::sym(l)).to_mat3());
        if self.continued {
            sc.corr.resize(n, DVec3::ZERO);
            self.pairs.continuation_force(&sc.s, &mut sc.corr);
        }
        let hg = !self.mu.is_empty();
        if hg {
            sc.d.resize(n, DVec3::ZERO);
            sc.t.resize(n, DMat3::ZERO);
            self.pairs
                .hourglass(self.mu, v, &sc.l, false, &mut sc.d, &mut sc.t);
            sc.s.par_iter_mut()
                .zip(sc.t.par_iter())
                .for_each(|(s, t)| *s += *t);
        }
        self.pairs.force(&sc.s, out);
        let m = self.pairs.m;
        out.par_iter_mut().enumerate().for_each(|(k, o)| {
            *o = v[k] * (m[k] * self.inertia) - *o;
            if hg {
                *o -= sc.d[k];
            }
            if self.continued {
                *o -= sc.corr[k];
            }
        });
    }
}

impl<K: Kernel> std::fmt::Debug for ViscousOperator<'_, K> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ViscousOperator({} particles, S/dt {} 1/s)",
            self.pairs.len(),
            self.inertia
        )
    }
}

fn to_vecs(m: MatRef<'_, f64>, out: &mut Vec<DVec3>) {
    let n = m.nrows() / 3;
    out.resize(n, DVec3::ZERO);
    for (k, o) in out.iter_mut().enumerate() {
        *o = DVec3::new(m[(3 * k, 0)], m[(3 * k + 1, 0)], m[(3 * k + 2, 0)]);
    }
}

fn from_vecs(v: &[DVec3], mut m: MatMut<'_, f64>) {
    for (k, x) in v.iter().enumerate() {
        m[(3 * k, 0)] = x.x;
        m[(3 * k + 1, 0)] = x.y;
        m[(3 * k + 2, 0)] = x.z;
    }
}

impl<K: Kernel> LinOp<f64> for ViscousOperator<'_, K> {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn nrows(&self) -> usize {
        3 * self.pairs.len()
    }
    fn ncols(&self) -> usize {
        3 * self.pairs.len()
    }
    fn apply(
        &self,
        mut out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        _par: Par,
        _stack: &mut MemStack,
    ) {
        let mut guard = self.scratch.lock().unwrap();
        let sc = &mut *guard;
        let t0 = std::time::Instant::now();
        for c in 0..rhs.ncols() {
            let mut v = std::mem::take(&mut sc.v);
            let mut o = std::mem::take(&mut sc.out);
            to_vecs(rhs.col(c).as_mat(), &mut v);
            o.resize(v.len(), DVec3::ZERO);
            self.apply_with(&v, &mut o, sc);
            from_vecs(
                &o,
                faer::reborrow::ReborrowMut::rb_mut(&mut out)
                    .col_mut(c)
                    .as_mat_mut(),
            );
            sc.v = v;
            sc.out = o;
        }
        sc.applications += rhs.ncols();
        sc.seconds += t0.elapsed().as_secs_f64();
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

/// The 3×3 block-Jacobi preconditioner: the inverses of A's diagonal blocks, s/kg.
#[derive(Debug, Clone)]
pub struct BlockJacobi {
    pub inv: Vec<DMat3>,
}

impl BlockJacobi {
    /// From the diagonal blocks `d` of A (kg/s).
    pub fn new(d: &[DMat3]) -> Self {
        BlockJacobi {
            inv: d.par_iter().map(|b| b.inverse()).collect(),
        }
    }
}

impl LinOp<f64> for BlockJacobi {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn nrows(&self) -> usize {
        3 * self.inv.len()
    }
    fn ncols(&self) -> usize {
        3 * self.inv.len()
    }
    fn apply(
        &self,
        mut out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        _par: Par,
        _stack: &mut MemStack,
    ) {
        for c in 0..rhs.ncols() {
            for (k, b) in self.inv.iter().enumerate() {
                let x = DVec3::new(rhs[(3 * k, c)], rhs[(3 * k + 1, c)], rhs[(3 * k + 2, c)]);
                let y = *b * x;
                out[(3 * k, c)] = y.x;
                out[(3 * k + 1, c)] = y.y;
                out[(3 * k + 2, c)] = y.z;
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

impl Precond<f64> for BlockJacobi {}

/// The tangent C_i (Pa·s) and the history stress σ_h,i (Pa) of every particle for a step `dt`
/// (s) with the stress update `update` (seed Eqs. 7–8, `first` for the run's first increment):
/// τ¹ = [ξη η⁰ + (1 − ξη) η¹] : D¹/(1 − ξτ) − ξτ/(1 − ξτ) τ⁰ and P¹ = P⁰ − K J Δt tr D¹ give
/// σ¹ = C : D¹ + σ_h with C = [ξη η⁰ + (1 − ξη) η¹]/(1 − ξτ) + K J Δt I⊗I and
/// σ_h = −P⁰ I − ξτ/(1 − ξτ) τ⁰. η⁰ is the stiffness of the fibers at the start of the step,
/// η¹ that of the fibers moved by exp(L Δt) with the particles' current L (one Picard pass:
/// the end state of the step before it is solved).
#[allow(clippy::too_many_arguments)]
pub fn tangents(
    p: &Particles,
    material: &crate::material::Material,
    update: crate::material::StressUpdate,
    first: bool,
    affine: bool,
    dt: f64,
    c: &mut Vec<Mandel>,
    hist: &mut Vec<Sym3>,
) {
    let law = material.viscosity;
    let k = material.bulk_modulus;
    let n = p.len();
    c.resize(n, [[0.0; 6]; 6]);
    hist.resize(n, Sym3::ZERO);
    c.par_iter_mut()
        .zip(hist.par_iter_mut())
        .enumerate()
        .for_each(|(i, (c, h))| {
            let start = p.fibers(i);
            // The predicted end state, which only the regularised update reads.
            let mut dirs = Vec::new();
            if update.needs_end_state() && affine {
                dirs = start.directions.to_vec();
                let finc = crate::sph::passes::material::exp3(p.l[i] * dt);
                crate::material::fibers::affine_update(&mut dirs, &finc);
            }
            let end = if dirs.is_empty() {
                start
            } else {
                crate::material::Fibers {
                    directions: &dirs,
                    weights: start.weights,
                }
            };
            // The update is affine in the rate: its columns on the Mandel basis (with τ⁰ = 0)
            // are the tangent, its value at zero rate the history term.
            let cols: [[f64; 6]; 6] = std::array::from_fn(|col| {
                let basis = Sym3::mandel_basis(col);
                update
                    .stress(&law, first, Sym3::ZERO, start, end, basis)
                    .to_mandel()
            });
            *c = std::array::from_fn(|row| std::array::from_fn(|col| cols[col][row]));
            let j = p.j(i);
            add_bulk(c, k, j, dt);
            let p0 = crate::material::penalty_pressure(k, j);
            *h = update.stress(&law, first, p.tau[i], start, end, Sym3::ZERO) - Sym3::IDENTITY * p0;
        });
}

/// What the last implicit step's solve did (history.csv's `cg_iterations`, `cg_residual`,
/// `solve_seconds`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImplicitStats {
    /// Krylov iterations of the accepted solve (CG, or BiCGSTAB at stick walls).
    pub iterations: usize,
    /// Its residual relative to the right-hand side.
    pub residual: f64,
    /// Wall time of the step's solves (retries included), s.
    pub seconds: f64,
    /// Solves retried with a quarter of the step.
    pub retries: u32,
    /// Operator applications of the step's solves, and their wall time, s.
    pub applications: usize,
    pub apply_seconds: f64,
    /// Whether a solve used block Jacobi alone because the two-level preconditioner's coarse
    /// matrix did not factor.
    pub coarse_fallback: bool,
    /// The Coulomb walls' active-set passes (solves after the first), and whether they
    /// settled within their budget (true without Coulomb walls).
    pub friction_passes: u32,
    pub friction_settled: bool,
}

/// What a Krylov solve did: iterations and the final residual relative to the right-hand side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    pub iterations: usize,
    pub rel_residual: f64,
    /// Operator applications (the solver's, the initial residual's included) and their wall time, s.
    pub applications: usize,
    pub apply_seconds: f64,
}

/// Solves A v = `rhs` (N) by preconditioned CG (faer), or by BiCGSTAB with the preconditioner
/// on the right where the operator carries the stick continuation (not symmetric), warm-started
/// from `v` (m/s), to `rel_tolerance` of |rhs| within `max_iters` (BiCGSTAB: iterations of two
/// applications each). A solve that does not converge is an error carrying its iterations and
/// residual.
pub fn solve<K: Kernel, P: Precond<f64>>(
    op: &ViscousOperator<'_, K>,
    precond: &P,
    rhs: &[DVec3],
    v: &mut [DVec3],
    rel_tolerance: f64,
    max_iters: usize,
) -> Result<SolveInfo, SolveInfo> {
    use faer::matrix_free::bicgstab::{bicgstab, bicgstab_scratch, BicgError, BicgParams};
    use faer::matrix_free::conjugate_gradient::{
        conjugate_gradient, conjugate_gradient_scratch, CgError, CgParams,
    };
    use faer::matrix_free::IdentityPrecond;
    let n = 3 * v.len();
    // faer's block CG factors pᵀAp by a pivoted Cholesky whose rank test is absolute: the
    // system is solved for b/|b|, so that its scale (N, m/s) does not read as rank 0.
    let scale = rhs.iter().map(|f| f.length_squared()).sum::<f64>().sqrt();
    if scale == 0.0 {
        v.fill(DVec3::ZERO);
        return Ok(SolveInfo {
            iterations: 0,
            rel_residual: 0.0,
            applications: 0,
            apply_seconds: 0.0,
        });
    }
    let mut b = faer::Mat::<f64>::zeros(n, 1);
    from_vecs(rhs, b.as_mut());
    let mut x = faer::Mat::<f64>::zeros(n, 1);
    from_vecs(v, x.as_mut());
    b *= faer::Scale(1.0 / scale);
    x *= faer::Scale(1.0 / scale);
    // (iterations, residual) or the residual of a solve that ran out of iterations (NaN: it
    // broke down).
    let result: Result<(usize, f64), f64> = if op.continued {
        let params = BicgParams {
            rel_tolerance,
            max_iters,
            ..Default::default()
        };
        let left = IdentityPrecond { dim: n };
        let mut buf =
            faer::dyn_stack::MemBuffer::new(bicgstab_scratch(left, precond, op, 1, Par::Seq));
        match bicgstab(
            x.as_mut(),
            left,
            precond,
            op,
            b.as_ref(),
            params,
            |_| {},
            Par::Seq,
            MemStack::new(&mut buf),
        ) {
            Ok(r) => Ok((r.iter_count, r.rel_residual)),
            Err(BicgError::NoConvergence { rel_residual, .. }) => Err(rel_residual),
        }
    } else {
        let params = CgParams {
            rel_tolerance,
            max_iters,
            ..Default::default()
        };
        let mut buf =
            faer::dyn_stack::MemBuffer::new(conjugate_gradient_scratch(precond, op, 1, Par::Seq));
        match conjugate_gradient(
            x.as_mut(),
            precond,
            op,
            b.as_ref(),
            params,
            |_| {},
            Par::Seq,
            MemStack::new(&mut buf),
        ) {
            Ok(r) => Ok((r.iter_count, r.rel_residual)),
            Err(CgError::NoConvergence { rel_residual, .. }) => Err(rel_residual),
            Err(_) => Err(f64::NAN),
        }
    };
    let mut out = Vec::new();
    to_vecs(x.as_ref(), &mut out);
    // A solve that runs out of iterations: faer reports its starting residual, so the last
    // iterate's own is computed (|b| = 1 here; NaN where the iterate is not finite).
    let result = result.map_err(|_| {
        let mut ax = vec![DVec3::ZERO; out.len()];
        op.apply_vec(&out, &mut ax);
        let mut bv = Vec::new();
        to_vecs(b.as_ref(), &mut bv);
        let r = bv
            .iter()
            .zip(&ax)
            .map(|(b, a)| (*b - *a).length_squared())
            .sum::<f64>()
            .sqrt();
        if r.is_finite() {
            r
        } else {
            f64::NAN
        }
    });
    for (v, o) in v.iter_mut().zip(&out) {
        *v = *o * scale;
    }
    let (applications, apply_seconds) = {
        let sc = op.scratch.lock().unwrap();
        (sc.applications, sc.seconds)
    };
    let info = |iterations, rel_residual| SolveInfo {
        iterations,
        rel_residual,
        applications,
        apply_seconds,
    };
    match result {
        Ok((iterations, residual)) => Ok(info(iterations, residual)),
        Err(residual) if residual.is_nan() => Err(info(0, residual)),
        Err(residual) => Err(info(max_iters, residual)),
    }
}
