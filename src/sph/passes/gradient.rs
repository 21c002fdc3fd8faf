//! The gradient pass: the corrected velocity gradient L_i = G_i M_i⁻¹ with
//! G_i = Σ_j V_j (v_j − v_i) ⊗ ∇W_ij and M_i = Σ_j V_j (x_j − x_i) ⊗ ∇W_ij (Bonet & Lok 1999,
//! first-order consistent: exact for linear velocity fields); B_i = M_i⁻ᵀ corrects kernel
//! gradients; the optional δ-SPH density diffusion (Molteni & Colagrossi 2009; Antuono et al.
//! 2010, δ ≈ 0.1); the shifting direction ([`super::shifting`]); the fluid-only M⁻¹ with
//! which the shift's displacement gradient is corrected, faded out where the fluid
//! neighbourhood is truncated ([`super::shifting::shift_jacobian`]); the volume error of the
//! volume-consistency shift ([`super::volume`]); and, for the sources of stick
//! ghosts, the fluid-only M⁻ᵀ that their stress extension needs ([`crate::sph::boundary`]).
//! The stick sources' M counts the symmetry planes' images among the ghosts as fluid (they
//! are the mirrored fluid, not a wall's extension), as their stress gradient does.

use super::shifting::shift_direction;
use super::volume::{surface_fade, volume_error};
use crate::sph::boundary::GhostSource;
use crate::sph::boundary::Ghosts;
use crate::sph::domain::Domain;
use crate::sph::kernel::Kernel;
use crate::sph::neighbors::NeighborList;
use crate::sph::pairs::{for_each_pair, outer, Fluid, NeighborSource};
use crate::sph::particles::Particles;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// What the gradient pass writes beside L (kept between steps, reused).
#[derive(Debug, Clone, Default)]
pub struct GradientScratch {
    /// Kernel-gradient correction B_i = M_i⁻ᵀ.
    pub b: Vec<DMat3>,
    /// δ-SPH density rate, kg/m³/s.
    pub drho: Vec<f64>,
    /// The shifting direction per unit diffusivity, 1/m (zero with shifting off).
    pub shift: Vec<DVec3>,
    /// M⁻ᵀ of the fluid neighbours alone (with the symmetry planes' images among the ghosts,
    /// the mirrored fluid), for the sources of stick (or Coulomb) ghosts whose fluid
    /// neighbourhood can be inverted; zero otherwise.
    pub stick_mt: Vec<DMat3>,
    /// Whether each particle is the source of a stick (or Coulomb) ghost.
    wanted: Vec<bool>,
    /// The volume error w (χ/χ₀ − 1) of each particle, faded out at free surfaces
    /// ([`super::volume::volume_error`]); zero with the volume-consistency shift off.
    pub vol_err: Vec<f64>,
    /// M⁻¹ of the fluid neighbours alone times the fade of their truncation
    /// ([`super::volume::surface_fade`] of h|∇C| over the fluid alone: 0 at free surfaces and
    /// walls; zero where M cannot be inverted), for the shift's displacement gradient; written
    /// only when the shifted volume follows the shift.
    pub fluid_minv: Vec<DMat3>,
}

impl GradientScratch {
    /// Scratch for `n` particles, B = I.
    pub fn new(n: usize) -> GradientScratch {
        GradientScratch {
            b: vec![DMat3::IDENTITY; n],
            drho: vec![0.0; n],
            shift: vec![DVec3::ZERO; n],
            stick_mt: vec![DMat3::ZERO; n],
            wanted: vec![false; n],
            vol_err: vec![0.0; n],
            fluid_minv: vec![DMat3::IDENTITY; n],
        }
    }
}

/// The pass's settings.
#[derive(Debug, Clone, Copy)]
pub struct GradientParams {
    /// Smoothing length, m.
    pub h: f64,
    /// δ-SPH coefficient 2δ h c, m²/s (0 = off).
    pub diffusion: f64,
    /// Whether particle shifting is on.
    pub shifting: bool,
    /// Whether the shifted volume follows the shift (a shift on and `sph.shift_volume =
    /// "follow"`), so that the fluid-only M⁻¹ is needed.
    pub follow: bool,
    /// Whether the volume-consistency shift is on.
    pub volume: bool,
    /// χ₀ = Σ V W on the initial lattice, dimensionless ([`crate::sph::kernel::lattice_sum`]).
    pub chi0: f64,
}

/// The moments one neighbour adds: G, M and ∇C = Σ V ∇W.
#[derive(Clone, Copy)]
struct Moments {
    g: DMat3,
    mm: DMat3,
    grad_c: DVec3,
}

impl Moments {
    const ZERO: Moments = Moments {
        g: DMat3::ZERO,
        mm: DMat3::ZERO,
        grad_c: DVec3::ZERO,
    };

