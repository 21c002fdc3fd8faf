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
//! [`faer::matrix_free::LinOp`]); [`BlockJacobi`] is its 3×3 block-diagonal preconditioner with
//! the exact diagonal blocks.
//!
//! Fluid particles only: the wall ghosts enter G as affine maps of their sources' velocities in a
//! later step.

use crate::material::Sym3;
use crate::sph::domain::Domain;
use crate::sph::kernel::Kernel;
use crate::sph::neighbors::NeighborList;
use crate::sph::pairs::{for_each_pair, outer, Fluid, NeighborSource};
use crate::sph::particles::Particles;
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

/// The block sym(e_a ⊗ g) : C : sym(e_b ⊗ g) (Pa·s/m²), the stiffness a particle's velocity
/// meets through one column g (1/m) of G.
fn block(c: &Mandel, g: DVec3) -> DMat3 {
    let d = [
        Sym3::sym(&outer(DVec3::X, g)).to_mandel(),
        Sym3::sym(&outer(DVec3::Y, g)).to_mandel(),
        Sym3::sym(&outer(DVec3::Z, g)).to_mandel(),
    ];
    let mut q = [[0.0; 3]; 3];
    for a in 0..3 {
        let cd: Vec<f64> = (0..6)
            .map(|r| (0..6).map(|s| c[r][s] * d[a][s]).sum())
            .collect();
        for b in 0..3 {
            q[b][a] = (0..6).map(|r| cd[r] * d[b][r]).sum();
        }
    }
    DMat3::from_cols_array_2d(&q)
}

/// What the operator reads of the particle set: positions, masses, volumes, the kernel
/// correction B (from the gradient pass) and the neighbour lists.
pub struct Pairs<'a, K: Kernel> {
    fluid: Fluid<'a>,
    x: &'a [DVec3],
    m: &'a [f64],
    vol: Vec<f64>,
    b: &'a [DMat3],
    lists: &'a NeighborList,
    domain: &'a Domain,
    h: f64,
    kernel: PhantomData<K>,
}

