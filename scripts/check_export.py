"""The exports a structural analyst and a ParaView user read: `fibersph export grid`'s .vti read
by VTK's own XML reader (the one ParaView uses), `fibersph export points`' CSV read by numpy.
Checks the layout and what the interpolation guarantees: a2's trace is 1 inside the part
(the weights sum to one and every particle's a2 has trace 1), every field is NaN outside, and
the two exports agree at the grid's own nodes.

Usage: check_export.py nodes GRID.vti NODES.csv   (writes every 7th grid node, x, y, z in m)
       check_export.py check GRID.vti POINTS.csv   (POINTS.csv: `export points --at NODES.csv`)"""
import sys

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


STRIDE = 7


def read(grid):
    r = vtk.vtkXMLImageDataReader()
    r.SetFileName(grid)
    r.Update()
    return r.GetOutput()


def nodes(grid, out):
    """Every STRIDE-th node of the grid, placed as fibersph placed it: f32 origin and spacing
    (as the .vti stores them), the sum in f64."""
    im = read(grid)
    dims = im.GetDimensions()
    o = np.float32(im.GetOrigin()).astype(np.float64)
    d = np.float32(im.GetSpacing()).astype(np.float64)
    k, j, i = np.meshgrid(*(np.arange(n) for n in dims[::-1]), indexing="ij")
    xyz = np.stack([o[0] + i.ravel() * d[0], o[1] + j.ravel() * d[1], o[2] + k.ravel() * d[2]], 1)
    np.savetxt(out, xyz[::STRIDE], delimiter=",", header="x,y,z", comments="", fmt="%.17g")


def main():
    if sys.argv[1] == "nodes":
        nodes(sys.argv[2], sys.argv[3])
        return
    _, _, grid, points = sys.argv[:4]
    im = read(grid)
    dims = im.GetDimensions()
    if min(dims) < 2:
        fail(f"{grid}: dimensions {dims}")
    pd = im.GetPointData()
    arr = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)) for i in range(pd.GetNumberOfArrays())}
    for name, comps in [("inside", 1), ("fill", 1), ("velocity", 3), ("speed", 1),
                        ("pressure", 1), ("a2", 6), ("a2_eigenvalues", 3), ("a2_principal_1", 3)]:
        if name not in arr:
            fail(f"{grid}: no point array {name}")
        got = 1 if arr[name].ndim == 1 else arr[name].shape[1]
        if got != comps or arr[name].shape[0] != np.prod(dims):
            fail(f"{grid}: {name} has shape {arr[name].shape}")
    inside = arr["inside"] == 1
    if not inside.any() or inside.all():
        fail(f"{grid}: {inside.sum()} of {inside.size} points inside")
    if np.abs(arr["a2"][inside, :3].sum(axis=1) - 1).max() > 1e-9:
        fail(f"{grid}: trace a2 != 1 inside")
    if not np.isnan(arr["a2"][~inside]).all() or not np.isnan(arr["pressure"][~inside]).all():
        fail(f"{grid}: fields outside the part are not NaN")
    if (arr["fill"][inside] < 0.5).any() or (arr["fill"][~inside] >= 0.5).any():
        fail(f"{grid}: inside does not follow fill >= 0.5")
    # The same points through `export points`: the node list was written from the grid.
    p = np.genfromtxt(points, delimiter=",", names=True)
    flag = p["inside"] == 1
    if not flag.any():
        fail(f"{points}: no point inside")
    tr = p["a11"][flag] + p["a22"][flag] + p["a33"][flag]
    if np.abs(tr - 1).max() > 1e-8:
        fail(f"{points}: trace a2 != 1 inside")
    if not np.isnan(p["a11"][~flag]).all():
        fail(f"{points}: outside points carry values")
    ids = np.arange(0, np.prod(dims), STRIDE)
    if (p["inside"] != arr["inside"][ids]).any():
        fail("export points and export grid disagree on inside")
    # The CSV keeps 10 significant digits.
    if np.abs(p["a11"][flag] - arr["a2"][ids[flag], 0]).max() > 1e-9:
        fail("export points and export grid disagree on a11")
    print(f"ok: {grid} ({dims[0]}x{dims[1]}x{dims[2]}, {inside.sum()} inside) read by VTK, "
          f"{points} ({flag.sum()} of {len(flag)} inside) read by numpy")


if __name__ == "__main__":
    main()
