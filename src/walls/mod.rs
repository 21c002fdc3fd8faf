//! Rigid mold walls and tools: parry3d shapes placed by a pose, static or moving. This is the
//! only module where parry types appear.
//!
//! The boundary method is mirror ghost particles (Libersky et al. 1993; Takeda et al. 1994;
//! the pressure extension of Adami, Hu & Adams 2012, Eq. 27). Every fluid particle within
//! 2h + skin of a wall has a ghost reflected across the wall's tangent plane at its closest
//! point. For a stick wall the ghost has v_g = 2v_w − v_i and τ_g = −Rτ_iR; for a slip wall it
//! has v_g = v_i − 2((v_i − v_w)·n)n and τ_g = Rτ_iR, with R = I − 2nn. In both cases
//! P_g = P_i + ρ_i(g − a_w)·(x_g − x_i). The extension is exact for linear velocity fields at
//! plane walls, so Couette flow is reproduced exactly. The wall's reaction is minus the sum of
//! the pair forces between the fluid and its ghosts. At sharp edges the closest-point mirror
//! crowds ghosts (convex) or leaves gaps (concave): [`creases`] corrects both.

use crate::error::{Error, Result};
use glam::{DQuat, DVec3};
use parry3d_f64::math::Pose;
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::{Cuboid, Cylinder, HalfSpace, TriMesh, TriMeshFlags};

pub mod creases;
pub use creases::{Creases, PreimageScratch, NO_PLANE, SQUARE};

/// Contact law of a wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactLaw {
    /// Free slip: no tangential traction.
    Slip,
    /// No slip: the fluid sticks to the wall.
    Stick,
    /// Coulomb friction with coefficient `friction` (see [`Wall::relax_stick_fraction`]).
    Coulomb,
}

/// The shape of a wall in its own frame.
#[derive(Debug, Clone)]
pub enum Geometry {
    HalfSpace(HalfSpace),
    Cuboid(Cuboid),
    /// Axis along the local z axis (parry's y axis, rotated).
    Cylinder(Cylinder),
    Mesh(Box<TriMesh>),
    /// A solid of revolution about the local z axis: a closed polygon in (r, z) with r ≥ 0, its
    /// edges on the axis excluded from the surface. The disk-cavity builder makes one.
    Revolved {
        profile: Vec<[f64; 2]>,
        /// A rounded convex edge of the solid: the arc's centre (r, z) and radius, m.
        fillet: Option<([f64; 2], f64)>,
    },
}

/// The profile of a center-gated disk mold (fluid inside), revolved about z: a cavity of
/// radius `radius` and thickness `gap` on z = 0, and a reservoir of radius `gate` and height
/// `reservoir` above its centre (m). The mold's convex edge where the reservoir wall meets the
/// cavity lid is rounded with radius `fillet` (m; 0 keeps it sharp), as 16 straight segments.
pub fn disk_cavity(radius: f64, gap: f64, gate: f64, reservoir: f64, fillet: f64) -> Geometry {
    let mut p = vec![[0.0, 0.0], [radius, 0.0], [radius, gap]];
    if fillet > 0.0 {
        // Quarter circle about (gate + f, gap + f) from (gate + f, gap) to (gate, gap + f).
        for k in 0..=16 {
            let a = std::f64::consts::FRAC_PI_2 * k as f64 / 16.0;
            p.push([
                gate + fillet - fillet * a.sin(),
                gap + fillet - fillet * a.cos(),
            ]);
        }
    } else {
        p.push([gate, gap]);
    }
    p.extend([[gate, gap + reservoir], [0.0, gap + reservoir]]);
    Geometry::Revolved {
        profile: p,
        fillet: (fillet > 0.0).then_some(([gate + fillet, gap + fillet], fillet)),
    }
}

/// Closest point on segment ab to p (2-D).
fn closest_on_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [a[0] + t * dx, a[1] + t * dy]
}

