"""Time one training step (forward + backward + AdamW) of candidate FNO configurations on the
CPU, side by side in one run, and print the "trade-off measured" table of train/README.md.

    python3 train/bench_train.py [--threads 2] [--repeats 3] [--batch 4]

Inputs are random (the step's cost does not depend on the values); the loss is the trainer's
masked RMSE with about 80 % fluid cells. Sizes on disk are computed from the parameter count
(f32 everything, or f16 spectral weights) plus the safetensors header, which is < 4 KiB.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fno  # noqa: E402

# (label, width, modes (z, y, x), layers, hidden, patch (z, y, x))
CANDIDATES = [
    ("A", 24, (8, 8, 8), 4, 96, (32, 32, 32)),
    ("B", 32, (6, 6, 6), 4, 96, (32, 32, 32)),
    ("C", 20, (8, 8, 8), 4, 96, (32, 32, 32)),
    ("D", 24, (6, 8, 8), 4, 96, (32, 40, 40)),
    ("E", 20, (6, 8, 8), 4, 64, (32, 32, 32)),
    ("F", 16, (8, 8, 8), 4, 64, (32, 32, 32)),
    # The next retrain's candidates (train/README.md, "Before the next retrain").
    ("G", 16, (8, 8, 8), 3, 64, (32, 32, 32)),
    ("H", 12, (6, 6, 6), 4, 48, (32, 32, 32)),
]


def sizes(model: fno.FNO) -> tuple[int, int, int]:
    spec = sum(p.numel() for n, p in model.named_parameters() if n.endswith("spectral.weight"))
    total = sum(p.numel() for p in model.parameters())
    return total, 4 * total, 4 * (total - spec) + 2 * spec


def make_step(width, modes, layers, hidden, patch, batch, seed=0, reference=False):
    """A closure running one training step of a fresh model, and the model and config.
    reference: use SpectralConv3d.forward_reference (plain rfftn) instead of forward."""
    version, channels = fno.features_version()
    cfg = fno.FnoConfig(features_version=version, in_channels=channels, width=width,
                        modes={"z": modes[0], "y": modes[1], "x": modes[2]}, n_layers=layers,
                        projection_hidden=hidden, patch=list(patch))
    torch.manual_seed(seed)
    model = fno.FNO(cfg)
    if reference:
        for layer in model.layers:
            layer.spectral.forward = layer.spectral.forward_reference
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    g = torch.Generator().manual_seed(seed)
    x = torch.randn((batch, *patch, channels), generator=g)
    y = torch.randn((batch, *patch, 3), generator=g)
    mask = (torch.rand((batch, *patch), generator=g) < 0.8).float()

    def step():
        opt.zero_grad(set_to_none=True)
        pred = model.forward_normalized(x)
        se = ((pred - y) ** 2).sum(-1) * mask
        loss = torch.sqrt(se.sum() / mask.sum().clamp(min=1.0))
        loss.backward()
        opt.step()

    return step, model, cfg


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--only", default="", help="comma-separated labels to run (default all)")
    ap.add_argument("--reference", action="store_true",
                    help="add a row per candidate with the plain rfftn spectral path ('ref')")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    only = set(filter(None, args.only.split(",")))
    cands = [c for c in CANDIDATES if not only or c[0] in only]
    if args.reference:
        cands = [c for c0 in cands for c in (c0, (c0[0] + " ref",) + c0[1:])]
    steps = []
    for label, w, m, l, h, p in cands:
        step, model, cfg = make_step(w, m, l, h, p, args.batch, reference=label.endswith("ref"))
        step()  # warm-up: allocations, optimizer state
        steps.append((step, model, cfg))
    # Interleaved rounds (each round times one step of every candidate), so that a change of
    # machine load hits all candidates alike; min over rounds is reported.
    wall = [[] for _ in cands]
    cpu = [[] for _ in cands]
    loads = [os.getloadavg()[0]]
    for r in range(args.repeats):
        for i, (step, _, _) in enumerate(steps):
            t, c = time.perf_counter(), time.process_time()
            step()
            wall[i].append(time.perf_counter() - t)
            cpu[i].append(time.process_time() - c)
        loads.append(os.getloadavg()[0])
        print(f"round {r + 1}: " + ", ".join(f"{c[0]} {wall[i][-1]:.2f}s"
                                            for i, c in enumerate(cands)),
              file=sys.stderr, flush=True)
    rows = []
    for i, (label, w, m, l, h, p) in enumerate(cands):
        n, f32, f16 = sizes(steps[i][1])
        ws, cs = sorted(wall[i]), sorted(cpu[i])
        rows.append((label, w, m, l, h, p, n, f32, f16, ws[0], ws[len(ws) // 2], cs[0], 0.0,
                     min(loads), max(loads)))
    ref, cref = rows[0][9], rows[0][11]
    print(f"torch {torch.__version__}, {args.threads} threads, batch {args.batch}, "
          f"{args.repeats} timed steps after one warm-up, "
          f"interleaved rounds, load average (1 min) {rows[0][13]:.1f}-{rows[0][14]:.1f}")
    print()
    print("| cand | W | modes (z,y,x) | L | hidden | patch | params | f32 MB | f16-spectral MB | "
          "s/step min / med | CPU s/step (min) | wall ratio to first | CPU ratio to first | steps in 2 h at min wall |")
    print("|---|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for (label, w, m, l, h, p, n, f32, f16, wmin, wmed, cmin, gflop, l0, l1) in rows:
        print(f"| {label} | {w} | {m} | {l} | {h} | {p} | {n / 1e6:.2f} M | {f32 / 1e6:.1f} | "
              f"{f16 / 1e6:.1f} | {wmin:.2f} / {wmed:.2f} | {cmin:.2f} | {wmin / ref:.2f} | "
              f"{cmin / cref:.2f} | {int(7200 / wmin)} |")


if __name__ == "__main__":
    main()
