"""Write the committed FNO parity fixtures under tests/fixtures/fno/ (see train/README.md).

Each fixture folder is a model folder (config.json + weights.safetensors) plus the input and
PyTorch's output. References are computed in float64 from the exact stored weights, so the Rust
float32 pass is compared with the architecture itself, not with PyTorch's rounding.

    python3 train/make_fixtures.py        # from the repository root; deterministic (seeded)
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fno  # noqa: E402

OUT = fno.REPO / "tests" / "fixtures" / "fno"
MASK64 = (1 << 64) - 1


def splitmix_input(shape, seed: int) -> np.ndarray:
    """Uniform [-1, 1) values from splitmix64 of the flat index; each is a multiple of 2^-23,
    so exact in float32. tests/fno_parity.rs regenerates the same array (too big to commit)."""
    n = int(np.prod(shape))
    with np.errstate(over="ignore"):
        state = (np.arange(1, n + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
                 + np.uint64(seed & MASK64))
        z = state
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    u = (z >> np.uint64(40)).astype(np.float64) / float(1 << 24)
    return (2.0 * u - 1.0).astype(np.float32).reshape(shape)


def build(name, shape, width, modes, n_layers, hidden, seed, spectral_dtype=torch.float32,
          input_kind="npy", z_slices=None):
    version, channels = fno.features_version()
    cfg = fno.FnoConfig(
        features_version=version, in_channels=channels, width=width,
        modes={"z": modes[0], "y": modes[1], "x": modes[2]}, n_layers=n_layers,
        projection_hidden=hidden, patch=list(shape),
        output_norm={"mean": [0.5, -0.25, 0.0], "std": [2.0, 1.5, 0.5]})
    torch.manual_seed(seed)
    model = fno.FNO(cfg)
    with torch.no_grad():
        for layer in model.layers:
            # Default init (scale 1/W²) gives tiny spectral paths; make them matter in the test.
            layer.spectral.weight.mul_(width)
            layer.spectral.weight.copy_(layer.spectral.weight.to(spectral_dtype).float())
    d = OUT / name
    if d.exists():
        shutil.rmtree(d)
    fno.save_model(model, d, spectral_dtype)

    rng = np.random.default_rng(seed)
    if input_kind == "npy":
        x = rng.standard_normal(tuple(shape) + (channels,)).astype(np.float32)
        np.save(d / "input.npy", x)
    else:
        x = splitmix_input(tuple(shape) + (channels,), seed)
    ref = fno.load_model(d).double()
    with torch.no_grad():
        y = ref(torch.from_numpy(x).double()[None])[0].numpy()
    meta = {"input": input_kind, "seed": seed}
    if z_slices is None:
        np.save(d / "output.npy", y.astype(np.float32))
    else:
        np.save(d / "output_z_slices.npy", y[z_slices].astype(np.float32))
        meta["z_slices"] = list(z_slices)
    meta["torch"] = torch.__version__
    (d / "fixture.json").write_text(json.dumps(meta, indent=2) + "\n")
    size = sum(f.stat().st_size for f in d.iterdir())
    print(f"{name}: {size / 1024:.0f} KiB, output rms {np.sqrt((y ** 2).mean()):.3f}")


def main():
    # Odd sizes, different modes per axis, two layers (GELU between).
    build("small", (9, 10, 11), 8, (2, 4, 3), 2, 16, seed=11)
    # Modes larger than the patch holds: clipped the same way in both implementations.
    build("clip", (5, 6, 7), 4, (4, 4, 4), 2, 8, seed=12)
    # Width above the 17 input channels, where Rust fuses the lifting into layer 0.
    build("wide", (7, 8, 9), 20, (2, 3, 2), 2, 12, seed=14, spectral_dtype=torch.float16)
    # Paper patch and modes at narrow width; f16 spectral weights; input regenerated in Rust
    # and only three z-slices of the output stored, to keep the committed files small.
    build("patch45", (45, 45, 45), 4, (12, 12, 12), 1, 8, seed=13,
          spectral_dtype=torch.float16, input_kind="splitmix", z_slices=[0, 22, 44])


if __name__ == "__main__":
    main()
