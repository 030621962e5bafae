"""Patch sampling from a geowind training dataset (layout: `geowind dataset build`,
documented in train/README.md "Dataset layout").

DIR/manifest.json lists the completed cities; each has float32 features (nz, ny, nx, 17),
float32 target (nz, ny, nx, 3) = time-mean CFD velocity / u_ref, and a uint8 fluid mask
(nz, ny, nx). Arrays are memory-mapped, so a city costs no memory until a patch is read.

Sampling (all random choices from one numpy Generator, so the same seed gives the same
batches, and its state can be checkpointed):
  city      chosen with probability proportional to its column count ny*nx, so every column
            of the split is equally likely whatever the city sizes
  offset    z0 uniform over [0, nz - pz], y0 over [0, ny - py], x0 over [0, nx - px]
  mirror    with probability 0.5 per patch (training only): y -> -y (flip axis 1), v -> -v,
            and the horizontal-MDDF sine channels ("mddf_h_s*") negated: the mirror symmetry
            of the reference problem (inflow along +x).

Extra inputs (a model's `extra_inputs`) are appended after the features: "fetch_km", the
distance of the cell centre downwind of the city's west edge in km, (x0 + i + 1/2)·dx / 1000
(the dataset's fields are at the reference wind, from 270°, on the city grid, whose west edge
is x = 0; geowind's src/predict/fetch.rs computes the same at mission time). The mirror leaves
it unchanged.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DATASET_FORMAT = "geowind-dataset/1"
FETCH_KM = "fetch_km"
EXTRA_INPUTS = (FETCH_KM,)
FLIGHT_BAND_M = (30.0, 120.0)


class DatasetError(ValueError):
    """A dataset that cannot be used, with the file and what to do."""


@dataclass
class City:
    name: str
    split: str
    shape: tuple  # (nz, ny, nx)
    dz: float
    dx: float
    features: np.ndarray  # memory-mapped (nz, ny, nx, C) float32
    target: np.ndarray  # memory-mapped (nz, ny, nx, 3) float32
    fluid: np.ndarray  # memory-mapped (nz, ny, nx) uint8


@dataclass
class Batch:
    x: np.ndarray  # (B, pz, py, px, C) float32
    y: np.ndarray  # (B, pz, py, px, 3) float32, dimensionless (velocity / u_ref)
    fluid: np.ndarray  # (B, pz, py, px) bool
    band: np.ndarray  # (B, pz, py, px) bool: fluid and cell centre in the flight band
    # (B, pz, 3) the base profile (velocity / u_ref) already taken off y at fluid cells; zero
    # without one. The full velocity of a fluid cell is y + base.
    base: np.ndarray


def _load_array(root: Path, rel: str, dtype, shape) -> np.ndarray:
    path = root / rel
    if not path.is_file():
        raise DatasetError(f"{path}: missing (listed in {root / 'manifest.json'}); "
                           "rebuild that city with `geowind dataset build`")
    a = np.load(path, mmap_mode="r")
    if a.dtype != np.dtype(dtype) or tuple(a.shape) != tuple(shape):
        raise DatasetError(f"{path}: dtype {a.dtype} shape {a.shape}, expected {np.dtype(dtype)} "
                           f"{tuple(shape)}; rebuild that city")
    return a


class Dataset:
    def __init__(self, root: Path):
        self.root = Path(root)
        mpath = self.root / "manifest.json"
        if not mpath.is_file():
            raise DatasetError(f"{mpath}: no manifest; build the dataset with `geowind dataset "
                               "build --config configs/train.toml --out DIR` or pass --data DIR")
        m = json.loads(mpath.read_text())
        if m.get("format") != DATASET_FORMAT:
            raise DatasetError(f"{mpath}: format {m.get('format')!r}, expected {DATASET_FORMAT!r}")
        self.manifest = m
        self.channels = list(m["channels"])
        self.features_version = m["features_version"]
        self.flight_band = tuple(m.get("flight_band_m", FLIGHT_BAND_M))
        self.sine_channels = [i for i, c in enumerate(self.channels) if c.startswith("mddf_h_s")]
        c = len(self.channels)
        self.cities = []
        for e in m["cities"]:
            shape = tuple(int(s) for s in e["shape"])
            if e["split"] not in ("train", "val"):
                raise DatasetError(f"{mpath}: city {e['name']} has split {e['split']!r}, "
                                   "expected 'train' or 'val'")
            self.cities.append(City(
                name=e["name"], split=e["split"], shape=shape, dz=float(e["dz"]),
                dx=float(e["dx"]),
                features=_load_array(self.root, e["features"], np.float32, shape + (c,)),
                target=_load_array(self.root, e["target"], np.float32, shape + (3,)),
                fluid=_load_array(self.root, e["fluid"], np.uint8, shape)))

    def split(self, name: str) -> list:
        return [c for c in self.cities if c.split == name]


class PatchSampler:
    """Random patches of one split. `rng` is a numpy Generator owned by the caller (its state
    goes into checkpoints)."""

    def __init__(self, ds: Dataset, split: str, patch, mirror: bool, base=None,
                 extra_inputs=()):
        """`base`: the base profile of the model (`base_profile_layers`), taken off the target
        at fluid cells so the network learns the deviation from it; None for none.
        `extra_inputs`: the model's extra input channels (module docstring), appended in order."""
        unknown = [e for e in extra_inputs if e not in EXTRA_INPUTS]
        if unknown:
            raise DatasetError(f"extra inputs {unknown} are unknown; known: {list(EXTRA_INPUTS)}")
        self.extra_inputs = tuple(extra_inputs)
        self.ds = ds
        self.base = None if base is None else np.asarray(base, dtype=np.float32)
        self.cities = ds.split(split)
        self.patch = tuple(int(p) for p in patch)
        self.mirror = mirror
        if not self.cities:
            raise DatasetError(f"{ds.root / 'manifest.json'}: no {split!r} cities yet; wait for "
                               "the dataset build to complete one or use another dataset")
        for c in self.cities:
            if any(n < p for n, p in zip(c.shape, self.patch)):
                raise DatasetError(f"{ds.root / 'manifest.json'}: city {c.name} shape {c.shape} "
                                   f"is smaller than the patch {self.patch}; use a smaller "
                                   "[model] patch in the config")
        cols = np.array([c.shape[1] * c.shape[2] for c in self.cities], dtype=np.float64)
        self.weights = cols / cols.sum()

    def positions(self, rng: np.random.Generator, n: int) -> list:
        """n patch positions (city index, z0, y0, x0, mirrored), drawn in a fixed order."""
        pz, py, px = self.patch
        out = []
        for _ in range(n):
            ci = int(rng.choice(len(self.cities), p=self.weights))
            nz, ny, nx = self.cities[ci].shape
            z0 = int(rng.integers(0, nz - pz + 1))
            y0 = int(rng.integers(0, ny - py + 1))
            x0 = int(rng.integers(0, nx - px + 1))
            mir = bool(rng.random() < 0.5) if self.mirror else False
            out.append((ci, z0, y0, x0, mir))
        return out

    def read(self, pos) -> tuple:
        """(x, y, fluid, band) of one patch position, as new arrays."""
        ci, z0, y0, x0, mir = pos
        c = self.cities[ci]
        pz, py, px = self.patch
        sl = (slice(z0, z0 + pz), slice(y0, y0 + py), slice(x0, x0 + px))
        x = np.array(c.features[sl], dtype=np.float32)
        y = np.array(c.target[sl], dtype=np.float32)
        fluid = np.array(c.fluid[sl]) != 0
        if mir:
            x, y, fluid = mirror_patch(x, y, fluid, self.ds.sine_channels)
        for e in self.extra_inputs:
            if e == FETCH_KM:
                km = (np.arange(x0, x0 + px, dtype=np.float64) + 0.5) * c.dx / 1000.0
                col = np.broadcast_to(km.astype(np.float32)[None, None, :, None], (pz, py, px, 1))
                x = np.concatenate([x, col], axis=-1)
        base = np.zeros((pz, 3), dtype=np.float32)
        if self.base is not None:
            if z0 + pz > len(self.base):
                raise DatasetError(f"city {c.name}: {c.shape[0]} layers, but the base profile "
                                   f"has {len(self.base)}; rebuild the profile")
            base = self.base[z0:z0 + pz]
            y -= base[:, None, None, :] * fluid[..., None]
        zc = (np.arange(z0, z0 + pz) + 0.5) * c.dz
        lo, hi = self.ds.flight_band
        in_band = (zc >= lo) & (zc <= hi)
        band = fluid & in_band[:, None, None]
        return x, y, fluid, band, base

    def batch(self, rng: np.random.Generator, batch_size: int) -> Batch:
        return self.assemble(self.positions(rng, batch_size))

    def assemble(self, positions) -> Batch:
        parts = [self.read(p) for p in positions]
        return Batch(*(np.stack([p[i] for p in parts]) for i in range(5)))


