"""Write a synthetic missions.jsonl (docs/render.md) to show `geowind render eval` before the eval
command exists. A toy response of three methods to the relative wind angle psi, for a picture
only: no number in it is a result. Deterministic (no random numbers).

    python3 scripts/synthetic_missions.py out/eval_demo/missions.jsonl
"""
import json
import math
import sys

out = open(sys.argv[1], "w")
for k in range(72):
    psi = 5.0 * k
    c = math.cos(math.radians(psi))
    edge = math.cos(math.radians(45))
    regime = "tail" if c >= edge else ("head" if c <= -edge else "cross")
    rows = {
        "agnostic": (75, 13, 2.0, 12 - 3 * c),
        "profile": (75 + 30 * c, 14 + 4 * c, 2.0 - 0.6 * c, 10 - 2.5 * c),
        "ours": (70 + 35 * c, 14.5 + 4.5 * c, 1.8 - 0.7 * c, 9.3 - 2.8 * c),
    }
    for m, (alt, gs, drag, wh) in rows.items():
        out.write(json.dumps({
            "method": m, "psi_deg": psi, "regime": regime, "cfd_wh_per_km": wh,
            "mean_altitude_m": alt, "mean_ground_speed_ms": gs, "mean_drag_n": drag,
            "feasible": True,
        }) + "\n")
