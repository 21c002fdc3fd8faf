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
//!   mode of the law over every orientation, DESIGN §2; where a wall squeezes the fill, L is
//!   the thickness it leaves at the run's end, [`Squeeze`]), the lubrication pressure of a film
//!   the walls feed or squeeze ([`film`]), the hydrostatic ρ|g|H (H the fill's extent along g)
//!   and the dynamic ρu² (u the flow speed: U, or the speed at which a squeezed or fed film
//!   leaves where faster). A force-controlled wall that squeezes caps the viscous and the
//!   lubrication terms at 2F/A, the most its target force F holds over the fill's footprint A
//!   ([`Squeeze::force_bound`]): its top speed is only a limit, its force sets the stress.
//!
//! K = σ*/ε_V with ε_V = [`VOLUME_ERROR_TARGET`]: the penalty law's compression P/K stays at
//! ε_V of the stress scale (the seed's rule of thumb, K about ten times the stress, would allow
//! 10%). S is the largest factor that keeps inertia negligible in two ways (DESIGN §6: mass
//! scaling is free while S·Re ≪ 1): the scaled Reynolds number S·ρuL/μ_min at most
//! [`REYNOLDS_TARGET`] (μ_min = λ_min/2, the softest mode, bound over every orientation), and the
//! scaled viscous relaxation time S·ρL²/μ_min at most [`RELAXATION_TARGET`] of the run's
//! duration, so that a start-up transient (Couette, Poiseuille: flows whose physics is their
//! inertia) keeps S = 1. Only a flow driven by moving walls from rest is scaled: a flow that is
//! the decay of its initial motion (a shear wave, a vortex) has nothing but inertia and keeps
//! S = 1 whatever its duration. A value the scene gives is kept.

use super::SphSetup;
use crate::analysis::lubrication::{hele_shaw_gate_pressure, stefan_centre_pressure};
use crate::config::Integrator;
use crate::material::Material;
use crate::walls::{ContactLaw, Motion, Wall};
use glam::DVec3;
use std::f64::consts::PI;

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
    /// The fastest flow speed the scene's scales show, m/s: U, or the edge speed of a fed film
    /// or a squeeze where faster.
    pub flow_speed: f64,
    /// The lubrication film the walls feed or squeeze, if any.
    pub film: Option<Film>,
    /// The squeeze of the fill by a wall, if any.
    pub squeeze: Option<Squeeze>,
}

/// A thin film of the fill that the walls feed or squeeze, and the pressure it builds: the
/// lubrication flows whose pressure exceeds the viscous scale μU/L by (ℓ/L)², ℓ the film's
/// flow length and L its thickness.
#[derive(Debug, Clone, PartialEq)]
pub struct Film {
    /// Its pressure scale, Pa.
    pub pressure: f64,
    /// Its mean speed where it leaves (the gate, or the film's free edge), m/s.
    pub speed: f64,
    /// How both were estimated, for `fibersph check`.
    pub what: String,
}

/// The speed at which a wall's prescribed motion moves along `axis` (unit), at its fastest,
/// m/s, and how far into the fluid (along its normal `n`) it gets by `end` (s), m: a
/// force-controlled wall at its top speed throughout, a motion table as deep as any of its
/// rows up to `end` takes it (a table that presses and comes back has squeezed the fill to its
/// deepest point, not to where it ends).
fn along(w: &Wall, axis: DVec3, n: DVec3, end: f64) -> (f64, f64) {
    match &w.motion {
        Motion::Static => (0.0, 0.0),
        Motion::Velocity(v) => (v.dot(axis).abs(), (v.dot(n) * end).max(0.0)),
        Motion::Force {
            axis: a, max_speed, ..
        } => {
            let u = a.dot(axis).abs() * max_speed.abs();
            (u, u * end)
        }
        Motion::Table(rows) => (
            rows.windows(2)
                .filter(|r| r[1].0 > r[0].0)
                .map(|r| (r[1].1 - r[0].1).dot(axis).abs() / (r[1].0 - r[0].0))
                .fold(0.0, f64::max),
            deepest(&w.motion, n, end),
        ),
    }
}

/// How far into the fluid (along the wall normal `n`) a motion gets from where it is at the
/// start (t = 0) by `end` (s), at its deepest, m (0 if it only retracts).
fn deepest(m: &Motion, n: DVec3, end: f64) -> f64 {
    let at = |t: f64| (m.displacement(t) - m.displacement(0.0)).dot(n);
    match m {
        Motion::Table(rows) => rows
            .iter()
            .filter(|r| r.0 >= 0.0 && r.0 <= end)
            .map(|r| at(r.0))
            .fold(at(end), f64::max)
            .max(0.0),
        _ => at(end).max(0.0),
    }
}

