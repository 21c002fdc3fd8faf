#!/usr/bin/env python3
"""Opens a fibersph snapshot with h5py and draws the fiber orientation map seen from below:
each particle of the lowest quarter of the height coloured by the in-plane orientation strength
|p2| = sqrt((a11 - a22)^2 + 4 a12^2) (0: planar random, 1: aligned), with a tick along the
principal in-plane fiber direction.

usage: orientation_map.py SNAPSHOT.h5 [OUT.png]
"""
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

path = sys.argv[1]
out = sys.argv[2] if len(sys.argv) > 2 else path.replace(".h5", "-orientation.png")
with h5py.File(path, "r") as f:
    x = f["particles/position"][()]
    a2 = f["particles/a2"][()]  # xx, yy, zz, yz, xz, xy
    t = float(f.attrs["time"])
bottom = x[:, 2] <= np.quantile(x[:, 2], 0.25)
a11, a22, a12 = a2[bottom, 0], a2[bottom, 1], a2[bottom, 5]
p2 = np.sqrt((a11 - a22) ** 2 + 4 * a12**2)
angle = 0.5 * np.arctan2(2 * a12, a11 - a22)
xb = x[bottom] * 1e3  # mm
fig, ax = plt.subplots(figsize=(6, 5.2))
sc = ax.scatter(xb[:, 0], xb[:, 1], c=p2, s=8, cmap="viridis", vmin=0, vmax=1)
ax.quiver(xb[:, 0], xb[:, 1], np.cos(angle), np.sin(angle), headwidth=0, headlength=0,
          headaxislength=0, pivot="middle", scale=60, width=0.002, color="w", alpha=0.7)
ax.set_aspect("equal")
ax.set_xlabel("x1 (mm)")
ax.set_ylabel("x2 (mm)")
ax.set_title(f"fiber orientation, bottom view, t = {t:.3g} s")
fig.colorbar(sc, ax=ax, label="|p2| (in-plane orientation strength)")
fig.savefig(out, dpi=120, bbox_inches="tight")
print(f"wrote {out}")
