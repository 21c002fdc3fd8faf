//! HDF5 particle snapshots (DESIGN §8), written with the pure-Rust `hdf5-pure` crate, and read
//! back for restarts and exports.
//!
//! Layout of `DIR/snapshots/NNNNNN.h5` (N particles, N_p fibers each, N_w walls; SI units):
//!
//! | path | shape | content |
//! |---|---|---|
//! | `/particles/position` | N×3 f64 | m |
//! | `/particles/velocity` | N×3 f64 | m/s |
//! | `/particles/pressure` | N f64 | Pa, positive in compression |
//! | `/particles/density` | N f64 | kg/m³ |
//! | `/particles/stress` | N×6 f64 | deviatoric stress τ, Pa, order xx, yy, zz, yz, xz, xy |
//! | `/particles/a2` | N×6 f64 | orientation tensor Σ w p⊗p, same order (zero without fibers) |
//! | `/particles/a2_eigenvalues` | N×3 f64 | a2's eigenvalues, largest first |
//! | `/particles/a2_principal` | N×3×3 f64 | `[i, k, :]`: the unit eigenvector of eigenvalue k |
//! | `/particles/fiber_direction` | N×N_p×3 f64 | unit-free (only with fibers) |
//! | `/particles/fiber_weight` | N×N_p f64 | (only with fibers) |
//! | `/particles/id` | N u64 | stable particle ids |
//! | `/topology/vertices` | N×1 u64 | 0..N−1, one vertex cell per particle (for XDMF readers) |
//! | `/walls/displacement` | N_w×3 f64 | each wall's translation from its scene pose, m |
//! | `/restart/*` | | the rest of the integrator state, for `run --restart` |
//!
//! Root attributes: `time` (s), `step`, `scene` (the resolved scene TOML), `fibersph_version`,
//! `format` (= [`FORMAT`]), `snapshot_index`, `fibers_per_particle`, `wall_names`.
//!
//! Every dataset is stored chunked with HDF5's Fletcher32 checksum filter (h5py and the HDF5
//! library verify it too); [`Snapshot::read`] reads every dataset, so a flipped byte in any of
//! them is a named error naming the dataset.

use crate::error::{Error, Result};
use crate::material::Sym3;
use crate::output::write_atomic;
use crate::sph::particles::Particles;
use crate::sph::solver::BuildState;
use crate::walls::ForceState;
use glam::{DMat3, DVec3};
use hdf5_pure::{AttrValue, File, FileBuilder};
use std::path::{Path, PathBuf};

/// The `format` attribute of a fibersph snapshot; a file without it is foreign.
pub const FORMAT: &str = "fibersph-snapshot-1";

/// Everything a snapshot holds.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// Simulated time, s.
    pub time: f64,
    pub step: u64,
    /// Sequence number of the snapshot in its run (the file name).
    pub index: u64,
    /// The resolved scene TOML the run used.
    pub scene: String,
    pub version: String,
    pub particles: Particles,
    pub wall_names: Vec<String>,
    /// Each wall's displacement from its scene pose, m.
    pub wall_displacement: Vec<DVec3>,
    /// Each wall's force-control state (zero for other motions).
    pub wall_force_state: Vec<ForceState>,
    /// Run counters: leaks, wall corrections, list rebuilds.
    pub leaks: u64,
    pub wall_corrections: u64,
    pub rebuilds: u64,
    /// History rows so far (numeric columns, see `crate::sim::history`), row-major, `history_width` wide.
    pub history: Vec<f64>,
    pub history_width: usize,
    /// What the run's lists were built from, in a snapshot a signal stopped the run at (off
    /// its schedule): a restart rebuilds them from it, not anew, and so continues the run
    /// bitwise; it writes the next scheduled snapshot under this one's index. None for a
    /// snapshot on the run's schedule (the run rebuilt its lists as it wrote it).
    pub build: Option<BuildState>,
}

/// Force-control states as rows (travel m, speed m/s), and a row back.
fn flat_force_state(v: &[ForceState]) -> Vec<f64> {
    v.iter().flat_map(|s| [s.travel, s.speed]).collect()
}

fn force_state(c: &[f64]) -> ForceState {
    ForceState {
        travel: c[0],
        speed: c[1],
    }
}

/// The file of snapshot `index` in run folder `dir`.
pub fn snapshot_path(dir: &Path, index: u64) -> PathBuf {
    dir.join("snapshots").join(format!("{index:06}.h5"))
}

