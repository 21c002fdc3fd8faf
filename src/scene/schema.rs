//! The scene file schema as serde types: what a TOML scene may contain, key by key.
//! Everything here is raw input; [`super::validate`] turns it into a checked setup.
//! All quantities are SI: Pa·s, Pa, kg/m³, s, 1/s.

use serde::{Deserialize, Serialize};

/// What a scene simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneKind {
    /// One material point driven through prescribed kinematics (`fibersph element`).
    Element,
}

/// The top level of a scene file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    pub kind: SceneKind,
    /// One line saying what the scene shows (listed by `fibersph scenes`).
    #[serde(default)]
    pub description: Option<String>,
    pub material: MaterialFile,
    #[serde(default)]
    pub fibers: Option<FibersFile>,
    #[serde(default)]
    pub element: Option<ElementFile>,
}

/// Viscous law names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelName {
    /// Transversely isotropic fiber suspension (seed Eq. 5): needs eta11, eta22, eta12.
    Anisotropic,
    /// Isotropic Newtonian fluid: needs viscosity.
    Newtonian,
}

/// `[material]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialFile {
    pub model: ModelName,
    /// Axial extensional viscosity, Pa·s (anisotropic).
    pub eta11: Option<f64>,
    /// Transverse extensional viscosity, Pa·s (anisotropic).
    pub eta22: Option<f64>,
    /// Axial shear viscosity, Pa·s (anisotropic).
    pub eta12: Option<f64>,
    /// Shear viscosity μ, Pa·s (newtonian).
    pub viscosity: Option<f64>,
    /// Density, kg/m³.
    pub density: f64,
    /// Penalty bulk modulus K, Pa.
    pub bulk_modulus: f64,
}

/// `[fibers]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FibersFile {
    /// Fiber directions (any non-zero length; normalised on load).
    pub directions: Vec<Vec<f64>>,
    /// Volume weights, one per direction, positive; normalised to sum one. Default: equal.
    #[serde(default)]
    pub weights: Option<Vec<f64>>,
    /// `affine` (default) or `frozen`.
    #[serde(default)]
    pub update: Option<crate::material::FiberUpdate>,
}

/// Stress update names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateName {
    /// VUMAT-style ξτ = 0, ξη = 1 (default).
    Explicit,
    /// UMAT-style ξτ = ξη = xi.
    Regularized,
}

/// `[element]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElementFile {
    #[serde(default)]
    pub update: Option<UpdateName>,
    /// Regularisation parameter ξ (with `update = "regularized"`), 0 ≤ ξ ≤ 0.5, default 0.4.
    #[serde(default)]
    pub xi: Option<f64>,
    /// `[[element.segment]]`: the loading history, run in order.
    #[serde(default)]
    pub segment: Vec<SegmentFile>,
}

/// `[[element.segment]]`: one constant loading for `duration` seconds in `steps` increments.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentFile {
    /// Prescribed velocity gradient L_ij = ∂v_i/∂x_j, rows i, 1/s.
    #[serde(default)]
    pub velocity_gradient: Option<Vec<Vec<f64>>>,
    /// Prescribed uniaxial stress state.
    #[serde(default)]
    pub uniaxial_stress: Option<UniaxialFile>,
    /// Segment length, s.
    pub duration: f64,
    /// Number of increments.
    pub steps: i64,
}

/// `uniaxial_stress = { axis = [...], rate = ... }`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UniaxialFile {
    /// Loading axis (normalised on load).
    pub axis: Vec<f64>,
    /// Stretch rate along the axis, 1/s.
    pub rate: f64,
}
