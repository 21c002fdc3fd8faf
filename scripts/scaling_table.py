"""Reads concatenated `fibersph bench --json` reports for one size from stdin and prints the
Markdown row of the median run (by ns per particle-step)."""
import json
import sys

text = sys.stdin.read()
dec = json.JSONDecoder()
runs, i = [], 0
while i < len(text):
    if text[i].isspace():
        i += 1
        continue
    obj, i = dec.raw_decode(text, i)
    runs.append(obj)
runs.sort(key=lambda r: r["ns_per_particle_step"])
m = runs[len(runs) // 2]
s = m["stage_ns_per_particle_step"]
print(
    "| {} | {:.1f} | {:.0f} | {:.1f} M | {:.0f} | {:.0f} | {:.0f} |".format(
        m["particles"], m["neighbors_per_particle"], m["ns_per_particle_step"],
        m["pair_interactions_per_second"] / 1e6, s["gradient"], s["material"], s["forces"],
    )
)
