"""Train geowind's wind model (the FNO of train/fno.py) on a dataset from `geowind dataset build`.

    python3 train/train.py --data out/dataset --out runs/default [--config configs/train.toml]
        [--resume] [--device auto|cpu|cuda] [--max-minutes M] [--threads N] [--seed S]
        [--epochs E]

Recipe (hyperparameters from the [trainer] and [model] tables of the config):
  loss       RMSE over the fluid cells of the batch, on the normalized target
             sqrt(sum_fluid sum_c (f(x)_c - (y_c - mean_c)/std_c)^2 / (3 * n_fluid))
  optimizer  AdamW (lr, weight_decay = 1e-4), StepLR: lr halves every lr_step_epochs epochs
  data       random patch positions (data.py), mirror augmentation y -> -y with p = 0.5
  epoch      batches_per_epoch batches of batch_size patches
  norm       output_norm = per-component mean/std of the target over the fluid cells of the
             training cities, computed once at the start and stored in the model config
  init       random (seeded), or trainer.init_from: an exported model's weights and
             output_norm, the lifting layer's columns for inputs it lacked set to zero, so the
             run starts from exactly that model's predictions (fine-tuning, init_weights)
  val        after every epoch, on a fixed seeded set of val_patches patches of the val cities:
             relative L2 of velocity and of wind speed over fluid cells whose centres lie in
             the flight band (30-120 m), appended to RUN_DIR/log.csv

RUN_DIR/checkpoint.pt (model, optimizer, scheduler, RNG states, position in the epoch, best
val) is written atomically after every epoch, every checkpoint_minutes, and when --max-minutes
runs out; --resume continues from it exactly (on CPU with the same thread count the result is
bit-identical to an uninterrupted run). RUN_DIR/best.pt holds the weights of the epoch with the
lowest velocity rel-L2 (what train/export.py exports).
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import json
import math
import os
import sys
import time
import tomllib
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import data  # noqa: E402
import export  # noqa: E402
import fno  # noqa: E402

CHECKPOINT_FORMAT = "geowind-train-checkpoint/1"
LOG_FIELDS = ["epoch", "step", "train_loss", "val_rel_l2_velocity", "val_rel_l2_speed", "lr",
              "seconds"]
TRAINER_KEYS = {  # name: (type, default)
    "seed": (int, 1),
    "batch_size": (int, 4),
    "batches_per_epoch": (int, 100),
    "epochs": (int, 20),
    "lr": (float, 1e-3),
    "weight_decay": (float, 1e-4),
    "lr_step_epochs": (int, 5),
    "lr_gamma": (float, 0.5),
    "val_patches": (int, 16),
    "val_batch": (int, 4),
    "checkpoint_minutes": (float, 5.0),
    # A geowind model folder (config.json + weights.safetensors) whose weights start the run
    # instead of random ones (fine-tuning; init_weights): "" for none. Relative paths are from
    # the repository root.
    "init_from": (str, ""),
}
MODEL_KEYS = {"width", "modes", "n_layers", "projection_hidden", "patch"}
# Optional [model] keys and their defaults. base: "profile" (learn the deviation from the
# dataset's profile.json, the profile baseline) or "none" (learn the velocity itself);
# extra_inputs: inputs appended after the features (train/data.py), e.g. ["fetch_km"].
MODEL_OPTIONAL = {"base": "none", "extra_inputs": []}
# Hyperparameters that may change on --resume (they do not change what was already computed).
RESUMABLE_CHANGES = {"epochs", "checkpoint_minutes"}


class TrainError(Exception):
    """A user error: the message names the flag or file, the problem and the fix."""


def read_config(path: Path) -> tuple[dict, dict]:
    """([trainer], [model]) tables of the TOML config, checked; other tables are ignored."""
    try:
        doc = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise TrainError(f"--config {path}: no such file; pass the path of configs/train.toml")
    except tomllib.TOMLDecodeError as e:
        raise TrainError(f"{path}: not valid TOML ({e}); fix the syntax")
    for table in ("trainer", "model"):
        if table not in doc:
            raise TrainError(f"{path}: no [{table}] table; add it (see configs/train.toml)")
    tr = {}
    for k, v in doc["trainer"].items():
        if k not in TRAINER_KEYS:
            raise TrainError(f"{path}: unknown key trainer.{k}; known: {sorted(TRAINER_KEYS)}")
        typ = TRAINER_KEYS[k][0]
        if typ is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, typ) or isinstance(v, bool):
            raise TrainError(f"{path}: trainer.{k} = {v!r} must be a {typ.__name__}")
        tr[k] = v
    for k, (_, default) in TRAINER_KEYS.items():
        tr.setdefault(k, default)
    for k in ("batch_size", "batches_per_epoch", "epochs", "lr_step_epochs", "val_patches",
              "val_batch"):
        if tr[k] < 1:
            raise TrainError(f"{path}: trainer.{k} = {tr[k]} must be at least 1")
    if not tr["lr"] > 0 or tr["weight_decay"] < 0 or not 0 < tr["lr_gamma"] <= 1:
        raise TrainError(f"{path}: trainer.lr must be > 0, weight_decay >= 0, lr_gamma in (0, 1]")
    m = dict(doc["model"])
    unknown = set(m) - MODEL_KEYS - set(MODEL_OPTIONAL)
    missing = MODEL_KEYS - set(m)
    if unknown or missing:
        raise TrainError(f"{path}: [model] has unknown keys {sorted(unknown)} / lacks "
                         f"{sorted(missing)}; it needs {sorted(MODEL_KEYS)} and may have "
                         f"{sorted(MODEL_OPTIONAL)}")
    for k, v in MODEL_OPTIONAL.items():
        m.setdefault(k, v)
    if m["base"] not in ("none", "profile"):
        raise TrainError(f"{path}: model.base = {m['base']!r} must be \"none\" or \"profile\"")
    extra = m["extra_inputs"]
    if (not isinstance(extra, list) or len(set(extra)) != len(extra)
            or any(e not in data.EXTRA_INPUTS for e in extra)):
        raise TrainError(f"{path}: model.extra_inputs = {extra!r} must list distinct names of "
                         f"{list(data.EXTRA_INPUTS)}")
    for k in ("modes", "patch"):
        if (not isinstance(m[k], list) or len(m[k]) != 3
                or not all(isinstance(v, int) and v > 0 for v in m[k])):
            raise TrainError(f"{path}: model.{k} = {m[k]!r} must be 3 positive integers (z, y, x)")
    for k in ("width", "n_layers", "projection_hidden"):
        if not isinstance(m[k], int) or m[k] < 1:
            raise TrainError(f"{path}: model.{k} = {m[k]!r} must be a positive integer")
    return tr, dict(m)


def base_profile(m: dict, ds: data.Dataset) -> dict | None:
    """The [model] base's profile per layer of the dataset's feature grid (velocity / u_ref),
    or None for base = "none"."""
    if m["base"] == "none":
        return None
    path = ds.root / "profile.json"
    if not path.is_file():
        raise TrainError(f"{path}: missing (model.base = \"profile\" needs the dataset's profile; "
                         "`geowind dataset build` writes it)")
    dz = ds.cities[0].dz
    nz = max(c.shape[0] for c in ds.cities)
    layers = data.base_profile_layers(json.loads(path.read_text()), dz, nz)
    return {"dz": dz, "u": [float(v) for v in layers[:, 0]],
            "w": [float(v) for v in layers[:, 2]]}


def base_layers(cfg: fno.FnoConfig) -> np.ndarray | None:
    """(nz, 3) base profile of a config, v = 0; None without one."""
    b = cfg.base_profile
    if b is None:
        return None
    out = np.zeros((len(b["u"]), 3), dtype=np.float32)
    out[:, 0], out[:, 2] = b["u"], b["w"]
    return out


def model_config(m: dict, ds: data.Dataset, output_norm: dict | None) -> fno.FnoConfig:
    version, channels = fno.features_version()
    if ds.features_version != version or len(ds.channels) != channels:
        raise TrainError(f"{ds.root / 'manifest.json'}: features {ds.features_version!r} with "
                         f"{len(ds.channels)} channels, but this geowind computes {version!r} "
                         f"with {channels}; rebuild the dataset")
    mz, my, mx = m["modes"]
    extra = list(m.get("extra_inputs", []))
    return fno.FnoConfig(features_version=version, in_channels=channels + len(extra),
                         extra_inputs=extra, width=m["width"],
                         modes={"z": mz, "y": my, "x": mx}, n_layers=m["n_layers"],
                         projection_hidden=m["projection_hidden"], patch=list(m["patch"]),
                         output_norm=output_norm, base_profile=base_profile(m, ds))


def init_weights(init_from: str, cfg: fno.FnoConfig) -> tuple[dict, dict, dict | None]:
    """(state_dict, output_norm, base_profile) for a run that starts from the exported model
    folder init_from, in training units (velocity / u_ref: the exported model's output_norm and
    base profile carry the factor u_ref, train/export.py).

    The architecture must match cfg's. The model's inputs must be the first of cfg's (the same
    features, then a prefix of cfg.extra_inputs): the lifting layer gains a zero column for every
    further input, so the new network computes exactly the old one until training moves those
    weights."""
    from safetensors.torch import load_file

    folder = Path(init_from)
    if not folder.is_absolute():
        folder = fno.REPO / folder
    where = f"trainer.init_from = {init_from!r}"
    try:
        old = fno.FnoConfig.load(folder / fno.CONFIG_FILE)
        state = {k: v.float() for k, v in load_file(str(folder / fno.WEIGHTS_FILE)).items()}
    except FileNotFoundError as e:
        raise TrainError(f"{where}: {e.filename} is missing; name a model folder with "
                         "config.json and weights.safetensors (e.g. data/models/default)")
    except (ValueError, TypeError, OSError) as e:
        raise TrainError(f"{where}: not a readable geowind model ({e})")
    arch = ("features_version", "out_channels", "width", "modes", "n_layers",
            "projection_hidden")
    differ = [k for k in arch if getattr(old, k) != getattr(cfg, k)]
    if differ:
        have = ", ".join(f"{k} {getattr(old, k)!r}" for k in differ)
        want = ", ".join(repr(getattr(cfg, k)) for k in differ)
        raise TrainError(f"{where}: its {have} differ from [model]'s ({want}); fine-tuning "
                         "needs the same architecture")
    n_extra = len(old.extra_inputs)
    if old.extra_inputs != cfg.extra_inputs[:n_extra]:
        raise TrainError(f"{where}: its extra inputs {old.extra_inputs} are not the first of "
                         f"[model].extra_inputs {cfg.extra_inputs}")
    if (old.base_profile is None) != (cfg.base_profile is None):
        old_base = "none" if old.base_profile is None else "profile"
        raise TrainError(f"{where}: its base ({old_base!r}) differs from [model].base; set "
                         "base to match the model")
    lift = state.get("lift.weight")
    if lift is None or lift.shape != (old.width, old.in_channels):
        raise TrainError(f"{where}: lift.weight missing or not ({old.width}, {old.in_channels})")
    state["lift.weight"] = torch.cat(
        [lift, torch.zeros(old.width, cfg.in_channels - old.in_channels)], dim=1)
    u_ref = export.U_REF
    norm = old.output_norm or {"mean": [0.0] * old.out_channels, "std": [1.0] * old.out_channels}
    norm = {"mean": [m / u_ref for m in norm["mean"]], "std": [s / u_ref for s in norm["std"]]}
    base = old.base_profile
    if base is not None:
        base = {"dz": base["dz"], "u": [v / u_ref for v in base["u"]],
                "w": [v / u_ref for v in base["w"]]}
    return state, norm, base


def masked_rmse(pred_n: torch.Tensor, y_n: torch.Tensor, fluid: torch.Tensor) -> torch.Tensor:
    """RMSE over the fluid cells of the batch, all components pooled."""
    se = ((pred_n - y_n) ** 2).sum(-1) * fluid
    n = fluid.sum().clamp(min=1.0) * pred_n.shape[-1]
    return torch.sqrt(se.sum() / n)


def val_metrics(pred: np.ndarray, y: np.ndarray, band: np.ndarray) -> np.ndarray:
    """Sums (|dv|^2, (|v̂|-|v|)^2, |v|^2) over the band cells, float64."""
    p = pred[band].astype(np.float64)
    t = y[band].astype(np.float64)
    sp = np.linalg.norm(p, axis=-1)
    st = np.linalg.norm(t, axis=-1)
    return np.array([((p - t) ** 2).sum(), ((sp - st) ** 2).sum(), (t ** 2).sum()])


def evaluate(model, val_batches, device) -> tuple[float, float]:
    if not val_batches:
        return math.nan, math.nan
    model.eval()
    sums = np.zeros(3)
    with torch.no_grad():
        for b in val_batches:
            pred = model(torch.from_numpy(b.x).to(device)).cpu().numpy()
            base = b.base[:, :, None, None, :]  # the full velocity: network output + base
            sums += val_metrics(pred + base, b.y + base, b.band)
    model.train()
    if sums[2] <= 0:
        return math.nan, math.nan
    return float(math.sqrt(sums[0] / sums[2])), float(math.sqrt(sums[1] / sums[2]))


def atomic_torch_save(obj, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainError("--device cuda: no CUDA device is available; use --device cpu or auto")
    if name not in ("cpu", "cuda"):
        raise TrainError(f"--device {name}: expected auto, cpu or cuda")
    return torch.device(name)


def read_log(path: Path, upto_epoch: int) -> list:
    """Rows of log.csv with epoch <= upto_epoch (a crash after the log line but before the
    checkpoint would otherwise leave a duplicate)."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if int(r["epoch"]) <= upto_epoch]


