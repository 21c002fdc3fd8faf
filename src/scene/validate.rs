//! Range and consistency checks: raw schema → validated setup. Every message names the key
//! path, the value and what is allowed.

use super::schema::{self, ModelName, SceneFile, UpdateName};
use super::SceneSource;
use crate::error::{Error, Result};
use crate::material::{
    Anisotropic, FiberPopulation, FiberUpdate, Material, Newtonian, StressUpdate, Viscosity,
};
use crate::sph::domain::Domain;
use crate::sph::kernel::KernelName;
use crate::sph::solver::{ShiftingRate, SolverConfig};
use glam::{DMat3, DVec3};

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

/// Default hourglass-control coefficient (see `crate::sph::solver`).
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
    let material = material(&file.material, &mut warnings)?;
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
            SceneSetup::Sph(Box::new(sph(&file, fiber_update, &base)?))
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
    let bulk_modulus = positive("material.bulk_modulus", m.bulk_modulus, "Pa")?;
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

fn element(e: &schema::ElementFile) -> Result<ElementSetup> {
    let update = match e.update.unwrap_or(UpdateName::Explicit) {
        UpdateName::Explicit => {
            if let Some(xi) = e.xi {
                return Err(Error::invalid(
                    "element.xi",
                    format!(
                        "xi = {xi} needs update = \"regularized\" (the explicit update has no xi)"
                    ),
                ));
            }
            StressUpdate::Explicit
        }
        UpdateName::Regularized => {
            let xi = e.xi.unwrap_or(0.4);
            if !(0.0..=0.5).contains(&xi) {
                return Err(Error::range(
                    "element.xi",
                    xi,
                    "0 <= xi <= 0.5 (0.3 to 0.45 damps rate jumps)",
                ));
            }
            StressUpdate::Regularized { xi }
        }
    };
    if e.segment.is_empty() {
        return Err(Error::MissingKey {
            path: "element.segment".into(),
            why: " (at least one [[element.segment]])".into(),
        });
    }
    let mut total: i64 = 0;
    let mut segments = Vec::with_capacity(e.segment.len());
    for (i, s) in e.segment.iter().enumerate() {
        let p = format!("element.segment[{i}]");
        let duration = positive(&format!("{p}.duration"), s.duration, "s")?;
        if s.steps <= 0 {
            return Err(Error::range(
                format!("{p}.steps"),
                s.steps as f64,
                "a whole number of increments >= 1",
            ));
        }
        total = total.saturating_add(s.steps);
        if total > MAX_ELEMENT_STEPS {
            return Err(Error::range(
                format!("{p}.steps"),
                s.steps as f64,
                format!("at most {MAX_ELEMENT_STEPS} increments over all segments"),
            ));
        }
        let dt = duration / s.steps as f64;
        let loading = match (&s.velocity_gradient, &s.uniaxial_stress) {
            (Some(l), None) => {
                let path = format!("{p}.velocity_gradient");
                let l = mat3(&path, l)?;
                let norm = (0..3)
                    .map(|j| l.col(j).length_squared())
                    .sum::<f64>()
                    .sqrt();
                if norm * dt > MAX_INCREMENT {
                    return Err(Error::invalid(
                        path,
                        format!(
                            "the strain of one increment |L| * duration/steps = {} exceeds {MAX_INCREMENT}; use more steps",
                            norm * dt
                        ),
                    ));
                }
                Loading::VelocityGradient(l)
            }
            (None, Some(u)) => {
                let axis = unit(&format!("{p}.uniaxial_stress.axis"), &u.axis)?;
                let path = format!("{p}.uniaxial_stress.rate");
                if u.rate == 0.0 {
                    return Err(Error::range(path, u.rate, "a non-zero stretch rate (1/s)"));
                }
                if u.rate.abs() * dt > MAX_INCREMENT {
                    return Err(Error::invalid(
                        path,
                        format!(
                            "the strain of one increment |rate| * duration/steps = {} exceeds {MAX_INCREMENT}; use more steps",
                            u.rate.abs() * dt
                        ),
                    ));
                }
                Loading::UniaxialStress { axis, rate: u.rate }
            }
            _ => {
                return Err(Error::invalid(
                    p,
                    "needs exactly one of velocity_gradient or uniaxial_stress",
                ))
            }
        };
        segments.push(Segment {
            loading,
            duration,
            steps: s.steps as u64,
        });
    }
    Ok(ElementSetup { update, segments })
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

fn walls(files: &[schema::WallFile], base: &std::path::Path) -> Result<Vec<crate::walls::Wall>> {
    use crate::walls::{self as w, Motion, Wall};
    let mut out = Vec::with_capacity(files.len());
    for (k, f) in files.iter().enumerate() {
        let p = format!("walls[{k}]");
        let name = f.name.clone().unwrap_or_else(|| format!("wall{k}"));
        let position = match &f.position {
            Some(v) => vec3(&format!("{p}.position"), v)?,
            None => DVec3::ZERO,
        };
        let rotation = match &f.rotation {
            Some(v) => {
                let a = vec3(&format!("{p}.rotation"), v)?;
                if a.length() > 0.0 {
                    glam::DQuat::from_scaled_axis(a)
                } else {
                    glam::DQuat::IDENTITY
                }
            }
            None => glam::DQuat::IDENTITY,
        };
        let only = |key: &str, present: bool, shape: &str| -> Result<()> {
            if present {
                Err(Error::invalid(
                    format!("{p}.{key}"),
                    format!("is not used by shape = \"{shape}\""),
                ))
            } else {
                Ok(())
            }
        };
        use schema::WallShapeName as S;
        let shape_name = match f.shape {
            S::HalfSpace => "half-space",
            S::Cuboid => "cuboid",
            S::Cylinder => "cylinder",
            S::Mesh => "mesh",
            S::DiskCavity => "disk-cavity",
        };
        only(
            "normal",
            f.normal.is_some() && f.shape != S::HalfSpace,
            shape_name,
        )?;
        only(
            "half_extents",
            f.half_extents.is_some() && f.shape != S::Cuboid,
            shape_name,
        )?;
        only(
            "radius",
            f.radius.is_some() && !matches!(f.shape, S::Cylinder | S::DiskCavity),
            shape_name,
        )?;
        only(
            "gap",
            f.gap.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "gate_radius",
            f.gate_radius.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "reservoir_height",
            f.reservoir_height.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "gate_fillet",
            f.gate_fillet.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "half_height",
            f.half_height.is_some() && f.shape != S::Cylinder,
            shape_name,
        )?;
        only("file", f.file.is_some() && f.shape != S::Mesh, shape_name)?;
        only(
            "fluid",
            f.fluid.is_some() && f.shape == S::HalfSpace,
            shape_name,
        )?;
        let geometry = match f.shape {
            S::HalfSpace => {
                let n = unit(
                    &format!("{p}.normal"),
                    required(
                        &f.normal,
                        &format!("{p}.normal"),
                        " (required by shape = \"half-space\")",
                    )?,
                )?;
                w::plane(n)
            }
            S::Cuboid => {
                let he = vec3(
                    &format!("{p}.half_extents"),
                    required(
                        &f.half_extents,
                        &format!("{p}.half_extents"),
                        " (m, required by shape = \"cuboid\")",
                    )?,
                )?;
                if he.min_element() <= 0.0 {
                    return Err(Error::Range {
                        path: format!("{p}.half_extents"),
                        value: format!("{:?}", he.to_array()),
                        allowed: "> 0 m on every axis".into(),
                    });
                }
                w::cuboid(he)
            }
            S::Cylinder => {
                let r = positive(
                    &format!("{p}.radius"),
                    *required(&f.radius, &format!("{p}.radius"), " (m)")?,
                    "m",
                )?;
                let hh = positive(
                    &format!("{p}.half_height"),
                    *required(&f.half_height, &format!("{p}.half_height"), " (m)")?,
                    "m",
                )?;
                w::cylinder(r, hh)
            }
            S::DiskCavity => {
                let num = |v: &Option<f64>, key: &str| -> Result<f64> {
                    let x = *required(
                        v,
                        &format!("{p}.{key}"),
                        " (m, required by shape = \"disk-cavity\")",
                    )?;
                    positive(&format!("{p}.{key}"), x, "m")
                };
                let radius = num(&f.radius, "radius")?;
                let gap = num(&f.gap, "gap")?;
                let gate = num(&f.gate_radius, "gate_radius")?;
                let reservoir = num(&f.reservoir_height, "reservoir_height")?;
                if gate >= radius {
                    return Err(Error::range(
                        format!("{p}.gate_radius"),
                        gate,
                        format!("< radius = {radius} m"),
                    ));
                }
                let fillet = f.gate_fillet.unwrap_or(0.0);
                let most = (radius - gate).min(reservoir);
                if !(0.0..most).contains(&fillet) {
                    return Err(Error::range(
                        format!("{p}.gate_fillet"),
                        fillet,
                        format!("0 <= gate_fillet < min(radius - gate_radius, reservoir_height) = {most} m"),
                    ));
                }
                w::disk_cavity(radius, gap, gate, reservoir, fillet)
            }
            S::Mesh => {
                let file = required(
                    &f.file,
                    &format!("{p}.file"),
                    " (an STL file, required by shape = \"mesh\")",
                )?;
                w::mesh_from_stl(&base.join(file), &format!("{p}.file"), file)?
            }
        };
        let given = [f.velocity.is_some(), f.motion.is_some(), f.force.is_some()]
            .iter()
            .filter(|x| **x)
            .count();
        if given > 1 {
            return Err(Error::invalid(
                p,
                "give at most one of velocity, motion and force",
            ));
        }
        let motion = match (&f.velocity, &f.motion) {
            (Some(_), Some(_)) => unreachable!("checked above"),
            (None, None) if f.force.is_some() => {
                let fc = f.force.as_ref().expect("checked");
                let axis = unit(&format!("{p}.force.axis"), &fc.axis)?;
                let target = positive(&format!("{p}.force.target"), fc.target, "N")?;
                let max_speed = positive(&format!("{p}.force.max_speed"), fc.max_speed, "m/s")?;
                Motion::Force {
                    axis,
                    target,
                    max_speed,
                }
            }
            (Some(v), None) => Motion::Velocity(vec3(&format!("{p}.velocity"), v)?),
            (None, Some(rows)) => {
                let mut table = Vec::with_capacity(rows.len());
                for (r, row) in rows.iter().enumerate() {
                    if row.len() != 4 {
                        return Err(Error::invalid(
                            format!("{p}.motion[{r}]"),
                            format!("must be [t, dx, dy, dz] (s, m), got {} numbers", row.len()),
                        ));
                    }
                    if r > 0 && row[0] <= table.last().map_or(f64::MIN, |x: &(f64, DVec3)| x.0) {
                        return Err(Error::range(
                            format!("{p}.motion[{r}]"),
                            row[0],
                            "times increasing from row to row",
                        ));
                    }
                    table.push((row[0], DVec3::new(row[1], row[2], row[3])));
                }
                if table.len() < 2 {
                    return Err(Error::invalid(
                        format!("{p}.motion"),
                        "needs at least two rows",
                    ));
                }
                Motion::Table(table)
            }
            (None, None) => Motion::Static,
        };
        let friction = match (f.contact, f.friction) {
            (crate::walls::ContactLaw::Coulomb, Some(mu)) => {
                if !(0.0..=100.0).contains(&mu) {
                    return Err(Error::range(
                        format!("{p}.friction"),
                        mu,
                        "0 <= friction <= 100",
                    ));
                }
                mu
            }
            (crate::walls::ContactLaw::Coulomb, None) => {
                return Err(Error::MissingKey {
                    path: format!("{p}.friction"),
                    why: " (required by contact = \"coulomb\")".into(),
                })
            }
            (_, Some(_)) => {
                return Err(Error::invalid(
                    format!("{p}.friction"),
                    "needs contact = \"coulomb\"",
                ))
            }
            (_, None) => 0.0,
        };
        let symmetry = f.symmetry.unwrap_or(false);
        if symmetry {
            let why = if f.shape != S::HalfSpace {
                Some("needs shape = \"half-space\"")
            } else if f.contact != crate::walls::ContactLaw::Slip {
                Some("needs contact = \"slip\"")
            } else if !matches!(motion, Motion::Static) {
                Some("needs a static wall (no velocity, motion or force)")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(Error::invalid(
                    format!("{p}.symmetry"),
                    format!("a symmetry plane is a static slip half-space: {why}"),
                ));
            }
        }
        let mut force_state = w::ForceState::default();
        if let Motion::Force { max_speed, .. } = motion {
            force_state.speed = max_speed;
        }
        out.push(Wall {
            friction,
            force_state,
            name,
            geometry,
            fluid_inside: f.fluid == Some(schema::FluidSide::Inside) || f.shape == S::DiskCavity,
            position,
            rotation,
            motion,
            contact: f.contact,
            symmetry,
        });
    }
    Ok(out)
}

fn sph(file: &SceneFile, fiber_update: FiberUpdate, base: &std::path::Path) -> Result<SphSetup> {
    let need = " (required by kind = \"sph\")";
    let g = required(&file.geometry, "geometry", need)?;
    let pf = required(&file.particles, "particles", need)?;
    let tf = required(&file.time, "time", need)?;
    let mut dx = positive("particles.dx", pf.dx, "m")?;
    if file.resolution == Some(schema::Resolution::Seed) {
        let count = *required(
            &pf.seed_count,
            "particles.seed_count",
            " (the seed model's particle count, required by resolution = \"seed\")",
        )?;
        if count < 1 {
            return Err(Error::range(
                "particles.seed_count",
                count as f64,
                "a whole number >= 1",
            ));
        }
        // The fill volume from the raw geometry (validated below).
        let volume = match (g.shape, &g.min, &g.max, g.radius, g.height) {
            (Some(schema::ShapeName::Cylinder), _, _, Some(r), Some(h)) => {
                std::f64::consts::PI * r * r * h
            }
            (_, Some(a), Some(b), _, _) if a.len() == 3 && b.len() == 3 => {
                (0..3).map(|k| b[k] - a[k]).product()
            }
            _ => 0.0,
        };
        if volume > 0.0 {
            dx = (volume / count as f64).cbrt();
        }
    }
    let jitter = pf.jitter.unwrap_or(0.0);
    if !(0.0..0.5).contains(&jitter) {
        return Err(Error::range(
            "particles.jitter",
            jitter,
            "0 <= jitter < 0.5 (a fraction of dx)",
        ));
    }
    let seed = pf.seed.unwrap_or(1);
    if seed < 0 {
        return Err(Error::range(
            "particles.seed",
            seed as f64,
            "a whole number >= 0",
        ));
    }
    let periodic = match &g.periodic {
        None => [false; 3],
        Some(p) if p.len() == 3 => [p[0], p[1], p[2]],
        Some(p) => {
            return Err(Error::invalid(
                "geometry.periodic",
                format!("must list 3 booleans (x, y, z), got {}", p.len()),
            ))
        }
    };
    let shape = g.shape.unwrap_or(schema::ShapeName::Box);
    let fill = match shape {
        schema::ShapeName::Box => {
            for k in ["center", "radius", "height"] {
                let present = match k {
                    "center" => g.center.is_some(),
                    "radius" => g.radius.is_some(),
                    _ => g.height.is_some(),
                };
                if present {
                    return Err(Error::invalid(
                        format!("geometry.{k}"),
                        "is only for shape = \"cylinder\"",
                    ));
                }
            }
            let min = vec3(
                "geometry.min",
                required(&g.min, "geometry.min", " (m, required by shape = \"box\")")?,
            )?;
            let max = vec3(
                "geometry.max",
                required(&g.max, "geometry.max", " (m, required by shape = \"box\")")?,
            )?;
            for a in 0..3 {
                if max[a] <= min[a] {
                    return Err(Error::Range {
                        path: "geometry.max".into(),
                        value: format!("{:?}", max.to_array()),
                        allowed: format!(
                            "greater than geometry.min = {:?} along every axis",
                            min.to_array()
                        ),
                    });
                }
            }
            Fill::Box { min, max }
        }
        schema::ShapeName::Cylinder => {
            if periodic.iter().any(|&p| p) {
                return Err(Error::invalid(
                    "geometry.periodic",
                    "periodic axes need shape = \"box\"",
                ));
            }
            let center = vec3(
                "geometry.center",
                required(
                    &g.center,
                    "geometry.center",
                    " (m, required by shape = \"cylinder\")",
                )?,
            )?;
            let radius = positive(
                "geometry.radius",
                *required(&g.radius, "geometry.radius", " (m)")?,
                "m",
            )?;
            let height = positive(
                "geometry.height",
                *required(&g.height, "geometry.height", " (m)")?,
                "m",
            )?;
            Fill::Cylinder {
                center,
                radius,
                height,
            }
        }
    };
    let (dmin, dmax) = fill.bounds();
    let domain = Domain {
        min: dmin,
        max: dmax,
        periodic,
    };

    let sf = file.sph.clone().unwrap_or_default();
    let kernel = sf.kernel.unwrap_or(KernelName::WendlandC2);
    let h_factor = sf.h_factor.unwrap_or(1.3);
    if !(0.8..=3.0).contains(&h_factor) {
        return Err(Error::range(
            "sph.h_factor",
            h_factor,
            "0.8 <= h_factor <= 3 (h = h_factor * dx)",
        ));
    }
    let h = h_factor * dx;
    let skin_f = sf.skin.unwrap_or(0.25);
    if !(0.0..=2.0).contains(&skin_f) || skin_f == 0.0 {
        return Err(Error::range(
            "sph.skin",
            skin_f,
            "0 < skin <= 2 (a fraction of h)",
        ));
    }
    let skin = skin_f * h;
    let reorder_every = sf.reorder_every.unwrap_or(20);
    if reorder_every < 1 {
        return Err(Error::range(
            "sph.reorder_every",
            reorder_every as f64,
            "a whole number >= 1",
        ));
    }
    let delta = sf.density_diffusion.unwrap_or(0.0);
    if !(0.0..=1.0).contains(&delta) {
        return Err(Error::range(
            "sph.density_diffusion",
            delta,
            "0 <= delta <= 1 (0.1 typical, 0 = off)",
        ));
    }
    let alpha = sf.artificial_viscosity.unwrap_or(0.0);
    if !(0.0..=10.0).contains(&alpha) {
        return Err(Error::range(
            "sph.artificial_viscosity",
            alpha,
            "0 <= alpha <= 10 (0 = off)",
        ));
    }
    let hourglass = sf.hourglass.unwrap_or(DEFAULT_HOURGLASS);
    if !(0.0..=1.0).contains(&hourglass) {
        return Err(Error::range(
            "sph.hourglass",
            hourglass,
            "0 <= hourglass <= 1 (0.1 default, 0 = off)",
        ));
    }
    let shifting = sf.shifting.unwrap_or(DEFAULT_SHIFTING);
    if !(0.0..=1000.0).contains(&shifting) {
        return Err(Error::range(
            "sph.shifting",
            shifting,
            "0 <= shifting <= 1000 (100 default, 0 = off)",
        ));
    }
    let gravity = match &sf.gravity {
        Some(gv) => vec3("sph.gravity", gv)?,
        None => DVec3::ZERO,
    };
    // Periodic lengths: a whole number of lattice spacings, and at least twice the list radius
    // so that the minimum image is unique.
    let size = dmax - dmin;
    for a in 0..3 {
        if periodic[a] {
            let n = size[a] / dx;
            if (n - n.round()).abs() > 1e-6 * n.max(1.0) {
                return Err(Error::invalid(
                    "geometry",
                    format!("the periodic length along {} = {} m is not a whole number of particles.dx = {} m", ["x", "y", "z"][a], size[a], dx),
                ));
            }
            let need = 2.0 * (2.0 * h + skin);
            if size[a] < need {
                return Err(Error::invalid(
                    "geometry",
                    format!(
                        "the periodic length along {} = {} m is below 2 x (kernel support + skin) = {} m; enlarge the box or reduce dx",
                        ["x", "y", "z"][a], size[a], need
                    ),
                ));
            }
        }
    }
    let cells = (0..3).map(|a| (size[a] / dx).max(1.0)).product::<f64>();
    if cells > 5.0e7 {
        return Err(Error::range(
            "particles.dx",
            dx,
            format!("a spacing giving at most 5e7 particles (this one gives about {cells:.3e})"),
        ));
    }
    // Verlet lists dominate memory: about (4π/3)((2h + skin)/dx)³ entries of 4 bytes each.
    let list = 4.0 / 3.0 * std::f64::consts::PI * ((2.0 * h + skin) / dx).powi(3);
    let bytes = cells * (1000.0 + 4.0 * list);
    if bytes > MAX_MEMORY_BYTES {
        return Err(Error::invalid(
            "sph",
            format!(
                "this resolution needs about {:.1} GB ({cells:.3e} particles with {list:.0} list entries each); at most {:.0} GB allowed: raise particles.dx or lower sph.h_factor or sph.skin",
                bytes / 1e9,
                MAX_MEMORY_BYTES / 1e9
            ),
        ));
    }

    // A squeeze ends at a gap ratio: the closing speed of the moving plate gives the time.
    let end = match (&file.squeeze, tf.end) {
        (Some(_), Some(_)) => {
            return Err(Error::invalid(
                "time.end",
                "is derived from squeeze.h0_over_h in a squeeze scene; set one of them",
            ))
        }
        (None, None) => {
            return Err(Error::MissingKey {
                path: "time.end".into(),
                why: " (s)".into(),
            })
        }
        (None, Some(e)) => positive("time.end", e, "s")?,
        (Some(sq), None) => {
            let r = sq.h0_over_h;
            if !(r > 1.0 && r <= 20.0) {
                return Err(Error::range("squeeze.h0_over_h", r, "1 < h0_over_h <= 20"));
            }
            let h0 = match fill {
                Fill::Cylinder { height, .. } => height,
                Fill::Box { min, max } => max.z - min.z,
            };
            let speed = file
                .walls
                .iter()
                .filter_map(|w| w.velocity.as_ref())
                .map(|v| v.get(2).copied().unwrap_or(0.0).abs())
                .fold(0.0, f64::max);
            if speed <= 0.0 {
                return Err(Error::invalid(
                    "squeeze",
                    "needs a wall with a constant velocity along z (the moving plate)",
                ));
            }
            h0 * (1.0 - 1.0 / r) / speed
        }
    };
    let fixed_dt = match &tf.dt {
        None => None,
        Some(toml::Value::String(s)) if s == "auto" => None,
        Some(toml::Value::Float(v)) => Some(positive("time.dt", *v, "s, or \"auto\"")?),
        Some(toml::Value::Integer(v)) => Some(positive("time.dt", *v as f64, "s, or \"auto\"")?),
        Some(other) => {
            return Err(Error::invalid(
                "time.dt",
                format!("must be \"auto\" or a step in seconds, got {other}"),
            ))
        }
    };
    let safety = tf.safety.unwrap_or(1.0);
    if !(safety > 0.0 && safety <= 1.0) {
        return Err(Error::range("time.safety", safety, "0 < safety <= 1"));
    }
    let mass_scaling = tf.mass_scaling.unwrap_or(1.0);
    if !(1.0..=1e12).contains(&mass_scaling) {
        return Err(Error::range(
            "time.mass_scaling",
            mass_scaling,
            "1 <= mass_scaling <= 1e12",
        ));
    }
    let max_steps = match tf.max_steps {
        None => None,
        Some(n) if n >= 1 => Some(n as u64),
        Some(n) => return Err(Error::range("time.max_steps", n as f64, "an integer >= 1")),
    };

    let initial = match &file.initial {
        None => Initial::Rest,
        Some(i) => {
            let kind = i.velocity.unwrap_or(schema::InitialName::Rest);
            let amp = |name: &str| -> Result<f64> {
                let a = *required(
                    &i.amplitude,
                    "initial.amplitude",
                    &format!(" (m/s, required by velocity = \"{name}\")"),
                )?;
                Ok(a)
            };
            match kind {
                schema::InitialName::Rest => Initial::Rest,
                schema::InitialName::ShearWave => {
                    if !periodic[2] {
                        return Err(Error::invalid(
                            "initial.velocity",
                            "\"shear-wave\" needs a box periodic along z",
                        ));
                    }
                    Initial::ShearWave {
                        amplitude: amp("shear-wave")?,
                    }
                }
                schema::InitialName::TaylorGreen => {
                    if !(periodic[0] && periodic[1]) || (size.x - size.y).abs() > 1e-9 * size.x {
                        return Err(Error::invalid(
                            "initial.velocity",
                            "\"taylor-green\" needs a box periodic along x and y with equal x and y lengths",
                        ));
                    }
                    Initial::TaylorGreen {
                        amplitude: amp("taylor-green")?,
                    }
                }
                schema::InitialName::Uniform => {
                    let v = vec3(
                        "initial.value",
                        required(
                            &i.value,
                            "initial.value",
                            " (m/s, required by velocity = \"uniform\")",
                        )?,
                    )?;
                    Initial::Uniform(v)
                }
                schema::InitialName::Extension => {
                    if periodic.iter().any(|p| *p) {
                        return Err(Error::invalid(
                            "initial.velocity",
                            "\"extension\" needs a fill that is periodic along no axis",
                        ));
                    }
                    let rate = *required(
                        &i.rate,
                        "initial.rate",
                        " (1/s, required by velocity = \"extension\")",
                    )?;
                    if !(rate.is_finite() && rate != 0.0 && rate.abs() <= 1e6) {
                        return Err(Error::range(
                            "initial.rate",
                            rate,
                            "a stretch rate with 0 < |rate| <= 1e6 1/s",
                        ));
                    }
                    Initial::Extension { rate }
                }
            }
        }
    };
    let history_rows = file
        .output
        .as_ref()
        .and_then(|o| o.history_rows)
        .unwrap_or(200);
    if !(1..=1_000_000).contains(&history_rows) {
        return Err(Error::range(
            "output.history_rows",
            history_rows as f64,
            "1 <= history_rows <= 1e6",
        ));
    }
    let lf = file.limits.clone();
    let limits = Limits {
        volume_error: lf.as_ref().and_then(|l| l.volume_error).unwrap_or(0.05),
        kinetic_to_viscous: lf
            .as_ref()
            .and_then(|l| l.kinetic_to_viscous)
            .unwrap_or(1.0),
        leaks: lf.as_ref().and_then(|l| l.leaks).unwrap_or(0),
        close_pairs: lf.as_ref().and_then(|l| l.close_pairs).unwrap_or(0.15),
        error: lf.as_ref().and_then(|l| l.action) == Some(schema::LimitAction::Error),
    };
    for (key, v) in [
        ("limits.volume_error", limits.volume_error),
        ("limits.kinetic_to_viscous", limits.kinetic_to_viscous),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(Error::range(key, v, "a number > 0"));
        }
    }
    if !(limits.close_pairs > 0.0 && limits.close_pairs <= 1.0) {
        return Err(Error::range(
            "limits.close_pairs",
            limits.close_pairs,
            "0 < close_pairs <= 1 (a fraction of the particles)",
        ));
    }
    if limits.leaks < 0 {
        return Err(Error::range(
            "limits.leaks",
            limits.leaks as f64,
            "a whole number >= 0",
        ));
    }
    let snapshot_interval = file
        .output
        .as_ref()
        .and_then(|o| o.snapshot_interval)
        .unwrap_or(end / 10.0);
    if !(snapshot_interval >= 0.0 && snapshot_interval.is_finite()) {
        return Err(Error::range(
            "output.snapshot_interval",
            snapshot_interval,
            "a finite time >= 0 s (0 writes only the last snapshot)",
        ));
    }
    let walls = walls(&file.walls, base)?;
    // No particle may start inside a wall.
    let fill_points = crate::sph::setup::fill_lattice(&fill, &domain, dx, &walls);
    for (k, wall) in walls.iter().enumerate() {
        let inside = fill_points
            .iter()
            .filter(|x| wall.probe(**x, 0.0).distance <= 0.0)
            .count();
        if inside > 0 {
            return Err(Error::invalid(
                format!("walls[{k}]"),
                format!(
                    "`{}` overlaps the initial fill: {inside} particles start inside it",
                    wall.name
                ),
            ));
        }
    }
    let reference = file.reference.as_ref().map(|r| r.kind);
    use schema::ReferenceName as R;
    let problem = match reference {
        Some(R::Squeeze | R::Stefan) => (!matches!(fill, Fill::Cylinder { .. })
            || file.squeeze.is_none())
        .then_some("the squeeze references need shape = \"cylinder\" and a [squeeze] table"),
        Some(R::DiskFill) => (!file
            .walls
            .iter()
            .any(|w| w.shape == schema::WallShapeName::DiskCavity))
        .then_some("\"disk-fill\" needs a wall with shape = \"disk-cavity\""),
        Some(R::Couette | R::Poiseuille | R::Hydrostatic) => (!matches!(fill, Fill::Box { .. }))
            .then_some("the channel references need shape = \"box\""),
        None => None,
    };
    if let Some(message) = problem {
        return Err(Error::invalid("reference.kind", message));
    }
    Ok(SphSetup {
        reference,
        walls,
        fill,
        domain,
        dx,
        jitter,
        seed: seed as u64,
        solver: SolverConfig {
            kernel,
            dx,
            h,
            skin,
            reorder_every: reorder_every.min(u32::MAX as i64) as u32,
            density_diffusion: delta,
            artificial_viscosity: alpha,
            hourglass,
            shifting,
            shifting_rate: sf.shifting_rate.unwrap_or(ShiftingRate::Strain),
            gravity,
            mass_scaling,
            safety,
            fixed_dt,
            fiber_update,
        },
        end,
        initial,
        history_rows: history_rows as usize,
        limits,
        snapshot_interval,
        max_steps,
    })
}
