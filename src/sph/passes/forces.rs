//! The force pass: dv_i/dt = (1/S) [Σ_j m_j (σ_i/ρ_i² + σ_j/ρ_j²)·∇̃W_ij + g] with the
//! antisymmetric corrected gradient ∇̃W_ij = ½(B_i + B_j)∇W_ij (linear momentum is conserved to
//! round-off), hourglass control ([`hourglass_term`]) and the optional Monaghan (1992)
//! artificial viscosity; S is the mass-scaling factor, which multiplies the inertia only: the
//! body force acts on the physical mass (S m a = F + m g), so a column at rest keeps ∇p = ρg
//! whatever S (as the wall ghosts' pressure assumes). Wall ghosts enter through the same pair
//! terms, and the opposite of their force on each particle is that wall's reaction.

use crate::material::Sym3;
use crate::sph::boundary::GhostSource;
use crate::sph::boundary::Ghosts;
use crate::sph::domain::Domain;
use crate::sph::kernel::Kernel;
use crate::sph::neighbors::NeighborList;
use crate::sph::pairs::{for_each_pair, Fluid, ForceSource, NeighborSource};
use crate::sph::particles::Particles;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// The pass's settings.
#[derive(Debug, Clone, Copy)]
pub struct ForceParams {
    /// Smoothing length, m.
    pub h: f64,
    /// 1/S, the inverse mass scaling.
    pub inv_s: f64,
    /// Body force per unit mass, m/s².
    pub gravity: DVec3,
    /// Monaghan α (0 = off).
    pub alpha: f64,
    /// Sound speed of the artificial viscosity, m/s.
    pub sound_speed: f64,
    /// Hourglass-control coefficient c_hg (0 = off).
    pub hourglass: f64,
}

/// Hourglass control for one pair (per unit mass of i): a Morris-type viscosity μ_hg acting only
/// on the part of the velocity difference that the pair's mean gradient does not explain,
/// `resid` = (v_j − v_i) + ½(L_i + L_j)(x_i − x_j). Zero for linear fields, it damps the modes
/// the corrected gradient cannot see; antisymmetric in i ↔ j. `fr` = (dW/dr)/r.
///
/// The viscosity is scaled to the mode it meets ([`hourglass_viscosity`]): the smallest
/// deviatoric stiffness for the resolved modes of the flow, up to the largest for the
/// unresolved (odd–even) ones.
#[inline(always)]
pub fn hourglass_term(
    resid: DVec3,
    mu_hg: f64,
    m_j: f64,
    rho_i: f64,
    rho_j: f64,
    fr: f64,
) -> DVec3 {
    resid * (-2.0 * mu_hg * m_j / (rho_i * rho_j) * fr)
}

/// A pair's hourglass residual and the part of its velocity difference that the mean gradient
/// explains, (e_ij, ½(L_i + L_j) r) with e_ij = (v_j − v_i) + ½(L_i + L_j) r, r = x_i − x_j
/// (m), for the velocity difference `dv` = v_j − v_i (m/s) and `l_sum` = L_i + L_j (1/s): zero
/// residual for a linear field. Shared by the explicit term and the implicit step's weights.
#[inline(always)]
pub fn hourglass_residual(dv: DVec3, l_sum: DMat3, r: DVec3) -> (DVec3, DVec3) {
    let resolved = l_sum * (r * 0.5);
    (dv + resolved, resolved)
}

/// The residual-to-resolved ratio q of a pair at which [`hourglass_viscosity`] starts to use the
/// stiff part of the stiffness: the trapezoid residual q = (kr)²/12 of a sine wave of 8
/// particles per wavelength across a pair at the support 2h = 2.6 dx (kr = 2.04). Resolved modes
/// (the kernel's smoothing error is already −15% at 10 per wavelength) stay below it.
pub const HOURGLASS_SENSOR: f64 = 0.35;