/// Even–odd point-in-polygon test (2-D).
fn in_polygon(p: [f64; 2], poly: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let n = poly.len();
    for k in 0..n {
        let (a, b) = (poly[k], poly[(k + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Local projection onto a revolved profile: (closest surface point, inside the solid of
/// revolution).
fn project_revolved(poly: &[[f64; 2]], p: DVec3) -> (DVec3, bool) {
    let r = (p.x * p.x + p.y * p.y).sqrt();
    let q = [r, p.z];
    let mut best = (f64::INFINITY, [0.0, 0.0]);
    let n = poly.len();
    for k in 0..n {
        let (a, b) = (poly[k], poly[(k + 1) % n]);
        if a[0] == 0.0 && b[0] == 0.0 {
            continue; // the axis is not a surface
        }
        let c = closest_on_segment(q, a, b);
        let d = (c[0] - q[0]).powi(2) + (c[1] - q[1]).powi(2);
        if d < best.0 {
            best = (d, c);
        }
    }
    let er = if r > 0.0 {
        DVec3::new(p.x / r, p.y / r, 0.0)
    } else {
        DVec3::X
    };
    let point = er * best.1[0] + DVec3::Z * best.1[1];
    (point, in_polygon(q, poly))
}

/// How a wall moves.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    Static,
    /// Constant translation velocity, m/s.
    Velocity(DVec3),
    /// Displacement against time, (s, m), linearly interpolated and held at both ends.
    Table(Vec<(f64, DVec3)>),
    /// Force control: the wall moves along `axis` at up to `max_speed` (m/s), slowing so that the
    /// fluid's resistance stays at `target` (N). The solver integrates its state.
    Force {
        axis: DVec3,
        target: f64,
        max_speed: f64,
    },
}

/// The integrated state of a force-controlled wall.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceState {
    /// Distance travelled along the axis, m.
    pub travel: f64,
    /// Current speed along the axis, m/s.
    pub speed: f64,
}

/// A rigid wall.
#[derive(Debug, Clone)]
pub struct Wall {
    pub name: String,
    pub geometry: Geometry,
    /// The fluid is inside the shape (a container) rather than outside it (a tool).
    pub fluid_inside: bool,
    /// Pose at t = 0.
    pub position: DVec3,
    pub rotation: DQuat,
    pub motion: Motion,
    pub contact: ContactLaw,
    /// State of a force-controlled wall (unused otherwise).
    pub force_state: ForceState,
    /// Coulomb friction coefficient μ_f (with `ContactLaw::Coulomb`), dimensionless.
    pub friction: f64,
    /// A mirror plane of the part (a static slip half-space).
    pub symmetry: bool,
}

/// The wall seen from a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    /// Signed distance to the surface, positive on the fluid side, m.
    pub distance: f64,
    /// Unit normal pointing into the fluid.
    pub normal: DVec3,
    /// Closest surface point, m.
    pub point: DVec3,
}

impl Motion {
    /// Displacement from the t = 0 pose, m.
    pub fn displacement(&self, t: f64) -> DVec3 {
        match self {
            Motion::Static => DVec3::ZERO,
            Motion::Velocity(v) => *v * t,
            Motion::Force { .. } => DVec3::ZERO,
            Motion::Table(rows) => {
                let first = rows[0];
                if t <= first.0 {
                    return first.1;
                }
                for w in rows.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    if t <= b.0 {
                        let s = (t - a.0) / (b.0 - a.0);
                        return a.1 + (b.1 - a.1) * s;
                    }
                }
                rows[rows.len() - 1].1
            }
        }
    }

    /// The fastest speed of the prescribed motion, m/s (a force-controlled wall's top speed).
    pub fn max_speed(&self) -> f64 {
        match self {
            Motion::Static => 0.0,
            Motion::Velocity(v) => v.length(),
            Motion::Force { max_speed, .. } => max_speed.abs(),
            Motion::Table(rows) => rows
                .windows(2)
                .filter(|r| r[1].0 > r[0].0)
                .map(|r| (r[1].1 - r[0].1).length() / (r[1].0 - r[0].0))
                .fold(0.0, f64::max),
        }
    }

    /// Velocity, m/s (the slope of the table segment holding t).
    pub fn velocity(&self, t: f64) -> DVec3 {
        match self {
            Motion::Static => DVec3::ZERO,
            Motion::Velocity(v) => *v,
            Motion::Force { .. } => DVec3::ZERO,
            Motion::Table(rows) => {
                for w in rows.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    if t >= a.0 && t < b.0 {
                        return (b.1 - a.1) / (b.0 - a.0);
                    }
                }
                DVec3::ZERO
            }
        }
    }
}

impl Wall {
    /// The parry pose at time t.
    fn pose(&self, t: f64) -> Pose {
        let mut rot = self.rotation;
        if let Geometry::Cylinder(_) = self.geometry {
            // parry's cylinder axis is y; ours is z.
            rot *= DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
        }
        Pose::from_parts(self.position + self.displacement(t), rot)
    }

    /// For a disk-cavity wall: (cavity radius, gap, gate radius, the cavity floor's centre), m.
    pub fn disk_cavity(&self) -> Option<(f64, f64, f64, DVec3)> {
        match &self.geometry {
            Geometry::Revolved { profile: p, .. } if p.len() >= 6 => {
                Some((p[1][0], p[2][1], p[p.len() - 2][0], self.position))
            }
            _ => None,
        }
    }

    /// Displacement from the t = 0 pose, m.
    pub fn displacement(&self, t: f64) -> DVec3 {
        match self.motion {
            Motion::Force { axis, .. } => axis * self.force_state.travel,
            _ => self.motion.displacement(t),
        }
    }

    /// Velocity, m/s.
    pub fn velocity(&self, t: f64) -> DVec3 {
        match self.motion {
            Motion::Force { axis, .. } => axis * self.force_state.speed,
            _ => self.motion.velocity(t),
        }
    }

    /// The next stick fraction β of a particle at this wall, given the force `f` (N) that the
    /// particle's ghost pairs exerted on the wall in the last step and the fluid normal n.
    /// Stick walls give 1 and slip walls 0. A Coulomb wall limits the tangential part of f to
    /// μ_f·max(−f·n, 0), the normal push. The transmitted shear grows with β, so
    /// β ← clamp(β·(limit/|f_t|)^0.02, 0, 1) (ratio clamped to [1/2, 2]) settles where
    /// |f_t| = limit while sliding and returns to 1 (stick) below the limit. The gain is small
    /// because the near-wall layer takes several steps to answer a change of β.
    pub fn relax_stick_fraction(&self, beta: f64, f: DVec3, n: DVec3) -> f64 {
        match self.contact {
            ContactLaw::Stick => 1.0,
            ContactLaw::Slip => 0.0,
            ContactLaw::Coulomb => {
                const GAIN: f64 = 0.02;
                let (ft, limit) = self.friction_limit(f, n);
                let ft = ft.length();
                let ratio = if ft > 1e-300 {
                    (limit / ft).clamp(0.5, 2.0)
                } else {
                    2.0
                };
                (beta.max(1e-6) * ratio.powf(GAIN)).clamp(0.0, 1.0)
            }
        }
    }

    /// Coulomb's law for the force `f` (N) on this wall across the fluid normal n: its
    /// tangential part f_t (N) and the largest one friction holds, μ_f·max(−f·n, 0) (N, the
    /// normal push times the friction coefficient; 0 for other contact laws).
    pub fn friction_limit(&self, f: DVec3, n: DVec3) -> (DVec3, f64) {
        let fnormal = f.dot(n);
        let limit = match self.contact {
            ContactLaw::Coulomb => self.friction * (-fnormal).max(0.0),
            _ => 0.0,
        };
        (f - n * fnormal, limit)
    }

    /// Advances a force-controlled wall by dt given the fluid's resistance `resist` (N, the
    /// reaction against the axis). The speed follows v ← v·√(target/resist), capped at
    /// max_speed: a viscous resistance grows with speed, so this settles at the target.
    pub fn control(&mut self, resist: f64, dt: f64) {
        if let Motion::Force {
            target, max_speed, ..
        } = self.motion
        {
            self.force_state.travel += self.force_state.speed * dt;
            let v = self.force_state.speed;
            let next = if resist > 0.0 {
                v * (target / resist).sqrt()
            } else {
                max_speed
            };
            self.force_state.speed = next.clamp(0.0, max_speed);
        }
    }

    fn project_local(&self, p: DVec3) -> (DVec3, bool) {
        let proj = match &self.geometry {
            Geometry::HalfSpace(s) => s.project_local_point(p, false),
            Geometry::Cuboid(s) => s.project_local_point(p, false),
            Geometry::Cylinder(s) => s.project_local_point(p, false),
            Geometry::Mesh(s) => s.project_local_point(p, false),
            Geometry::Revolved { profile, .. } => return project_revolved(profile, p),
        };
        (proj.point, proj.is_inside)
    }

    /// Signed distance, normal and closest point for a world point at time t.
    pub fn probe(&self, x: DVec3, t: f64) -> Probe {
        let pose = self.pose(t);
        let local = pose.inverse_transform_point(x);
        let (surf, inside) = self.project_local(local);
        let in_solid = inside != self.fluid_inside;
        let diff = local - surf;
        let d = diff.length();
        let mut n_local = if d > 1e-300 { diff / d } else { DVec3::ZERO };
        if in_solid {
            n_local = -n_local;
        }
        if d <= 1e-300 {
            // On the surface: the normal from a probe slightly off it.
            if let Geometry::HalfSpace(h) = &self.geometry {
                n_local = h.normal;
            } else {
                let eps = 1e-9 * (1.0 + local.length());
                let grad = DVec3::new(
                    self.sd_local(local + DVec3::X * eps) - self.sd_local(local - DVec3::X * eps),
                    self.sd_local(local + DVec3::Y * eps) - self.sd_local(local - DVec3::Y * eps),
                    self.sd_local(local + DVec3::Z * eps) - self.sd_local(local - DVec3::Z * eps),
                );
                n_local = grad.normalize_or_zero();
            }
        }
        Probe {
            distance: if in_solid { -d } else { d },
            normal: pose.rotation * n_local,
            point: pose.transform_point(surf),
        }
    }

    /// Volume of the mirror ghost of the particle at `x` (probe `pr`) per unit volume of the
    /// particle: the Jacobian of the mirror map x → x − 2dn, Π_k (1 − κ_k d)/(1 + κ_k d) over
    /// the surface's principal curvatures κ_k (positive where the solid is convex), clipped at
    /// 0. Without it, mirror ghosts crowd into a convex solid and thin out in a concave one.
    /// Revolved profiles use the exact hoop ratio r_ghost/r_particle and the fillet's
    /// curvature; other shapes return 1 (flat faces are exact). Sharp edges are corrected on top
    /// ([`Wall::mirror_preimages`], [`Wall::crease_ghosts`]).
    pub fn ghost_volume_ratio(&self, x: DVec3, pr: &Probe, t: f64) -> f64 {
        let Geometry::Revolved { fillet, .. } = &self.geometry else {
            return 1.0;
        };
        let pose = self.pose(t);
        let local = pose.inverse_transform_point(x);
        let n = pose.rotation.inverse() * pr.normal;
        let d = pr.distance;
        let ghost = local - n * (2.0 * d);
        let r_src = local.truncate().length();
        let r_ghost = ghost.truncate().length();
        let hoop = if r_src > 1e-12 * (1.0 + d.abs()) {
            r_ghost / r_src
        } else {
            1.0
        };
        let mut profile = 1.0;
        if let Some((c, f)) = fillet {
            let surf = pose.inverse_transform_point(pr.point);
            let (rs, zs) = (surf.truncate().length(), surf.z);
            let on_arc = rs <= c[0] + 1e-12
                && zs <= c[1] + 1e-12
                && ((rs - c[0]).hypot(zs - c[1]) - f).abs() < 0.05 * f;
            if on_arc {
                profile = ((f - d) / (f + d)).max(0.0);
            }
        }
        (hoop * profile).max(0.0)
    }

    fn sd_local(&self, p: DVec3) -> f64 {
        let (surf, inside) = self.project_local(p);
        let d = (p - surf).length();
        if inside != self.fluid_inside {
            -d
        } else {
            d
        }
    }

    /// Whether the segment x0 → x1 (at time t) crosses the wall's surface.
    pub fn crosses(&self, x0: DVec3, x1: DVec3, t: f64) -> bool {
        let pose = self.pose(t);
        let a = pose.inverse_transform_point(x0);
        let b = pose.inverse_transform_point(x1);
        let dir = b - a;
        if dir.length_squared() == 0.0 {
            return false;
        }
        let ray = Ray::new(a, dir);
        let hit = match &self.geometry {
            Geometry::HalfSpace(s) => s.cast_local_ray(&ray, 1.0, false),
            Geometry::Cuboid(s) => s.cast_local_ray(&ray, 1.0, false),
            Geometry::Cylinder(s) => s.cast_local_ray(&ray, 1.0, false),
            Geometry::Mesh(s) => s.cast_local_ray(&ray, 1.0, false),
            // A revolved profile is thick: a crossing shows as a change of side.
            Geometry::Revolved { .. } => {
                return (self.sd_local(a) > 0.0) != (self.sd_local(b) > 0.0)
            }
        };
        hit.is_some_and(|toi| toi > 0.0 && toi < 1.0)
    }
}

/// A half-space wall: the solid is on the side opposite to `normal` (which points into the
/// fluid), bounded by the plane through `point`.
pub fn half_space(
    name: &str,
    point: DVec3,
    normal: DVec3,
    motion: Motion,
    contact: ContactLaw,
) -> Wall {
    Wall {
        name: name.into(),
        geometry: Geometry::HalfSpace(HalfSpace::new(normal.normalize())),
        fluid_inside: false,
        position: point,
        rotation: DQuat::IDENTITY,
        motion,
        contact,
        force_state: ForceState::default(),
        friction: 0.0,
        symmetry: false,
    }
}

/// A plane whose normal points into the fluid.
pub fn plane(normal: DVec3) -> Geometry {
    Geometry::HalfSpace(HalfSpace::new(normal.normalize()))
}

/// A cuboid with half extents (m).
pub fn cuboid(half_extents: DVec3) -> Geometry {
    Geometry::Cuboid(Cuboid::new(half_extents))
}

/// A cylinder along z with a radius and half height (m).
pub fn cylinder(radius: f64, half_height: f64) -> Geometry {
    Geometry::Cylinder(Cylinder::new(half_height, radius))
}

/// A closed, outward-oriented triangle mesh read from an ASCII or binary STL file. Messages
/// name the file as `shown` (the scene's own spelling).
pub fn mesh_from_stl(path: &std::path::Path, key: &str, shown: &str) -> Result<Geometry> {
    let mut f =
        std::fs::File::open(path).map_err(|e| Error::invalid(key, format!("{shown}: {e}")))?;
    let mesh = stl_io::read_stl(&mut f)
        .map_err(|e| Error::invalid(key, format!("{}: not a readable STL file: {e}", shown)))?;
    if mesh.faces.is_empty() {
        return Err(Error::invalid(
            key,
            format!("{}: the mesh has no triangles", shown),
        ));
    }
    let vertices: Vec<DVec3> = mesh
        .vertices
        .iter()
        .map(|v| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64))
        .collect();
    let indices: Vec<[u32; 3]> = mesh
        .faces
        .iter()
        .map(|f| {
            [
                f.vertices[0] as u32,
                f.vertices[1] as u32,
                f.vertices[2] as u32,
            ]
        })
        .collect();
    // A closed mesh: every edge is shared by exactly two triangles.
    let mut edges = std::collections::HashMap::new();
    for t in &indices {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_insert(0u32) += 1;
        }
    }
    let open = edges.values().filter(|&&c| c != 2).count();
    if open > 0 {
        return Err(Error::invalid(
            key,
            format!(
                "{}: the mesh is not closed ({open} edges are not shared by exactly two triangles)",
                shown
            ),
        ));
    }
    let tm = TriMesh::with_flags(
        vertices,
        indices,
        TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES,
    )
    .map_err(|e| Error::invalid(key, format!("{}: {e}", shown)))?;
    Ok(Geometry::Mesh(Box::new(tm)))
}
