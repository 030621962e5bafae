"""Write a model folder's MODEL_CARD.md from what made it: the dataset manifest, the training
run (checkpoint, log.csv, export report) and `geowind accuracy --json` results on held-out
cities. Standard library + torch (to read the checkpoint's metadata).

    python3 train/model_card.py --run runs/default --model data/models/default \
        --accuracy out/acc/*.json [--status "..."]
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
from pathlib import Path

import torch


def machine() -> str:
    model = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} logical CPUs, {platform.system()}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--accuracy", type=Path, nargs="*", default=[])
    ap.add_argument("--status", default="")
    ap.add_argument("--threads", default="?")
    ap.add_argument("--config", default="configs/train.toml",
                    help="the dataset's config (its [dataset] table)")
    ap.add_argument("--train-config", default=None,
                    help="the trainer's config ([trainer], [model]); default --config")
    ap.add_argument("--limit", default="", help="LIMIT of scripts/rebuild_model.sh, if any")
    a = ap.parse_args(argv)

    ck = torch.load(a.run / "checkpoint.pt", map_location="cpu", weights_only=False)
    cfg = json.loads((a.model / "config.json").read_text())
    size = sum((a.model / f).stat().st_size for f in ("config.json", "weights.safetensors"))
    manifest = json.loads((Path(ck["data"]) / "manifest.json").read_text())
    by_name = {c["name"]: c for c in manifest["cities"]}
    used = [by_name[n] for n in ck["cities"] if n in by_name]
    log = list(csv.DictReader((a.run / "log.csv").open()))
    exports = sorted(a.run.glob("export_*.json"))
    export = json.loads(exports[-1].read_text()) if exports else {}
    tr, st = ck["trainer"], ck["state"]
    train_config = a.train_config or a.config
    dataset = os.path.relpath(ck["data"], Path.cwd())

    L = [f"# Model card: {a.model.name}", ""]
    if a.status:
        L += [f"**Status: {a.status}**", ""]
    L += ["## Architecture", "",
          f"Local 3D Fourier neural operator (docs/model-format.md): width {cfg['width']}, modes "
          f"{cfg['modes']}, {cfg['n_layers']} Fourier layers, projection hidden "
          f"{cfg['projection_hidden']}, training patch {cfg['patch']} cells (nz, ny, nx) = "
          f"{cfg['patch'][0] * 1.5:.0f} m × {cfg['patch'][1] * 4:.0f} m × {cfg['patch'][2] * 4:.0f} m; "
          f"features {cfg['features_version']} ({cfg['in_channels']} channels"
          + (f", the last {len(cfg['extra_inputs'])} the extra inputs {cfg['extra_inputs']}"
             if cfg.get("extra_inputs") else "")
          + "). Output: (u, v, w) "
          f"in m/s at the reference inflow 4 m/s from 270° (output_norm {cfg.get('output_norm')}). "
          + (f"Residual model: the network predicts the deviation from the training set's "
             f"profile baseline (config.base_profile, {len(cfg['base_profile']['u'])} layers of "
             f"{cfg['base_profile']['dz']} m, {min(cfg['base_profile']['u']):.2f}–"
             f"{max(cfg['base_profile']['u']):.2f} m/s at U_ref), which `geowind predict` adds "
             f"back at each fluid cell (docs/model-format.md). "
             if cfg.get("base_profile") else "") +
          f"Folder size {size / 1e6:.2f} MB "
          f"({export.get('spectral_dtype', '?')} spectral weights).", ""]
    L += ["## Training data", "",
          f"`geowind dataset build --config {a.config}` (docs/dataset.md): {len(used)} "
          f"cities of the run ({sum(c['split'] == 'train' for c in used)} train, "
          f"{sum(c['split'] == 'val' for c in used)} val), CFD at 4 m/s from 270°:", "",
          "| city | split | style | size (m) | grid (nz, ny, nx) | CFD steps | CFD final mean change |",
          "|---|---|---|---|---|---:|---:|"]
    for c in used:
        L.append(f"| {c['name']} | {c['split']} | {c['style']} | {c['size_m'][0]:.0f} × "
                 f"{c['size_m'][1]:.0f} | {tuple(c['shape'])} | {c['cfd']['steps']} | "
                 f"{100 * (c['cfd']['final_mean_change'] or 0):.2f} % |")
    L += ["", "## Training", "",
          f"train/train.py, the paper's recipe (RMSE on fluid cells, AdamW weight decay "
          f"{tr.get('weight_decay')}, StepLR ×{tr.get('lr_gamma')} every {tr.get('lr_step_epochs')} "
          f"epochs, random patch positions, mirror augmentation y → −y): batch {tr.get('batch_size')}, "
          f"lr {tr.get('lr')}, {tr.get('batches_per_epoch')} batches per epoch, "
          f"{tr.get('epochs')} epochs scheduled; ran {st['epoch']} epochs, {st['step']} steps in "
          f"{st['elapsed_s'] / 60:.1f} min on {machine()} ({a.threads} PyTorch threads, "
          f"CPU). "
          + (f"Fine-tuned: the run started from the weights and output_norm of "
             f"{tr['init_from']} (trainer.init_from), the lifting layer's column of each input "
             f"that model lacked set to zero. " if tr.get("init_from") else "")
          + (f"Best epoch {st.get('best_epoch')} by val rel-L2." if st.get("best_epoch")
             else "No val city: the last epoch is exported."), "",
          "| epoch | step | train loss | val rel-L2 velocity | val rel-L2 speed | lr | s |",
          "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in log:
        L.append(f"| {r['epoch']} | {r['step']} | {r['train_loss']} | {r['val_rel_l2_velocity']} "
                 f"| {r['val_rel_l2_speed']} | {r['lr']} | {r['seconds']} |")
    L += ["", "Val numbers here are PyTorch's on fixed random val patches (flight-band fluid cells); "
          "the held-out table below is the Rust pipeline on whole cities.", ""]
    if export:
        L += ["## Export parity", "",
              f"Rust `geowind model run` vs PyTorch on {export.get('parity_patch')}: relative L2 "
              f"{export.get('rel_l2_error'):.2e} (tolerance {export.get('tolerance')}), f16 rounding "
              f"effect {export.get('f16_rounding_effect_rel_l2'):.2e}.", ""]
    L += ["## Held-out accuracy (Rust pipeline, `geowind accuracy`)", "",
          "Relative L2 of velocity and of wind speed over the CFD's fluid cells with centres in the "
          "flight band 30–120 m, whole city (`--full` prediction), at the reference wind. Profile: "
          "the height-only baseline (profile.json of the training CFD); zero: no wind (1 by "
          "definition).", "",
          "| city | cells | ours vel. | ours speed | profile vel. | profile speed | zero | ours / profile |",
          "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for p in a.accuracy:
        d = json.loads(p.read_text())
        m = {e["method"]: e["error"] for e in d["methods"]}
        o, pr, z = m["ours"], m["profile"], m["zero"]
        city = Path(d["city"])
        # A dataset city is cities/NAME/city.npy; a sample city is data/cities/C.npy.
        name = city.parent.name if city.stem == "city" else city.stem
        L.append(f"| {name or d['city']} | {o['cells']} | "
                 f"{o['rel_l2_velocity']:.4f} | {o['rel_l2_speed']:.4f} | "
                 f"{pr['rel_l2_velocity']:.4f} | {pr['rel_l2_speed']:.4f} | "
                 f"{z['rel_l2_velocity']:.1f} | {o['rel_l2_velocity'] / pr['rel_l2_velocity']:.2f} |")
    L += ["", "Goal (issue 6): ours at most half the profile baseline's error (ratio ≤ 0.5).", "",
          "## Reproduce", "",
          "One resumable command does all of it (`scripts/rebuild_model.sh`, with `HELDOUT` the "
          "sample cities scored):", "", "```",
          " ".join(x for x in (f"CONFIG={a.config}",
                               f"TRAIN_CONFIG={train_config}" if train_config != a.config else "",
                               f"DATASET={dataset} RUN={a.run} MODEL={a.model}",
                               f"LIMIT={a.limit}" if a.limit else "",
                               "bash scripts/rebuild_model.sh") if x),
          "```", "",
          "or step by step:", "", "```",
          f"cargo run --release -- dataset build --config {a.config} --out {dataset}"
          + (f" --limit {a.limit}" if a.limit else ""),
          f"python3 train/train.py --data {dataset} --out {a.run} --config {train_config} "
          "--threads 2",
          f"python3 train/export.py --run {a.run} --out {a.model} --f16",
          (f"cp {tr['init_from']}/profile.json {a.model}/profile.json" if tr.get("init_from")
           else f"cp {dataset}/profile.json {a.model}/profile.json"),
          f"target/release/geowind accuracy --city {dataset}/cities/NAME/city.npy \\",
          f"    --cfd {dataset}/cities/NAME/cfd.npy --wind 4,270 --json out/acc/NAME.json",
          f"python3 train/model_card.py --run {a.run} --model {a.model} --accuracy out/acc/*.json",
          "```", ""]
    (a.model / "MODEL_CARD.md").write_text("\n".join(L))
    print(f"wrote {a.model / 'MODEL_CARD.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
