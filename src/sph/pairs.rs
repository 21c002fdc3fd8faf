//! The pair loop of every pass, written once: [`for_each_pair`] over a [`NeighborSource`]
//! (the fluid's particles here, the wall ghosts in [`super::boundary`]), monomorphised per
//! source and per kernel, so the hot loop has no runtime branch on either; and the small pair
//! helpers the passes share.

use super::domain::Domain;
use super::kernel::Kernel;
use super::particles::Particles;
use crate::material::{Material, Sym3};
use glam::{DMat3, DVec3};

/// What a pair term needs of a neighbour: the fluid's particles or the wall ghosts, each seen
/// as particles with a position, velocity, mass, density and the per-particle fields of the
/// step. Ghosts carry their source's density and stiffness range and its mass times the mirror Jacobian.
pub trait NeighborSource: Sync {
    /// Position, m.
    fn x(&self, k: usize) -> DVec3;
    /// Velocity, m/s.
    fn v(&self, k: usize) -> DVec3;
    /// Mass, kg.
    fn mass(&self, k: usize) -> f64;
    /// Density, kg/m³.
    fn rho(&self, k: usize) -> f64;
    /// Volume m/ρ, m³.
    #[inline(always)]
    fn vol(&self, k: usize) -> f64 {
        self.mass(k) / self.rho(k)
    }
}

/// The fields of the force pass beyond kinematics: σ/ρ², the kernel-gradient correction, the
/// velocity gradient and the stiffness range.
pub trait ForceSource: NeighborSource {
    /// σ/ρ², Pa·m⁶/kg².
    fn s(&self, k: usize) -> Sym3;
    /// Kernel-gradient correction B.
    fn b(&self, k: usize) -> DMat3;
    /// Velocity gradient, 1/s.
    fn l(&self, k: usize) -> DMat3;
    /// Smallest deviatoric Mandel stiffness eigenvalue λ_min, Pa·s.
    fn lam_min(&self, k: usize) -> f64;
    /// Largest Mandel stiffness eigenvalue λ_max, Pa·s.
    fn lam_max(&self, k: usize) -> f64;
}

/// The fluid particles as neighbours, with the step's σ/ρ² and B (empty where a pass does not
/// read them). Slices, so that the hot loop indexes them directly.
pub struct Fluid<'a> {
    x: &'a [DVec3],
    v: &'a [DVec3],
    m: &'a [f64],
    rho: &'a [f64],
    l: &'a [DMat3],
    lam_min: &'a [f64],
    lam_max: &'a [f64],
    s: &'a [Sym3],
    b: &'a [DMat3],
}

impl<'a> Fluid<'a> {
    /// The particles `p` with σ/ρ² `s` and kernel corrections `b`.
    pub fn new(p: &'a Particles, s: &'a [Sym3], b: &'a [DMat3]) -> Fluid<'a> {
        Fluid {
            x: &p.x,
            v: &p.v,
            m: &p.m,
            rho: &p.rho,
            l: &p.l,
            lam_min: &p.lambda_min,
            lam_max: &p.lambda_max,
            s,
            b,
        }
    }
}

impl NeighborSource for Fluid<'_> {
    #[inline(always)]
    fn x(&self, k: usize) -> DVec3 {
        self.x[k]
    }
    #[inline(always)]
    fn v(&self, k: usize) -> DVec3 {
        self.v[k]
    }
    #[inline(always)]
    fn mass(&self, k: usize) -> f64 {
        self.m[k]
    }
    #[inline(always)]
    fn rho(&self, k: usize) -> f64 {
        self.rho[k]
    }
}

impl ForceSource for Fluid<'_> {
    #[inline(always)]
    fn s(&self, k: usize) -> Sym3 {
        self.s[k]
    }
    #[inline(always)]
    fn b(&self, k: usize) -> DMat3 {
        self.b[k]
    }
    #[inline(always)]
    fn l(&self, k: usize) -> DMat3 {
        self.l[k]
    }
    #[inline(always)]
    fn lam_min(&self, k: usize) -> f64 {
        self.lam_min[k]
    }
    #[inline(always)]
    fn lam_max(&self, k: usize) -> f64 {
        self.lam_max[k]
    }
}

/// Calls `f(k, r, r², (dW/dr)/r)` for every neighbour k of `list` (indices into `src`) within
/// the kernel support of the point `xi`, with r = x_i − x_k (minimum image): the one pair loop
/// of every pass.
#[inline(always)]
pub fn for_each_pair<K: Kernel, S: NeighborSource>(
    src: &S,
    list: &[u32],
    xi: DVec3,
    domain: &Domain,
    h: f64,
    mut f: impl FnMut(usize, DVec3, f64, f64),
) {
    let r2max = K::support(h) * K::support(h);
    for &k in list {
        let k = k as usize;
        let r = domain.separation(xi, src.x(k));
        let r2 = r.length_squared();
        if r2 >= r2max {
            continue;
        }
        f(k, r, r2, K::f(r2.sqrt(), h));
    }
}

/// σ/ρ² of a particle (or ghost) from its deviatoric stress, pressure and density, with
/// σ = τ − P I ([`Material::cauchy`]).
#[inline(always)]
pub fn stress_over_rho2(tau: Sym3, pressure: f64, rho: f64) -> Sym3 {
    Material::cauchy(tau, pressure) * (1.0 / (rho * rho))
}

/// The outer product a ⊗ b.
#[inline(always)]
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}
