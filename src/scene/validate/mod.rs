//! Range and consistency checks: raw schema → validated setup. Every message names the key
//! path, the value and what is allowed.

use super::schema::{self, ModelName, SceneFile, UpdateName};
use super::SceneSource;
use crate::config::{
    Domain, ImplicitSettings, Integrator, KernelName, ShiftVolume, ShiftingRate, SolverConfig,
};
use crate::error::{Error, Result};
use crate::material::{
    Anisotropic, FiberPopulation, FiberUpdate, Material, Newtonian, StressUpdate, Viscosity,
};
use glam::{DMat3, DVec3};

pub mod defaults;
mod element;
mod sph;
mod walls;

use element::element;
use sph::sph;
use walls::walls;

/// The most increments one element run may take (the run keeps every row in memory).
pub const MAX_ELEMENT_STEPS: i64 = 10_000_000;

/// What a particle run tolerates before it warns (or, with `error`, fails).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest |volume error|.
    pub volume_error: f64,
    /// Largest kinetic energy / viscous work in a mass-scaled run.
    pub kinetic_to_viscous: f64,
    /// Most leaked particles.
    pub leaks: i64,
    /// Largest fraction of particles with a neighbour closer than dx/2 at the end.
    pub close_pairs: f64,
    /// Fail instead of warning.
    pub error: bool,
}

/// Default hourglass-control coefficient (see `crate::sph::passes`).
pub const DEFAULT_HOURGLASS: f64 = 0.1;

/// Default particle-shifting coefficient A, with the strain rate setting the rate (see
/// `crate::sph::solver`): the smallest that keeps the stretching bar in one piece (measured:
/// 50 tears it, 100 and 200 hold it).
pub const DEFAULT_SHIFTING: f64 = 100.0;

/// The most memory a particle run may plan for, bytes (the machines have 24 GB).
pub const MAX_MEMORY_BYTES: f64 = 16e9;

/// The largest strain one increment may take, |L|·Δt (dimensionless).
pub const MAX_INCREMENT: f64 = 10.0;

/// A validated scene.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Built-in name or file path.
    pub name: String,
    pub description: String,
    pub source: SceneSource,
    /// The scene text after overrides (TOML), recorded with results.
    pub resolved: String,
    pub material: Material,
    /// `None` for a material that does not use fibers.
    pub fibers: Option<FiberSetup>,
    pub setup: SceneSetup,
    /// Keys that were accepted but have no effect, with the reason.
    pub warnings: Vec<String>,
}

#[derive(Debug, Clone)]
pub struct FiberSetup {
    /// The population of every particle (for a random distribution: the midpoint population,
    /// used by reports and references).
    pub population: FiberPopulation,
    pub update: FiberUpdate,
    /// Each particle draws its own planar angles.
    pub random: Option<RandomPlanar>,
}

/// A per-particle random planar population: `count` angles uniform in [−θ, θ] from x1 in the
/// x1–x2 plane, equal weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomPlanar {
    /// θ, rad.
    pub half_angle: f64,
    pub count: usize,
    pub seed: u64,
}

/// The planar midpoint population: angles −θ + (k + ½)·2θ/count, k = 0…count−1, equal weights.
pub fn planar_midpoints(half_angle: f64, count: usize) -> FiberPopulation {
    let dirs = (0..count)
        .map(|k| {
            let a = -half_angle + (k as f64 + 0.5) * 2.0 * half_angle / count as f64;
            DVec3::new(a.cos(), a.sin(), 0.0)
        })
        .collect();
    FiberPopulation::new(dirs, vec![1.0; count])
}

#[derive(Debug, Clone)]
pub enum SceneSetup {
    Element(ElementSetup),
    Sph(Box<SphSetup>),
}

/// The region first filled with particles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fill {
    /// Axis-aligned box, m.
    Box { min: DVec3, max: DVec3 },
    /// Cylinder along z from its base centre, m.
    Cylinder {
        center: DVec3,
        radius: f64,
        height: f64,
    },
}

impl Fill {
    /// The volume, m³.
    pub fn volume(&self) -> f64 {
        match *self {
            Fill::Box { min, max } => (max - min).element_product(),
            Fill::Cylinder { radius, height, .. } => {
                std::f64::consts::PI * radius * radius * height
            }
        }
    }

