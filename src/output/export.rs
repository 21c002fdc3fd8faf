//! `fibersph export points` and `fibersph export grid`: a snapshot's fields interpolated at a
//! user's points (CSV, e.g. the nodes or integration points of a structural mesh) or on a
//! regular grid (`.vti` for ParaView), by the linearly corrected kernel interpolation of
//! [`crate::output::interp`]. Points outside the part are flagged (`inside = 0`, fields
//! `nan`), never extrapolated.

use crate::error::{Error, Result};
use crate::output::interp::{Sample, SnapshotFields};
use crate::output::snapshot::{require_snapshots, Snapshot};
use crate::output::write_atomic;
use glam::DVec3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use vtkio::model::{
    Attribute, Attributes, ByteOrder, DataSet, Extent, ImageDataPiece, Piece, Version, Vtk,
};

/// The most grid points `export grid` writes (about 2 GB of `.vti`).
pub const MAX_GRID_POINTS: u64 = 20_000_000;

/// The most points `export points` reads.
pub const MAX_POINTS: usize = 50_000_000;

/// The snapshot `index` of run folder `dir` (the last one when `None`): its path and contents.
pub fn pick_snapshot(dir: &Path, index: Option<u64>) -> Result<(PathBuf, Snapshot)> {
    let list = require_snapshots(dir)?;
    let last = &list[list.len() - 1];
    let path = match index {
        None => last.1.clone(),
        Some(k) => match list.iter().find(|(i, _)| *i == k) {
            Some((_, p)) => p.clone(),
            None => {
                return Err(Error::Usage(format!(
                    "--snapshot {k}: {} has snapshots {} to {} (see {}/snapshots/)",
                    dir.display(),
                    list[0].0,
                    last.0,
                    dir.display()
                )))
            }
        },
    };
    let snap = Snapshot::read(&path)?;
    Ok((path, snap))
}

/// The column names of `export points`, in order.
pub const POINT_COLUMNS: [&str; 24] = [
    "x", "y", "z", "inside", "fill", "a11", "a22", "a33", "a23", "a13", "a12", "a2_e1", "a2_e2",
    "a2_e3", "p1_x", "p1_y", "p1_z", "vx", "vy", "vz", "speed", "pressure", "time", "snapshot",
];

/// Reads a CSV of points, m: three numbers a row (x, y, z), an optional header row of names,
/// `#` comments and blank lines skipped.
pub fn read_points(path: &Path) -> Result<Vec<DVec3>> {
    // A points file that cannot be read is bad input (exit 2), named with the reason.
    let text = std::fs::read(path).map_err(|e| {
        Error::Usage(format!(
            "--at {}: cannot be read ({e}): expected a CSV of points x, y, z in m",
            path.display()
        ))
    })?;
    let text = String::from_utf8(text).map_err(|e| {
        Error::Usage(format!(
            "{}: not UTF-8 text (byte {}): expected CSV rows x, y, z in m",
            path.display(),
            e.utf8_error().valid_up_to()
        ))
    })?;
    let mut out = Vec::new();
    let mut first = true;
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let nums: Vec<Option<f64>> = fields.iter().map(|f| f.parse::<f64>().ok()).collect();
        if first && nums.iter().all(Option::is_none) {
            // A header row.
            first = false;
            continue;
        }
        first = false;
        let bad = |what: String| {
            Error::Usage(format!(
                "{} line {}: {what}: expected three numbers x, y, z in m",
                path.display(),
                k + 1
            ))
        };
        if fields.len() != 3 {
            return Err(bad(format!("{} fields", fields.len())));
        }
        let mut v = [0.0; 3];
        for a in 0..3 {
            match nums[a] {
                Some(x) if x.is_finite() => v[a] = x,
                _ => return Err(bad(format!("`{}` is not a finite number", fields[a]))),
            }
        }
        if out.len() == MAX_POINTS {
            return Err(bad(format!("more than {MAX_POINTS} points")));
        }
        out.push(DVec3::from_array(v));
    }
    if out.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no points: expected CSV rows x, y, z in m",
            path.display()
        )));
    }
    Ok(out)
}

fn sample_all(f: &SnapshotFields, at: &[DVec3]) -> Vec<Sample> {
    at.par_iter()
        .map_init(Vec::new, |buf, x| f.sample(*x, buf))
        .collect()
}

/// `export points`: writes the fields of snapshot `index` (the last when `None`) of run `dir`
/// at the points of `at` into `out` (CSV, columns [`POINT_COLUMNS`]); returns how many points
/// were inside the part.
pub fn points(dir: &Path, index: Option<u64>, at: &Path, out: &Path) -> Result<(usize, usize)> {
    let pts = read_points(at)?;
    let (path, snap) = pick_snapshot(dir, index)?;
    let fields = SnapshotFields::new(&snap, &path)?;
    let samples = sample_all(&fields, &pts);
    let inside = samples.iter().filter(|s| s.inside).count();
    let mut text = POINT_COLUMNS.join(",");
    text.push('\n');
    for (x, s) in pts.iter().zip(&samples) {
        let (lam, e) = if s.inside {
            s.a2.principal()
        } else {
            ([f64::NAN; 3], [DVec3::NAN; 3])
        };
        let a = s.a2;
        let row: Vec<String> = [x.x, x.y, x.z]
            .iter()
            .map(|v| format!("{v:e}"))
            .chain([format!("{}", s.inside as u8), format!("{:.6e}", s.fill)])
            .chain(
                [a.xx, a.yy, a.zz, a.yz, a.xz, a.xy, lam[0], lam[1], lam[2]]
                    .into_iter()
                    .chain(e[0].to_array())
                    .chain(s.velocity.to_array())
                    .chain([s.velocity.length(), s.pressure])
                    .map(|v| format!("{v:.9e}")),
            )
            .chain([format!("{:e}", snap.time), format!("{}", snap.index)])
            .collect();
        text.push_str(&row.join(","));
        text.push('\n');
    }
    write_atomic(out, |w| w.write_all(text.as_bytes()))?;
    Ok((pts.len(), inside))
}

