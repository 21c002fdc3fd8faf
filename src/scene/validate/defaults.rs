//! The penalty bulk modulus K and the mass scaling S of a particle scene that does not give
//! them, derived from the scene's own physics: its speed, length and stress scales.
//!
//! - Speed U: the fastest of the moving walls (constant velocity, the steepest segment of a
//!   displacement table, a force-controlled wall's top speed) and of the initial velocity field
//!   (a shear wave's or vortex's amplitude, an extension rate times half the fill); a uniform
//!   initial velocity is a rigid motion and strains nothing.
//! - Length L: the smallest extent of the fill across its non-periodic axes (a periodic axis
//!   is a repeat, not a size: across a fully periodic box, its longest period), or a disk
//!   cavity's gap where it is smaller.
//! - Stress σ*: the largest of the viscous stress μ_max U/L (μ_max = λ_max/2, the stiffest
//!   mode of the law over every orientation, DESIGN §2), the hydrostatic ρ|g|H (H the fill's
//!   extent along g) and the dynamic ρU².
//!
//! K = σ*/ε_V with ε_V = [`VOLUME_ERROR_TARGET`]: the penalty law's compression P/K stays at
//! ε_V of the stress scale (the seed's rule of thumb, K about ten times the stress, would allow
//! 10%). S is the largest factor that keeps inertia negligible in two ways (DESIGN §6: mass
//! scaling is free while S·Re ≪ 1): the scaled Reynolds number S·ρUL/μ_min at most
//! [`REYNOLDS_TARGET`] (μ_min = λ_min/2, the softest mode, bound over every orientation), and the
//! scaled viscous relaxation time S·ρL²/μ_min at most [`RELAXATION_TARGET`] of the run's
//! duration, so that a start-up transient (Couette, Poiseuille: flows whose physics is their
//! inertia) keeps S = 1. Only a flow driven by moving walls from rest is scaled: a flow that is
//! the decay of its initial motion (a shear wave, a vortex) has nothing but inertia and keeps
//! S = 1 whatever its duration. A value the scene gives is kept.

use super::SphSetup;
use crate::material::Material;
use glam::DVec3;

/// The relative compression the derived bulk modulus allows at the stress scale, ε_V.
pub const VOLUME_ERROR_TARGET: f64 = 1e-3;

/// The Reynolds number, with the scaled inertia, that the derived mass scaling aims at.
pub const REYNOLDS_TARGET: f64 = 0.1;

/// The largest fraction of the run's duration that the scaled viscous relaxation time may take.
pub const RELAXATION_TARGET: f64 = 0.1;

/// The largest mass scaling the defaults choose (a larger S is the user's to give).
pub const MAX_DERIVED_MASS_SCALING: f64 = 1e4;

/// How a numerical setting was chosen, for `fibersph check`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Choice {
    pub value: f64,
    /// Why, when it was derived; `None` when the scene gave it.
    pub derived: Option<String>,
}

/// The choices of K and S.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Numerics {
    /// Penalty bulk modulus K, Pa.
    pub bulk_modulus: Choice,
    /// Mass scaling S, dimensionless.
    pub mass_scaling: Choice,
}

/// The scales of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scales {
    /// m/s, and what sets it.
    pub speed: (f64, String),
    /// m, and what sets it.
    pub length: (f64, String),
    /// The stiffest and the softest viscosity over every orientation, λ_max/2 and λ_min/2, Pa·s.
    pub viscosity: (f64, f64),
    /// Pa, and which term sets it.
    pub stress: (f64, &'static str),
}

