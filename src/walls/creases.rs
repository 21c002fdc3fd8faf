//! Sharp convex edges and corners of a wall's solid ("creases"), and the overlap of mirror
//! ghosts behind them.
//!
//! The mirror map x → x − 2d(x)n(x) is one-to-one near a flat face. Around a convex solid
//! edge (a 90° solid wedge in a 270° fluid one: the step insert of a plate mold, a gate
//! without fillet) three fluid regions map into the same solid wedge: the two faces' slabs by
//! reflection in their planes, and the edge's normal fan by the half-turn about the edge line.
//! At a convex corner of three faces up to seven do. Near such a crease the ghosts of a point
//! of the solid are as many as its preimages, and the fluid sees that many times the wall's
//! mass there. The correction gives each ghost 1/N of its volume, N the number of fluid points
//! within the ghosts' reach whose mirror is that ghost's position: the ghost field then fills
//! the solid once, as it does behind a flat face. (The mirror maps involved are isometries, so
//! the volume fractions are exactly 1/N; a curved crease, the rim of a revolved profile,
//! keeps its hoop ratio on top.) A face a crease does not border (a solid fin thinner than
//! the reach whose edges are far away) is not seen; neither are the rims of a cylinder.
//!
//! The preimages are found from the crease's own geometry. Each candidate surface point p near
//! the ghost y (its projection on the planes of the crease's faces, on the crease's line, and
//! the crease's corners) gives x' = 2p − y; x' is a preimage when the wall's closest point to
//! x' is p and x' is on the fluid side within the reach.

use super::{Geometry, Probe, Wall};
use glam::DVec3;
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};

/// Edges whose face normals differ by less than this angle (rad) are flat: STL coordinates
/// are single precision, so coplanar triangles differ by about 1e-7 rad.
const FLAT_ANGLE: f64 = 1e-4;

/// A straight crease: the segment ab and its two faces' planes (a point, the unit normal).
#[derive(Debug, Clone)]
struct Edge {
    a: DVec3,
    b: DVec3,
    planes: [(DVec3, DVec3); 2],
}

/// A crease of a revolved profile: a vertex (r, z) of the profile and its two segments' lines
/// (a point and the unit direction), a circle in 3-D.
#[derive(Debug, Clone)]
struct Rim {
    v: [f64; 2],
    lines: [([f64; 2], [f64; 2]); 2],
}

/// No crease plane: a ghost reflected through its source's closest point.
pub const NO_PLANE: u32 = u32::MAX;

/// Faces (or walls) meeting at a concave crease count as perpendicular, so that the images of
/// the quadrants tile the solid, when their normals' dot product is below this.
pub const SQUARE: f64 = 1e-3;

/// A candidate preimage found by reflecting in the closest point.
const CLOSEST: u32 = u32::MAX;

/// A candidate preimage reflected in both faces of the concave crease in the low bits.
const BOTH: u32 = 1 << 31;

/// Scratch of [`Wall::mirror_preimages`] (kept by the caller, reused).
#[derive(Debug, Clone, Default)]
pub struct PreimageScratch {
    /// Candidate preimages (wall frame) and how each maps to the ghost.
    candidates: Vec<(DVec3, u32)>,
    /// Surface points, then the preimages found.
    points: Vec<DVec3>,
}

impl PreimageScratch {
    fn clear(&mut self) {
        self.candidates.clear();
        self.points.clear();
    }
}

/// The creases of one wall, in the wall's own frame.
#[derive(Debug, Clone, Default)]
pub struct Creases {
    /// Convex creases.
    edges: Vec<Edge>,
    /// Concave right-angle creases (a 90° fluid wedge: a cavity's floor meeting its side).
    inner: Vec<Edge>,
    /// Ends of the straight creases (a corner is one end of several).
    corners: Vec<DVec3>,
    /// Bounding boxes of the edges, then of the corners.
    bvh: Option<Bvh>,
    /// Bounding boxes of the concave creases.
    inner_bvh: Option<Bvh>,
    rims: Vec<Rim>,
}