/// A fill squeezed along its thinnest open axis by the walls whose faces across that axis move
/// into the fluid, over the run (one plunger, or two plates closing from both sides).
#[derive(Debug, Clone, PartialEq)]
pub struct Squeeze {
    /// The fastest pressing wall's name.
    pub wall: String,
    /// The fastest pressing wall of the other face, if one presses (the plate closing from
    /// the other side).
    pub others: Vec<String>,
    /// The thin axis, 0..3.
    pub axis: usize,
    /// The closing speed along the axis, m/s: the two faces' speeds added, each face's its
    /// fastest pressing wall's (two plates closing at U each close the gap at 2U; two walls
    /// moving together on one face close it at U).
    pub speed: f64,
    /// The fill's thickness along the axis at the start, m.
    pub initial_thickness: f64,
    /// Its thickness at the run's end, L − d with d the two faces' deepest travels added (at
    /// least a quarter of L), m.
    pub thickness: f64,
    /// The flow length to the free edge at the start, m: the largest half-extent of the fill
    /// across the axis, or, where a symmetry plane halves the part, its reach from that plane.
    pub initial_reach: f64,
    /// The flow length at the run's end, spread conserving volume radially, ℓ√(L/(L − d)), m.
    pub reach: f64,
    /// For a force-controlled wall, the largest pressure its target force F can hold over the
    /// fill's modelled footprint A at the start (V/L, less what symmetry planes cut away),
    /// 2F/A (Stefan's centre pressure is twice its mean over the plate; the footprint only
    /// grows), Pa.
    pub force_bound: Option<f64>,
}

impl Squeeze {
    /// The pressing walls, for messages: "wall a", or "walls a and b".
    pub fn names(&self) -> String {
        if self.others.is_empty() {
            format!("wall {}", self.wall)
        } else {
            format!("walls {} and {}", self.wall, self.others.join(" and "))
        }
    }

    /// Who squeezes, for messages: "wall a squeezes", or "walls a and b squeeze (closing
    /// speeds added)".
    pub fn who(&self) -> String {
        if self.others.is_empty() {
            format!("{} squeezes", self.names())
        } else {
            format!("{} squeeze (closing speeds added)", self.names())
        }
    }

    /// The speed at which the fill leaves through its free edge at the run's end, Uℓ/(2L)
    /// (volume conservation, radial), m/s: the mean speed of a stick film, the edge speed of
    /// the homogeneous slip squeeze (DESIGN §4).
    pub fn edge_speed(&self) -> f64 {
        self.speed * self.reach / (2.0 * self.thickness)
    }
}