/// A regular grid over the particles' bounding box grown by one smoothing length, spacing `d`:
/// its origin (m) and points per axis.
pub fn grid_over(f: &SnapshotFields, d: f64) -> Result<(DVec3, [u64; 3])> {
    if !(d.is_finite() && d > 0.0) {
        return Err(Error::range("--spacing", d, "a positive length in m"));
    }
    let (lo, hi) = f.interp.bounds();
    let pad = f.interp.h();
    let (lo, hi) = (lo - DVec3::splat(pad), hi + DVec3::splat(pad));
    // Counted in f64 first: a tiny spacing must not wrap the integer counts.
    let nf = ((hi - lo) / d).to_array().map(|v| v.floor() + 1.0);
    let total = nf[0] * nf[1] * nf[2];
    if total.is_nan() || total > MAX_GRID_POINTS as f64 {
        let min = ((hi - lo).x * (hi - lo).y * (hi - lo).z / MAX_GRID_POINTS as f64).cbrt();
        return Err(Error::range(
            "--spacing",
            d,
            format!(
                "a grid of at most {MAX_GRID_POINTS} points over the part's {:.3e} x {:.3e} x {:.3e} m box (--spacing >= {min:.2e} m; this one has {total:.3e})",
                (hi - lo).x,
                (hi - lo).y,
                (hi - lo).z
            ),
        ));
    }
    Ok((lo, nf.map(|v| v as u64)))
}

/// `export grid`: writes the fields of snapshot `index` of run `dir` on a regular grid of
/// spacing `d` (m) as a VTK image (`.vti`) to `out`; returns the grid's points per axis and
/// how many are inside.
pub fn grid(dir: &Path, index: Option<u64>, d: f64, out: &Path) -> Result<([u64; 3], usize)> {
    let (path, snap) = pick_snapshot(dir, index)?;
    let fields = SnapshotFields::new(&snap, &path)?;
    let (lo, n) = grid_over(&fields, d)?;
    // The .vti stores origin and spacing as f32 (vtkio): sample at exactly those nodes.
    let (lo, d) = (lo.as_vec3().as_dvec3(), d as f32 as f64);
    let at: Vec<DVec3> = (0..n[2])
        .flat_map(|k| {
            (0..n[1]).flat_map(move |j| {
                (0..n[0]).map(move |i| lo + DVec3::new(i as f64, j as f64, k as f64) * d)
            })
        })
        .collect();
    let s = sample_all(&fields, &at);
    let inside = s.iter().filter(|s| s.inside).count();
    let principal: Vec<([f64; 3], [DVec3; 3])> = s
        .iter()
        .map(|s| {
            if s.inside {
                s.a2.principal()
            } else {
                ([f64::NAN; 3], [DVec3::NAN; 3])
            }
        })
        .collect();
    let point = vec![
        Attribute::scalars("inside", 1)
            .with_data(s.iter().map(|s| s.inside as u8).collect::<Vec<u8>>()),
        Attribute::scalars("fill", 1).with_data(s.iter().map(|s| s.fill).collect::<Vec<f64>>()),
        Attribute::vectors("velocity").with_data(
            s.iter()
                .flat_map(|s| s.velocity.to_array())
                .collect::<Vec<f64>>(),
        ),
        Attribute::scalars("speed", 1)
            .with_data(s.iter().map(|s| s.velocity.length()).collect::<Vec<f64>>()),
        Attribute::scalars("pressure", 1)
            .with_data(s.iter().map(|s| s.pressure).collect::<Vec<f64>>()),
        Attribute::scalars("a2", 6)
            .with_data(s.iter().flat_map(|s| s.a2.to_array()).collect::<Vec<f64>>()),
        Attribute::scalars("a2_eigenvalues", 3)
            .with_data(principal.iter().flat_map(|p| p.0).collect::<Vec<f64>>()),
        Attribute::vectors("a2_principal_1").with_data(
            principal
                .iter()
                .flat_map(|p| p.1[0].to_array())
                .collect::<Vec<f64>>(),
        ),
    ];
    let extent = Extent::Ranges([
        0..=(n[0] as i32 - 1),
        0..=(n[1] as i32 - 1),
        0..=(n[2] as i32 - 1),
    ]);
    let vtk = Vtk {
        version: Version::new_xml(1, 0),
        title: format!(
            "fibersph grid t = {:e} s snapshot {}",
            snap.time, snap.index
        ),
        byte_order: ByteOrder::LittleEndian,
        file_path: None,
        data: DataSet::ImageData {
            extent: extent.clone(),
            origin: lo.as_vec3().to_array(),
            spacing: [d as f32; 3],
            meta: None,
            pieces: vec![Piece::Inline(Box::new(ImageDataPiece {
                extent,
                data: Attributes {
                    point,
                    cell: Vec::new(),
                },
            }))],
        },
    };
    write_atomic(out, |w| {
        vtk.write_xml(w)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })?;
    Ok((n, inside))
}
