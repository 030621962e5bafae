"""Our exact SDF against scipy.ndimage.distance_transform_edt on the same voxel grid, in one run.

A signed distance with scipy takes two EDTs (air cells to the nearest building, building cells
to the nearest air), so that is what is timed; ours computes the same two transforms (with the
box-gap metric of docs/features.md). Usage: python3 bench/sdf_vs_scipy.py [CITY.npy] [REPEATS]
Needs numpy and scipy (pip install numpy scipy).
"""
import os
import re
import subprocess
import sys
import time

import numpy as np
from scipy import ndimage

root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
city = sys.argv[1] if len(sys.argv) > 1 else os.path.join(root, "data/cities/A.npy")
repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
binary = os.path.join(root, "target/release/geowind")
subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=root, check=True)

# The same voxelization as geowind: solid where the cell-centre height is below the roof.
h = np.load(city).astype(np.float32)
dz, top = 1.5, 150.0
nz = int(np.ceil(top / dz - 1e-9))
zc = ((np.arange(nz) + 0.5) * dz).astype(np.float32)
solid = zc[:, None, None] < h[None, :, :]
print(f"grid {solid.shape[2]} x {solid.shape[1]} x {solid.shape[0]} (nx, ny, nz), "
      f"{solid.size / 1e6:.1f} M cells; load {os.getloadavg()[0]:.2f}")


def scipy_sdf():
    out = ndimage.distance_transform_edt(~solid, sampling=(dz, 4.0, 4.0))
    inn = ndimage.distance_transform_edt(solid, sampling=(dz, 4.0, 4.0))
    return np.where(solid, -inn, out)


def ours(threads):
    res = subprocess.run([binary, "features", "--city", city, "--wind", "4,270", "--timings",
                          "--threads", str(threads)], capture_output=True, text=True, check=True)
    return float(re.search(r"SDF\s+([0-9.]+) s", res.stderr).group(1))


t_scipy = min(
    (lambda t0: (scipy_sdf(), time.perf_counter() - t0)[1])(time.perf_counter())
    for _ in range(repeats)
)
t1 = min(ours(1) for _ in range(repeats))
tn = min(ours(os.cpu_count()) for _ in range(repeats))
print(f"scipy distance_transform_edt x2 (1 thread): {t_scipy:.3f} s")
print(f"geowind SDF, 1 thread:                       {t1:.3f} s   ratio ours/scipy {t1 / t_scipy:.2f}")
print(f"geowind SDF, {os.cpu_count()} threads:                      {tn:.3f} s   ratio ours/scipy {tn / t_scipy:.2f}")
