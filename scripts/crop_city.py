"""Cut the central square of a city height map into a new city (F.npy + F.json sidecar).

Held-out accuracy on a sample city whose full CFD takes hours on two cores (A, B, D) can be
measured on its central crop instead: the crop is simulated as a city of its own, with the CFD's
open-ground margin around it (docs/cfd.md), so its edges see the inflow profile, not the rest of
the city. MODEL_CARD.md says which rows are crops.

    python3 scripts/crop_city.py data/cities/A.npy out/crops/A480.npy --size 480
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("city", type=Path, help="height map (ny, nx) .npy with its .json sidecar")
    ap.add_argument("out", type=Path, help="output .npy (its .json is written beside it)")
    ap.add_argument("--size", type=float, required=True, help="side of the square crop, m")
    a = ap.parse_args(argv)
    try:
        h = np.load(a.city)
        meta = json.loads(a.city.with_suffix(".json").read_text())
    except (OSError, ValueError) as e:
        print(f"error: {a.city}: cannot read the city or its sidecar: {e}", file=sys.stderr)
        return 1
    dx, dy = float(meta.get("dx", 4.0)), float(meta.get("dy", 4.0))
    nx, ny = round(a.size / dx), round(a.size / dy)
    if h.ndim != 2 or not (0 < nx <= h.shape[1] and 0 < ny <= h.shape[0]):
        print(f"error: --size {a.size}: must be positive and fit the {h.shape[1] * dx:.0f} m × "
              f"{h.shape[0] * dy:.0f} m city {a.city}", file=sys.stderr)
        return 1
    j0, i0 = (h.shape[0] - ny) // 2, (h.shape[1] - nx) // 2
    crop = np.ascontiguousarray(h[j0:j0 + ny, i0:i0 + nx])
    origin = list(meta.get("origin") or [0.0, 0.0, 0.0]) + [0.0] * 3
    out_meta = dict(meta)
    out_meta["origin"] = [origin[0] + i0 * dx, origin[1] + j0 * dy, origin[2]]
    out_meta["size"] = [nx * dx, ny * dy]
    out_meta["crop_of"] = {"city": str(a.city), "rows": [j0, j0 + ny], "cols": [i0, i0 + nx]}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    np.save(a.out, crop)
    a.out.with_suffix(".json").write_text(json.dumps(out_meta, indent=2) + "\n")
    print(f"wrote {a.out}: {nx} × {ny} cells, rows {j0}:{j0 + ny}, cols {i0}:{i0 + nx} of {a.city}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
