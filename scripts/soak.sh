#!/usr/bin/env bash
# Soak run: a million steps of a small periodic scene (the at-rest box, 6 x 6 x 6 particles,
# Newtonian, one thread, translating at a uniform 11 mm/s through its periodic boundaries:
# about 50 box lengths, with list rebuilds all along), with the process's resident memory sampled every second, then the
# checks: no memory growth (the largest RSS of the run's second half within 1 MiB of its first
# half's), linear momentum conserved to round-off (|P(t) - P(0)| within 1e-10 of M max|v|, the
# momentum the box carries), and no drift of the volume error (its mean over the
# last tenth of the run within 1e-6 of its mean over the second tenth, after the jittered
# lattice has settled). About 20 minutes on the 2-core test machine.
#
# usage: scripts/soak.sh [STEPS]     (default 1000000; the run's time.end follows from its step)
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-1000000}
# The binary the test tiers build (see scripts/bitwise.sh).
cargo test --release --no-run -q
bin=target/release/fibersph
out=target/soak
rm -rf "$out"
mkdir -p "$out"
sets=(--set 'geometry.max=[0.006, 0.006, 0.006]' --set 'material.model="newtonian"'
      --set material.viscosity=10.0 --set 'initial.velocity="uniform"'
      --set 'initial.value=[0.01, 0.005, 0.0]' --set output.snapshot_interval=0
      --set output.history_rows=1000)
# The step is fixed by the scene (the viscous limit of this box): the end time of `steps`.
dt=$("$bin" check at-rest "${sets[@]}" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["dt"])')
end=$(python3 -c "print($steps * $dt)")
"$bin" run at-rest "${sets[@]}" --set "time.end=$end" --set "time.max_steps=$((steps + 10))" \
  --threads 1 --quiet --no-report --out "$out/run" &
pid=$!
: >"$out/rss.csv"
while kill -0 "$pid" 2>/dev/null; do
  awk '/VmRSS/ {print $2}' "/proc/$pid/status" 2>/dev/null >>"$out/rss.csv" || true
  sleep 1
done
wait "$pid"
python3 - "$out" <<'PY'
import csv, json, sys
out = sys.argv[1]
rss = [int(x) for x in open(f"{out}/rss.csv").read().split()]
s = json.load(open(f"{out}/run/summary.json"))
rows = list(csv.DictReader(open(f"{out}/run/history.csv")))
n = len(rss)
if n < 4:
    sys.exit(f"too few RSS samples ({n}): run more steps")
first, second = max(rss[n // 20 : n // 2]), max(rss[n // 2 :])
mass = s["particles"] * 1500.0 * 1e-9  # kg: 216 particles of 1 mm^3 at 1500 kg/m^3
vmax = max(float(r["max_speed"]) for r in rows)
p = [[float(r[f"momentum_{c}"]) for c in "xyz"] for r in rows]
drift = max(sum((a - b) ** 2 for a, b in zip(q, p[0])) ** 0.5 for q in p)
vol = [float(r["volume_error"]) for r in rows]
k = len(vol) // 10
early, late = sum(vol[k : 2 * k]) / k, sum(vol[-k:]) / k
print(f"steps {s['steps']}, wall {s['wall_seconds']:.0f} s, {n} RSS samples")
print(f"RSS: max {first} KiB in the first half, {second} KiB in the second")
print(f"momentum: max |P - P0| = {drift:.3e} kg m/s, M max|v| = {mass * vmax:.3e} kg m/s, ratio {drift / max(mass * vmax, 1e-300):.2e}")
print(f"volume error: {early:.6e} (second tenth), {late:.6e} (last tenth), drift {late - early:+.2e}")
ok = second <= first + 1024 and drift <= 1e-10 * mass * vmax and abs(late - early) <= 1e-6
print("ok" if ok else "FAILED")
sys.exit(0 if ok else 1)
PY
