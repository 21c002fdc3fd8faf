//! `fibersph export vtk`: one VTK XML unstructured grid (`.vtu`, written by vtkio) per HDF5
//! snapshot, every field as point data on vertex cells, plus a ParaView `.pvd` series file.

use crate::error::{Error, Result};
use crate::output::snapshot::{
    flat3, flat6, orientation, principal_axes, require_snapshots, Snapshot,
};
use crate::output::write_atomic;
use std::path::{Path, PathBuf};
use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, UnstructuredGridPiece, Version,
    VertexNumbers, Vtk,
};

/// The `.vtu` model of one snapshot.
pub fn snapshot_vtk(s: &Snapshot) -> Vtk {
    let p = &s.particles;
    let n = p.len();
    let a2 = orientation(p);
    let (eig, principal) = principal_axes(&a2);
    let axis = |k: usize| -> Vec<f64> {
        principal
            .chunks_exact(9)
            .flat_map(|e| e[3 * k..3 * k + 3].to_vec())
            .collect()
    };
    let mut point = vec![
        Attribute::vectors("velocity").with_data(flat3(&p.v)),
        Attribute::scalars("pressure", 1).with_data(p.p.clone()),
        Attribute::scalars("density", 1).with_data(p.rho.clone()),
        Attribute::scalars("stress", 6).with_data(flat6(&p.tau)),
        Attribute::scalars("a2", 6).with_data(flat6(&a2)),
        Attribute::scalars("a2_eigenvalues", 3).with_data(eig),
        Attribute::vectors("a2_principal_1").with_data(axis(0)),
        Attribute::vectors("a2_principal_2").with_data(axis(1)),
        Attribute::vectors("a2_principal_3").with_data(axis(2)),
        Attribute::scalars("id", 1).with_data(p.id.clone()),
    ];
    if p.np > 0 {
        point.push(Attribute::scalars("fiber_weight", p.np as u32).with_data(p.fiber_w.clone()));
        point.push(
            Attribute::scalars("fiber_direction", 3 * p.np as u32).with_data(flat3(&p.fiber_dir)),
        );
    }
    Vtk {
        version: Version::new_xml(1, 0),
        title: format!("fibersph t = {:e} s step {}", s.time, s.step),
        byte_order: ByteOrder::LittleEndian,
        file_path: None,
        data: DataSet::inline(UnstructuredGridPiece {
            points: flat3(&p.x).into(),
            cells: Cells {
                cell_verts: VertexNumbers::XML {
                    connectivity: (0..n as u64).collect(),
                    offsets: (1..=n as u64).collect(),
                },
                types: vec![CellType::Vertex; n],
            },
            data: Attributes {
                point,
                cell: Vec::new(),
            },
        }),
    }
}

/// Writes `out/NNNNNN.vtu` for every snapshot of run folder `dir` and `out/fibersph.pvd`.
/// Returns the files written.
pub fn export(dir: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let list = require_snapshots(dir)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let mut written = Vec::new();
    let mut series = Vec::new();
    for (k, path) in &list {
        let snap = Snapshot::read(path)?;
        let vtu = out.join(format!("{k:06}.vtu"));
        let model = snapshot_vtk(&snap);
        write_atomic(&vtu, |w| {
            model
                .write_xml(w)
                .map_err(|e| std::io::Error::other(e.to_string()))
        })?;
        series.push((snap.time, format!("{k:06}.vtu")));
        written.push(vtu);
    }
    let mut pvd = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (t, f) in &series {
        pvd.push_str(&format!(
            "    <DataSet timestep=\"{t:.17e}\" group=\"\" part=\"0\" file=\"{f}\"/>\n"
        ));
    }
    pvd.push_str("  </Collection>\n</VTKFile>\n");
    let pvd_path = out.join("fibersph.pvd");
    write_atomic(&pvd_path, |w| w.write_all(pvd.as_bytes()))?;
    written.push(pvd_path);
    Ok(written)
}
