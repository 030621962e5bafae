"""Write the random-weight model tests/fixtures/fno/patch16 used by tests/predict.rs.

A 16³-cell patch keeps the prediction tests fast. Same approach as train/make_fixtures.py
(seeded init, spectral weights scaled by the width so the Fourier path matters); no parity
reference is stored: tests/predict.rs checks properties of the pipeline, not numbers.

    python3 scripts/make_predict_fixture.py     # from the repository root; deterministic
"""

import json
import shutil
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "train"))
import fno  # noqa: E402


def main():
    version, channels = fno.features_version()
    width = 4
    cfg = fno.FnoConfig(
        features_version=version, in_channels=channels, width=width,
        modes={"z": 4, "y": 4, "x": 4}, n_layers=1, projection_hidden=8,
        patch=[16, 16, 16],
        output_norm={"mean": [2.0, 0.0, 0.0], "std": [1.0, 0.5, 0.25]})
    torch.manual_seed(16)
    model = fno.FNO(cfg)
    with torch.no_grad():
        for layer in model.layers:
            layer.spectral.weight.mul_(width)
    d = REPO / "tests" / "fixtures" / "fno" / "patch16"
    if d.exists():
        shutil.rmtree(d)
    fno.save_model(model, d, torch.float32)
    (d / "fixture.json").write_text(json.dumps(
        {"purpose": "random weights for tests/predict.rs", "seed": 16,
         "torch": torch.__version__}, indent=2) + "\n")
    print(sum(f.stat().st_size for f in d.iterdir()), "bytes")


if __name__ == "__main__":
    main()
