//! Fields of a snapshot at arbitrary points: SPH kernel interpolation with the first-order
//! correction, for `fibersph export points`, `fibersph export grid` and the report's field
//! pictures.
//!
//! At a point x with neighbours j (volume V_j = m_j/ρ_j, r_j = x_j − x, W_j = W(|r_j|, h)) the
//! value is the constant term of the kernel-weighted linear least-squares fit
//! f(x_j) ≈ a + b·r_j (moving least squares with the kernel as weight: Belytschko, Krongauz,
//! Dolbow & Gerlach 1998, "On the completeness of meshfree particle methods", Eq. 2.9 ff.; the
//! linear correction of Bonet & Lok 1999). Its weights reproduce every linear field exactly,
//! also at a free surface or a wall where the neighbourhood is one-sided:
//!
//! w_j = V_j W_j (1/m₀ − r̄ᵀ C⁺ (r_j − r̄)), m₀ = Σ V_j W_j, r̄ = Σ V_j W_j r_j / m₀,
//! C = Σ V_j W_j (r_j − r̄)(r_j − r̄)ᵀ,
//!
//! where C⁺ inverts C on the directions the neighbours span (eigenvalues above 1e-6 of the
//! largest): a sheet one particle thick is fitted linearly in its plane and constantly across.
//!
//! A point belongs to the part where the kernel sum of volumes m₀ (the Shepard sum) is at least
//! [`INSIDE_FILL`]: m₀ ≈ 1 in the bulk and falls through 1/2 where the particles' volumes end
//! (exactly 1/2 on a flat surface of a continuous half-space). A point outside is reported as
//! outside, never extrapolated.

use crate::config::Domain;
use crate::error::{Error, Result};
use crate::material::Sym3;
use crate::output::snapshot::{orientation, Snapshot};
use crate::scene::{SceneSetup, SceneSource};
use crate::sph::kernel::{with_kernel, Kernel, KernelName};
use crate::sph::neighbors::CellGrid;
use crate::walls::Wall;
use glam::DVec3;
use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// The Shepard sum m₀ at or above which a point is inside the part (dimensionless).
pub const INSIDE_FILL: f64 = 0.5;

/// Relative eigenvalue of the neighbours' covariance below which a direction is treated as
/// not spanned (the fit is constant along it).
const SPAN_TOL: f64 = 1e-6;

/// A particle cloud ready for interpolation.
pub struct Interpolator {
    x: Vec<DVec3>,
    vol: Vec<f64>,
    h: f64,
    w: fn(f64, f64) -> f64,
    support: f64,
    domain: Domain,
    grid: CellGrid,
}

impl Interpolator {
    /// Particles at `x` (m) with volumes `vol` (m³), smoothing length `h` (m).
    pub fn new(
        x: Vec<DVec3>,
        vol: Vec<f64>,
        h: f64,
        kernel: KernelName,
        domain: Domain,
    ) -> Interpolator {
        let support = kernel.support(h);
        let w: fn(f64, f64) -> f64 = with_kernel!(kernel, K => <K as Kernel>::w);
        let grid = CellGrid::build(&x, &domain, support);
        Interpolator {
            x,
            vol,
            h,
            w,
            support,
            domain,
            grid,
        }
    }

    /// The particles' positions, m.
    pub fn positions(&self) -> &[DVec3] {
        &self.x
    }

    /// The smoothing length, m.
    pub fn h(&self) -> f64 {
        self.h
    }