def mirror_patch(x: np.ndarray, y: np.ndarray, fluid: np.ndarray, sine_channels) -> tuple:
    """Mirror one patch (nz, ny, nx, ·) about y: flip axis 1, v -> -v, sine channels negated."""
    x = np.ascontiguousarray(x[:, ::-1])
    y = np.ascontiguousarray(y[:, ::-1])
    fluid = np.ascontiguousarray(fluid[:, ::-1])
    x[..., sine_channels] *= -1.0
    y[..., 1] *= -1.0
    return x, y, fluid


def base_profile_layers(profile: dict, dz: float, nz: int) -> np.ndarray:
    """(nz, 3) base profile (velocity / u_ref) at the layer centres (k + 1/2)·dz from a
    geowind-profile/1 document (the dataset's profile.json): u and w linearly interpolated in
    z (held constant beyond its ends), v = 0 (the mirror symmetry), NaN layers (no fluid
    cell) as 0."""
    if profile.get("format") != "geowind-profile/1":
        raise DatasetError(f"profile format {profile.get('format')!r}, expected "
                           "'geowind-profile/1'")
    z = np.asarray(profile["z_m"], dtype=np.float64)
    zc = (np.arange(nz) + 0.5) * dz
    out = np.zeros((nz, 3), dtype=np.float64)
    for col, key in ((0, "u_over_uref"), (2, "w_over_uref")):
        v = np.asarray(profile[key], dtype=np.float64)
        ok = np.isfinite(v)
        if ok.any():
            out[:, col] = np.interp(zc, z[ok], v[ok])
    return out.astype(np.float32)