    /// The bounding box (lower and upper corners), m.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match *self {
            Fill::Box { min, max } => (min, max),
            Fill::Cylinder {
                center,
                radius,
                height,
            } => (
                center - DVec3::new(radius, radius, 0.0),
                center + DVec3::new(radius, radius, height),
            ),
        }
    }
}

/// The initial velocity field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Initial {
    Rest,
    /// v1 = U sin(2π (z − z_min)/L_z).
    ShearWave {
        amplitude: f64,
    },
    /// v = U (sin kx cos ky, −cos kx sin ky, 0), k = 2π/L_x.
    TaylorGreen {
        amplitude: f64,
    },
    Uniform(DVec3),
    /// Uniaxial extension along x about the centre of the fill:
    /// v = ε̇ (x − x_c, −(y − y_c)/2, −(z − z_c)/2), ε̇ in 1/s.
    Extension {
        rate: f64,
    },
}

/// A validated particle scene.
#[derive(Debug, Clone)]
pub struct SphSetup {
    pub fill: Fill,
    pub domain: Domain,
    /// Lattice spacing, m.
    pub dx: f64,
    /// Random displacement, fraction of dx.
    pub jitter: f64,
    pub seed: u64,
    pub solver: SolverConfig,
    /// End time, s.
    pub end: f64,
    pub initial: Initial,
    pub history_rows: usize,
    /// What the run tolerates.
    pub limits: Limits,
    /// Simulated time between snapshots, s (0: only the last).
    pub snapshot_interval: f64,
    /// Step budget (`time.max_steps`), none by default.
    pub max_steps: Option<u64>,
    pub walls: Vec<crate::walls::Wall>,
    pub reference: Option<schema::ReferenceName>,
    /// How K and S were chosen (given, or derived from the scene's physics).
    pub numerics: defaults::Numerics,
}

#[derive(Debug, Clone)]
pub struct ElementSetup {
    pub update: StressUpdate,
    pub segments: Vec<Segment>,
}

/// One constant loading.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub loading: Loading,
    /// s
    pub duration: f64,
    pub steps: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loading {
    /// Prescribed velocity gradient L (1/s).
    VelocityGradient(DMat3),
    /// Uniaxial stress along a unit axis at a stretch rate (1/s); the rest of D is solved.
    UniaxialStress { axis: DVec3, rate: f64 },
}

pub(super) fn validate(file: SceneFile, resolved: String, source: SceneSource) -> Result<Scene> {
    let mut warnings = Vec::new();
    let mut material = material(&file.material, &mut warnings)?;
    let fibers = fibers(file.fibers.as_ref(), &material.viscosity, &mut warnings)?;
    let setup = match file.kind {
        schema::SceneKind::Element => {
            for (key, present) in [
                ("geometry", file.geometry.is_some()),
                ("particles", file.particles.is_some()),
                ("sph", file.sph.is_some()),
                ("time", file.time.is_some()),
                ("initial", file.initial.is_some()),
                ("output", file.output.is_some()),
                ("walls", !file.walls.is_empty()),
                ("reference", file.reference.is_some()),
                ("squeeze", file.squeeze.is_some()),
                ("resolution", file.resolution.is_some()),
                ("limits", file.limits.is_some()),
            ] {
                if present {
                    return Err(Error::invalid(key, "is only for kind = \"sph\" scenes"));
                }
            }
            if file.material.bulk_modulus.is_none() {
                return Err(Error::MissingKey {
                    path: "material.bulk_modulus".into(),
                    why: " (required by kind = \"element\", Pa)".into(),
                });
            }
            let e = file.element.as_ref().ok_or_else(|| Error::MissingKey {
                path: "element".into(),
                why: " (a table with at least one [[element.segment]], required by kind = \"element\")".into(),
            })?;
            SceneSetup::Element(element(e)?)
        }
        schema::SceneKind::Sph => {
            if file.element.is_some() {
                return Err(Error::invalid(
                    "element",
                    "is only for kind = \"element\" scenes",
                ));
            }
            let fiber_update = fibers.as_ref().map_or(FiberUpdate::Frozen, |f| f.update);
            let base = match &source {
                SceneSource::File(p) => p.parent().map(|d| d.to_path_buf()).unwrap_or_default(),
                SceneSource::Builtin(_) => std::path::PathBuf::from("."),
            };
            let mut setup = sph(&file, fiber_update, &base)?;
            let given_s = file.time.as_ref().and_then(|t| t.mass_scaling);
            setup.numerics = defaults::derive(
                &mut setup,
                &mut material,
                file.material.bulk_modulus,
                given_s,
            );
            SceneSetup::Sph(Box::new(setup))
        }
    };
    let name = match &source {
        SceneSource::Builtin(n) => n.to_string(),
        SceneSource::File(p) => p.display().to_string(),
    };
    Ok(Scene {
        name,
        description: file.description.clone().unwrap_or_default(),
        source,
        resolved,
        material,
        fibers,
        setup,
        warnings,
    })
}