/// Vectors as a flat row-major N×3 array.
pub fn flat3(v: &[DVec3]) -> Vec<f64> {
    v.iter().flat_map(|x| x.to_array()).collect()
}

/// Symmetric tensors as a flat row-major N×6 array (xx, yy, zz, yz, xz, xy).
pub fn flat6(v: &[Sym3]) -> Vec<f64> {
    v.iter().flat_map(|x| x.to_array()).collect()
}

/// The orientation tensor a2 of every particle (zero without fibers).
pub fn orientation(p: &Particles) -> Vec<Sym3> {
    (0..p.len())
        .map(|i| {
            if p.np > 0 {
                p.fibers(i).a2()
            } else {
                Sym3::ZERO
            }
        })
        .collect()
}

/// Every particle's a2 eigenvalues (N×3, largest first) and unit eigenvectors (N×3×3, row k
/// the eigenvector of eigenvalue k, signs as [`Sym3::principal`]), flat row-major.
pub fn principal_axes(a2: &[Sym3]) -> (Vec<f64>, Vec<f64>) {
    let mut eig = Vec::with_capacity(3 * a2.len());
    let mut vec = Vec::with_capacity(9 * a2.len());
    for a in a2 {
        let (l, e) = a.principal();
        eig.extend(l);
        for v in e {
            vec.extend(v.to_array());
        }
    }
    (eig, vec)
}

impl Snapshot {
    /// A snapshot file's bytes per particle with `np` fibers and `nw` walls: the datasets of
    /// [`Self::to_bytes`] (position, velocity, acceleration 3 × 24; pressure, density, mass,
    /// reference density, λ_max 5 × 8; stress and a2 2 × 48; a2's eigenvalues 24 and
    /// eigenvectors 72; the velocity gradient 72; id and vertex 2 × 8; the fibers' directions
    /// and weights 32 np; the stick fractions 8 nw).
    pub fn bytes_per_particle(np: usize, nw: usize) -> usize {
        3 * 24 + 5 * 8 + 2 * 48 + 24 + 72 + 72 + 2 * 8 + 32 * np + 8 * nw
    }

    /// The HDF5 bytes of this snapshot.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let p = &self.particles;
        let n = p.len() as u64;
        let np = p.np as u64;
        let mut b = FileBuilder::new();
        b.set_attr("time", AttrValue::F64(self.time));
        b.set_attr("step", AttrValue::U64(self.step));
        b.set_attr("snapshot_index", AttrValue::U64(self.index));
        b.set_attr("scene", AttrValue::String(self.scene.clone()));
        b.set_attr("fibersph_version", AttrValue::String(self.version.clone()));
        b.set_attr("format", AttrValue::String(FORMAT.into()));
        b.set_attr("fibers_per_particle", AttrValue::U64(np));
        b.set_attr("wall_names", AttrValue::String(self.wall_names.join("\n")));

        let mut g = b.create_group("particles");
        g.create_dataset("position")
            .with_fletcher32()
            .with_f64_data(&flat3(&p.x))
            .with_shape(&[n, 3])
            .set_attr("units", AttrValue::String("m".into()));
        g.create_dataset("velocity")
            .with_fletcher32()
            .with_f64_data(&flat3(&p.v))
            .with_shape(&[n, 3])
            .set_attr("units", AttrValue::String("m/s".into()));
        g.create_dataset("pressure")
            .with_fletcher32()
            .with_f64_data(&p.p)
            .with_shape(&[n])
            .set_attr("units", AttrValue::String("Pa".into()));
        g.create_dataset("density")
            .with_fletcher32()
            .with_f64_data(&p.rho)
            .with_shape(&[n])
            .set_attr("units", AttrValue::String("kg/m^3".into()));
        g.create_dataset("stress")
            .with_fletcher32()
            .with_f64_data(&flat6(&p.tau))
            .with_shape(&[n, 6])
            .set_attr(
                "units",
                AttrValue::String("Pa; xx, yy, zz, yz, xz, xy".into()),
            );
        let a2 = orientation(p);
        g.create_dataset("a2")
            .with_fletcher32()
            .with_f64_data(&flat6(&a2))
            .with_shape(&[n, 6])
            .set_attr(
                "units",
                AttrValue::String("1; xx, yy, zz, yz, xz, xy".into()),
            );
        let (eig, principal) = principal_axes(&a2);
        g.create_dataset("a2_eigenvalues")
            .with_fletcher32()
            .with_f64_data(&eig)
            .with_shape(&[n, 3])
            .set_attr(
                "units",
                AttrValue::String("1; a2's eigenvalues, largest first".into()),
            );
        g.create_dataset("a2_principal")
            .with_fletcher32()
            .with_f64_data(&principal)
            .with_shape(&[n, 3, 3])
            .set_attr(
                "units",
                AttrValue::String(
                    "1; [i, k, :] is the unit eigenvector of a2_eigenvalues[i, k]".into(),
                ),
            );
        if np > 0 {
            g.create_dataset("fiber_direction")
                .with_fletcher32()
                .with_f64_data(&flat3(&p.fiber_dir))
                .with_shape(&[n, np, 3]);
            g.create_dataset("fiber_weight")
                .with_fletcher32()
                .with_f64_data(&p.fiber_w)
                .with_shape(&[n, np]);
        }
        g.create_dataset("id")
            .with_fletcher32()
            .with_u64_data(&p.id)
            .with_shape(&[n]);
        b.add_group(g.finish());
        // One vertex cell per particle, for readers that want the topology spelled out.
        let mut topo = b.create_group("topology");
        topo.create_dataset("vertices")
            .with_fletcher32()
            .with_u64_data(&(0..n).collect::<Vec<u64>>())
            .with_shape(&[n, 1]);
        b.add_group(topo.finish());

