#!/usr/bin/env python3
"""Checks a fibersph run folder with the tools people use on it: h5py and h5dump read every
snapshot dataset with the documented shapes and consistent values, and meshio reads the .vtu
export and the XDMF series with the same values.

usage: check_snapshots.py RUN_DIR   (after `fibersph run ... --out RUN_DIR` and
                                      `fibersph export vtk RUN_DIR`)
"""
import json
import pathlib
import subprocess
import sys
import tempfile

import h5py
import meshio
import numpy as np

SHAPES = {  # dataset: shape as a function of (N, N_p)
    "particles/position": lambda n, p: (n, 3),
    "particles/velocity": lambda n, p: (n, 3),
    "particles/pressure": lambda n, p: (n,),
    "particles/density": lambda n, p: (n,),
    "particles/stress": lambda n, p: (n, 6),
    "particles/a2": lambda n, p: (n, 6),
    "particles/a2_eigenvalues": lambda n, p: (n, 3),
    "particles/a2_principal": lambda n, p: (n, 3, 3),
    "particles/fiber_direction": lambda n, p: (n, p, 3),
    "particles/fiber_weight": lambda n, p: (n, p),
    "particles/id": lambda n, p: (n,),
}


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def h5dump_values(path, dataset):
    """The values of one dataset as h5dump prints them (17 significant digits)."""
    with tempfile.TemporaryDirectory() as tmp:
        data = pathlib.Path(tmp) / "data.txt"
        subprocess.run(
            ["h5dump", "-d", dataset, "-m", "%.17g", "-y", "-w", "0", "-o", str(data), str(path)],
            capture_output=True, text=True, check=True,
        )
        # With -o the values alone go to the file, comma separated.
        text = data.read_text()
    return np.array([float(v) for v in text.replace("\n", ",").split(",") if v.strip()])


