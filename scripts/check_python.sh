#!/usr/bin/env bash
# The Python side of the output, as users meet it: a small run's snapshots read by h5py and
# h5dump, its .vtu export read by meshio, and the orientation-map example drawn with matplotlib.
# Installs h5py, numpy, matplotlib and meshio into .venv (and h5dump from Debian's hdf5-tools
# when it is missing and apt-get is available).
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v h5dump >/dev/null 2>&1; then
    apt-get update -q && apt-get install -y -q hdf5-tools
fi
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/pip install -q h5py numpy matplotlib meshio
run=target/python-check
rm -rf "$run"
# The binary the test tiers build (see scripts/bitwise.sh).
cargo test --release --no-run -q
bin=target/release/fibersph
"$bin" run squeeze-flow --set squeeze.h0_over_h=1.05 --quiet --out "$run"
"$bin" export vtk "$run"
.venv/bin/python scripts/check_snapshots.py "$run"
last=$(ls "$run"/snapshots/*.h5 | tail -1)
.venv/bin/python scripts/orientation_map.py "$last" "$run/orientation.png"
# The structural-analysis exports: a grid read by VTK's reader, points read by numpy.
.venv/bin/pip install -q vtk
"$bin" export grid "$run" --spacing 2e-4 --out "$run/export/grid.vti"
.venv/bin/python scripts/check_export.py nodes "$run/export/grid.vti" "$run/export/nodes.csv"
"$bin" export points "$run" --at "$run/export/nodes.csv" --out "$run/export/points.csv"
.venv/bin/python scripts/check_export.py check "$run/export/grid.vti" "$run/export/points.csv"