    /// The kernel's support radius, m.
    pub fn support(&self) -> f64 {
        self.support
    }

    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// The particles' bounding box, m.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        self.x.iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(a, b), p| (a.min(*p), b.max(*p)),
        )
    }

    /// The Shepard sum m₀ = Σ V_j W(|x_j − x|, h) at `at` (dimensionless).
    pub fn fill(&self, at: DVec3) -> f64 {
        let mut m0 = 0.0;
        self.for_each(at, |_, _, vw| m0 += vw);
        m0
    }

    /// Whether the Shepard sum at `at` reaches `level` (stops summing once it does).
    pub fn fill_reaches(&self, at: DVec3, level: f64) -> bool {
        let s2 = self.support * self.support;
        let mut m0 = 0.0;
        let mut reached = false;
        self.grid.for_each_near(at, |j| {
            if reached {
                return;
            }
            let d2 = self
                .domain
                .separation(self.x[j as usize], at)
                .length_squared();
            if d2 < s2 {
                m0 += self.vol[j as usize] * (self.w)(d2.sqrt(), self.h);
                reached = m0 >= level;
            }
        });
        reached
    }

    /// A ray along axis `a` through `at` (its other two coordinates), to be marched from
    /// depth `start` (m) in the direction `dir` (+1 or −1) with [`Ray::fill_reaches`]. None
    /// where the domain is periodic along `a` (the nearest image along the ray changes with
    /// depth; use [`Interpolator::fill_reaches`]).
    pub fn ray(&self, at: DVec3, a: usize, start: f64, dir: f64) -> Option<Ray<'_>> {
        if self.domain.periodic[a] {
            return None;
        }
        let mut p = at;
        p[a] = start;
        let ci = self.grid.cell_of(p);
        let step: i64 = if dir > 0.0 { 1 } else { -1 };
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        Some(Ray {
            interp: self,
            at,
            a,
            step,
            cu: self.grid.adjacent(u, ci[u]),
            cv: self.grid.adjacent(v, ci[v]),
            axes: (u, v),
            // Two layers before the start's: a point at `start` reaches the one before, and a
            // bisection back from the first depth by less than a layer the one before that.
            next: ci[a] as i64 - 2 * step,
            pts: Vec::new(),
        })
    }

    fn for_each(&self, at: DVec3, mut f: impl FnMut(u32, DVec3, f64)) {
        let s2 = self.support * self.support;
        self.grid.for_each_near(at, |j| {
            let r = self.domain.separation(self.x[j as usize], at);
            let d2 = r.length_squared();
            if d2 < s2 {
                f(j, r, self.vol[j as usize] * (self.w)(d2.sqrt(), self.h));
            }
        });
    }

    /// The linearly corrected weights at `at` into `out` (particle, weight; they sum to 1 and
    /// reproduce linear fields), and the Shepard sum. `out` is left empty when the point is
    /// outside the part (m₀ < [`INSIDE_FILL`]).
    pub fn weights(&self, at: DVec3, out: &mut Vec<(u32, f64)>) -> f64 {
        out.clear();
        let (mut m0, mut m1, mut m2) = (0.0, DVec3::ZERO, Sym3::ZERO);
        self.for_each(at, |j, r, vw| {
            out.push((j, vw));
            m0 += vw;
            m1 += vw * r;
            m2 += Sym3::dyad(r) * vw;
        });
        if m0 < INSIDE_FILL {
            out.clear();
            return m0;
        }
        let rbar = m1 / m0;
        // The weighted covariance Σ V W (r − r̄)(r − r̄)ᵀ = Σ V W r rᵀ − m₀ r̄ r̄ᵀ.
        let c = m2 - Sym3::dyad(rbar) * m0;
        // C⁺ r̄ on the spanned directions.
        let (val, vec) = c.eigen();
        let top = val.iter().fold(0.0_f64, |a, b| a.max(*b));
        let mut g = DVec3::ZERO;
        for k in 0..3 {
            if val[k] > SPAN_TOL * top && val[k] > 0.0 {
                g += vec[k] * (vec[k].dot(rbar) / val[k]);
            }
        }
        for e in out.iter_mut() {
            let d = self.domain.separation(self.x[e.0 as usize], at) - rbar;
            e.1 *= 1.0 / m0 - g.dot(d);
        }
        m0
    }
}

