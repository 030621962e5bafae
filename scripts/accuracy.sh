#!/usr/bin/env bash
# Accuracy of the predicted wind against CFD on held-out cities at non-reference winds (issue 7,
# docs/accuracy.md): for each case CITY_SPEED_DIR, the CFD field (shared with the benchmark
# suite's cache, reused when present, resumed from its checkpoint when interrupted), then
# `geowind accuracy` for ours, profile and zero over the flight band (30–120 m) in the corridor of
# a diagonal mission (start and goal 10 % of the side inside opposite corners, 75 m) and over the
# whole field; finally a Markdown table in OUT/REPORT.md.
#
#   bash scripts/accuracy.sh                                   # the CI city, 5 winds (~1.5 h)
#   CASES="A_4_225 A_4_300" bash scripts/accuracy.sh           # sample city A (many hours)
#   CITY_DIR=out/heldout CASES="val01_4_225" bash scripts/accuracy.sh   # another held-out city
#
# Environment: CASES (space-separated CITY_SPEED_DIR, CITY a file CITY.npy with its sidecar in
# CITY_DIR or else data/cities, no underscore in CITY), CITY_DIR (searched first), MODEL (data/models/default), CFD_DIR
# (results/suite/cfd), OUT (results/accuracy), THREADS.
set -euo pipefail
cd "$(dirname "$0")/.."
CASES=${CASES:-"ci_4_270 ci_4_225 ci_4_300 ci_2_270 ci_8_270"}
MODEL=${MODEL:-data/models/default}
CFD_DIR=${CFD_DIR:-results/suite/cfd}
CITY_DIR=${CITY_DIR:-data/cities}
OUT=${OUT:-results/accuracy}
T=()
[ -n "${THREADS:-}" ] && T=(--threads "$THREADS")
G=${GEOWIND:-target/release/geowind}
[ -n "${GEOWIND:-}" ] || cargo build --release --quiet
mkdir -p "$CFD_DIR" "$OUT"
# shellcheck source=scripts/lib.sh
. scripts/lib.sh

for c in $CASES; do
  IFS=_ read -r city speed dir <<<"$c"
  f="$CFD_DIR/$c.npy"
  city_npy="$CITY_DIR/$city.npy"
  [ -f "$city_npy" ] || city_npy="data/cities/$city.npy"
  [ -f "$city_npy" ] || { echo "accuracy: no city $city.npy in $CITY_DIR or data/cities (set CITY_DIR or CASES)" >&2; exit 2; }
  cached_cfd "$f" "$city_npy" "$speed" "$dir" "$OUT/accuracy.log" --quiet
  # Diagonal mission from the city's extent (sidecar dx, dy and the height map's shape).
  read -r sx sy gx gy < <(python3 - "$city_npy" <<'PY'
import json, sys, numpy as np
p = sys.argv[1]
h = np.load(p, mmap_mode="r")
meta = json.load(open(p[:-4] + ".json"))
ox, oy = (meta.get("origin") or [0, 0])[:2]
w, l = h.shape[1] * meta.get("dx", 4.0), h.shape[0] * meta.get("dy", 4.0)
print(ox + 0.1 * w, oy + 0.1 * l, ox + 0.9 * w, oy + 0.9 * l)
PY
  )
  "$G" "${T[@]}" accuracy --city "$city_npy" --cfd "$f" --wind "$speed,$dir" \
    --model "$MODEL" --start "$sx,$sy,75" --goal "$gx,$gy,75" --json "$OUT/${c}_corridor.json" \
    > /dev/null
  "$G" "${T[@]}" accuracy --city "$city_npy" --cfd "$f" --wind "$speed,$dir" \
    --model "$MODEL" --json "$OUT/${c}_full.json" > /dev/null
  echo "accuracy: scored $c $(stamp)"
done

python3 - "$OUT" $CASES > "$OUT/REPORT.md" <<'PY'
import json, sys
out, cases = sys.argv[1], sys.argv[2:]
print("| city | wind | region | cells | ours | profile | zero | ours / profile |")
print("|---|---|---|---:|---:|---:|---:|---:|")
for c in cases:
    city, speed, d = c.split("_")
    for region in ("corridor", "full"):
        r = json.load(open(f"{out}/{c}_{region}.json"))
        e = {m["method"]: m["error"] for m in r["methods"]}
        v = {k: e[k]["rel_l2_velocity"] for k in e}
        print(f"| {city} | {speed} m/s from {d}° | {region} | {e['ours']['cells']} | "
              f"{v['ours']:.3f} | {v['profile']:.3f} | {v['zero']:.3f} | {v['ours'] / v['profile']:.2f} |")
print()
print("Relative L2 of the velocity over fluid cells at 30–120 m; model " + r["model"] + ".")
# Where in the band, and how far downwind, each method is too fast or too slow
# (docs/accuracy.md): the whole field's CFD mean speed per height slice and per strip across
# the wind, and the bias of ours / the profile.
def bias_table(key, parts, title):
    heads, rows = None, []
    for c in cases:
        r = json.load(open(f"{out}/{c}_full.json"))
        if key not in r:
            continue  # written by a geowind without this table
        by = {m["method"]: m[parts] for m in r[key]}
        mine = [f"{s['lo_m']:.0f}–{s['hi_m']:.0f} m" for s in by["ours"]]
        heads = mine if heads is None or len(mine) > len(heads) else heads  # the longest city
        cells = []
        for o, p in zip(by["ours"], by["profile"]):
            eo, ep = o["error"], p["error"]
            ref = eo["mean_reference_speed"]
            cells.append(f"{ref:.2f}: {100 * (eo['mean_speed'] / ref - 1):+.0f} / "
                         f"{100 * (ep['mean_speed'] / ref - 1):+.0f}")
        rows.append(f"| {c} | " + " | ".join(cells) + " |")
    if rows:
        print()
        print(title)
        print()
        print("| case | " + " | ".join(heads) + " |")
        print("|---|" + "---|" * len(heads))
        print("\n".join(rows))


bias_table("by_height", "slices",
           "Whole field by height: CFD mean speed (m/s): bias of ours / profile (%)")
bias_table("by_fetch", "strips", "Whole field by distance downwind of the city's upwind edge "
           "(30–120 m): CFD mean speed (m/s): bias of ours / profile (%)")
PY
cat "$OUT/REPORT.md"