impl<'a, K: Kernel> Pairs<'a, K> {
    /// The pairs of the particles `p` with the kernel corrections `b` (B_i = M_i⁻ᵀ, the
    /// gradient pass's) over `lists`, smoothing length `h` (m).
    pub fn new(
        p: &'a Particles,
        b: &'a [DMat3],
        lists: &'a NeighborList,
        domain: &'a Domain,
        h: f64,
    ) -> Self {
        let fluid = Fluid::new(p, &[], &[]);
        let vol = (0..p.len()).map(|i| fluid.vol(i)).collect();
        Pairs {
            fluid,
            x: &p.x,
            m: &p.m,
            vol,
            b,
            lists,
            domain,
            h,
            kernel: PhantomData,
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// The corrected velocity gradients L = G v (1/s) of the velocities `v` (m/s).
    pub fn gradient(&self, v: &[DVec3], out: &mut [DMat3]) {
        out.par_iter_mut().enumerate().for_each(|(i, l)| {
            let mut g = DMat3::ZERO;
            for_each_pair::<K, _>(
                &self.fluid,
                self.lists.of(i),
                self.x[i],
                self.domain,
                self.h,
                |j, r, _, f| {
                    g += outer((v[j] - v[i]) * self.vol[j], r * f);
                },
            );
            *l = g * self.b[i].transpose();
        });
    }

    /// The internal force f(S) = −Gᵀ V S (N) of the symmetric stresses `s` (Pa).
    pub fn force(&self, s: &[Sym3], out: &mut [DVec3]) {
        out.par_iter_mut().enumerate().for_each(|(k, fk)| {
            let sb_k = s[k].to_mat3() * self.b[k];
            let mut f = DVec3::ZERO;
            for_each_pair::<K, _>(
                &self.fluid,
                self.lists.of(k),
                self.x[k],
                self.domain,
                self.h,
                |j, r, _, w| {
                    f += (s[j].to_mat3() * self.b[j] + sb_k) * (r * (w * self.vol[j]));
                },
            );
            *fk = f * self.vol[k];
        });
    }

    /// The exact 3×3 diagonal blocks of M/Δt + Gᵀ V C G for the tangents `c`, kg/s;
    /// `inertia` = S/Δt (1/s, S the mass scaling), so that the inertia term is m S/Δt.
    pub fn diagonal(&self, c: &[Mandel], inertia: f64, out: &mut [DMat3]) {
        out.par_iter_mut().enumerate().for_each(|(k, d)| {
            // L_k's own column: −Σ_j V_j g_kj; a neighbour i's: V_k g_ik, g_ik = −B_i ∇_k W_ki.
            let mut own = DVec3::ZERO;
            let mut sum = DMat3::ZERO;
            for_each_pair::<K, _>(
                &self.fluid,
                self.lists.of(k),
                self.x[k],
                self.domain,
                self.h,
                |i, r, _, w| {
                    let grad = r * w;
                    own += self.b[k] * grad * self.vol[i];
                    let g = self.b[i] * grad * -self.vol[k];
                    sum += block(&c[i], g) * self.vol[i];
                },
            );
            *d = DMat3::from_diagonal(DVec3::splat(self.m[k] * inertia))
                + sum
                + block(&c[k], -own) * self.vol[k];
        });
    }
}

/// The implicit step's operator A = M/Δt + Gᵀ V C G on the 3N velocity components (particle
/// k's x, y, z at rows 3k, 3k+1, 3k+2), kg/s.
pub struct ViscousOperator<'a, K: Kernel> {
    pub pairs: &'a Pairs<'a, K>,
    /// The tangents C_i, Pa·s.
    pub c: &'a [Mandel],
    /// S/Δt, 1/s (S the mass scaling, Δt the step): the inertia term is m S/Δt.
    pub inertia: f64,
    scratch: Mutex<ApplyScratch>,
}

/// One application's buffers: the velocities in, L, C : D and the result.
#[derive(Default)]
struct ApplyScratch {
    v: Vec<DVec3>,
    l: Vec<DMat3>,
    s: Vec<Sym3>,
    out: Vec<DVec3>,
}

impl<'a, K: Kernel> ViscousOperator<'a, K> {
    pub fn new(pairs: &'a Pairs<'a, K>, c: &'a [Mandel], inertia: f64) -> Self {
        ViscousOperator {
            pairs,
            c,
            inertia,
            scratch: Mutex::new(Default::default()),
        }
    }

    /// A v (N·s/m · m/s = kg/s · m/s) of the velocities `v`.
    pub fn apply_vec(&self, v: &[DVec3], out: &mut [DVec3]) {
        let n = v.len();
        let mut l = vec![DMat3::ZERO; n];
        let mut s = vec![Sym3::ZERO; n];
        self.apply_with(v, out, &mut l, &mut s);
    }

