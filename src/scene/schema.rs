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
    /// A particle flow (`fibersph run`).
    Sph,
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
    #[serde(default)]
    pub geometry: Option<GeometryFile>,
    #[serde(default)]
    pub particles: Option<ParticlesFile>,
    #[serde(default)]
    pub sph: Option<SphFile>,
    #[serde(default)]
    pub time: Option<TimeFile>,
    #[serde(default)]
    pub initial: Option<InitialFile>,
    #[serde(default)]
    pub output: Option<OutputFile>,
    /// `[[walls]]`: mold surfaces and tools.
    #[serde(default)]
    pub walls: Vec<WallFile>,
    /// `[reference]`: the exact solution the scene is checked against.
    #[serde(default)]
    pub reference: Option<ReferenceFile>,
    /// `[squeeze]`: the end point of a squeeze between plates.
    #[serde(default)]
    pub squeeze: Option<SqueezeFile>,
    /// `"default"` (particles.dx) or `"seed"`: the spacing that gives the fill
    /// `particles.seed_count` particles, the seed paper's model size.
    #[serde(default)]
    pub resolution: Option<Resolution>,
    /// `[limits]`: what a run tolerates before it warns or fails.
    #[serde(default)]
    pub limits: Option<LimitsFile>,
}

/// `[limits]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsFile {
    /// Largest |volume error| (default 0.05).
    #[serde(default)]
    pub volume_error: Option<f64>,
    /// Largest kinetic energy / viscous work in a mass-scaled run (default 1).
    #[serde(default)]
    pub kinetic_to_viscous: Option<f64>,
    /// Most leaked particles (default 0).
    #[serde(default)]
    pub leaks: Option<i64>,
    /// Largest fraction of particles whose nearest neighbour is closer than dx/2 at the end of
    /// the run, beyond which a run whose closest pair is below 0.1 dx has paired (default 0.15).
    #[serde(default)]
    pub close_pairs: Option<f64>,
    /// `"warn"` (default) or `"error"`: what a run does beyond a limit.
    #[serde(default)]
    pub action: Option<LimitAction>,
}

/// What a run does beyond a limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LimitAction {
    Warn,
    Error,
}

/// Resolution presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Resolution {
    Default,
    Seed,
}

/// `[squeeze]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SqueezeFile {
    /// The run ends when h0/h reaches this value (> 1), h the gap between the plates.
    pub h0_over_h: f64,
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
    /// Penalty bulk modulus K, Pa (particle scenes derive it from their stress scale when it is
    /// absent; element scenes need it).
    #[serde(default)]
    pub bulk_modulus: Option<f64>,
}

/// `[fibers]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FibersFile {
    /// Fiber directions (any non-zero length; normalised on load).
    #[serde(default)]
    pub directions: Option<Vec<Vec<f64>>>,
    /// A generated population instead of `directions`: `planar-uniform` (in the x1–x2 plane,
    /// symmetric about x1).
    #[serde(default)]
    pub distribution: Option<DistributionName>,
    /// Half opening angle θ of `planar-uniform`, degrees, 0 < θ ≤ 90.
    #[serde(default)]
    pub half_angle_deg: Option<f64>,
    /// Fibers per particle of `planar-uniform`.
    #[serde(default)]
    pub count: Option<i64>,
    /// false (default): the midpoint angles −θ + (k + ½)·2θ/count for every particle; true: each
    /// particle draws its own angles uniformly in [−θ, θ] (seeded).
    #[serde(default)]
    pub random: Option<bool>,
    /// Seed of `random` (default 1).
    #[serde(default)]
    pub seed: Option<i64>,
    /// Volume weights, one per direction, positive; normalised to sum one. Default: equal.
    #[serde(default)]
    pub weights: Option<Vec<f64>>,
    /// `affine` (default) or `frozen`.
    #[serde(default)]
    pub update: Option<crate::material::FiberUpdate>,
}

/// Generated fiber distributions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistributionName {
    PlanarUniform,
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

/// `[geometry]` of a particle scene: the region first filled with particles.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryFile {
    /// `box` (default) or `cylinder` (axis along z).
    #[serde(default)]
    pub shape: Option<ShapeName>,
    /// Box lower corner, m.
    #[serde(default)]
    pub min: Option<Vec<f64>>,
    /// Box upper corner, m.
    #[serde(default)]
    pub max: Option<Vec<f64>>,
    /// Cylinder base centre, m.
    #[serde(default)]
    pub center: Option<Vec<f64>>,
    /// Cylinder radius, m.
    #[serde(default)]
    pub radius: Option<f64>,
    /// Cylinder height, m.
    #[serde(default)]
    pub height: Option<f64>,
    /// Periodic along x, y, z (box only). Default: none.
    #[serde(default)]
    pub periodic: Option<Vec<bool>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeName {
    Box,
    Cylinder,
}