def main():
    run = pathlib.Path(sys.argv[1])
    snaps = sorted((run / "snapshots").glob("*.h5"))
    if not snaps:
        fail(f"no snapshots in {run}/snapshots")
    summary = json.loads((run / "summary.json").read_text())
    last_time = -1.0
    for path in snaps:
        with h5py.File(path, "r") as f:
            for a in ("time", "step", "scene", "fibersph_version"):
                if a not in f.attrs:
                    fail(f"{path}: root attribute {a} missing")
            t = float(f.attrs["time"])
            if not t > last_time:
                fail(f"{path}: time {t} does not increase")
            last_time = t
            n = f["particles/id"].shape[0]
            npf = int(f.attrs["fibers_per_particle"])
            for name, shape in SHAPES.items():
                if npf == 0 and "fiber" in name:
                    continue
                if f[name].shape != shape(n, npf):
                    fail(f"{path}: {name} has shape {f[name].shape}, expected {shape(n, npf)}")
                if not np.all(np.isfinite(f[name][()])):
                    fail(f"{path}: {name} is not finite")
            # Every dataset carries the Fletcher32 checksum filter (h5py verifies it as it
            # reads, above).
            unchecked = []
            f.visititems(lambda k, o: unchecked.append(k)
                         if isinstance(o, h5py.Dataset) and not o.fletcher32 else None)
            if unchecked:
                fail(f"{path}: datasets without the Fletcher32 filter: {unchecked}")
            if f["particles/id"].dtype != np.uint64:
                fail(f"{path}: id dtype {f['particles/id'].dtype}")
            ids = f["particles/id"][()]
            if len(np.unique(ids)) != n:
                fail(f"{path}: particle ids are not unique")
            rho = f["particles/density"][()]
            if not np.all(rho > 0):
                fail(f"{path}: non-positive density")
            if npf > 0:
                p = f["particles/fiber_direction"][()]
                w = f["particles/fiber_weight"][()]
                a2 = np.einsum("nk,nki,nkj->nij", w, p, p)
                voigt = np.stack([a2[:, 0, 0], a2[:, 1, 1], a2[:, 2, 2],
                                  a2[:, 1, 2], a2[:, 0, 2], a2[:, 0, 1]], axis=1)
                # a2 is stored from the same directions: equal up to summation rounding.
                if np.abs(voigt - f["particles/a2"][()]).max() > 1e-12:
                    fail(f"{path}: a2 differs from sum w p p")
                # Directions are stretched by the affine update, a2 normalised: trace 1.
                if np.abs(f["particles/a2"][()][:, :3].sum(axis=1) - 1).max() > 1e-12:
                    fail(f"{path}: trace a2 != 1")
            # The principal axes against numpy's (LAPACK) symmetric eigensolver: the same
            # eigenvalues, largest first, and eigenvectors that rebuild a2 (both to round-off
            # of a 3x3 eigenproblem with entries at most 1).
            v = f["particles/a2"][()]
            full = np.empty((n, 3, 3))
            for (i, j), k in {(0, 0): 0, (1, 1): 1, (2, 2): 2, (1, 2): 3, (0, 2): 4, (0, 1): 5}.items():
                full[:, i, j] = v[:, k]
                full[:, j, i] = v[:, k]
            lam = f["particles/a2_eigenvalues"][()]
            vec = f["particles/a2_principal"][()]
            if np.abs(lam - np.linalg.eigvalsh(full)[:, ::-1]).max() > 1e-12:
                fail(f"{path}: a2_eigenvalues differ from numpy's eigvalsh")
            rebuilt = np.einsum("nk,nki,nkj->nij", lam, vec, vec)
            if np.abs(rebuilt - full).max() > 1e-12:
                fail(f"{path}: a2_principal and a2_eigenvalues do not rebuild a2")
            if np.abs(np.einsum("nki,nli->nkl", vec, vec) - np.eye(3)).max() > 1e-12:
                fail(f"{path}: a2_principal is not orthonormal")
            dumped = h5dump_values(path, "/particles/density")
            if not np.array_equal(dumped, rho):
                fail(f"{path}: h5dump and h5py disagree on /particles/density")
            vtu = run / "vtk" / (path.stem + ".vtu")
            if vtu.exists():
                m = meshio.read(vtu)
                if not np.array_equal(m.points, f["particles/position"][()]):
                    fail(f"{vtu}: points differ from the snapshot")
                for name in ("velocity", "stress", "a2", "a2_eigenvalues", "density", "pressure"):
                    got = np.asarray(m.point_data[name]).reshape(f[f"particles/{name}"].shape)
                    if not np.array_equal(got, f[f"particles/{name}"][()]):
                        fail(f"{vtu}: {name} differs from the snapshot")
                for k in range(3):
                    got = np.asarray(m.point_data[f"a2_principal_{k + 1}"])
                    if not np.array_equal(got, f["particles/a2_principal"][()][:, k, :]):
                        fail(f"{vtu}: a2_principal_{k + 1} differs from the snapshot")
            else:
                fail(f"{vtu} missing (run `fibersph export vtk {run}` first)")
    # The XDMF index, read as a time series by meshio's XDMF reader: one step per snapshot,
    # each step's attributes equal to its snapshot's datasets.
    with meshio.xdmf.TimeSeriesReader(run / "fibersph.xdmf") as r:
        points, cells = r.read_points_cells()
        if r.num_steps != len(snaps):
            fail(f"fibersph.xdmf has {r.num_steps} steps for {len(snaps)} snapshots")
        if cells[0].type != "vertex" or len(cells[0].data) != len(points):
            fail("fibersph.xdmf: expected one vertex cell per particle")
        for k, path in enumerate(snaps):
            t, pd, _ = r.read_data(k)
            with h5py.File(path, "r") as f:
                if t != float(f.attrs["time"]):
                    fail(f"fibersph.xdmf step {k}: time {t} != {f.attrs['time']}")
                for name in ("velocity", "pressure", "density", "stress", "a2", "a2_eigenvalues"):
                    if not np.array_equal(pd[name], f[f"particles/{name}"][()]):
                        fail(f"fibersph.xdmf step {k}: {name} differs from {path}")
    if last_time != summary["simulated_time"]:
        fail(f"last snapshot at t = {last_time}, run ended at {summary['simulated_time']}")
    print(f"ok: {len(snaps)} snapshots in {run} read by h5py, h5dump and meshio (.vtu and .xdmf)")


if __name__ == "__main__":
    main()
