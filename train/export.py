"""Export a training run's best weights to a geowind model folder and check that the Rust
loader reproduces PyTorch's output.

    python3 train/export.py --run RUN_DIR --out data/models/NAME [--f16] [--data DIR]
        [--geowind target/release/geowind] [--seed 0] [--threads 2]

Writes OUT/config.json and OUT/weights.safetensors (train/fno.py save_model; other files in
OUT, e.g. profile.json or MODEL_CARD.md, are left alone). With --f16 the spectral weights are
stored as float16 (half the folder). The exported model outputs m/s at the reference inflow
u_ref = 4 m/s: the trained network's output (velocity / u_ref) times u_ref, folded into
config.json's output_norm.

Parity check: one patch at the model's training patch size, from the first val city of the
dataset (seeded position; --data, else the dataset recorded in the run) or, when no dataset is
available, seeded uniform random features. PyTorch (float32, the exported weights: with --f16
the f16-rounded spectral weights widened to float32, exactly what Rust computes with) and
`geowind model run` predict it; the check fails (exit 1) when the relative L2 error
||rust - torch|| / ||torch|| exceeds 1e-4. The bound is the same for --f16 because both sides
run the same rounded weights; the difference between the f32 and f16 weights themselves is
reported separately ("f16 rounding effect"). The report also goes to RUN_DIR/export_NAME.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import data  # noqa: E402
import fno  # noqa: E402

REL_TOL = 1e-4
U_REF = 4.0  # m/s, the reference inflow of the training set (DESIGN.md §2)
SIZE_LIMIT_MB = 24.0


class ExportError(Exception):
    pass


def parity_patch(cfg: fno.FnoConfig, data_dir: Path | None, seed: int) -> tuple:
    """(patch (nz, ny, nx, C) float32, description)."""
    if data_dir is not None and (Path(data_dir) / "manifest.json").is_file():
        ds = data.Dataset(data_dir)
        split = "val" if ds.split("val") else "train"
        s = data.PatchSampler(ds, split, cfg.patch, mirror=False, extra_inputs=cfg.extra_inputs)
        pos = s.positions(np.random.default_rng([seed, 2]), 1)[0]
        x = s.read(pos)[0]
        c = s.cities[pos[0]]
        return x, f"{split} city {c.name} at (z0, y0, x0) = {pos[1:4]} ({data_dir})"
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, tuple(cfg.patch) + (cfg.in_channels,)).astype(np.float32)
    return x, f"seeded uniform [0, 1) random features (seed {seed}; no dataset found)"


def run(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", required=True, type=Path, help="training run folder (best.pt)")
    ap.add_argument("--out", required=True, type=Path, help="model folder to write")
    ap.add_argument("--f16", action="store_true", help="store spectral weights as float16")
    ap.add_argument("--data", type=Path, default=None, help="dataset for the parity patch")
    ap.add_argument("--geowind", type=Path, default=fno.REPO / "target" / "release" / "geowind")
    ap.add_argument("--seed", type=int, default=0, help="seed of the parity patch position")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    best = args.run / "best.pt"
    if not best.is_file():
        raise ExportError(f"--run {args.run}: no best.pt (written after the first completed "
                          "epoch); train at least one epoch or check the path")
    ck = torch.load(best, map_location="cpu", weights_only=False)
    cfg = fno.FnoConfig(**ck["model_config"])
    fno.check_features(cfg)
    model = fno.FNO(cfg)
    model.load_state_dict(ck["model"])
    model.eval()
    if not args.geowind.is_file():
        raise ExportError(f"--geowind {args.geowind}: not found; build it with "
                          "`cargo build --release` or pass the binary's path")

    dtype = torch.float16 if args.f16 else torch.float32
    # The network learns velocity / u_ref (the dataset's target); the exported model outputs
    # m/s at the reference inflow, so its output_norm carries the factor u_ref (= 4 m/s,
    # DESIGN.md §2) and `geowind predict` only scales by U / u_ref.
    u_ref = float(ck.get("u_ref", U_REF))
    norm = cfg.output_norm or {"mean": [0.0] * cfg.out_channels,
                               "std": [1.0] * cfg.out_channels}
    base = cfg.base_profile
    if base is not None:  # the base profile too: velocity / u_ref in training, m/s exported
        base = {"dz": base["dz"], "u": [u_ref * v for v in base["u"]],
                "w": [u_ref * v for v in base["w"]]}
    cfg_out = fno.FnoConfig(**{**ck["model_config"], "output_norm": {
        "mean": [u_ref * m for m in norm["mean"]], "std": [u_ref * s for s in norm["std"]]},
        "base_profile": base})
    exported = fno.FNO(cfg_out)
    exported.load_state_dict(model.state_dict())
    exported.eval()
    if args.f16:
        with torch.no_grad():
            for layer in exported.layers:
                w = layer.spectral.weight
                w.copy_(w.to(torch.float16).float())
    fno.save_model(exported, args.out, dtype)
    size = sum((args.out / f).stat().st_size for f in (fno.CONFIG_FILE, fno.WEIGHTS_FILE))

    data_dir = args.data if args.data is not None else (
        Path(ck["data"]) if ck.get("data") else None)
    x, where = parity_patch(cfg, data_dir, args.seed)
    with torch.no_grad():
        xt = torch.from_numpy(x)[None]
        y_torch = exported(xt)[0].numpy()
        y_f32w = u_ref * model(xt)[0].numpy()
    with tempfile.TemporaryDirectory() as tmp:
        inp, outp = Path(tmp) / "patch.npy", Path(tmp) / "y.npy"
        np.save(inp, x)
        r = subprocess.run([str(args.geowind), "model", "--threads", str(args.threads), "run",
                            "--model", str(args.out), "--input", str(inp), "--out", str(outp)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise ExportError(f"geowind model run failed on {args.out}:\n{r.stderr.strip()}")
        y_rust = np.load(outp)
    if y_rust.shape != y_torch.shape:
        raise ExportError(f"geowind model run returned shape {y_rust.shape}, PyTorch "
                          f"{y_torch.shape}")
    diff = y_rust.astype(np.float64) - y_torch.astype(np.float64)
    rel = float(np.linalg.norm(diff) / max(np.linalg.norm(y_torch.astype(np.float64)), 1e-30))
    f16_effect = float(np.linalg.norm(y_torch.astype(np.float64) - y_f32w)
                       / max(np.linalg.norm(y_f32w.astype(np.float64)), 1e-30))
    report = {
        "model": str(args.out), "run": str(args.run), "epoch": ck.get("epoch"),
        "val_rel_l2_velocity": ck.get("val_rel_l2_velocity"),
        "val_rel_l2_speed": ck.get("val_rel_l2_speed"),
        "spectral_dtype": "float16" if args.f16 else "float32", "size_bytes": size,
        "parity_patch": where, "patch": list(cfg.patch),
        "max_abs_diff": float(np.abs(diff).max()), "rel_l2_error": rel, "tolerance": REL_TOL,
        "f16_rounding_effect_rel_l2": f16_effect if args.f16 else 0.0,
        "passed": rel <= REL_TOL}
    (args.run / f"export_{args.out.name}.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"exported {best} (epoch {ck.get('epoch')}, val rel-L2 velocity "
          f"{ck.get('val_rel_l2_velocity')}) -> {args.out}: {size / 1e6:.2f} MB "
          f"({report['spectral_dtype']} spectral weights)")
    if size / 1e6 > SIZE_LIMIT_MB:
        print(f"warning: {size / 1e6:.1f} MB is above the {SIZE_LIMIT_MB} MB limit of the "
              "shipped model; use --f16 or a smaller [model]")
    print(f"parity on {where}: max |diff| {report['max_abs_diff']:.3e}, relative L2 error "
          f"{rel:.3e} (tolerance {REL_TOL:.0e})")
    if args.f16:
        print(f"f16 rounding effect (f16 vs f32 weights, both PyTorch): relative L2 "
              f"{f16_effect:.3e}")
    if rel > REL_TOL:
        print(f"FAILED: Rust and PyTorch differ by {rel:.3e} > {REL_TOL:.0e}", file=sys.stderr)
        return 1
    print("parity OK")
    return 0


def main():
    try:
        sys.exit(run())
    except (ExportError, data.DatasetError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