/// The scene's scales ([`Scales`]).
pub fn scales(setup: &SphSetup, material: &Material) -> Scales {
    let (lo, hi) = setup.fill.bounds();
    let ext = hi - lo;
    let open: Vec<f64> = (0..3)
        .filter(|&a| !setup.domain.periodic[a])
        .map(|a| ext[a])
        .collect();
    let mut length = if open.is_empty() {
        (
            ext.max_element(),
            "the longest period of the box".to_string(),
        )
    } else {
        (
            open.iter().copied().fold(f64::INFINITY, f64::min),
            "the smallest extent of the fill".to_string(),
        )
    };
    for w in &setup.walls {
        if let Some((_, gap, _, _)) = w.disk_cavity() {
            if gap < length.0 {
                length = (gap, format!("the gap of wall {}", w.name));
            }
        }
    }
    let mut speed = (0.0, "nothing moves".to_string());
    for w in &setup.walls {
        let s = w.motion.max_speed();
        if s > speed.0 {
            speed = (s, format!("wall {}", w.name));
        }
    }
    let initial = match setup.initial {
        super::Initial::ShearWave { amplitude } | super::Initial::TaylorGreen { amplitude } => {
            amplitude.abs()
        }
        super::Initial::Extension { rate } => rate.abs() * 0.5 * ext.max_element(),
        super::Initial::Rest | super::Initial::Uniform(_) => 0.0,
    };
    if initial > speed.0 {
        speed = (initial, "the initial velocity".to_string());
    }
    let law = &material.viscosity;
    let viscosity = (0.5 * law.lambda_max_bound(), 0.5 * law.lambda_min_bound());
    let rho = material.density;
    let g = setup.solver.gravity;
    let height = if g == DVec3::ZERO {
        0.0
    } else {
        ext.dot(g.normalize().abs())
    };
    let mut stress = (viscosity.0 * speed.0 / length.0, "viscous");
    for (s, name) in [
        (rho * g.length() * height, "hydrostatic"),
        (rho * speed.0 * speed.0, "dynamic"),
    ] {
        if s > stress.0 {
            stress = (s, name);
        }
    }
    Scales {
        speed,
        length,
        viscosity,
        stress,
    }
}

/// Fills in K (`material.bulk_modulus`) and S (`setup.solver.mass_scaling`) where the scene
/// gave neither (`given_k`, `given_s`), and says how each was chosen.
pub fn derive(
    setup: &mut SphSetup,
    material: &mut Material,
    given_k: Option<f64>,
    given_s: Option<f64>,
) -> Numerics {
    let sc = scales(setup, material);
    let describe = || {
        format!(
            "the {} stress scale {:.4e} Pa (speed {:.4e} m/s of {}, length {:.4e} m, {}; viscosities {:.4e}..{:.4e} Pa s)",
            sc.stress.1, sc.stress.0, sc.speed.0, sc.speed.1, sc.length.0, sc.length.1, sc.viscosity.1, sc.viscosity.0
        )
    };
    let bulk_modulus = match given_k {
        Some(k) => Choice {
            value: k,
            derived: None,
        },
        None if sc.stress.0 > 0.0 => Choice {
            value: sc.stress.0 / VOLUME_ERROR_TARGET,
            derived: Some(format!("{:e} x {}", 1.0 / VOLUME_ERROR_TARGET, describe())),
        },
        None => {
            // Nothing moves and nothing weighs: any K holds the fluid at rest. This one makes
            // the acoustic step 0.25 h/c equal to the viscous 0.125 ρh²/μ_max: c = 2μ_max/(ρh).
            let (mu, rho, h) = (sc.viscosity.0, material.density, setup.solver.h);
            let c = 2.0 * mu / (rho * h);
            Choice {
                value: rho * c * c,
                derived: Some(format!(
                    "the scene has no stress scale (nothing moves, no gravity): the K whose acoustic step equals the viscous one, rho (2 mu_max/(rho h))^2 with mu_max = {mu:.4e} Pa s"
                )),
            }
        }
    };
    material.bulk_modulus = bulk_modulus.value;
    let rho = material.density;
    let re = rho * sc.speed.0 * sc.length.0 / sc.viscosity.1;
    let relax = rho * sc.length.0 * sc.length.0 / sc.viscosity.1;
    let mass_scaling = match given_s {
        Some(s) => Choice {
            value: s,
            derived: None,
        },
        None if !setup.walls.iter().any(|w| w.motion.max_speed() > 0.0)
            || !matches!(setup.initial, super::Initial::Rest) =>
        {
            Choice {
                value: 1.0,
                derived: Some(
                    "no wall drives the flow from rest: its inertia is its physics".to_string(),
                ),
            }
        }
        None => {
            let by_re = if re > 0.0 {
                REYNOLDS_TARGET / re
            } else {
                f64::INFINITY
            };
            let by_time = RELAXATION_TARGET * setup.end / relax;
            let s = by_re.min(by_time).clamp(1.0, MAX_DERIVED_MASS_SCALING);
            Choice {
                value: s,
                derived: Some(format!(
                    "the largest S with S Re <= {REYNOLDS_TARGET} (Re = rho U L / mu_min = {re:.4e}, mu_min = {:.4e} Pa s) and S rho L^2/mu_min <= {RELAXATION_TARGET} x the run's {:.4e} s (rho L^2/mu_min = {relax:.4e} s), between 1 and {MAX_DERIVED_MASS_SCALING:e}",
                    sc.viscosity.1, setup.end
                )),
            }
        }
    };
    setup.solver.mass_scaling = mass_scaling.value;
    Numerics {
        bulk_modulus,
        mass_scaling,
    }
}