/// The scene of a snapshot, parsed from its resolved TOML. A mesh wall's file is relative to
/// the scene file's folder: the scene file named by the run's `summary.json` (`scene`), else
/// the snapshot's own folder; where neither holds it, the scene is read without its mesh walls
/// (they only draw the mold's outline in pictures).
pub fn snapshot_scene(snap: &Snapshot, path: &Path) -> Result<crate::scene::Scene> {
    let display = format!("{} (its scene)", path.display());
    let parse = |text: &str, source: &Path| {
        crate::scene::from_str(text, &display, SceneSource::File(source.to_path_buf()), &[])
    };
    let first = parse(&snap.scene, path);
    if first.is_ok() {
        return first;
    }
    // DIR/snapshots/NNNNNN.h5 → DIR/summary.json.
    let summary = path
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join("summary.json"))
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    if let Some(scene) = summary
        .as_ref()
        .and_then(|v| v.get("scene"))
        .and_then(|v| v.as_str())
    {
        if let Ok(s) = parse(&snap.scene, Path::new(scene)) {
            return Ok(s);
        }
    }
    let Ok(mut table) = snap.scene.parse::<toml::Table>() else {
        return first;
    };
    if let Some(toml::Value::Array(walls)) = table.get_mut("walls") {
        walls.retain(|w| w.get("shape").and_then(|s| s.as_str()) != Some("mesh"));
    }
    match toml::to_string(&table) {
        Ok(text) => parse(&text, path).or(first),
        Err(_) => first,
    }
}

/// A snapshot's particles and walls, with the fields a user interpolates.
pub struct SnapshotFields {
    pub interp: Interpolator,
    /// Simulated time of the snapshot, s.
    pub time: f64,
    /// Particle spacing of the scene, m.
    pub dx: f64,
    /// The walls at the snapshot's pose.
    pub walls: Vec<Wall>,
    pub velocity: Vec<DVec3>,
    pub pressure: Vec<f64>,
    pub a2: Vec<Sym3>,
    pub has_fibers: bool,
    /// The views sampled so far (see `crate::output::views::sample_view`).
    pub view_cache: Mutex<HashMap<String, Arc<Vec<crate::output::views::Pixel>>>>,
    /// For each view axis pair (u, v): the particles' columns, a 2-D occupancy grid of cell
    /// h dilated by the kernel's support (built on first use).
    columns: Mutex<HashMap<(usize, usize), Arc<Columns>>>,
}

/// A ray through a particle cloud along one axis, marched one way: the particles within the
/// kernel's reach of its line are gathered one layer of grid cells at a time as the march
/// reaches them (the layers of [`CellGrid::for_each_near`]'s 27 cells at each depth) and kept
/// sorted along the ray, so that the Shepard sum at a depth visits only those within a support
/// radius of it. The sum has the terms of [`Interpolator::fill`] (the same particles, the same
/// kernel), summed in another order. A report's picture marches one per pixel.
pub struct Ray<'a> {
    interp: &'a Interpolator,
    at: DVec3,
    a: usize,
    /// +1 marching towards higher layers, −1 towards lower ones.
    step: i64,
    /// The grid cells across the ray (along the two other axes) and their counts.
    cu: ([usize; 3], usize),
    cv: ([usize; 3], usize),
    axes: (usize, usize),
    /// The next cell layer along the ray to gather.
    next: i64,
    /// (the coordinate along the ray times the direction, m; the squared distance from the
    /// line, m²; the volume, m³), sorted by the first.
    pts: Vec<(f64, f64, f64)>,
}