def target_stats(ds: Dataset, split: str = "train", base=None) -> dict:
    """Mean and standard deviation of the target per component over the fluid cells of a
    split (float64 sums, read z-layer block by block so memory stays small); with `base`
    ((nz, 3), see PatchSampler), of the target minus the base profile."""
    s = np.zeros(3)
    s2 = np.zeros(3)
    n = 0
    for c in ds.split(split):
        for k0 in range(0, c.shape[0], 8):
            t = np.asarray(c.target[k0:k0 + 8], dtype=np.float64)
            if base is not None:
                t = t - np.asarray(base[k0:k0 + t.shape[0]], dtype=np.float64)[:, None, None, :]
            f = np.asarray(c.fluid[k0:k0 + 8]) != 0
            v = t[f]
            s += v.sum(0)
            s2 += (v * v).sum(0)
            n += v.shape[0]
    if n == 0:
        raise DatasetError(f"{ds.root / 'manifest.json'}: no fluid cells in the {split!r} split")
    mean = s / n
    std = np.sqrt(np.maximum(s2 / n - mean * mean, 0.0))
    std = np.where(std > 1e-6, std, 1.0)  # a constant component is left unscaled
    return {"mean": [float(v) for v in mean], "std": [float(v) for v in std], "cells": int(n)}