fn positive(path: &str, v: f64, unit: &str) -> Result<f64> {
    if v > 0.0 {
        Ok(v)
    } else {
        Err(Error::range(path, v, format!("> 0 {unit}")))
    }
}

fn material(m: &schema::MaterialFile, warnings: &mut Vec<String>) -> Result<Material> {
    let density = positive("material.density", m.density, "kg/m^3")?;
    // Absent: derived from the particle scene's stress scale after its setup
    // ([`defaults::derive`]); element scenes require it.
    let bulk_modulus = match m.bulk_modulus {
        Some(k) => positive("material.bulk_modulus", k, "Pa")?,
        None => f64::NAN,
    };
    let need = |v: Option<f64>, key: &str, model: &str| -> Result<f64> {
        v.ok_or_else(|| Error::MissingKey {
            path: format!("material.{key}"),
            why: format!(" (required by model = \"{model}\", Pa s)"),
        })
    };
    let viscosity = match m.model {
        ModelName::Anisotropic => {
            if m.viscosity.is_some() {
                warnings.push("material.viscosity is ignored by model = \"anisotropic\" (it uses eta11, eta22, eta12)".into());
            }
            let eta11 = need(m.eta11, "eta11", "anisotropic")?;
            let eta22 = need(m.eta22, "eta22", "anisotropic")?;
            let eta12 = need(m.eta12, "eta12", "anisotropic")?;
            Viscosity::Anisotropic(Anisotropic::new(eta11, eta22, eta12)?)
        }
        ModelName::Newtonian => {
            for (k, v) in [("eta11", m.eta11), ("eta22", m.eta22), ("eta12", m.eta12)] {
                if v.is_some() {
                    warnings.push(format!(
                        "material.{k} is ignored by model = \"newtonian\" (it uses viscosity)"
                    ));
                }
            }
            Viscosity::Newtonian(Newtonian::new(need(
                m.viscosity,
                "viscosity",
                "newtonian",
            )?)?)
        }
    };
    Ok(Material {
        viscosity,
        density,
        bulk_modulus,
    })
}

fn vec3(path: &str, v: &[f64]) -> Result<DVec3> {
    if v.len() != 3 {
        return Err(Error::invalid(
            path,
            format!("must be a vector of 3 numbers, got {}", v.len()),
        ));
    }
    Ok(DVec3::new(v[0], v[1], v[2]))
}

fn unit(path: &str, v: &[f64]) -> Result<DVec3> {
    let p = vec3(path, v)?;
    let n = p.length();
    if n < 1e-12 {
        return Err(Error::Range {
            path: path.into(),
            value: format!("{v:?}"),
            allowed: "a direction of non-zero length".into(),
        });
    }
    Ok(p / n)
}

