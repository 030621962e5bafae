"""PyTorch reference of geowind's local 3D Fourier neural operator.

The same architecture runs in Rust (src/fno/); both are defined by one config.json and share
the weight file format (docs/model-format.md). Training uses this module; the Rust side only
runs inference.

Layouts: patches are channel-last, (B, nz, ny, nx, C) float32, like the features file
(nz, ny, nx, 17); the output is (B, nz, ny, nx, 3) = (u, v, w).

Architecture:
  lift      Linear(in_channels, W), pointwise
  L times   h = K_l(h) + Linear_l(h); GELU (exact erf form) after every layer but the last
            K_l: rfftn over (z, y, x), keep the lowest modes in the 4 corners
            (+-kz) x (+-ky) x (kx >= 0), complex W x W channel mixing per mode, irfftn
  project   Linear(W, hidden) -> GELU -> Linear(hidden, out_channels)
  denorm    v = raw * std + mean per output channel (optional)
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

CONFIG_FORMAT = "geowind-fno/1"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.safetensors"
REPO = Path(__file__).resolve().parent.parent


def features_version() -> tuple[str, int]:
    """Feature version and channel count, read from the Rust source so they cannot drift."""
    src = (REPO / "src" / "features" / "mod.rs").read_text()
    version = re.search(r'FEATURES_VERSION: &str = "([^"]+)"', src).group(1)
    block = re.search(r"CHANNELS: \[&str; (\d+)\]", src)
    return version, int(block.group(1))


@dataclass
class FnoConfig:
    features_version: str
    in_channels: int
    out_channels: int = 3
    width: int = 60
    modes: dict = field(default_factory=lambda: {"z": 12, "y": 12, "x": 12})
    n_layers: int = 4
    projection_hidden: int = 128
    patch: list = field(default_factory=lambda: [45, 45, 45])
    output_norm: dict | None = None
    # The network predicts the deviation from this height profile, which the caller adds back
    # at each fluid cell: {"dz": m, "u": [...], "w": [...]} per layer (k + 1/2)·dz of the
    # feature grid, in the output's units (velocity / u_ref in training, m/s at u_ref once
    # exported; docs/model-format.md). None: the network predicts the velocity itself.
    base_profile: dict | None = None
    format: str = CONFIG_FORMAT
    # Inputs appended after the feature channels, in order: "fetch_km" (distance downwind of
    # the city's upwind edge, km; data.FETCH_KM). Empty: the feature channels alone.
    extra_inputs: list = field(default_factory=list)

    def save(self, path: Path) -> None:
        d = asdict(self)
        if not d["extra_inputs"]:
            del d["extra_inputs"]  # the file of a plain model stays as before
        Path(path).write_text(json.dumps(d, indent=2) + "\n")

    @staticmethod
    def load(path: Path) -> "FnoConfig":
        d = json.loads(Path(path).read_text())
        if d.get("format") != CONFIG_FORMAT:
            raise ValueError(f"{path}: format {d.get('format')!r}, expected {CONFIG_FORMAT!r}")
        return FnoConfig(**d)


def kept_modes(modes: dict, shape) -> dict:
    """Modes used on a patch shape (nz, ny, nx); identical to FnoConfig::kept_modes in Rust.

    Positive corners keep at most ceil(n/2) frequencies, negative ones at most floor(n/2), so
    corners never overlap; the rfft half axis keeps at most nx//2 + 1.
    """
    nz, ny, nx = shape
    return {
        "z_pos": min(modes["z"], (nz + 1) // 2),
        "z_neg": min(modes["z"], nz // 2),
        "y_pos": min(modes["y"], (ny + 1) // 2),
        "y_neg": min(modes["y"], ny // 2),
        "x": min(modes["x"], nx // 2 + 1),
    }


_DFT_CACHE: dict = {}


def _dft_pair(n: int, pos: int, neg: int, cdt, device):
    """Forward rows F[k, j] = exp(-2 pi i f_k j / n) and inverse columns G[j, k] =
    exp(+2 pi i f_k j / n) / n for the kept frequencies f = 0..pos-1, then -neg..-1."""
    key = (n, pos, neg, cdt, str(device))
    if key not in _DFT_CACHE:
        f = torch.cat([torch.arange(pos), torch.arange(n - neg, n)])
        j = torch.arange(n)
        # (k, n) angles from the exact integer phase f*j mod n
        ang = 2.0 * torch.pi * (torch.outer(f, j) % n).double() / n
        fwd = torch.polar(torch.ones_like(ang), -ang).to(cdt)
        inv = (torch.polar(torch.ones_like(ang), ang) / n).T.contiguous().to(cdt)
        _DFT_CACHE[key] = (fwd.to(device), inv.to(device))
    return _DFT_CACHE[key]


class SpectralConv3d(nn.Module):
    """Spectral convolution on channel-last input (B, nz, ny, nx, W).

    weight: (4, W_in, W_out, mz, my, mx, 2) real, last axis (re, im); corners
    0: (+z, +y), 1: (-z, +y), 2: (+z, -y), 3: (-z, -y). Along a negative axis, weight index j
    is frequency j - m (PyTorch slicing [-m:]).
    """

    def __init__(self, width: int, modes: dict):
        super().__init__()
        self.width = width
        self.modes = dict(modes)
        scale = 1.0 / (width * width)
        shape = (4, width, width, modes["z"], modes["y"], modes["x"], 2)
        self.weight = nn.Parameter(scale * torch.rand(shape))

    def forward_reference(self, h: torch.Tensor) -> torch.Tensor:
        """Plain rfftn -> per-corner mixing -> irfftn; the definition `forward` is tested
        against (train/tests/test_train.py, TestFastSpectral). Slow in backward (many small
        slice copies)."""
        _, nz, ny, nx, _ = h.shape
        k = kept_modes(self.modes, (nz, ny, nx))
        mz, my = self.modes["z"], self.modes["y"]
        kx = k["x"]
        spec = torch.fft.rfftn(h, dim=(1, 2, 3))
        w = torch.view_as_complex(self.weight.to(spec.real.dtype).contiguous())
        out = torch.zeros(spec.shape[:-1] + (self.width,), dtype=spec.dtype, device=h.device)
        # (spectrum slice, weight slice) for the positive and negative corner of an axis
        z_sides = [(slice(0, k["z_pos"]), slice(0, k["z_pos"])),
                   (slice(nz - k["z_neg"], nz), slice(mz - k["z_neg"], mz))]
        y_sides = [(slice(0, k["y_pos"]), slice(0, k["y_pos"])),
                   (slice(ny - k["y_neg"], ny), slice(my - k["y_neg"], my))]
        for cy, (ys, wys) in enumerate(y_sides):
            for cz, (zs, wzs) in enumerate(z_sides):
                wc = w[cz + 2 * cy][:, :, wzs, wys, :kx]
                out[:, zs, ys, :kx, :] = torch.einsum(
                    "bzyxi,iozyx->bzyxo", spec[:, zs, ys, :kx, :], wc)
        return torch.fft.irfftn(out, s=(nz, ny, nx), dim=(1, 2, 3))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """Same map as `forward_reference`, computed as truncated transforms (like the Rust
        engine): rfft along x keeping the kx bins, then dense DFT matrices along y and z for
        the kept frequencies only, one batched matrix product for the mixing of all kept modes,
        inverse DFT matrices along z and y, and irfft along x (which zero-pads the missing x bins
        and drops the imaginary parts of kx = 0 and Nyquist, as irfftn does). A few large
        GEMMs instead of many small slice copies: a training step of the shipped configuration
        took 1.2x (1 thread) to 1.5x (2 threads) less CPU time (train/README.md)."""
        b, nz, ny, nx, w = h.shape
        k = kept_modes(self.modes, (nz, ny, nx))
        kx = k["x"]
        cdt = torch.complex128 if h.dtype == torch.float64 else torch.complex64
        fz, gz = _dft_pair(nz, k["z_pos"], k["z_neg"], cdt, h.device)
        fy, gy = _dft_pair(ny, k["y_pos"], k["y_neg"], cdt, h.device)
        kz, ky = fz.shape[0], fy.shape[0]
        a = torch.fft.rfft(h, dim=3)[:, :, :, :kx, :]                 # (b, nz, ny, kx, w)
        a = a.permute(0, 1, 3, 4, 2) @ fy.T                             # (b, nz, kx, w, ky)
        a = a.permute(0, 2, 3, 4, 1) @ fz.T                             # (b, kx, w, ky, kz)
        a = a.permute(1, 3, 4, 0, 2).reshape(kx * ky * kz, b, w)        # (modes, b, w_in)
        a = torch.bmm(a, self._mixing(k, kx, cdt))                      # (modes, b, w_out)
        a = a.reshape(kx, ky, kz, b, w).permute(3, 0, 4, 1, 2) @ gz.T   # (b, kx, w, ky, nz)
        a = a.transpose(3, 4) @ gy.T                                    # (b, kx, w, nz, ny)
        a = a.permute(0, 3, 4, 1, 2)                                    # (b, nz, ny, kx, w)
        return torch.fft.irfft(a, n=nx, dim=3)

    def _mixing(self, k: dict, kx: int, cdt) -> torch.Tensor:
        """Complex weights of the kept modes as (kx*ky*kz, w_in, w_out), modes ordered
        (x, y, z) with y and z in the order of `_dft_pair` (positive, then negative)."""
        w = torch.view_as_complex(self.weight.to(cdt.to_real()).contiguous())
        mz, my = self.modes["z"], self.modes["y"]
        rows = []
        for cy in range(2):
            zc = torch.cat([w[2 * cy][:, :, :k["z_pos"]], w[1 + 2 * cy][:, :, mz - k["z_neg"]:]],
                           dim=2)
            rows.append(zc)
        wf = torch.cat([rows[0][:, :, :, :k["y_pos"]], rows[1][:, :, :, my - k["y_neg"]:]], dim=3)
        wf = wf[..., :kx]                                  # (w_in, w_out, kz, ky, kx)
        return wf.permute(4, 3, 2, 0, 1).reshape(-1, self.width, self.width)


class FourierLayer(nn.Module):
    def __init__(self, width: int, modes: dict):
        super().__init__()
        self.spectral = SpectralConv3d(width, modes)
        self.pointwise = nn.Linear(width, width)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.spectral(h) + self.pointwise(h)


class FNO(nn.Module):
    def __init__(self, cfg: FnoConfig):
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.lift = nn.Linear(cfg.in_channels, w)
        self.layers = nn.ModuleList(FourierLayer(w, cfg.modes) for _ in range(cfg.n_layers))
        self.proj1 = nn.Linear(w, cfg.projection_hidden)
        self.proj2 = nn.Linear(cfg.projection_hidden, cfg.out_channels)
        norm = cfg.output_norm or {"mean": [0.0] * cfg.out_channels,
                                   "std": [1.0] * cfg.out_channels}
        # Not parameters and not in state_dict: the constants live in config.json.
        self.register_buffer("out_mean", torch.tensor(norm["mean"]), persistent=False)
        self.register_buffer("out_std", torch.tensor(norm["std"]), persistent=False)

    def forward_normalized(self, x: torch.Tensor) -> torch.Tensor:
        """Network output before de-normalization (what the training loss should see)."""
        h = self.lift(x)
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i + 1 < len(self.layers):
                h = F.gelu(h)  # exact erf GELU, as in the Rust kernels
        return self.proj2(F.gelu(self.proj1(h)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, nz, ny, nx, in_channels) -> (B, nz, ny, nx, out_channels) in physical units."""
        y = self.forward_normalized(x)
        return y * self.out_std.to(y.dtype) + self.out_mean.to(y.dtype)