/// The hourglass viscosity of a pair, Pa·s:
///
/// μ_hg = (c_hg/4) [(λ_min,i + λ_min,j) + (Δ_i + Δ_j) φ],  Δ = λ_max − λ_min,
/// φ = q⁴ / (q⁴ + ε⁴ R),  q = |resid| / |½(L_i + L_j) r|,  R = Σλ_max / Σλ_min, ε = [`HOURGLASS_SENSOR`].
///
/// λ_min and λ_max are the extreme deviatoric Mandel stiffness eigenvalues
/// ([`crate::material::Viscosity::stiffness_range`]). Every physical mode is at least as stiff as
/// λ_min, so the λ_min part adds at most c_hg × (its lattice symbol, O((kh)²)) to the decay of
/// any mode at any anisotropy. The sensor q measures how much of the pair's velocity difference
/// the resolved gradient does not explain: (kr)²/12 for a smooth mode of wavenumber k, of order
/// one or more for the odd–even mode that the corrected gradient cannot see. For a resolved mode
/// the stiff part adds (Δ/2) q⁴/(ε⁴R) ≤ (λ_min/2)(q/ε)⁴, a fraction (q/ε)⁴ of the λ_min part
/// whatever the anisotropy (1e-3 at 20 per wavelength); for a pair whose residual exceeds
/// ε R^¼ times its resolved difference it acts with the full λ_max, as the control did before
/// it was scaled (an η11-sized viscosity in every direction, which doubled the decay of an η12
/// shear wave at η11/η12 = 1e3, DESIGN §5). Isotropic (R = 1): μ_hg = c_hg μ for every mode.
/// The switch follows the idea of Balsara's (1995, JCP 121) limiter of artificial viscosity:
/// dissipation where a sensor sees unresolved motion only.
#[inline(always)]
pub fn hourglass_viscosity(
    c_hg: f64,
    resid: DVec3,
    resolved: DVec3,
    lam_min: (f64, f64),
    lam_max: (f64, f64),
) -> f64 {
    let lo = lam_min.0 + lam_min.1;
    0.25 * c_hg * (lo + unresolved_stiffness(resid, resolved, lam_min, lam_max))
}

/// The sensor's share of the stiff part in [`hourglass_viscosity`], (Δ_i + Δ_j) φ (Pa·s): zero
/// for an isotropic pair and for a resolved one up to (q/ε)⁴ of its λ_min part.
#[inline(always)]
fn unresolved_stiffness(
    resid: DVec3,
    resolved: DVec3,
    lam_min: (f64, f64),
    lam_max: (f64, f64),
) -> f64 {
    let lo = lam_min.0 + lam_min.1;
    let stiff = lam_max.0 + lam_max.1 - lo;
    if stiff > 0.0 && lo > 0.0 {
        let q4 = resid.length_squared().powi(2);
        if q4 > 0.0 {
            let e4 = HOURGLASS_SENSOR.powi(4) * (lam_max.0 + lam_max.1) / lo;
            return stiff * q4 / (q4 + e4 * resolved.length_squared().powi(2));
        }
    }
    0.0
}

/// The hourglass viscosity of the implicit step's ghost pairs, Pa·s: the sensor's stiff part
/// of [`hourglass_viscosity`] alone, (c_hg/4)(Δ_i + Δ_j)φ. A ghost pair's residual measures the
/// wall extension's error as well as an odd–even mode: the mirror's gradient (stick −L R) is
/// not the first layer's quadratic extension's, so a resolved shear layer at a stick wall has a
/// residual of its curvature: for v = v_w + a y + b y² and the first layer at distance d,
/// 4b d² with the quadratic term in the ghost's velocity (2b d² with the plain mirror).
/// The λ_min part on it damps the wall layer's curvature: the implicit coarse Poiseuille
/// channel's first layer went from 1.8% to 5.8% of the centre-line speed off the series with
/// it. The sensor's part acts where the residual exceeds ε R^¼ times the resolved difference:
/// the unresolved motion of a wall layer (the plunger's corner of the anisotropic disk).
#[inline(always)]
pub fn ghost_hourglass_viscosity(
    c_hg: f64,
    resid: DVec3,
    resolved: DVec3,
    lam_min: (f64, f64),
    lam_max: (f64, f64),
) -> f64 {
    0.25 * c_hg * unresolved_stiffness(resid, resolved, lam_min, lam_max)
}

/// What the pair terms need of particle i.
#[derive(Clone, Copy)]
struct Own {
    v: DVec3,
    s: Sym3,
    b: DMat3,
    l: DMat3,
    lam_min: f64,
    lam_max: f64,
    rho: f64,
}