        let nw = self.wall_names.len() as u64;
        let mut w = b.create_group("walls");
        if nw > 0 {
            w.create_dataset("displacement")
                .with_fletcher32()
                .with_f64_data(&flat3(&self.wall_displacement))
                .with_shape(&[nw, 3])
                .set_attr("units", AttrValue::String("m".into()));
            let fs = flat_force_state(&self.wall_force_state);
            w.create_dataset("force_state")
                .with_fletcher32()
                .with_f64_data(&fs)
                .with_shape(&[nw, 2])
                .set_attr("units", AttrValue::String("travel m, speed m/s".into()));
        }
        b.add_group(w.finish());

        let mut r = b.create_group("restart");
        r.set_attr("leaks", AttrValue::U64(self.leaks));
        r.set_attr("wall_corrections", AttrValue::U64(self.wall_corrections));
        r.set_attr("rebuilds", AttrValue::U64(self.rebuilds));
        if let Some(bs) = &self.build {
            r.set_attr("stopped", AttrValue::U64(1));
            r.set_attr("build_time", AttrValue::F64(bs.time));
            r.set_attr(
                "rebuilds_since_reorder",
                AttrValue::U64(bs.rebuilds_since_reorder.into()),
            );
            r.create_dataset("build_position")
                .with_fletcher32()
                .with_f64_data(&flat3(&bs.x))
                .with_shape(&[n, 3]);
            r.create_dataset("lambda_min")
                .with_fletcher32()
                .with_f64_data(&bs.lambda_min)
                .with_shape(&[n]);
            if nw > 0 {
                let fs = flat_force_state(&bs.wall_force_state);
                r.create_dataset("build_force_state")
                    .with_fletcher32()
                    .with_f64_data(&fs)
                    .with_shape(&[nw, 2]);
            }
        }
        r.create_dataset("mass")
            .with_fletcher32()
            .with_f64_data(&p.m)
            .with_shape(&[n]);
        r.create_dataset("reference_density")
            .with_fletcher32()
            .with_f64_data(&p.rho0)
            .with_shape(&[n]);
        r.create_dataset("acceleration")
            .with_fletcher32()
            .with_f64_data(&flat3(&p.a))
            .with_shape(&[n, 3]);
        let l: Vec<f64> = p.l.iter().flat_map(|m| m.to_cols_array()).collect();
        r.create_dataset("velocity_gradient")
            .with_fletcher32()
            .with_f64_data(&l)
            .with_shape(&[n, 9]);
        r.create_dataset("lambda_max")
            .with_fletcher32()
            .with_f64_data(&p.lambda_max)
            .with_shape(&[n]);
        if nw > 0 {
            r.create_dataset("wall_beta")
                .with_fletcher32()
                .with_f64_data(&p.wall_beta)
                .with_shape(&[n, nw]);
        }
        let rows = self
            .history
            .len()
            .checked_div(self.history_width)
            .unwrap_or(0) as u64;
        if rows > 0 {
            r.create_dataset("history")
                .with_fletcher32()
                .with_f64_data(&self.history)
                .with_shape(&[rows, self.history_width as u64]);
        }
        b.add_group(r.finish());
        b.finish().map_err(|e| Error::Hdf5 {
            message: e.to_string(),
        })
    }

    /// Writes the snapshot atomically (temporary name, then rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        write_atomic(path, |w| {
            let (head, tail) = bytes.split_at(bytes.len() / 2);
            w.write_all(head)?;
            // The reliability tests' fault in the middle of a snapshot's write.
            if let Some(fault) = crate::error::injected_fault("snapshot", self.step) {
                w.flush()?;
                panic!("{fault}");
            }
            w.write_all(tail)
        })
    }

    /// Reads a snapshot; a truncated, foreign or inconsistent file is a named error.
    pub fn read(path: &Path) -> Result<Snapshot> {
        let bad = |what: String| Error::Snapshot {
            path: path.to_path_buf(),
            message: what,
        };
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let file =
            File::from_bytes(bytes).map_err(|e| bad(format!("not a readable HDF5 file ({e})")))?;
        let attrs = file
            .root()
            .attrs()
            .map_err(|e| bad(format!("root attributes unreadable ({e})")))?;
        let string = |name: &str| -> Result<String> {
            match attrs.get(name) {
                Some(AttrValue::String(s)) | Some(AttrValue::AsciiString(s)) => Ok(s.clone()),
                Some(_) => Err(bad(format!("root attribute `{name}` is not a string"))),
                None => Err(bad(format!("root attribute `{name}` is missing"))),
            }
        };
        let format = string("format").map_err(|_| {
            bad(format!(
                "not a fibersph snapshot (no root attribute format = \"{FORMAT}\")"
            ))
        })?;
        if format != FORMAT {
            return Err(bad(format!(
                "snapshot format `{format}` is not supported (expected `{FORMAT}`)"
            )));
        }
        let uint = |name: &str| -> Result<u64> {
            match attrs.get(name) {
                Some(AttrValue::U64(v)) => Ok(*v),
                Some(AttrValue::I64(v)) if *v >= 0 => Ok(*v as u64),
                _ => Err(bad(format!(
                    "root attribute `{name}` is missing or not an integer"
                ))),
            }
        };
        let time = match attrs.get("time") {
            Some(AttrValue::F64(t)) => *t,
            _ => {
                return Err(bad(
                    "root attribute `time` is missing or not a number".into()
                ))
            }
        };
        let step = uint("step")?;
        let index = uint("snapshot_index")?;
        let np = uint("fibers_per_particle")? as usize;
        let scene = string("scene")?;
        let version = string("fibersph_version")?;
        let wall_names: Vec<String> = {
            let s = string("wall_names")?;
            if s.is_empty() {
                Vec::new()
            } else {
                s.split('\n').map(str::to_string).collect()
            }
        };
        let nw = wall_names.len();

        let f64s = |name: &str, shape: &[u64]| -> Result<Vec<f64>> {
            let ds = file
                .dataset(name)
                .map_err(|e| bad(format!("dataset `/{name}` is missing ({e})")))?;
            let got = ds
                .shape()
                .map_err(|e| bad(format!("dataset `/{name}`: {e}")))?;
            if got != shape {
                return Err(bad(format!(
                    "dataset `/{name}` has shape {got:?}, expected {shape:?}"
                )));
            }
            let data = ds
                .read_f64()
                .map_err(|e| bad(format!("dataset `/{name}` unreadable ({e})")))?;
            let want: u64 = shape.iter().product();
            if data.len() as u64 != want {
                return Err(bad(format!(
                    "dataset `/{name}` holds {} values, its shape {shape:?} {want}",
                    data.len()
                )));
            }
            Ok(data)
        };
        let id_ds = file
            .dataset("particles/id")
            .map_err(|e| bad(format!("dataset `/particles/id` is missing ({e})")))?;
        let id = id_ds
            .read_u64()
            .map_err(|e| bad(format!("dataset `/particles/id` unreadable ({e})")))?;
        let n = id.len() as u64;
        let vec3 = |v: Vec<f64>| -> Vec<DVec3> {
            v.chunks_exact(3)
                .map(|c| DVec3::new(c[0], c[1], c[2]))
                .collect()
        };
        let sym = |v: Vec<f64>| -> Vec<Sym3> {
            v.chunks_exact(6)
                .map(|c| Sym3::from_array([c[0], c[1], c[2], c[3], c[4], c[5]]))
                .collect()
        };
        let npu = np as u64;
        let (fiber_dir, fiber_w) = if np > 0 {
            (
                vec3(f64s("particles/fiber_direction", &[n, npu, 3])?),
                f64s("particles/fiber_weight", &[n, npu])?,
            )
        } else {
            (Vec::new(), Vec::new())
        };
        let l: Vec<DMat3> = f64s("restart/velocity_gradient", &[n, 9])?
            .chunks_exact(9)
            .map(DMat3::from_cols_slice)
            .collect();
        let wall_beta = if nw > 0 {
            f64s("restart/wall_beta", &[n, nw as u64])?
        } else {
            Vec::new()
        };
        let particles = Particles {
            x: vec3(f64s("particles/position", &[n, 3])?),
            v: vec3(f64s("particles/velocity", &[n, 3])?),
            m: f64s("restart/mass", &[n])?,
            rho: f64s("particles/density", &[n])?,
            rho0: f64s("restart/reference_density", &[n])?,
            tau: sym(f64s("particles/stress", &[n, 6])?),
            p: f64s("particles/pressure", &[n])?,
            fiber_dir,
            fiber_w,
            np,
            id,
            lambda_max: f64s("restart/lambda_max", &[n])?,
            // Recomputed from the fibers by the rebuild that every resume starts with.
            lambda_min: vec![0.0; n as usize],
            a: vec3(f64s("restart/acceleration", &[n, 3])?),
            l,
            wall_beta,
            walls: nw,
        };
        let (wall_displacement, wall_force_state) = if nw > 0 {
            let fs = f64s("walls/force_state", &[nw as u64, 2])?;
            (
                vec3(f64s("walls/displacement", &[nw as u64, 3])?),
                fs.chunks_exact(2).map(force_state).collect(),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        let rattrs = file
            .group("restart")
            .and_then(|g| g.attrs())
            .map_err(|e| bad(format!("group `/restart` unreadable ({e})")))?;
        let counter = |name: &str| -> Result<u64> {
            match rattrs.get(name) {
                Some(AttrValue::U64(v)) => Ok(*v),
                _ => Err(bad(format!("attribute `/restart/{name}` is missing"))),
            }
        };
        // Every dataset is stored with HDF5's Fletcher32 checksum filter, which reading
        // verifies: a flipped byte is the error of the dataset that holds it. The derived
        // datasets a restart does not read are read here for that check alone (where the file
        // has them: a2's eigenpairs came on 2026-12-23).
        for name in [
            "particles/a2",
            "particles/a2_eigenvalues",
            "particles/a2_principal",
            "topology/vertices",
        ] {
            let Ok(ds) = file.dataset(name) else {
                continue;
            };
            let read = if name.starts_with("topology") {
                ds.read_u64().map(drop)
            } else {
                ds.read_f64().map(drop)
            };
            read.map_err(|e| bad(format!("dataset `/{name}` unreadable ({e})")))?;
        }
        let (history, history_width) = match file.dataset("restart/history") {
            Ok(ds) => {
                let shape = ds
                    .shape()
                    .map_err(|e| bad(format!("dataset `/restart/history`: {e}")))?;
                if shape.len() != 2 {
                    return Err(bad("dataset `/restart/history` is not 2-D".into()));
                }
                let data = ds
                    .read_f64()
                    .map_err(|e| bad(format!("dataset `/restart/history` unreadable ({e})")))?;
                if data.len() as u64 != shape[0] * shape[1] || shape[1] == 0 {
                    return Err(bad(format!(
                        "dataset `/restart/history` holds {} values, its shape {shape:?}",
                        data.len()
                    )));
                }
                (data, shape[1] as usize)
            }
            Err(_) => (Vec::new(), 0),
        };
        let build = match rattrs.get("stopped") {
            None => None,
            Some(AttrValue::U64(1)) => {
                let build_time = match rattrs.get("build_time") {
                    Some(AttrValue::F64(t)) => *t,
                    _ => return Err(bad("attribute `/restart/build_time` is missing".into())),
                };
                let since = match rattrs.get("rebuilds_since_reorder") {
                    Some(AttrValue::U64(v)) if *v <= u64::from(u32::MAX) => *v as u32,
                    _ => {
                        return Err(bad(
                            "attribute `/restart/rebuilds_since_reorder` is missing".into(),
                        ))
                    }
                };
                let wall_force_state = if nw > 0 {
                    f64s("restart/build_force_state", &[nw as u64, 2])?
                        .chunks_exact(2)
                        .map(force_state)
                        .collect()
                } else {
                    Vec::new()
                };
                Some(BuildState {
                    x: vec3(f64s("restart/build_position", &[n, 3])?),
                    time: build_time,
                    wall_force_state,
                    lambda_min: f64s("restart/lambda_min", &[n])?,
                    lambda_max: particles.lambda_max.clone(),
                    rebuilds_since_reorder: since,
                })
            }
            Some(_) => return Err(bad("attribute `/restart/stopped` is not 1".into())),
        };
        Ok(Snapshot {
            time,
            step,
            index,
            scene,
            version,
            particles,
            wall_names,
            wall_displacement,
            wall_force_state,
            leaks: counter("leaks")?,
            wall_corrections: counter("wall_corrections")?,
            rebuilds: counter("rebuilds")?,
            history,
            history_width,
            build,
        })
    }
}

/// The snapshots of run folder `dir`, by index.
pub fn list_snapshots(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut out: Vec<(u64, PathBuf)> = std::fs::read_dir(dir.join("snapshots"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            let stem = p.file_stem()?.to_str()?;
            (p.extension()? == "h5" && stem.len() == 6)
                .then(|| stem.parse().ok().map(|k| (k, p.clone())))
                .flatten()
        })
        .collect();
    out.sort();
    out
}

/// [`list_snapshots`], with a folder that has none a named error (bad input).
pub fn require_snapshots(dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let list = list_snapshots(dir);
    if list.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no snapshots (expected {}/snapshots/NNNNNN.h5)",
            dir.display(),
            dir.display()
        )));
    }
    Ok(list)
}

