#!/usr/bin/env bash
# Cost per particle-step from 1e4 to 1e6 particles (anisotropic, 8 fibers, Wendland C2,
# h_factor 1.3, f64): prints a Markdown table of `fibersph bench` medians over REPEAT runs.
# Usage: scripts/scaling.sh [STEPS] [REPEAT]
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-10}
repeat=${2:-3}
cargo build --release --quiet
bin=target/release/fibersph
echo "| particles | neighbours | ns per particle-step (median of $repeat) | pair interactions/s | gradient | material | forces |"
echo "| --- | --- | --- | --- | --- | --- | --- |"
for n in 10000 20000 50000 100000 200000 500000 1000000; do
    for r in $(seq "$repeat"); do
        "$bin" bench --particles "$n" --steps "$steps" --json
    done | python3 scripts/scaling_table.py
done
