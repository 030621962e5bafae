"""Time the FNO forward pass per patch in Rust (geowind model bench) and PyTorch CPU with the
same thread count, in one run, and print a markdown table with ratios and GFLOP/s.

    cargo build --release && python3 train/bench_fno.py [--threads 2] [--repeats 5] [--only TEXT]

Both use random weights of the same architecture; FLOPs are counted as the Rust pass computes
them (fno.flops_per_patch), so GFLOP/s compare like with like. The matrix-multiply peaks are a
2048^3 SGEMM through matrixmultiply (what geowind uses) and through torch.mm.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fno  # noqa: E402

CONFIGS = [  # (label, width, modes, layers, hidden, patch, batch, rust f16 spectral weights)
    ("paper: W=60, 12 modes, L=4, 45^3", 60, 12, 4, 128, 45, 1, False),
    ("paper, Rust with f16 spectral weights", 60, 12, 4, 128, 45, 1, True),
    ("paper, batch of 4 (per patch)", 60, 12, 4, 128, 45, 4, False),
    ("W=32, 8 modes, L=4, 45^3", 32, 8, 4, 128, 45, 1, False),
    ("W=32, 8 modes, L=4, 32^3 (ship candidate)", 32, 8, 4, 128, 32, 1, False),
    # The shipped model (data/models/default: W 24, hidden 96, f16 spectral weights) and the
    # planned retrain G (train/README.md), in batches of 4 as `geowind predict` runs them.
    ("shipped: W=24, 8 modes, L=4, hidden 96, 32^3, f16, batch 4", 24, 8, 4, 96, 32, 4, True),
    ("planned G: W=16, 8 modes, L=3, hidden 64, 32^3, f16, batch 4", 16, 8, 3, 64, 32, 4, True),
]


def cpu_model() -> str:
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def torch_time(width, modes, layers, hidden, patch, batch, repeats):
    """(min, median) seconds per patch, and the config."""
    version, channels = fno.features_version()
    cfg = fno.FnoConfig(features_version=version, in_channels=channels, width=width,
                        modes={"z": modes, "y": modes, "x": modes}, n_layers=layers,
                        projection_hidden=hidden, patch=[patch] * 3)
    model = fno.FNO(cfg).eval()
    x = torch.randn(batch, patch, patch, patch, channels)
    times = []
    with torch.inference_mode():
        model(x)
        for _ in range(repeats):
            t = time.perf_counter()
            model(x)
            times.append(time.perf_counter() - t)
    times = sorted(t / batch for t in times)
    return (times[0], times[len(times) // 2]), cfg


def torch_gemm_peak() -> float:
    n = 2048
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        torch.mm(a, b)
        best = min(best, time.perf_counter() - t)
    return 2 * n ** 3 / best / 1e9


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--geowind", default=str(fno.REPO / "target" / "release" / "geowind"))
    ap.add_argument("--only", default="",
                    help="run only the configs whose label contains this text (default all)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    load_before = open("/proc/loadavg").read().split()[0]
    rows = []
    rust_peak = None
    for label, w, m, l, h, p, b, f16 in CONFIGS:
        if args.only not in label:
            continue
        cmd = [args.geowind, "--threads", str(args.threads), "model", "bench", "--width", str(w),
               "--modes", str(m), "--layers", str(l), "--hidden", str(h), "--patch", str(p), "--batch", str(b),
               "--repeats", str(args.repeats), "--json"]
        if rust_peak is None:
            cmd.append("--gemm-peak")
        if f16:
            cmd.append("--f16")
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        rust_peak = rust_peak or r["gemm_peak_gflops"]
        t_torch, cfg = torch_time(w, m, l, h, p, b, args.repeats)
        flops = fno.flops_per_patch(cfg, [p] * 3)
        assert abs(flops / 1e9 - r["gflop"]) < 1e-6, "FLOP counts of Rust and Python disagree"
        rows.append((label, flops / 1e9, (r["min_s"], r["median_s"]), t_torch))
    torch_peak = torch_gemm_peak()

    print(f"CPU: {cpu_model()}, {args.threads} threads, torch {torch.__version__}")
    print(f"SGEMM 2048^3 peak: matrixmultiply {rust_peak:.1f} GFLOP/s, torch.mm {torch_peak:.1f} GFLOP/s")
    print()
    print(f"load average before/after: {load_before} / {open('/proc/loadavg').read().split()[0]}")
    print()
    print("Times are seconds per patch, min / median of the repeats; ratio and GFLOP/s use min.")
    print()
    print("| config | GFLOP/patch | Rust s | PyTorch s | Rust/PyTorch | Rust GFLOP/s (% of mm peak) | PyTorch GFLOP/s |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, gf, (rmin, rmed), (tmin, tmed) in rows:
        print(f"| {label} | {gf:.2f} | {rmin:.3f} / {rmed:.3f} | {tmin:.3f} / {tmed:.3f} | "
              f"{rmin / tmin:.2f} | {gf / rmin:.1f} ({100 * gf / rmin / rust_peak:.0f}%) | "
              f"{gf / tmin:.1f} |")

if __name__ == "__main__":
    main()
