//! Range and consistency checks: raw schema → validated setup. Every message names the key
//! path, the value and what is allowed.

use super::schema::{self, ModelName, SceneFile, UpdateName};
use super::SceneSource;
use crate::error::{Error, Result};
use crate::material::{
    Anisotropic, FiberPopulation, FiberUpdate, Material, Newtonian, StressUpdate, Viscosity,
};
use glam::{DMat3, DVec3};

/// The most increments one element run may take (the run keeps every row in memory).
pub const MAX_ELEMENT_STEPS: i64 = 10_000_000;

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
    pub population: FiberPopulation,
    pub update: FiberUpdate,
}

#[derive(Debug, Clone)]
pub enum SceneSetup {
    Element(ElementSetup),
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
            let e = file.element.as_ref().ok_or_else(|| Error::MissingKey {
                path: "element".into(),
                why: " (a table with at least one [[element.segment]], required by kind = \"element\")".into(),
            })?;
            SceneSetup::Element(element(e)?)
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
                    warnings.push(format!("material.{k} is ignored by model = \"newtonian\" (it uses viscosity)"));
                }
            }
            Viscosity::Newtonian(Newtonian::new(need(m.viscosity, "viscosity", "newtonian")?)?)
        }
    };
    Ok(Material { viscosity, density, bulk_modulus })
}

fn vec3(path: &str, v: &[f64]) -> Result<DVec3> {
    if v.len() != 3 {
        return Err(Error::invalid(path, format!("must be a vector of 3 numbers, got {}", v.len())));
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
                why: " (a [fibers] table with directions, required by model = \"anisotropic\")".into(),
            });
        }
        return Ok(None);
    };
    if f.directions.is_empty() {
        return Err(Error::invalid("fibers.directions", "needs at least one direction"));
    }
    let dirs = f
        .directions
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
                positive(&format!("fibers.weights[{i}]"), x, "(weights are normalised to sum 1)")?;
            }
            w.clone()
        }
    };
    if !law.uses_fibers() {
        warnings.push("[fibers] is ignored by model = \"newtonian\"".into());
        return Ok(None);
    }
    Ok(Some(FiberSetup {
        population: FiberPopulation::new(dirs, weights),
        update: f.update.unwrap_or(FiberUpdate::Affine),
    }))
}

fn element(e: &schema::ElementFile) -> Result<ElementSetup> {
    let update = match e.update.unwrap_or(UpdateName::Explicit) {
        UpdateName::Explicit => {
            if let Some(xi) = e.xi {
                return Err(Error::invalid(
                    "element.xi",
                    format!("xi = {xi} needs update = \"regularized\" (the explicit update has no xi)"),
                ));
            }
            StressUpdate::Explicit
        }
        UpdateName::Regularized => {
            let xi = e.xi.unwrap_or(0.4);
            if !(0.0..=0.5).contains(&xi) {
                return Err(Error::range("element.xi", xi, "0 <= xi <= 0.5 (0.3 to 0.45 damps rate jumps)"));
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
            return Err(Error::range(format!("{p}.steps"), s.steps as f64, "a whole number of increments >= 1"));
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
                let norm = (0..3).map(|j| l.col(j).length_squared()).sum::<f64>().sqrt();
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
        segments.push(Segment { loading, duration, steps: s.steps as u64 });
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