/// The squeeze of a scene ([`Squeeze`]); none for a disk cavity, which a wall feeds rather than
/// squeezes (its film is [`film`]'s Hele-Shaw one).
pub fn squeeze(setup: &SphSetup) -> Option<Squeeze> {
    let walls = &setup.walls;
    if walls.iter().any(|w| w.disk_cavity().is_some()) {
        return None;
    }
    let (lo, hi) = setup.fill.bounds();
    let ext = hi - lo;
    let centre = 0.5 * (lo + hi);
    let open: Vec<usize> = (0..3).filter(|&a| !setup.domain.periodic[a]).collect();
    let &thin = open.iter().min_by(|&&a, &&b| ext[a].total_cmp(&ext[b]))?;
    let axis = DVec3::AXES[thin];
    let normal_along = |w: &Wall, e: DVec3| w.probe(centre, 0.0).normal.dot(e).abs() > 0.99;
    // A wall squeezes the fill if its face across the thin axis moves into the fluid: a wall
    // that retracts, or slides along its own face, does not.
    let presses = |w: &Wall| {
        let n = w.probe(centre, 0.0).normal;
        let into = match &w.motion {
            Motion::Velocity(v) => v.dot(n) > 0.0,
            Motion::Force { axis: a, .. } => a.dot(n) > 0.0,
            Motion::Static | Motion::Table(_) => deepest(&w.motion, n, setup.end) > 0.0,
        };
        normal_along(w, axis) && into
    };
    let mut pressers: Vec<(&Wall, (f64, f64))> = walls
        .iter()
        .filter(|w| presses(w))
        .map(|w| (w, along(w, axis, w.probe(centre, 0.0).normal, setup.end)))
        .collect();
    // The fastest first (stable: equal speeds keep the scene's order).
    pressers.sort_by(|a, b| b.1 .0.total_cmp(&a.1 .0));
    let presser = pressers.first()?.0;
    // Walls on one face (a split plunger, an insert moving with it) close the gap as the
    // fastest and deepest of them; the two faces' closings add. Keep the fastest wall of each
    // face in the names.
    let face = |w: &Wall| w.probe(centre, 0.0).normal.dot(axis) > 0.0;
    let mut sides = [(0.0f64, 0.0f64); 2];
    for (w, (uw, dw)) in &pressers {
        let s = &mut sides[face(w) as usize];
        *s = (s.0.max(*uw), s.1.max(*dw));
    }
    let (u, travel) = (sides[0].0 + sides[1].0, sides[0].1 + sides[1].1);
    let mut seen = [false; 2];
    pressers.retain(|(w, _)| !std::mem::replace(&mut seen[face(w) as usize], true));
    if u <= 0.0 {
        return None;
    }
    // The symmetry planes across axis b: where each cuts it, m, and the extent of the fill on
    // its fluid side, m.
    let cuts = |b: usize| {
        let e = DVec3::AXES[b];
        walls
            .iter()
            .filter(move |w| w.symmetry && normal_along(w, e))
            .map(move |w| {
                let p = w.probe(centre, 0.0);
                let c = p.point.dot(e);
                let side = if p.normal.dot(e) > 0.0 {
                    hi[b] - c
                } else {
                    c - lo[b]
                };
                (c, side)
            })
    };
    let flow_length = open
        .iter()
        .filter(|&&b| b != thin)
        .map(|&b| {
            cuts(b)
                .map(|(c, _)| (hi[b] - c).max(c - lo[b]))
                .fold(0.5 * ext[b], f64::max)
        })
        .fold(0.0, f64::max);
    if flow_length <= 0.0 {
        return None;
    }
    let l0 = ext[thin];
    let l = (l0 - travel).max(0.25 * l0);
    // The modelled footprint: the fill's volume over its thickness, less what the symmetry
    // planes across the other axes cut away (the target force acts on the modelled part).
    let kept: f64 = open
        .iter()
        .filter(|&&b| b != thin)
        .map(|&b| {
            cuts(b)
                .map(|(_, side)| (side / ext[b]).clamp(0.0, 1.0))
                .fold(1.0, f64::min)
        })
        .product();
    let force_bound = match &presser.motion {
        Motion::Force { target, .. } => {
            Some(2.0 * target.abs() * l0 / (kept * setup.fill.volume()))
        }
        _ => None,
    };
    Some(Squeeze {
        wall: presser.name.clone(),
        others: pressers[1..].iter().map(|(w, _)| w.name.clone()).collect(),
        axis: thin,
        speed: u,
        initial_thickness: l0,
        thickness: l,
        initial_reach: flow_length,
        reach: flow_length * (l0 / l).sqrt(),
        force_bound,
    })
}