    #[inline(always)]
    fn add(&mut self, dv: DVec3, r: DVec3, grad: DVec3, vol: f64) {
        self.g += outer(dv * vol, grad);
        self.mm += outer(r * -vol, grad);
        self.grad_c += grad * vol;
    }
}

/// Writes L into the particles and B, the δ-SPH rate, the shifting direction, the volume
/// error and the fluid-only M⁻¹ (with the shifted volume following the shift; M⁻ᵀ for the
/// stick sources) into the scratch.
#[allow(clippy::too_many_arguments)]
pub fn gradient<K: Kernel>(
    p: &mut Particles,
    lists: &NeighborList,
    domain: &Domain,
    ghosts: &Ghosts,
    ghost_lists: &NeighborList,
    params: GradientParams,
    scratch: &mut GradientScratch,
) {
    let h = params.h;
    // L is written; everything else of the particles is read.
    let mut l = std::mem::take(&mut p.l);
    let (x, v, rho) = (&p.x, &p.v, &p.rho);
    let fluid = Fluid::new(p, &[], &[]);
    // The sources of stick (or Coulomb) ghosts, which need their fluid-only M.
    scratch.wanted.clear();
    scratch.wanted.resize(x.len(), false);
    for (src, beta) in ghosts.src.iter().zip(&ghosts.beta) {
        if *beta > 0.0 {
            scratch.wanted[*src as usize] = true;
        }
    }
    let wanted = &scratch.wanted;
    let volume = params.volume;
    scratch.vol_err.resize(x.len(), 0.0);
    scratch.fluid_minv.resize(x.len(), DMat3::IDENTITY);
    let gsrc = GhostSource::new(ghosts, p);
    l.par_iter_mut()
        .zip(scratch.b.par_iter_mut())
        .zip(scratch.drho.par_iter_mut())
        .zip(scratch.shift.par_iter_mut())
        .zip(scratch.stick_mt.par_iter_mut())
        .zip(scratch.vol_err.par_iter_mut())
        .zip(scratch.fluid_minv.par_iter_mut())
        .enumerate()
        .for_each(|(i, ((((((l, b), dr), sh), mt), ve), fm))| {
            let (xi, vi, ri) = (x[i], v[i], rho[i]);
            let mut mo = Moments::ZERO;
            let mut diff = 0.0;
            // χ = Σ_j V_j W_ij, the particle itself included.
            let mut chi = if volume {
                fluid.vol(i) * K::w(0.0, h)
            } else {
                0.0
            };
            for_each_pair::<K, _>(&fluid, lists.of(i), xi, domain, h, |j, r, r2, f| {
                let vol = fluid.vol(j);
                mo.add(fluid.v(j) - vi, r, r * f, vol);
                if volume {
                    chi += vol * K::w(r2.sqrt(), h);
                }
                // ψ_ij·∇W_ij with ψ_ij = 2(ρ_j − ρ_i)(x_j − x_i)/r²: (x_j − x_i)·∇W = −r²f.
                diff -= vol * (rho[j] - ri) * f;
            });
            // The shifted volume's M⁻¹: the fluid neighbours alone, as the shift's displacement
            // gradient sums them ([`super::shifting::shift_jacobian`]), faded out where they are
            // truncated (a symmetry plane included).
            if params.follow {
                let fluid_det = mo.mm.determinant();
                *fm = if fluid_det > 1e-2 {
                    mo.mm.inverse() * surface_fade(h * mo.grad_c.length())
                } else {
                    DMat3::ZERO
                };
            }
            // The stick sources' M: the fluid neighbours and the symmetry images among the
            // ghosts (the mirrored fluid itself), as their stress gradient sums them.
            let mut stick_mm = mo.mm;
            if !ghosts.is_empty() {
                for_each_pair::<K, _>(&gsrc, ghost_lists.of(i), xi, domain, h, |k, r, r2, f| {
                    if ghosts.fluid[k] {
                        stick_mm += outer(r * -gsrc.vol(k), r * f);
                    }
                    mo.add(gsrc.v(k) - vi, r, r * f, gsrc.vol(k));
                    if volume {
                        chi += gsrc.vol(k) * K::w(r2.sqrt(), h);
                    }
                });
            }
            *mt = if wanted[i] && stick_mm.determinant() >= 0.125 {
                stick_mm.inverse().transpose()
            } else {
                DMat3::ZERO
            };
            let det = mo.mm.determinant();
            let minv = if det > 1e-2 {
                mo.mm.inverse()
            } else {
                DMat3::IDENTITY
            };
            *l = mo.g * minv;
            *b = minv.transpose();
            *dr = params.diffusion * diff;
            *ve = if volume {
                volume_error(chi, params.chi0, h * mo.grad_c.length())
            } else {
                0.0
            };
            *sh = if params.shifting {
                shift_direction(mo.mm, mo.grad_c)
            } else {
                DVec3::ZERO
            };
        });
    p.l = l;
}