def write_log(path: Path, rows: list) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="dataset folder (manifest.json)")
    ap.add_argument("--out", required=True, type=Path, help="run folder")
    ap.add_argument("--config", type=Path, default=fno.REPO / "configs" / "train.toml")
    ap.add_argument("--resume", action="store_true", help="continue RUN_DIR/checkpoint.pt")
    ap.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    ap.add_argument("--max-minutes", type=float, default=None,
                    help="stop cleanly with a checkpoint after this many minutes")
    ap.add_argument("--threads", type=int, default=None, help="CPU threads for PyTorch")
    ap.add_argument("--seed", type=int, default=None, help="overrides trainer.seed")
    ap.add_argument("--epochs", type=int, default=None, help="overrides trainer.epochs")
    ap.add_argument("--quiet", action="store_true")
    return ap.parse_args(argv)


def run(argv=None) -> int:
    args = parse_args(argv)
    t_session = time.perf_counter()
    tr, mtab = read_config(args.config)
    if args.seed is not None:
        tr["seed"] = args.seed
    if args.epochs is not None:
        if args.epochs < 1:
            raise TrainError(f"--epochs {args.epochs}: must be at least 1")
        tr["epochs"] = args.epochs
    if args.threads is not None:
        if args.threads < 1:
            raise TrainError(f"--threads {args.threads}: must be at least 1")
        torch.set_num_threads(args.threads)
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise TrainError(f"--max-minutes {args.max_minutes}: must be positive")
    device = pick_device(args.device)
    if device.type == "cpu":
        torch.use_deterministic_algorithms(True)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))

    ds = data.Dataset(args.data)
    out = args.out
    init_state = None
    ckpt_path, best_path, log_path = out / "checkpoint.pt", out / "best.pt", out / "log.csv"
    if args.resume:
        if not ckpt_path.exists():
            raise TrainError(f"--resume: {ckpt_path} does not exist; start without --resume")
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if ck.get("format") != CHECKPOINT_FORMAT:
            raise TrainError(f"{ckpt_path}: not a {CHECKPOINT_FORMAT} checkpoint")
        diff = {k for k in tr if tr[k] != ck["trainer"].get(k)} - RESUMABLE_CHANGES
        if diff or {**MODEL_OPTIONAL, **ck["model_table"]} != mtab:
            raise TrainError(f"--resume: {args.config} differs from the checkpoint's settings "
                             f"({sorted(diff) or '[model]'}); resume with the config the run "
                             "started with (only epochs and checkpoint_minutes may change)")
        cfg = fno.FnoConfig(**ck["model_config"])
        # The dataset may have grown since (the build adds cities as they finish): keep training
        # on the cities the run started with, so the continuation is exact and output_norm fits.
        names = ck["cities"]
        have = {c.name for c in ds.cities}
        lost = [n for n in names if n not in have]
        if lost:
            raise TrainError(f"--data {args.data}: cities {lost} of the checkpoint are gone from "
                             "the manifest; resume with the dataset the run started with")
        new = sorted(have - set(names))
        if new:
            say(f"note: ignoring {len(new)} cities added to the dataset since the run started")
        ds.cities = [c for c in ds.cities if c.name in set(names)]
    else:
        if ckpt_path.exists():
            raise TrainError(f"--out {out}: already holds a checkpoint; pass --resume to continue "
                             "it or choose another --out")
        cfg = model_config(mtab, ds, None)
        if tr["init_from"]:
            init_state, cfg.output_norm, init_base = init_weights(tr["init_from"], cfg)
            if init_base is not None:
                cfg.base_profile = init_base  # the model's own, which its weights fit
            say(f"starting from the weights of {tr['init_from']} (its output_norm kept)")
        else:
            say("computing output_norm over the fluid cells of the training cities ...")
            stats = data.target_stats(ds, "train", base_layers(cfg))
            cfg.output_norm = {"mean": stats["mean"], "std": stats["std"]}
        out.mkdir(parents=True, exist_ok=True)
        ck = None
    patch = tuple(cfg.patch)
    base = base_layers(cfg)
    train_s = data.PatchSampler(ds, "train", patch, mirror=True, base=base,
                                extra_inputs=cfg.extra_inputs)
    val_cities = ds.split("val")
    val_batches = []
    if val_cities:
        val_s = data.PatchSampler(ds, "val", patch, mirror=False, base=base,
                                  extra_inputs=cfg.extra_inputs)
        vpos = val_s.positions(np.random.default_rng([tr["seed"], 1]), tr["val_patches"])
        val_batches = [val_s.assemble(vpos[i:i + tr["val_batch"]])
                       for i in range(0, len(vpos), tr["val_batch"])]
    else:
        say("warning: no val cities in the manifest yet; validation is skipped (NaN)")

    torch.manual_seed(tr["seed"])
    model = fno.FNO(cfg).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=tr["lr"], weight_decay=tr["weight_decay"])
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=tr["lr_step_epochs"],
                                            gamma=tr["lr_gamma"])
    rng = np.random.default_rng([tr["seed"], 0])
    state = {"epoch": 0, "batch_in_epoch": 0, "step": 0, "loss_sum": 0.0, "loss_n": 0,
             "best_val": math.inf, "best_epoch": 0, "elapsed_s": 0.0}
    if ck is None and init_state is not None:
        model.load_state_dict(init_state, strict=True)
    if ck is not None:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        rng.bit_generator.state = ck["rng_numpy"]
        torch.set_rng_state(ck["rng_torch"])
        state.update(ck["state"])
        say(f"resumed {ckpt_path}: epoch {state['epoch']}, batch {state['batch_in_epoch']}, "
            f"step {state['step']}")
    else:
        (out / "model_config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    log_rows = read_log(log_path, state["epoch"])
    mean = torch.tensor(cfg.output_norm["mean"], device=device)
    std = torch.tensor(cfg.output_norm["std"], device=device)

    elapsed0 = state["elapsed_s"]
    t_last_ckpt = time.perf_counter()

    def elapsed() -> float:
        return elapsed0 + time.perf_counter() - t_session

    def save_checkpoint():
        state["elapsed_s"] = elapsed()
        atomic_torch_save({
            "format": CHECKPOINT_FORMAT, "model": model.state_dict(),
            "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
            "rng_numpy": copy.deepcopy(rng.bit_generator.state),
            "rng_torch": torch.get_rng_state(), "state": dict(state), "trainer": dict(tr),
            "model_table": mtab, "model_config": asdict(cfg),
            "cities": [c.name for c in ds.cities],
            "data": str(Path(args.data).resolve())}, ckpt_path)

    say(f"device {device}, threads {torch.get_num_threads()}, patch {patch}, width {cfg.width}, "
        f"modes {cfg.modes}, {sum(p.numel() for p in model.parameters()):,} parameters, "
        f"{len(train_s.cities)} train / {len(val_cities)} val cities")
    model.train()
    while state["epoch"] < tr["epochs"]:
        while state["batch_in_epoch"] < tr["batches_per_epoch"]:
            b = train_s.batch(rng, tr["batch_size"])
            x = torch.from_numpy(b.x).to(device)
            y_n = (torch.from_numpy(b.y).to(device) - mean) / std
            fl = torch.from_numpy(b.fluid).to(device=device, dtype=torch.float32)
            opt.zero_grad(set_to_none=True)
            loss = masked_rmse(model.forward_normalized(x), y_n, fl)
            loss.backward()
            opt.step()
            state["loss_sum"] += float(loss.detach())
            state["loss_n"] += 1
            state["batch_in_epoch"] += 1
            state["step"] += 1
            now = time.perf_counter()
            if args.max_minutes is not None and now - t_session >= 60.0 * args.max_minutes:
                save_checkpoint()
                say(f"--max-minutes {args.max_minutes} reached at step {state['step']} (epoch "
                    f"{state['epoch'] + 1}, batch {state['batch_in_epoch']}); checkpoint "
                    f"written, continue with --resume")
                return 0
            if now - t_last_ckpt >= 60.0 * tr["checkpoint_minutes"]:
                save_checkpoint()
                t_last_ckpt = now
        # end of epoch: validate, step the schedule, log, checkpoint
        lr = opt.param_groups[0]["lr"]
        v_vel, v_spd = evaluate(model, val_batches, device)
        state["epoch"] += 1
        train_loss = state["loss_sum"] / max(state["loss_n"], 1)
        state.update(batch_in_epoch=0, loss_sum=0.0, loss_n=0)
        with warnings.catch_warnings():
            # A process resumed exactly at an epoch end steps the schedule before any
            # optimizer step of its own; PyTorch warns, but the loaded state is already right.
            warnings.filterwarnings("ignore", message="Detected call of `lr_scheduler.step")
            sched.step()
        # Without val cities the latest epoch counts as the best.
        if not math.isfinite(v_vel) or v_vel < state["best_val"]:
            if math.isfinite(v_vel):
                state["best_val"], state["best_epoch"] = v_vel, state["epoch"]
            atomic_torch_save({"format": CHECKPOINT_FORMAT + "+best", "model": model.state_dict(),
                               "model_config": asdict(cfg), "epoch": state["epoch"],
                               "data": str(Path(args.data).resolve()),
                               "val_rel_l2_velocity": v_vel, "val_rel_l2_speed": v_spd},
                              best_path)
        log_rows.append({"epoch": state["epoch"], "step": state["step"],
                         "train_loss": f"{train_loss:.6g}", "val_rel_l2_velocity": f"{v_vel:.6g}",
                         "val_rel_l2_speed": f"{v_spd:.6g}", "lr": f"{lr:.6g}",
                         "seconds": f"{elapsed():.1f}"})
        save_checkpoint()
        write_log(log_path, log_rows)
        t_last_ckpt = time.perf_counter()
        say(f"epoch {state['epoch']}/{tr['epochs']} step {state['step']}: train {train_loss:.4f}, "
            f"val rel-L2 velocity {v_vel:.4f} speed {v_spd:.4f}, lr {lr:.3g}, "
            f"{elapsed():.0f} s")
    if state["best_epoch"]:
        say(f"done: best val rel-L2 velocity {state['best_val']:.4f} at epoch "
            f"{state['best_epoch']}")
    else:
        say(f"done: no val cities, so best.pt holds the last epoch ({state['epoch']})")
    return 0


def main():
    try:
        sys.exit(run())
    except (TrainError, data.DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