impl Creases {
    /// Whether the wall has no convex crease (its ghosts never overlap).
    pub fn is_empty(&self) -> bool {
        self.edges.is_empty() && self.rims.is_empty()
    }

    /// Whether the wall has concave right-angle creases.
    pub fn has_inner(&self) -> bool {
        !self.inner.is_empty()
    }

    /// The number of convex straight creases, of rims and of concave right-angle creases.
    pub fn count(&self) -> (usize, usize, usize) {
        (self.edges.len(), self.rims.len(), self.inner.len())
    }

    /// A concave crease's face plane `k` (2 × crease + side): a point and the unit normal into
    /// the fluid, in the wall's frame.
    fn inner_plane(&self, k: u32) -> (DVec3, DVec3) {
        self.inner[k as usize / 2].planes[k as usize % 2]
    }

    /// The mirror image of `x` (wall frame) in the concave crease plane `k`.
    fn reflect(&self, x: DVec3, k: u32) -> DVec3 {
        let (o, n) = self.inner_plane(k);
        x - n * (2.0 * (x - o).dot(n))
    }

    /// Candidate surface points (local frame) for a preimage of `y` among the creases within
    /// `radius` of it, appended to `out`.
    fn candidates(&self, y: DVec3, radius: f64, out: &mut Vec<DVec3>) {
        if let Some(bvh) = &self.bvh {
            let q = Aabb::new(y - DVec3::splat(radius), y + DVec3::splat(radius));
            let ne = self.edges.len();
            for leaf in bvh.intersect_aabb(&q) {
                let leaf = leaf as usize;
                if leaf < ne {
                    let e = &self.edges[leaf];
                    for (o, n) in e.planes {
                        out.push(y - n * (y - o).dot(n));
                    }
                    let ab = e.b - e.a;
                    let s = ((y - e.a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
                    out.push(e.a + ab * s);
                } else {
                    out.push(self.corners[leaf - ne]);
                }
            }
        }
        if self.rims.is_empty() {
            return;
        }
        let r = y.truncate().length();
        let er = if r > 0.0 {
            DVec3::new(y.x / r, y.y / r, 0.0)
        } else {
            DVec3::X
        };
        let q = [r, y.z];
        let lift = |p: [f64; 2]| er * p[0] + DVec3::Z * p[1];
        for rim in &self.rims {
            if (q[0] - rim.v[0]).hypot(q[1] - rim.v[1]) > radius {
                continue;
            }
            for (o, d) in rim.lines {
                let s = (q[0] - o[0]) * d[0] + (q[1] - o[1]) * d[1];
                out.push(lift([o[0] + d[0] * s, o[1] + d[1] * s]));
            }
            out.push(lift(rim.v));
        }
    }
}

impl Wall {
    /// The sharp convex edges and corners of the wall's solid. Meshes: every edge whose two
    /// triangles meet at more than [`FLAT_ANGLE`] and that is convex on the solid's side;
    /// cuboid tools (fluid outside): their twelve edges; revolved profiles: the vertices that
    /// turn convex on the solid's side, except those of the rounded fillet (whose curvature
    /// [`Wall::ghost_volume_ratio`] already counts). Half-spaces and cylinders have none.
    pub fn creases(&self) -> Creases {
        let mut c = Creases::default();
        match &self.geometry {
            Geometry::Mesh(m) => {
                let v = m.vertices();
                let tris = m.indices();
                let normal = |t: &[u32; 3]| {
                    let [a, b, cc] = t.map(|k| v[k as usize]);
                    (b - a).cross(cc - a).normalize_or_zero()
                };
                let mut by_edge = std::collections::HashMap::new();
                for (k, t) in tris.iter().enumerate() {
                    for e in 0..3 {
                        let (a, b) = (t[e], t[(e + 1) % 3]);
                        by_edge
                            .entry((a.min(b), a.max(b)))
                            .or_insert_with(Vec::new)
                            .push((k, t[(e + 2) % 3]));
                    }
                }
                let mut keys: Vec<_> = by_edge.keys().copied().collect();
                keys.sort_unstable();
                for key in keys {
                    let side = &by_edge[&key];
                    let [(t1, _), (t2, o2)] = side[..] else {
                        continue;
                    };
                    let (n1, n2) = (normal(&tris[t1]), normal(&tris[t2]));
                    let (a, b) = (v[key.0 as usize], v[key.1 as usize]);
                    if n1.angle_between(n2) < FLAT_ANGLE {
                        continue;
                    }
                    // Convex for the mesh's volume when the second triangle's far vertex lies
                    // behind the first one's plane (outward normals).
                    let mesh_convex = (v[o2 as usize] - a).dot(n1) < 0.0;
                    // The planes with normals into the fluid.
                    let s = if self.fluid_inside { -1.0 } else { 1.0 };
                    let e = Edge {
                        a,
                        b,
                        planes: [(a, n1 * s), (a, n2 * s)],
                    };
                    if mesh_convex != self.fluid_inside {
                        c.edges.push(e);
                    } else if n1.dot(n2).abs() < SQUARE {
                        c.inner.push(e);
                    }
                }
            }
            Geometry::Cuboid(cu) => {
                let h = cu.half_extents;
                // A tool's edges are convex; a container's are concave, with the normals
                // pointing inwards.
                let s = if self.fluid_inside { -1.0 } else { 1.0 };
                for axis in 0..3 {
                    let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
                    for (su, sw) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                        let mut mid = DVec3::ZERO;
                        mid[u] = su * h[u];
                        mid[w] = sw * h[w];
                        let mut along = DVec3::ZERO;
                        along[axis] = h[axis];
                        let (mut nu, mut nw) = (DVec3::ZERO, DVec3::ZERO);
                        nu[u] = su * s;
                        nw[w] = sw * s;
                        let e = Edge {
                            a: mid - along,
                            b: mid + along,
                            planes: [(mid, nu), (mid, nw)],
                        };
                        if self.fluid_inside {
                            c.inner.push(e);
                        } else {
                            c.edges.push(e);
                        }
                    }
                }
            }
            Geometry::Revolved { profile, fillet } => {
                let n = profile.len();
                let area2: f64 = (0..n)
                    .map(|k| {
                        let (a, b) = (profile[k], profile[(k + 1) % n]);
                        a[0] * b[1] - b[0] * a[1]
                    })
                    .sum();
                for k in 0..n {
                    let (p, v, q) = (profile[(k + n - 1) % n], profile[k], profile[(k + 1) % n]);
                    if v[0] == 0.0 {
                        continue; // on the axis
                    }
                    if let Some((fc, f)) = fillet {
                        if ((v[0] - fc[0]).hypot(v[1] - fc[1]) - f).abs() < 0.05 * f {
                            continue;
                        }
                    }
                    let (d1, d2) = ([v[0] - p[0], v[1] - p[1]], [q[0] - v[0], q[1] - v[1]]);
                    let (l1, l2) = (d1[0].hypot(d1[1]), d2[0].hypot(d2[1]));
                    if l1 == 0.0 || l2 == 0.0 {
                        continue;
                    }
                    let turn = (d1[0] * d2[1] - d1[1] * d2[0]) / (l1 * l2);
                    if turn.abs() < FLAT_ANGLE {
                        continue;
                    }
                    let polygon_convex = turn * area2 > 0.0;
                    if polygon_convex != self.fluid_inside {
                        c.rims.push(Rim {
                            v,
                            lines: [(v, [d1[0] / l1, d1[1] / l1]), (v, [d2[0] / l2, d2[1] / l2])],
                        });
                    }
                }
            }
            _ => {}
        }
        if !c.inner.is_empty() {
            let boxes: Vec<Aabb> = c
                .inner
                .iter()
                .map(|e| Aabb::new(e.a.min(e.b), e.a.max(e.b)))
                .collect();
            c.inner_bvh = Some(Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes));
        }
        if !c.edges.is_empty() {
            for e in &c.edges {
                for end in [e.a, e.b] {
                    if !c.corners.contains(&end) {
                        c.corners.push(end);
                    }
                }
            }
            let boxes: Vec<Aabb> = c
                .edges
                .iter()
                .map(|e| Aabb::new(e.a.min(e.b), e.a.max(e.b)))
                .chain(c.corners.iter().map(|p| Aabb::new(*p, *p)))
                .collect();
            c.bvh = Some(Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes));
        }
        c
    }

    /// Whether the point `y` (a ghost's position at time `t`, m) lies within `radius` (m) of
    /// one of the wall's creases, convex or concave.
    pub fn near_crease(&self, creases: &Creases, y: DVec3, radius: f64, t: f64) -> bool {
        let y = self.pose(t).inverse_transform_point(y);
        let q = Aabb::new(y - DVec3::splat(radius), y + DVec3::splat(radius));
        let hit = |b: &Option<Bvh>| {
            b.as_ref()
                .is_some_and(|b| b.intersect_aabb(&q).next().is_some())
        };
        let r = y.truncate().length();
        hit(&creases.bvh)
            || hit(&creases.inner_bvh)
            || creases
                .rims
                .iter()
                .any(|rim| (r - rim.v[0]).hypot(y.z - rim.v[1]) <= radius)
    }

    /// The number N ≥ 1 of fluid points within `reach` (m) of the wall that have a ghost at
    /// `y` (m, time `t`), the ghost's own source at `x` included: the closest-point mirrors
    /// (see the module [`creases`](self)) and the images of the concave creases
    /// ([`Wall::crease_ghosts`]). Each of those ghosts takes 1/N of its volume. `scratch`
    /// holds the candidates.
    pub fn mirror_preimages(
        &self,
        creases: &Creases,
        x: DVec3,
        y: DVec3,
        reach: f64,
        t: f64,
        scratch: &mut PreimageScratch,
    ) -> u32 {
        let pose = self.pose(t);
        let own = pose.inverse_transform_point(x);
        let y = pose.inverse_transform_point(y);
        scratch.clear();
        // A closest-point preimage x' = 2p − y has its foot p within `reach` of the ghost,
        // and p's crease is within twice that for wedges of 60° or more.
        let mut feet = std::mem::take(&mut scratch.points);
        creases.candidates(y, 2.0 * reach, &mut feet);
        scratch
            .candidates
            .extend(feet.drain(..).map(|p| (p * 2.0 - y, CLOSEST)));
        scratch.points = feet;
        // The concave creases' images: reflected in one face, or in both (the planes are
        // perpendicular, so the order does not matter).
        if let Some(bvh) = &creases.inner_bvh {
            let r = 2.0 * reach;
            let q = Aabb::new(y - DVec3::splat(r), y + DVec3::splat(r));
            for e in bvh.intersect_aabb(&q) {
                let [a, b] = [2 * e, 2 * e + 1];
                let ya = creases.reflect(y, a);
                scratch.candidates.extend([
                    (ya, a),
                    (creases.reflect(y, b), b),
                    (creases.reflect(ya, b), BOTH | e),
                ]);
            }
        }
        let tol = 1e-6 * reach;
        let found = &mut scratch.points;
        for &(xp, kind) in &scratch.candidates {
            if (xp - own).length() < tol || found.iter().any(|f| (*f - xp).length() < tol) {
                continue;
            }
            let on = |k: u32| self.foot_on_face(creases, xp, k, reach, tol);
            let valid = match kind {
                CLOSEST => {
                    let (surf, inside) = self.project_local(xp);
                    let d = (xp - surf).length();
                    inside == self.fluid_inside
                        && d > 0.0
                        && d < reach
                        && (surf - (xp + y) * 0.5).length() < tol
                }
                k if k & BOTH != 0 => on(2 * (k & !BOTH)) && on(2 * (k & !BOTH) + 1),
                k => on(k),
            };
            if valid {
                found.push(xp);
            }
        }
        1 + found.len() as u32
    }

    /// Whether the point `x` (wall frame) is within (0, `reach`) of the concave crease plane
    /// `k` with its foot on that plane's face.
    fn foot_on_face(&self, creases: &Creases, x: DVec3, k: u32, reach: f64, tol: f64) -> bool {
        let (o, n) = creases.inner_plane(k);
        let d = (x - o).dot(n);
        if d <= 0.0 || d >= reach {
            return false;
        }
        let foot = x - n * d;
        let (surf, _) = self.project_local(foot + n * tol);
        (surf - foot).length() <= 2.0 * tol
    }

    /// A concave crease plane `k` of the wall at time `t` (s): a point on it and its unit
    /// normal into the fluid, world frame.
    pub fn crease_plane(&self, creases: &Creases, k: u32, t: f64) -> (DVec3, DVec3) {
        let pose = self.pose(t);
        let (o, n) = creases.inner_plane(k);
        (pose.transform_point(o), pose.rotation * n)
    }

    /// The extra ghosts of the particle at `x` (time `t`) at the wall's concave right-angle
    /// creases, appended to `out` as (first plane, second plane or [`NO_PLANE`]).
    ///
    /// Closest-point mirroring leaves most of the solid behind a concave crease empty: a fluid
    /// point closer to the floor has no ghost behind the side face and none in the quadrant
    /// opposite the fluid. The method of images (as for orthogonal symmetry planes) fills it: a
    /// ghost in each face's plane whose foot lies on that face within `reach` (m) of the
    /// particle, the one its closest point already gives excepted, and where both do, the
    /// image of the ghost in the second plane (the half-turn about the crease). The quadrants
    /// of a right angle tile the solid exactly; other concave angles are left as they are.
    pub fn crease_ghosts(
        &self,
        creases: &Creases,
        x: DVec3,
        pr: &Probe,
        reach: f64,
        t: f64,
        out: &mut Vec<[u32; 2]>,
    ) {
        let Some(bvh) = &creases.inner_bvh else {
            return;
        };
        let pose = self.pose(t);
        let xl = pose.inverse_transform_point(x);
        let own = pose.inverse_transform_point(x - pr.normal * (2.0 * pr.distance));
        let tol = 1e-6 * reach;
        let q = Aabb::new(xl - DVec3::splat(reach), xl + DVec3::splat(reach));
        // Creases sharing a face (a box's edges, a crease split into several mesh edges) give
        // the same ghost more than once: each position is taken once.
        let start = out.len();
        let place = |v: &[u32; 2]| {
            let y = creases.reflect(xl, v[0]);
            if v[1] == NO_PLANE {
                y
            } else {
                creases.reflect(y, v[1])
            }
        };
        let fresh = |out: &[[u32; 2]], y: DVec3| out.iter().all(|o| (place(o) - y).length() > tol);
        for e in bvh.intersect_aabb(&q) {
            let seen = [0, 1].map(|side| self.foot_on_face(creases, xl, 2 * e + side, reach, tol));
            for side in 0..2 {
                let via = [2 * e + side, NO_PLANE];
                let y = place(&via);
                if seen[side as usize] && (y - own).length() > tol && fresh(&out[start..], y) {
                    out.push(via);
                }
            }
            let via = [2 * e, 2 * e + 1];
            if seen[0] && seen[1] && fresh(&out[start..], place(&via)) {
                out.push(via);
            }
        }
    }
}