/// Writes `DIR/fibersph.xdmf`: an XDMF 3 temporal collection of the snapshots `list`
/// ((index, time, particles)), each a poly-vertex grid whose attributes point at the HDF5
/// datasets, so that ParaView's XDMF reader opens the series directly.
pub fn write_xdmf(dir: &Path, list: &[(u64, f64, usize, usize)]) -> Result<()> {
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n  <Domain>\n");
    s.push_str(
        "    <Grid Name=\"fibersph\" GridType=\"Collection\" CollectionType=\"Temporal\">\n",
    );
    for &(k, t, n, np) in list {
        let file = format!("snapshots/{k:06}.h5");
        let item = |dims: &str, path: &str| {
            format!("<DataItem Dimensions=\"{dims}\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">{file}:{path}</DataItem>")
        };
        s.push_str(&format!(
            "      <Grid Name=\"step{k:06}\" GridType=\"Uniform\">\n"
        ));
        s.push_str(&format!("        <Time Value=\"{t:.17e}\"/>\n"));
        s.push_str(&format!(
            "        <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{n}\" NodesPerElement=\"1\"><DataItem Dimensions=\"{n} 1\" NumberType=\"UInt\" Precision=\"8\" Format=\"HDF\">{file}:/topology/vertices</DataItem></Topology>\n"
        ));
        s.push_str(&format!(
            "        <Geometry GeometryType=\"XYZ\">{}</Geometry>\n",
            item(&format!("{n} 3"), "/particles/position")
        ));
        let mut attr = |name: &str, kind: &str, dims: String, path: &str| {
            s.push_str(&format!(
                "        <Attribute Name=\"{name}\" AttributeType=\"{kind}\" Center=\"Node\">{}</Attribute>\n",
                item(&dims, path)
            ));
        };
        attr(
            "velocity",
            "Vector",
            format!("{n} 3"),
            "/particles/velocity",
        );
        attr("pressure", "Scalar", format!("{n}"), "/particles/pressure");
        attr("density", "Scalar", format!("{n}"), "/particles/density");
        attr("stress", "Tensor6", format!("{n} 6"), "/particles/stress");
        attr("a2", "Tensor6", format!("{n} 6"), "/particles/a2");
        attr(
            "a2_eigenvalues",
            "Vector",
            format!("{n} 3"),
            "/particles/a2_eigenvalues",
        );
        if np > 0 {
            attr(
                "fiber_weight",
                "Matrix",
                format!("{n} {np}"),
                "/particles/fiber_weight",
            );
        }
        s.push_str(&format!(
            "        <Attribute Name=\"id\" AttributeType=\"Scalar\" Center=\"Node\"><DataItem Dimensions=\"{n}\" NumberType=\"UInt\" Precision=\"8\" Format=\"HDF\">{file}:/particles/id</DataItem></Attribute>\n"
        ));
        s.push_str("      </Grid>\n");
    }
    s.push_str("    </Grid>\n  </Domain>\n</Xdmf>\n");
    write_atomic(&dir.join("fibersph.xdmf"), |w| w.write_all(s.as_bytes()))
}