/// The stress term of the pair (i, k) and the corrected kernel gradient ½(B_i + B_k)∇W.
#[inline(always)]
fn stress_term<S: ForceSource>(src: &S, k: usize, me: &Own, r: DVec3, fr: f64) -> (DVec3, DVec3) {
    let gt = (me.b + src.b(k)) * (0.5 * (r * fr));
    ((me.s + src.s(k)).mul_vec(gt) * src.mass(k), gt)
}

/// The hourglass term of the pair (i, k) with the coefficient `c_hg`.
#[inline(always)]
fn hourglass<S: ForceSource>(src: &S, k: usize, me: &Own, r: DVec3, fr: f64, c_hg: f64) -> DVec3 {
    let (resid, resolved) = hourglass_residual(src.v(k) - me.v, me.l + src.l(k), r);
    let mu = hourglass_viscosity(
        c_hg,
        resid,
        resolved,
        (me.lam_min, src.lam_min(k)),
        (me.lam_max, src.lam_max(k)),
    );
    hourglass_term(resid, mu, src.mass(k), me.rho, src.rho(k), fr)
}

/// Writes the acceleration of every particle, and the reaction force of each of the `nw`
/// walls from each particle's ghost pairs into `wall_force` (N × nw, N).
#[allow(clippy::too_many_arguments)]
pub fn forces<K: Kernel>(
    particles: &mut Particles,
    s: &[Sym3],
    b: &[DMat3],
    lists: &NeighborList,
    domain: &Domain,
    ghosts: &Ghosts,
    ghost_lists: &NeighborList,
    wall_force: &mut [DVec3],
    nw: usize,
    params: ForceParams,
) {
    let h = params.h;
    let eps = 0.01 * h * h;
    let (alpha, c, c_hg) = (params.alpha, params.sound_speed, params.hourglass);
    // The acceleration is written; everything else of the particles is read.
    let mut acc = std::mem::take(&mut particles.a);
    let p = &*particles;
    let fluid = Fluid::new(p, s, b);
    let gsrc = GhostSource::new(ghosts, p);
    let own = |i: usize| Own {
        v: p.v[i],
        s: s[i],
        b: b[i],
        l: p.l[i],
        lam_min: p.lambda_min[i],
        lam_max: p.lambda_max[i],
        rho: p.rho[i],
    };
    if nw > 0 {
        wall_force
            .par_chunks_mut(nw)
            .enumerate()
            .for_each(|(i, f)| {
                f.iter_mut().for_each(|x| *x = DVec3::ZERO);
                let me = own(i);
                for_each_pair::<K, _>(
                    &gsrc,
                    ghost_lists.of(i),
                    p.x[i],
                    domain,
                    h,
                    |k, r, _, fr| {
                        let (mut term, _) = stress_term(&gsrc, k, &me, r, fr);
                        if c_hg > 0.0 {
                            term += hourglass(&gsrc, k, &me, r, fr, c_hg);
                        }
                        // Force on particle i from the ghost; the wall takes the opposite.
                        f[ghosts.wall[k] as usize] -= term * p.m[i];
                    },
                );
            });
    }
    let wf = &*wall_force;
    acc.par_iter_mut().enumerate().for_each(|(i, a)| {
        let me = own(i);
        let mut sum = DVec3::ZERO;
        for_each_pair::<K, _>(&fluid, lists.of(i), p.x[i], domain, h, |j, r, r2, fr| {
            let (term, gt) = stress_term(&fluid, j, &me, r, fr);
            sum += term;
            if c_hg > 0.0 {
                sum += hourglass(&fluid, j, &me, r, fr, c_hg);
            }
            if alpha > 0.0 {
                let vr = (me.v - fluid.v(j)).dot(r);
                if vr < 0.0 {
                    let mu = h * vr / (r2 + eps);
                    let pi = -alpha * c * mu / (0.5 * (me.rho + fluid.rho(j)));
                    sum -= gt * (fluid.mass(j) * pi);
                }
            }
        });
        if nw > 0 {
            let wsum: DVec3 = wf[i * nw..(i + 1) * nw].iter().copied().sum();
            sum -= wsum / p.m[i];
        }
        *a = (sum + params.gravity) * params.inv_s;
    });
    particles.a = acc;
}
