"""Write a tiny synthetic dataset in the layout of `geowind dataset build` (manifest.json +
cities/<name>/{features,target,fluid}.npy), to test the trainer, resume and export end to end
without CFD.

    python3 train/make_toy_dataset.py --out /tmp/toy [--seed 7] [--cities 3] [--nz 40]

It is NOT physics: fields are "physically shaped" stand-ins. Cities are random boxes on a
4 m grid. Features: exact occupancy, height, a box-distance SDF (exact outside the boxes,
distance to the own box's faces inside), and MDDF stand-ins built from smoothed openness
(mode 0) and its gradients (cosine terms ~ d/dx, sine terms ~ d/dy, so the sine channels are
odd under y -> -y like the real ones). Target: a power-law profile u = (z/100 m)^0.2 slowed
near buildings, v ~ d(openness)/dy (odd in y), w ~ d(openness)/dx; zero in solid cells.
Cities 0..n-2 are "train", the last one "val". Deterministic for a seed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fno  # noqa: E402
import data  # noqa: E402


def channel_names() -> list:
    import re

    src = (fno.REPO / "src" / "features" / "mod.rs").read_text()
    block = re.search(r"CHANNELS: \[&str; \d+\] = \[(.*?)\];", src, re.S).group(1)
    return re.findall(r'"([^"]+)"', block)


def box_filter(a: np.ndarray, r: int, axes) -> np.ndarray:
    """Mean over a (2r+1)-wide window along each axis, edges clamped."""
    for ax in axes:
        pad = [(0, 0)] * a.ndim
        pad[ax] = (r + 1, r)
        c = np.cumsum(np.pad(a, pad, mode="edge"), axis=ax)
        n = a.shape[ax]
        hi = np.take(c, np.arange(2 * r + 1, 2 * r + 1 + n), axis=ax)
        lo = np.take(c, np.arange(0, n), axis=ax)
        a = (hi - lo) / (2 * r + 1)
    return a


def make_city(rng: np.random.Generator, shape, dx: float, dz: float, names):
    nz, ny, nx = shape
    margin = 3
    boxes = []  # (i0, i1, j0, j1, height_m), cells [i0, i1) x [j0, j1)
    for _ in range(int(rng.integers(6, 11))):
        w, d = int(rng.integers(3, 9)), int(rng.integers(3, 9))
        i0 = int(rng.integers(margin, nx - margin - w))
        j0 = int(rng.integers(margin, ny - margin - d))
        boxes.append((i0, i0 + w, j0, j0 + d, float(rng.uniform(10.0, 70.0))))
    xc = (np.arange(nx) + 0.5) * dx
    yc = (np.arange(ny) + 0.5) * dx
    zc = (np.arange(nz) + 0.5) * dz
    Z, Y, X = np.meshgrid(zc, yc, xc, indexing="ij")
    occ = np.zeros(shape, dtype=bool)
    dist = np.full(shape, np.inf)
    inside = np.full(shape, np.inf)
    for i0, i1, j0, j1, h in boxes:
        bx0, bx1, by0, by1 = i0 * dx, i1 * dx, j0 * dx, j1 * dx
        ddx = np.maximum(np.maximum(bx0 - X, X - bx1), 0.0)
        ddy = np.maximum(np.maximum(by0 - Y, Y - by1), 0.0)
        ddz = np.maximum(Z - h, 0.0)
        dist = np.minimum(dist, np.sqrt(ddx ** 2 + ddy ** 2 + ddz ** 2))
        box = (X > bx0) & (X < bx1) & (Y > by0) & (Y < by1) & (Z < h)
        occ |= box
        face = np.minimum.reduce([X - bx0, bx1 - X, Y - by0, by1 - Y, h - Z])
        inside = np.where(box, np.minimum(inside, face), inside)
    sdf = np.where(occ, -inside, dist)
    fluid = ~occ
    open_ = box_filter(fluid.astype(np.float64), 4, (1, 2))
    gy = np.gradient(open_, axis=1)
    gx = np.gradient(open_, axis=2)
    gz = np.gradient(box_filter(fluid.astype(np.float64), 3, (0,)), axis=0)
    f = np.zeros(shape + (len(names),), dtype=np.float32)
    col = {n: i for i, n in enumerate(names)}
    f[..., col["occupancy"]] = occ
    f[..., col["sdf"]] = np.clip(sdf, -200.0, 200.0) / 50.0
    f[..., col["height"]] = Z / 150.0
    air = fluid.astype(np.float64)
    stand_in = {
        "mddf_h_c0": open_, "mddf_h_c1": 2 * gx, "mddf_h_s1": 2 * gy,
        "mddf_h_c2": gx * gx - gy * gy, "mddf_h_s2": 2 * gx * gy,
        "mddf_h_c3": gx * (gx * gx - 3 * gy * gy), "mddf_h_s3": gy * (3 * gx * gx - gy * gy),
        "mddf_v_c0": box_filter(air, 3, (0, 2)), "mddf_v_c1": 2 * gx, "mddf_v_s1": 2 * gz,
        "mddf_v_c2": gx * gz, "mddf_v_s2": gz * gz, "mddf_v_c3": gx * gx, "mddf_v_s3": gz,
    }
    for n, v in stand_in.items():
        f[..., col[n]] = np.where(fluid, v, 0.0)
    slow = 1.0 - np.exp(-np.maximum(sdf, 0.0) / 10.0)
    u = (Z / 100.0) ** 0.2 * slow * (0.6 + 0.4 * open_)
    t = np.zeros(shape + (3,), dtype=np.float32)
    t[..., 0] = u
    t[..., 1] = 3.0 * gy * slow
    t[..., 2] = -2.0 * gx * slow
    t[~fluid] = 0.0
    return f, t, fluid.astype(np.uint8)


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--cities", type=int, default=3)
    ap.add_argument("--nz", type=int, default=40, help="layers; dz = 150 m / nz")
    args = ap.parse_args(argv)
    if args.cities < 2:
        ap.error("--cities: need at least 2 (one train, one val)")
    names = channel_names()
    version, _ = fno.features_version()
    dz = 150.0 / args.nz
    dx = 4.0
    rng = np.random.default_rng(args.seed)
    out = args.out
    (out / "cities").mkdir(parents=True, exist_ok=True)
    entries = []
    for ci in range(args.cities):
        split = "val" if ci == args.cities - 1 else "train"
        shape = (args.nz, int(rng.integers(36, 49)), int(rng.integers(36, 49)))
        name = f"toy_{ci:02d}_{split}_s{args.seed}"
        f, t, fl = make_city(rng, shape, dx, dz, names)
        d = out / "cities" / name
        d.mkdir(parents=True, exist_ok=True)
        for fname, arr in (("features", f), ("target", t), ("fluid", fl)):
            np.save(d / f"{fname}.npy", arr)
        entries.append({
            "name": name, "split": split, "style": "toy-boxes", "seed": args.seed * 100 + ci,
            "size_m": [shape[2] * dx, shape[1] * dx], "shape": list(shape),
            "dx": dx, "dy": dx, "dz": dz,
            "features": f"cities/{name}/features.npy", "target": f"cities/{name}/target.npy",
            "fluid": f"cities/{name}/fluid.npy", "interior": [3, shape[2] - 3, 3, shape[1] - 3],
            "cfd": {"synthetic": True}})
    manifest = {
        "format": data.DATASET_FORMAT, "features_version": version, "channels": names,
        "u_ref": 4.0, "dir_ref": 270.0,
        "target": "synthetic stand-in for time-mean velocity / u_ref (make_toy_dataset.py)",
        "flight_band_m": list(data.FLIGHT_BAND_M), "cities": entries}
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=2) + "\n")
    print(f"{out}: {len(entries)} toy cities, shapes {[e['shape'] for e in entries]}")


if __name__ == "__main__":
    main()