fn fibers(
    f: Option<&schema::FibersFile>,
    law: &Viscosity,
    warnings: &mut Vec<String>,
) -> Result<Option<FiberSetup>> {
    let Some(f) = f else {
        if law.uses_fibers() {
            return Err(Error::MissingKey {
                path: "fibers".into(),
                why: " (a [fibers] table with directions, required by model = \"anisotropic\")"
                    .into(),
            });
        }
        return Ok(None);
    };
    let mut random = None;
    let (dirs, weights) = match (&f.directions, f.distribution) {
        (Some(_), Some(_)) => {
            return Err(Error::invalid(
                "fibers",
                "give either directions or distribution, not both",
            ));
        }
        (None, None) => {
            return Err(Error::MissingKey {
                path: "fibers.directions".into(),
                why: " (or fibers.distribution = \"planar-uniform\")".into(),
            })
        }
        (None, Some(schema::DistributionName::PlanarUniform)) => {
            if f.weights.is_some() {
                return Err(Error::invalid(
                    "fibers.weights",
                    "is not used by a generated distribution (weights are equal)",
                ));
            }
            let theta = *f.half_angle_deg.as_ref().ok_or_else(|| Error::MissingKey {
                path: "fibers.half_angle_deg".into(),
                why: " (degrees, required by distribution = \"planar-uniform\")".into(),
            })?;
            if !(theta > 0.0 && theta <= 90.0) {
                return Err(Error::range(
                    "fibers.half_angle_deg",
                    theta,
                    "0 < half_angle_deg <= 90",
                ));
            }
            let count = f.count.unwrap_or(8);
            if !(1..=256).contains(&count) {
                return Err(Error::range(
                    "fibers.count",
                    count as f64,
                    "1 <= count <= 256",
                ));
            }
            let seed = f.seed.unwrap_or(1);
            if seed < 0 {
                return Err(Error::range(
                    "fibers.seed",
                    seed as f64,
                    "a whole number >= 0",
                ));
            }
            if f.random.unwrap_or(false) {
                random = Some(RandomPlanar {
                    half_angle: theta.to_radians(),
                    count: count as usize,
                    seed: seed as u64,
                });
            }
            let p = planar_midpoints(theta.to_radians(), count as usize);
            (p.directions, p.weights)
        }
        (Some(directions), None) => {
            for key in ["half_angle_deg", "count", "random", "seed"] {
                let present = match key {
                    "half_angle_deg" => f.half_angle_deg.is_some(),
                    "count" => f.count.is_some(),
                    "random" => f.random.is_some(),
                    _ => f.seed.is_some(),
                };
                if present {
                    return Err(Error::invalid(
                        format!("fibers.{key}"),
                        "needs distribution = \"planar-uniform\"",
                    ));
                }
            }
            if directions.is_empty() {
                return Err(Error::invalid(
                    "fibers.directions",
                    "needs at least one direction",
                ));
            }
            let dirs = directions
                .iter()
                .enumerate()
                .map(|(i, d)| unit(&format!("fibers.directions[{i}]"), d))
                .collect::<Result<Vec<_>>>()?;
            let weights = match &f.weights {
                None => vec![1.0; dirs.len()],
                Some(w) => {
                    if w.len() != dirs.len() {
                        return Err(Error::invalid(
                            "fibers.weights",
                            format!("needs one weight per direction: {} weights for {} directions (set both, or leave weights out for equal weights)", w.len(), dirs.len()),
                        ));
                    }
                    for (i, &x) in w.iter().enumerate() {
                        positive(
                            &format!("fibers.weights[{i}]"),
                            x,
                            "(weights are normalised to sum 1)",
                        )?;
                    }
                    w.clone()
                }
            };
            (dirs, weights)
        }
    };
    if !law.uses_fibers() {
        warnings.push("[fibers] is ignored by model = \"newtonian\"".into());
        return Ok(None);
    }
    Ok(Some(FiberSetup {
        population: FiberPopulation::new(dirs, weights),
        update: f.update.unwrap_or(FiberUpdate::Affine),
        random,
    }))
}

/// A 3×3 matrix given as rows.
fn mat3(path: &str, rows: &[Vec<f64>]) -> Result<DMat3> {
    let bad = || {
        Error::invalid(
            path,
            format!(
                "must be a 3x3 matrix (3 rows of 3 numbers), got rows of lengths {:?}",
                rows.iter().map(Vec::len).collect::<Vec<_>>()
            ),
        )
    };
    if rows.len() != 3 || rows.iter().any(|r| r.len() != 3) {
        return Err(bad());
    }
    // glam is column-major: column j holds (M_0j, M_1j, M_2j).
    Ok(DMat3::from_cols(
        DVec3::new(rows[0][0], rows[1][0], rows[2][0]),
        DVec3::new(rows[0][1], rows[1][1], rows[2][1]),
        DVec3::new(rows[0][2], rows[1][2], rows[2][2]),
    ))
}

fn required<'a, T>(v: &'a Option<T>, path: &str, why: &str) -> Result<&'a T> {
    v.as_ref().ok_or_else(|| Error::MissingKey {
        path: path.into(),
        why: why.into(),
    })
}