impl Ray<'_> {
    /// Whether the Shepard sum at depth `depth` (m) along the ray reaches `level`. Depths are
    /// taken in the march's direction from its start (a bisection back between two depths
    /// already taken is allowed, and back from the start by less than a cell).
    pub fn fill_reaches(&mut self, depth: f64, level: f64) -> bool {
        let g = &self.interp.grid;
        let mut p = self.at;
        p[self.a] = depth;
        // Gather up to the layer past the depth's own (clamped to the grid).
        let last = (g.cell_of(p)[self.a] as i64 + self.step).clamp(0, g.dims[self.a] as i64 - 1);
        while (last - self.next) * self.step >= 0 {
            self.gather(self.next);
            self.next += self.step;
        }
        let s = self.interp.support;
        let (s2, key) = (s * s, depth * self.step as f64);
        let lo = self.pts.partition_point(|q| q.0 <= key - s);
        let mut m0 = 0.0;
        for &(k, r2, vol) in &self.pts[lo..] {
            if k >= key + s {
                break;
            }
            let d2 = r2 + (k - key) * (k - key);
            if d2 < s2 {
                m0 += vol * (self.interp.w)(d2.sqrt(), self.interp.h);
                if m0 >= level {
                    return true;
                }
            }
        }
        false
    }

    /// Appends layer `k`'s particles within the support of the line, sorted along the ray
    /// (layers come in the march's order, so the whole list stays sorted).
    fn gather(&mut self, k: i64) {
        if k < 0 || k >= self.interp.grid.dims[self.a] as i64 {
            return;
        }
        let it = self.interp;
        let s2 = it.support * it.support;
        let from = self.pts.len();
        let (u, v) = self.axes;
        for &cu in &self.cu.0[..self.cu.1] {
            for &cv in &self.cv.0[..self.cv.1] {
                let mut c = [0usize; 3];
                (c[self.a], c[u], c[v]) = (k as usize, cu, cv);
                for &j in it.grid.cell(c) {
                    let xj = it.x[j as usize];
                    let mut on = self.at;
                    on[self.a] = xj[self.a];
                    let r2 = it.domain.separation(xj, on).length_squared();
                    if r2 < s2 {
                        self.pts
                            .push((xj[self.a] * self.step as f64, r2, it.vol[j as usize]));
                    }
                }
            }
        }
        self.pts[from..].sort_unstable_by(|p, q| p.0.total_cmp(&q.0));
    }
}

/// Which (u, v) columns hold a particle within the kernel's support.
struct Columns {
    origin: (f64, f64),
    cell: f64,
    dims: (usize, usize),
    occupied: Vec<bool>,
    /// The lowest and highest particle coordinate along the third axis over each cell's
    /// dilated footprint, m (a ray's fill is zero outside [lo − support, hi + support]).
    depth: Vec<(f64, f64)>,
}

/// Interpolated values at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Shepard sum (dimensionless); the point is inside where it is at least [`INSIDE_FILL`].
    pub fill: f64,
    pub inside: bool,
    /// m/s (NaN outside).
    pub velocity: DVec3,
    /// Pa (NaN outside).
    pub pressure: f64,
    /// Orientation tensor (NaN outside; zero without fibers).
    pub a2: Sym3,
}