def check_features(cfg: FnoConfig) -> None:
    version, channels = features_version()
    want = channels + len(cfg.extra_inputs)
    if cfg.features_version != version or cfg.in_channels != want:
        raise ValueError(
            f"config has features {cfg.features_version!r} with {cfg.in_channels} channels; "
            f"geowind computes {version!r} with {channels} plus {len(cfg.extra_inputs)} extra "
            "inputs")


def save_model(model: FNO, directory: Path, spectral_dtype: torch.dtype = torch.float32) -> None:
    """Write config.json + weights.safetensors. Spectral weights may go to float16 (half the
    size); everything else stays float32."""
    from safetensors.torch import save_file

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model.cfg.save(directory / CONFIG_FILE)
    tensors = {}
    for name, t in model.state_dict().items():
        t = t.detach().to("cpu")
        t = t.to(spectral_dtype if name.endswith("spectral.weight") else torch.float32)
        tensors[name] = t.contiguous()
    save_file(tensors, str(directory / WEIGHTS_FILE))


def load_model(directory: Path, check: bool = True) -> FNO:
    from safetensors.torch import load_file

    directory = Path(directory)
    cfg = FnoConfig.load(directory / CONFIG_FILE)
    if check:
        check_features(cfg)
    model = FNO(cfg)
    state = {k: v.float() for k, v in load_file(str(directory / WEIGHTS_FILE)).items()}
    model.load_state_dict(state, strict=True)
    return model


def flops_per_patch(cfg: FnoConfig, shape) -> float:
    """FLOPs of the Rust forward pass on one patch (same count as geowind::fno::flops_per_patch)."""
    nz, ny, nx = shape
    n = nz * ny * nx
    k = kept_modes(cfg.modes, shape)
    w, c, p, o = cfg.width, cfg.in_channels, cfg.projection_hidden, cfg.out_channels
    mx, kz, ky = k["x"], k["z_pos"] + k["z_neg"], k["y_pos"] + k["y_neg"]
    plane = ny * w
    x_fwd = 2 * mx * nx * nz * plane
    z_fwd = mx * 2 * kz * 2 * nz * plane
    y_fwd = mx * kz * 2 * ky * 2 * ny * w
    per_layer = 2 * (x_fwd + z_fwd + y_fwd) + mx * kz * ky * w * w * 4 + n * w * w
    return 2.0 * (n * c * w + cfg.n_layers * per_layer + n * (w * p + p * o))


__all__ = ["FNO", "FnoConfig", "SpectralConv3d", "kept_modes", "save_model", "load_model",
           "features_version", "flops_per_patch"]