/// `[particles]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticlesFile {
    /// Lattice spacing, m.
    pub dx: f64,
    /// Random displacement of each particle, fraction of dx (default 0).
    #[serde(default)]
    pub jitter: Option<f64>,
    /// Seed of the jitter (default 1).
    #[serde(default)]
    pub seed: Option<i64>,
    /// Particles of the seed paper's model of this scene, for `resolution = "seed"`.
    #[serde(default)]
    pub seed_count: Option<i64>,
}

/// `[sph]` numerics.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphFile {
    /// `wendland-c2` (default) or `cubic-spline`.
    #[serde(default)]
    pub kernel: Option<crate::config::KernelName>,
    /// h = h_factor × dx (default 1.3).
    #[serde(default)]
    pub h_factor: Option<f64>,
    /// Verlet skin as a fraction of h (default 0.25).
    #[serde(default)]
    pub skin: Option<f64>,
    /// Neighbour rebuilds between locality reorders (default 20).
    #[serde(default)]
    pub reorder_every: Option<i64>,
    /// δ-SPH coefficient δ (default 0 = off; 0.1 typical).
    #[serde(default)]
    pub density_diffusion: Option<f64>,
    /// Artificial viscosity α (default 0 = off).
    #[serde(default)]
    pub artificial_viscosity: Option<f64>,
    /// Hourglass-control coefficient (default 0.1; 0 = off).
    #[serde(default)]
    pub hourglass: Option<f64>,
    /// Particle-shifting coefficient A of δr = −A h² × rate × Δt ∇C (default 100; 0 = off).
    #[serde(default)]
    pub shifting: Option<f64>,
    /// What sets the shifting rate: "strain" (|D|, default) or "speed" (|v|/h).
    #[serde(default)]
    pub shifting_rate: Option<crate::config::ShiftingRate>,
    /// Volume-consistency shifting coefficient A_v (default 0 = off).
    #[serde(default)]
    pub volume_shifting: Option<f64>,
    /// What a shifted particle's volume does: "keep" (default) or "follow" the shift.
    #[serde(default)]
    pub shift_volume: Option<crate::config::ShiftVolume>,
    /// Body force per unit mass, m/s² (default [0, 0, 0]).
    #[serde(default)]
    pub gravity: Option<Vec<f64>>,
}

/// `[time]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeFile {
    /// End time, s (derived from `squeeze.h0_over_h` in squeeze scenes).
    #[serde(default)]
    pub end: Option<f64>,
    /// `"auto"` (default) or a fixed step in seconds.
    #[serde(default)]
    pub dt: Option<toml::Value>,
    /// Safety factor on the automatic step, 0 < safety ≤ 1 (default 1).
    #[serde(default)]
    pub safety: Option<f64>,
    /// Mass scaling S ≥ 1 (derived from the scene's Reynolds number when absent).
    #[serde(default)]
    pub mass_scaling: Option<f64>,
    /// A step budget: the run refuses to start when it predicts more steps, and stops when it
    /// takes more (default: none).
    #[serde(default)]
    pub max_steps: Option<i64>,
    /// `"explicit"` (default) or `"implicit"` (backward Euler in velocity, a CG solve a step).
    #[serde(default)]
    pub integrator: Option<IntegratorName>,
    /// The implicit step's stress update: `"explicit"` (ξτ = 0, ξη = 1, default) or
    /// `"regularized"` (ξτ = ξη = `xi`, seed Eqs. 7–8).
    #[serde(default)]
    pub update: Option<UpdateName>,
    /// ξ of the regularized update, 0 ≤ ξ ≤ 0.5 (default 0.4, as the element driver's).
    #[serde(default)]
    pub xi: Option<f64>,
    /// The implicit solve's relative residual tolerance (default 1e-8).
    #[serde(default)]
    pub cg_tolerance: Option<f64>,
    /// The implicit solve's iteration budget (default 2000).
    #[serde(default)]
    pub cg_max_iterations: Option<i64>,
    /// The implicit solve's preconditioner: `"jacobi"` (default) or `"two-level"`.
    #[serde(default)]
    pub preconditioner: Option<crate::config::PreconditionerName>,
}

/// Time integrators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorName {
    Explicit,
    Implicit,
}

/// Initial velocity fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialName {
    Rest,
    ShearWave,
    TaylorGreen,
    Uniform,
    Extension,
}

/// `[initial]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialFile {
    /// `rest` (default), `shear-wave` (v1 = U sin(2π z/Lz)), `taylor-green`
    /// (v = U(sin kx cos ky, −cos kx sin ky, 0), k = 2π/Lx), `uniform` or `extension`
    /// (v = ε̇ (x − x_c, −(y − y_c)/2, −(z − z_c)/2) about the centre of the fill).
    #[serde(default)]
    pub velocity: Option<InitialName>,
    /// U, m/s.
    #[serde(default)]
    pub amplitude: Option<f64>,
    /// The velocity of `uniform`, m/s.
    #[serde(default)]
    pub value: Option<Vec<f64>>,
    /// The stretch rate of `extension`, 1/s.
    #[serde(default)]
    pub rate: Option<f64>,
}