impl SnapshotFields {
    /// Reads the snapshot's scene (its resolved TOML) for h, the kernel, the domain and the
    /// walls.
    pub fn new(snap: &Snapshot, path: &Path) -> Result<SnapshotFields> {
        let bad = |m: String| Error::Snapshot {
            path: path.to_path_buf(),
            message: m,
        };
        let scene = snapshot_scene(snap, path)?;
        let SceneSetup::Sph(setup) = scene.setup else {
            return Err(bad("its scene is not a particle scene".into()));
        };
        let p = &snap.particles;
        let vol: Vec<f64> = (0..p.len()).map(|i| p.m[i] / p.rho[i]).collect();
        if vol.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(bad(
                "a particle's volume m/ρ is not a positive number (restart/mass or density)".into(),
            ));
        }
        let mut walls = setup.walls.clone();
        for (k, w) in walls.iter_mut().enumerate() {
            if let Some(s) = snap.wall_force_state.get(k) {
                w.force_state = *s;
            }
        }
        Ok(SnapshotFields {
            interp: Interpolator::new(
                p.x.clone(),
                vol,
                setup.solver.h,
                setup.solver.kernel,
                setup.domain,
            ),
            time: snap.time,
            dx: setup.dx,
            walls,
            velocity: p.v.clone(),
            pressure: p.p.clone(),
            a2: orientation(p),
            has_fibers: p.np > 0,
            view_cache: Mutex::new(HashMap::new()),
            columns: Mutex::new(HashMap::new()),
        })
    }

    /// The fields at `at`, with `buf` as scratch.
    pub fn sample(&self, at: DVec3, buf: &mut Vec<(u32, f64)>) -> Sample {
        let fill = self.interp.weights(at, buf);
        if buf.is_empty() {
            let nan = f64::NAN;
            return Sample {
                fill,
                inside: false,
                velocity: DVec3::splat(nan),
                pressure: nan,
                a2: Sym3::new(nan, nan, nan, nan, nan, nan),
            };
        }
        let (mut v, mut p, mut a) = (DVec3::ZERO, 0.0, Sym3::ZERO);
        for &(j, w) in buf.iter() {
            let j = j as usize;
            v += self.velocity[j] * w;
            p += self.pressure[j] * w;
            a += self.a2[j] * w;
        }
        Sample {
            fill,
            inside: true,
            velocity: v,
            pressure: p,
            a2: a,
        }
    }

    /// The range of particle coordinates along the third axis that can reach a ray at
    /// (u, v) = (`cu`, `cv`), m: None where no particle is within the support radius of its
    /// column; unbounded in periodic domains.
    pub fn column_depth(&self, u: usize, v: usize, cu: f64, cv: f64) -> Option<(f64, f64)> {
        if self.interp.domain().periodic.iter().any(|p| *p) {
            return Some((f64::NEG_INFINITY, f64::INFINITY));
        }
        let cols = {
            let Ok(mut map) = self.columns.lock() else {
                return Some((f64::NEG_INFINITY, f64::INFINITY));
            };
            map.entry((u, v))
                .or_insert_with(|| Arc::new(self.build_columns(u, v)))
                .clone()
        };
        let i = ((cu - cols.origin.0) / cols.cell).floor();
        let j = ((cv - cols.origin.1) / cols.cell).floor();
        if i < 0.0 || j < 0.0 || i >= cols.dims.0 as f64 || j >= cols.dims.1 as f64 {
            return None;
        }
        let k = j as usize * cols.dims.0 + i as usize;
        cols.occupied[k].then_some(cols.depth[k])
    }

    fn build_columns(&self, u: usize, v: usize) -> Columns {
        let (lo, hi) = self.interp.bounds();
        let cell = self.interp.h();
        let reach = self.interp.support();
        let origin = (lo[u] - reach - cell, lo[v] - reach - cell);
        let dims = (
            ((hi[u] - lo[u] + 2.0 * (reach + cell)) / cell).ceil() as usize + 1,
            ((hi[v] - lo[v] + 2.0 * (reach + cell)) / cell).ceil() as usize + 1,
        );
        let mut occupied = vec![false; dims.0 * dims.1];
        let a = 3 - u - v;
        let mut depth = vec![(f64::INFINITY, f64::NEG_INFINITY); dims.0 * dims.1];
        // A cell is occupied when some particle's column lies within the support of any point
        // of the cell: dilate each particle's cell by ceil(support / cell) + 1.
        let r = (reach / cell).ceil() as isize + 1;
        for x in self.interp.positions() {
            let ci = ((x[u] - origin.0) / cell).floor() as isize;
            let cj = ((x[v] - origin.1) / cell).floor() as isize;
            for dj in -r..=r {
                for di in -r..=r {
                    let (i, j) = (ci + di, cj + dj);
                    if i >= 0 && j >= 0 && (i as usize) < dims.0 && (j as usize) < dims.1 {
                        let k = j as usize * dims.0 + i as usize;
                        occupied[k] = true;
                        depth[k] = (depth[k].0.min(x[a]), depth[k].1.max(x[a]));
                    }
                }
            }
        }
        Columns {
            origin,
            cell,
            dims,
            occupied,
            depth,
        }
    }

    /// Whether `at` is inside the solid of any wall (not a symmetry plane) at the snapshot's
    /// time.
    pub fn in_wall(&self, at: DVec3) -> bool {
        self.walls
            .iter()
            .any(|w| !w.symmetry && w.probe(at, self.time).distance < 0.0)
    }
}