    fn apply_with(&self, v: &[DVec3], out: &mut [DVec3], l: &mut [DMat3], s: &mut [Sym3]) {
        self.pairs.gradient(v, l);
        s.par_iter_mut()
            .zip(l.par_iter())
            .zip(self.c.par_iter())
            .for_each(|((s, l), c)| *s = mandel_apply(c, Sym3::sym(l)));
        self.pairs.force(s, out);
        let m = self.pairs.m;
        out.par_iter_mut()
            .enumerate()
            .for_each(|(k, o)| *o = v[k] * (m[k] * self.inertia) - *o);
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
        let ApplyScratch { v, l, s, out: o } = &mut *guard;
        let n = self.pairs.len();
        l.resize(n, DMat3::ZERO);
        s.resize(n, Sym3::ZERO);
        o.resize(n, DVec3::ZERO);
        for c in 0..rhs.ncols() {
            to_vecs(rhs.col(c).as_mat(), v);
            self.apply_with(v, o, l, s);
            from_vecs(
                o,
                faer::reborrow::ReborrowMut::rb_mut(&mut out)
                    .col_mut(c)
                    .as_mat_mut(),
            );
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
    let (xi_tau, xi_eta) = update.weights(first);
    let inv = 1.0 / (1.0 - xi_tau);
    let n = p.len();
    c.resize(n, [[0.0; 6]; 6]);
    hist.resize(n, Sym3::ZERO);
    c.par_iter_mut()
        .zip(hist.par_iter_mut())
        .enumerate()
        .for_each(|(i, (c, h))| {
            let start = p.fibers(i);
            let mut eta = law.mandel_stiffness(start);
            if xi_eta < 1.0 {
                let mut dirs = start.directions.to_vec();
                if affine {
                    let finc = crate::sph::passes::material::exp3(p.l[i] * dt);
                    crate::material::fibers::affine_update(&mut dirs, &finc);
                }
                let end = law.mandel_stiffness(crate::material::Fibers {
                    directions: &dirs,
                    weights: start.weights,
                });
                for (row, end_row) in eta.iter_mut().zip(&end) {
                    for (x, e) in row.iter_mut().zip(end_row) {
                        *x = xi_eta * *x + (1.0 - xi_eta) * e;
                    }
                }
            }
            for row in eta.iter_mut() {
                for x in row.iter_mut() {
                    *x *= inv;
                }
            }
            let j = p.j(i);
            add_bulk(&mut eta, k, j, dt);
            *c = eta;
            let p0 = crate::material::penalty_pressure(k, j);
            *h = Sym3::IDENTITY * -p0 - p.tau[i] * (xi_tau * inv);
        });
}

/// What the last implicit step's solve did (history.csv's `cg_iterations`, `cg_residual`,
/// `solve_seconds`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImplicitStats {
    /// CG iterations of the accepted solve.
    pub iterations: usize,
    /// Its residual relative to the right-hand side.
    pub residual: f64,
    /// Wall time of the step's solves (retries included), s.
    pub seconds: f64,
    /// Solves retried with a quarter of the step.
    pub retries: u32,
}

/// What a CG solve did: iterations and the final residual relative to the right-hand side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    pub iterations: usize,
    pub rel_residual: f64,
}

/// Solves A v = `rhs` (N) by block-Jacobi preconditioned CG (faer), warm-started from `v`
/// (m/s), to `rel_tolerance` of |rhs| within `max_iters`. A solve that does not converge is an
/// error carrying its iterations and residual.
pub fn solve<K: Kernel>(
    op: &ViscousOperator<'_, K>,
    precond: &BlockJacobi,
    rhs: &[DVec3],
    v: &mut [DVec3],
    rel_tolerance: f64,
    max_iters: usize,
) -> Result<SolveInfo, SolveInfo> {
    use faer::matrix_free::conjugate_gradient::{
        conjugate_gradient, conjugate_gradient_scratch, CgError, CgParams,
    };
    let n = 3 * v.len();
    // faer's block CG factors pᵀAp by a pivoted Cholesky whose rank test is absolute: the
    // system is solved for b/|b|, so that its scale (N, m/s) does not read as rank 0.
    let scale = rhs.iter().map(|f| f.length_squared()).sum::<f64>().sqrt();
    if scale == 0.0 {
        v.fill(DVec3::ZERO);
        return Ok(SolveInfo {
            iterations: 0,
            rel_residual: 0.0,
        });
    }
    let mut b = faer::Mat::<f64>::zeros(n, 1);
    from_vecs(rhs, b.as_mut());
    let mut x = faer::Mat::<f64>::zeros(n, 1);
    from_vecs(v, x.as_mut());
    b *= faer::Scale(1.0 / scale);
    x *= faer::Scale(1.0 / scale);
    let params = CgParams {
        rel_tolerance,
        max_iters,
        ..Default::default()
    };
    let mut buf =
        faer::dyn_stack::MemBuffer::new(conjugate_gradient_scratch(precond, op, 1, Par::Seq));
    let result = conjugate_gradient(
        x.as_mut(),
        precond,
        op,
        b.as_ref(),
        params,
        |_| {},
        Par::Seq,
        MemStack::new(&mut buf),
    );
    let mut out = Vec::new();
    to_vecs(x.as_ref(), &mut out);
    for (v, o) in v.iter_mut().zip(&out) {
        *v = *o * scale;
    }
    match result {
        Ok(info) => Ok(SolveInfo {
            iterations: info.iter_count,
            rel_residual: info.rel_residual,
        }),
        Err(CgError::NoConvergence { rel_residual, .. }) => Err(SolveInfo {
            iterations: max_iters,
            rel_residual,
        }),
        Err(_) => Err(SolveInfo {
            iterations: 0,
            rel_residual: f64::NAN,
        }),
    }
}