/// `[output]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputFile {
    /// Rows of history.csv over the run (default 200).
    #[serde(default)]
    pub history_rows: Option<i64>,
    /// Simulated time between HDF5 snapshots, s (default end/10; 0 writes only the last).
    #[serde(default)]
    pub snapshot_interval: Option<f64>,
}

/// Wall shape names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WallShapeName {
    /// A plane with the solid behind it: `normal` points into the fluid.
    HalfSpace,
    /// A box with `half_extents`.
    Cuboid,
    /// A cylinder along the local z axis with `radius` and `half_height`.
    Cylinder,
    /// A closed triangle mesh from an STL `file`.
    Mesh,
    /// A center-gated disk mold (fluid inside): cavity `radius` and `gap` on the plane z = 0 of
    /// the wall's frame, reservoir `gate_radius` and `reservoir_height` above its centre.
    DiskCavity,
}

/// Which side of a closed wall holds the fluid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FluidSide {
    /// The shape is a tool; the fluid surrounds it (default).
    Outside,
    /// The shape is a container; the fluid fills it.
    Inside,
}

/// `[[walls]]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallFile {
    /// A name for reports (default `wall{k}`).
    #[serde(default)]
    pub name: Option<String>,
    pub shape: WallShapeName,
    /// Position of the shape's origin (half-space: a point of the plane; cuboid, cylinder: the
    /// centre), m. Default [0, 0, 0].
    #[serde(default)]
    pub position: Option<Vec<f64>>,
    /// Rotation as an axis-angle vector, rad. Default [0, 0, 0].
    #[serde(default)]
    pub rotation: Option<Vec<f64>>,
    /// Half-space normal, pointing into the fluid.
    #[serde(default)]
    pub normal: Option<Vec<f64>>,
    /// Cuboid half extents, m.
    #[serde(default)]
    pub half_extents: Option<Vec<f64>>,
    /// Cylinder radius, m.
    #[serde(default)]
    pub radius: Option<f64>,
    /// Cylinder half height, m.
    #[serde(default)]
    pub half_height: Option<f64>,
    /// Mesh STL file (ascii or binary), relative to the scene file.
    #[serde(default)]
    pub file: Option<String>,
    /// Disk-cavity thickness b, m.
    #[serde(default)]
    pub gap: Option<f64>,
    /// Disk-cavity reservoir (gate) radius, m.
    #[serde(default)]
    pub gate_radius: Option<f64>,
    /// Disk-cavity reservoir height above the cavity, m.
    #[serde(default)]
    pub reservoir_height: Option<f64>,
    /// Disk-cavity: radius of the rounded edge between the reservoir wall and the lid, m
    /// (default 0, sharp).
    #[serde(default)]
    pub gate_fillet: Option<f64>,
    /// `outside` (default) or `inside` for closed shapes.
    #[serde(default)]
    pub fluid: Option<FluidSide>,
    /// `stick`, `slip` or `coulomb`.
    pub contact: crate::walls::ContactLaw,
    /// Coulomb friction coefficient (with `contact = "coulomb"`), ≥ 0.
    #[serde(default)]
    pub friction: Option<f64>,
    /// Constant velocity, m/s.
    #[serde(default)]
    pub velocity: Option<Vec<f64>>,
    /// Displacement table: rows [t, dx, dy, dz] (s, m), times increasing.
    #[serde(default)]
    pub motion: Option<Vec<Vec<f64>>>,
    /// Force control: `{ axis = [..], target = N, max_speed = m/s }`.
    #[serde(default)]
    pub force: Option<ForceFile>,
    /// A mirror plane of the part (default false): a static slip half-space. The scene models
    /// the part on the fluid side only; squeeze references count the mirrored part.
    #[serde(default)]
    pub symmetry: Option<bool>,
}

/// Exact solutions a scene can be checked against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceName {
    /// Start-up of plane Couette flow: fill between y = min and y = max, the wall at max moving
    /// along x.
    Couette,
    /// Body-force driven flow between plates at y = min and y = max (gravity along x).
    Poiseuille,
    /// A column at rest under gravity along −y on a wall at y = min.
    Hydrostatic,
    /// Lubricated (slip) squeeze flow of a disk between plates closing along z: D1/D2 against
    /// the exact homogeneous solution, press force 3μ(|ḣ|/h)πR² for a Newtonian fluid.
    Squeeze,
    /// Squeeze flow between stick plates: Stefan's force 3πμR⁴|ḣ|/(2h³).
    Stefan,
    /// Center-gated disk fill: fill fraction, flow-front radii along x1 and x2, eccentricity,
    /// against the volume-conservation radius √(R0² + V_in/(πb)).
    DiskFill,
}

/// `[reference]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceFile {
    pub kind: ReferenceName,
}

/// `force = { axis, target, max_speed }` of a force-controlled wall.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceFile {
    /// Direction of motion (normalised).
    pub axis: Vec<f64>,
    /// The resisting force to hold, N (> 0).
    pub target: f64,
    /// Speed limit, m/s (> 0); the wall starts at this speed.
    pub max_speed: f64,
}