/// The lubrication film of a scene, estimated from its walls and fill with the stiffest
/// viscosity `mu_max` (Pa·s), so that the pressure is an upper bound over orientations.
///
/// - A disk cavity fed by a moving wall: the Hele-Shaw gate pressure 6μQ/(πb³)·ln(R/r_g) with
///   the front at the cavity's radius R (DESIGN §4; [`hele_shaw_gate_pressure`]), Q = U·πr_g²
///   the rate a wall moving at U pushes through the gate, and the film's speed Q/(2πr_g b) at
///   the gate.
/// - The scene's squeeze (`squeeze`, found by [`squeeze`]) with a stick or Coulomb wall for the
///   film to shear against: Stefan's centre pressure 3μUℓ²/L³ (Stefan 1874; DESIGN §4;
///   [`stefan_centre_pressure`]) at the end of the run, L and ℓ the squeeze's thickness and
///   flow length there. A slip face normal to the thin axis (a slip plate, a mid-plane) makes
///   the film one half of a symmetric film twice as thick closing twice as fast: a quarter of
///   the pressure. The film's speed is the squeeze's edge speed.
pub fn film(setup: &SphSetup, mu_max: f64, squeeze: Option<&Squeeze>) -> Option<Film> {
    let walls = &setup.walls;
    for w in walls {
        let Some((radius, gap, gate, _)) = w.disk_cavity() else {
            continue;
        };
        let feed = walls
            .iter()
            .max_by(|a, b| a.motion.max_speed().total_cmp(&b.motion.max_speed()))
            .filter(|f| f.motion.max_speed() > 0.0)?;
        let u = feed.motion.max_speed();
        let q = u * PI * gate * gate;
        return Some(Film {
            pressure: hele_shaw_gate_pressure(mu_max, q, gap, gate, radius),
            speed: q / (2.0 * PI * gate * gap),
            what: format!(
                "the Hele-Shaw gate pressure 6 mu_max Q ln(R/r_g)/(pi b^3) of wall {} filled to R = {radius:.4e} m, b = {gap:.4e} m, r_g = {gate:.4e} m, Q = {q:.4e} m^3/s from wall {} at {u:.4e} m/s",
                w.name, feed.name
            ),
        });
    }
    if !walls
        .iter()
        .any(|w| matches!(w.contact, ContactLaw::Stick | ContactLaw::Coulomb))
    {
        return None;
    }
    let sq = squeeze?;
    let (lo, hi) = setup.fill.bounds();
    let centre = 0.5 * (lo + hi);
    let axis = DVec3::AXES[sq.axis];
    let slip_face = walls.iter().any(|w| {
        matches!(w.contact, ContactLaw::Slip) && w.probe(centre, 0.0).normal.dot(axis).abs() > 0.99
    });
    let share = if slip_face { 0.25 } else { 1.0 };
    Some(Film {
        pressure: share * stefan_centre_pressure(mu_max, sq.speed, sq.reach, sq.thickness),
        speed: sq.edge_speed(),
        what: format!(
            "Stefan's centre pressure {}3 mu_max U l^2/L^3 of the film that {} along axis {} at U = {:.4e} m/s, at the run's end: thickness L = {:.4e} m (from {:.4e} m), flow length l = {:.4e} m (from {:.4e} m){}",
            if slip_face { "1/4 x " } else { "" },
            sq.who(),
            sq.axis,
            sq.speed,
            sq.thickness,
            sq.initial_thickness,
            sq.reach,
            sq.initial_reach,
            if slip_face { ", a quarter for its slip face" } else { "" }
        ),
    })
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
    let mut fastest: Option<&Wall> = None;
    for w in &setup.walls {
        let s = w.motion.max_speed();
        if s > speed.0 {
            fastest = Some(w);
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
    let squeeze = squeeze(setup);
    let film = film(setup, viscosity.0, squeeze.as_ref());
    let flow_speed = film
        .as_ref()
        .map(|f| f.speed)
        .into_iter()
        .chain(squeeze.as_ref().map(Squeeze::edge_speed))
        .fold(speed.0, f64::max);
    // A squeeze's strain rate grows as it thins the fill: U/L at the run's end. A
    // force-controlled wall holds no more than its force over the footprint (its top speed
    // bounds the rate, its force the stress): the bound caps the terms of that wall alone.
    let bound = squeeze
        .as_ref()
        .and_then(|q| q.force_bound)
        .unwrap_or(f64::INFINITY);
    let fastest_presses = squeeze
        .as_ref()
        .zip(fastest)
        .is_some_and(|(q, w)| q.wall == w.name);
    let by_speed = viscosity.0 * speed.0 / length.0;
    let viscous = squeeze
        .as_ref()
        .map_or(0.0, |q| (viscosity.0 * q.speed / q.thickness).min(bound))
        .max(if fastest_presses {
            by_speed.min(bound)
        } else {
            by_speed
        });
    let mut stress = (viscous, "viscous");
    for (s, name) in [
        (
            film.as_ref().map_or(0.0, |f| f.pressure.min(bound)),
            "lubrication",
        ),
        (rho * g.length() * height, "hydrostatic"),
        (rho * flow_speed * flow_speed, "dynamic"),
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
        flow_speed,
        film,
        squeeze,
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
        let film = match (&sc.film, &sc.squeeze, sc.stress.1) {
            (_, Some(q), _) if q.force_bound == Some(sc.stress.0) => format!(
                ": bound by 2F/A, the largest pressure the target force F of wall {} holds over the fill's modelled footprint A at the start",
                q.wall
            ),
            (Some(f), _, "lubrication") => format!(": {}", f.what),
            (_, Some(q), "viscous") if q.speed / q.thickness >= sc.speed.0 / sc.length.0 => {
                format!(
                    ": mu_max U/L at the run's end, {} closing at U = {:.4e} m/s with L = {:.4e} m left of {:.4e} m",
                    q.names(), q.speed, q.thickness, q.initial_thickness
                )
            }
            _ => String::new(),
        };
        format!(
            "the {} stress scale {:.4e} Pa{film} (speed {:.4e} m/s of {}, length {:.4e} m, {}; viscosities {:.4e}..{:.4e} Pa s)",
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
    let re = rho * sc.flow_speed * sc.length.0 / sc.viscosity.1;
    let relax = rho * sc.length.0 * sc.length.0 / sc.viscosity.1;
    let mass_scaling = match given_s {
        Some(s) => Choice {
            value: s,
            derived: None,
        },
        None if matches!(setup.solver.integrator, Integrator::Implicit(_)) => Choice {
            value: 1.0,
            derived: Some(
                "the implicit step has no viscous limit for mass scaling to raise: real inertia"
                    .to_string(),
            ),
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
                    "the largest S with S Re <= {REYNOLDS_TARGET} (Re = rho u L / mu_min = {re:.4e}, u = {:.4e} m/s, mu_min = {:.4e} Pa s) and S rho L^2/mu_min <= {RELAXATION_TARGET} x the run's {:.4e} s (rho L^2/mu_min = {relax:.4e} s), between 1 and {MAX_DERIVED_MASS_SCALING:e}",
                    sc.flow_speed, sc.viscosity.1, setup.end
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
