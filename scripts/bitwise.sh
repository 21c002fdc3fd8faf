#!/usr/bin/env bash
# Bitwise regression check of the particle solver: runs every shipped particle scene (short
# variants of the ones that take minutes, plus variants that reach the other kernel and the
# optional stabilisers), and compares each run's summary.json (less its timing fields) and the
# bytes of its final HDF5 snapshot with the records in scripts/bitwise/.
#
# usage: scripts/bitwise.sh check     compare with the records (exit 1 on any difference)
#        scripts/bitwise.sh record    rewrite the records (only for a change meant to change
#                                     numbers; say so in its commit)
# A code change that only restructures must pass `check` unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-check}
case "$mode" in check | record) ;; *) echo "usage: $0 check|record" >&2; exit 2 ;; esac
# The binary the test tiers build (`cargo test` links target/release/fibersph with the dev
# dependencies' features unified in, serde's and either's among them): `cargo build` would build
# the crate a second time, with the other feature set, for the same numbers.
cargo test --release --no-run -q
bin=target/release/fibersph
work=target/bitwise
rec=scripts/bitwise
rm -rf "$work"
mkdir -p "$work" "$rec"

# name | scene | overrides (space-separated --set values)
cases=(
  "shear-wave|shear-wave|"
  "shear-wave-cubic-stabilised|shear-wave|sph.kernel=cubic-spline sph.artificial_viscosity=0.5 sph.density_diffusion=0.1 sph.hourglass=0.3"
  "taylor-green|taylor-green|"
  "at-rest|at-rest|"
  "couette|couette|"
  "couette-coulomb-gravity|couette|walls[0].contact=coulomb walls[0].friction=0.02 sph.gravity=[0,-9.81,0]"
  "poiseuille|poiseuille|"
  "hydrostatic|hydrostatic|"
  "squeeze-flow-short|squeeze-flow|squeeze.h0_over_h=1.1"
  "stefan-squeeze-short|stefan-squeeze|squeeze.h0_over_h=1.05"
  "center-gated-disk-short|center-gated-disk|time.end=0.03"
  "bar-extension-short|tests/scenes/bar-extension.toml|time.end=0.05"
  "plate-step-short|scenes/molds/plate-step.toml|time.end=0.02"
)

status=0
for c in "${cases[@]}"; do
  IFS='|' read -r name scene sets <<<"$c"
  args=()
  for s in $sets; do args+=(--set "$s"); done
  out="$work/$name"
  if ! "$bin" run "$scene" ${args[@]+"${args[@]}"} --quiet --no-report --out "$out" >"$work/$name.log" 2>&1; then
    echo "$name: the run failed"; cat "$work/$name.log"; status=1; continue
  fi
  last=$(ls "$out"/snapshots/*.h5 2>/dev/null | tail -1 || true)
  if [ -z "$last" ]; then
    echo "$name: the run wrote no snapshot"; status=1; continue
  fi
  python3 - "$out/summary.json" "$last" "$work/$name.json" <<'PY'
import hashlib, json, sys
summary, snapshot, dest = sys.argv[1:]
d = json.load(open(summary))
for k in ("wall_seconds", "particle_steps_per_second", "stage_seconds", "threads"):
    d.pop(k, None)
d["final_snapshot"] = snapshot.rsplit("/", 1)[-1]
d["final_snapshot_sha256"] = hashlib.sha256(open(snapshot, "rb").read()).hexdigest()
json.dump(d, open(dest, "w"), indent=1, sort_keys=True)
PY
  if [ "$mode" = record ]; then
    cp "$work/$name.json" "$rec/$name.json"
    echo "$name: recorded"
  elif cmp -s "$work/$name.json" "$rec/$name.json"; then
    echo "$name: bitwise the same"
  else
    echo "$name: DIFFERS from $rec/$name.json"
    diff "$rec/$name.json" "$work/$name.json" | head -20 || true
    status=1
  fi
done
exit $status
