"""End-to-end tests of the trainer on a toy dataset (train/make_toy_dataset.py): sampling,
mirror augmentation, loss and metrics against brute force, bit-identical resume, export and
parity through the Rust loader. Needs PyTorch (not part of `cargo test`).

    python3 -m unittest discover -s train/tests -v        # from the repository root
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
import tempfile
import unittest
from pathlib import Path

import numpy as np
import torch

TRAIN = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(TRAIN))
import data  # noqa: E402
import export  # noqa: E402
import fno  # noqa: E402
import make_toy_dataset  # noqa: E402
import train  # noqa: E402

GEOWIND = fno.REPO / "target" / "release" / "geowind"
TOY_CONFIG = """
[trainer]
seed = 3
batch_size = 2
batches_per_epoch = 3
epochs = 2
lr = 3e-3
lr_step_epochs = 1
val_patches = 3
val_batch = 2
checkpoint_minutes = 5.0

[model]
width = 6
modes = [3, 4, 3]
n_layers = 2
projection_hidden = 8
patch = [16, 16, 16]

[dataset]  # another tool's table: ignored by the trainer
anything = 1
"""


class ToyCase(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = Path(tempfile.mkdtemp(prefix="gw-train-test-"))
        cls.data = cls.tmp / "toy"
        make_toy_dataset.main(["--out", str(cls.data), "--seed", "5", "--nz", "24"])
        cls.config = cls.tmp / "train.toml"
        cls.config.write_text(TOY_CONFIG)
        cls.ds = data.Dataset(cls.data)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def train(self, out, *extra):
        rc = train.run(["--data", str(self.data), "--out", str(out), "--config", str(self.config),
                        "--threads", "1", "--device", "cpu", "--quiet", *extra])
        self.assertEqual(rc, 0)


class TestData(ToyCase):
    def test_same_seed_same_batches(self):
        s = data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True)
        a = s.batch(np.random.default_rng(9), 3)
        b = s.batch(np.random.default_rng(9), 3)
        c = s.batch(np.random.default_rng(10), 3)
        for f in ("x", "y", "fluid", "band"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        self.assertFalse(np.array_equal(a.x, c.x))

    def test_positions_cover_the_ranges(self):
        s = data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True)
        pos = s.positions(np.random.default_rng(1), 4000)
        for ci, city in enumerate(s.cities):
            p = np.array([q[1:4] for q in pos if q[0] == ci])
            self.assertGreater(len(p), 500)
            np.testing.assert_array_equal(p.min(0), [0, 0, 0])
            np.testing.assert_array_equal(p.max(0), np.array(city.shape) - 16)
        mirrored = np.mean([q[4] for q in pos])
        self.assertAlmostEqual(mirrored, 0.5, delta=0.04)
        # column-weighted city choice
        cols = np.array([c.shape[1] * c.shape[2] for c in s.cities], dtype=float)
        freq = np.bincount([q[0] for q in pos], minlength=len(cols)) / len(pos)
        np.testing.assert_allclose(freq, cols / cols.sum(), atol=0.03)

    def test_mirror_is_the_flipped_city(self):
        s = data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True)
        city = s.cities[0]
        nz, ny, nx = city.shape
        z0, y0, x0 = 2, 5, 7
        x, y, fl, band, _ = s.read((0, z0, y0, x0, True))
        # brute force: mirror the whole city, then cut the patch at the mirrored position
        f = np.array(city.features)[:, ::-1].copy()
        t = np.array(city.target)[:, ::-1].copy()
        f[..., self.ds.sine_channels] *= -1
        t[..., 1] *= -1
        ym = ny - y0 - 16
        np.testing.assert_array_equal(x, f[z0:z0 + 16, ym:ym + 16, x0:x0 + 16])
        np.testing.assert_array_equal(y, t[z0:z0 + 16, ym:ym + 16, x0:x0 + 16])
        np.testing.assert_array_equal(fl, np.array(city.fluid)[:, ::-1][z0:z0 + 16, ym:ym + 16,
                                                                        x0:x0 + 16] != 0)
        self.assertEqual(self.ds.sine_channels, [5, 7, 9])
        # twice is the identity
        x2, y2, fl2 = data.mirror_patch(x, y, fl, self.ds.sine_channels)
        x0_, y0_, fl0_, _, _ = s.read((0, z0, y0, x0, False))
        np.testing.assert_array_equal(x2, x0_)
        np.testing.assert_array_equal(y2, y0_)
        np.testing.assert_array_equal(fl2, fl0_)

    def test_fetch_channel_follows_the_patch_position(self):
        plain = data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True)
        fetch = data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True,
                                  extra_inputs=["fetch_km"])
        pos = plain.positions(np.random.default_rng(4), 12)
        self.assertTrue(any(p[4] for p in pos) and not all(p[4] for p in pos))
        for p in pos:
            a, b = plain.read(p)[0], fetch.read(p)[0]
            self.assertEqual(b.shape, a.shape[:3] + (a.shape[3] + 1,))
            np.testing.assert_array_equal(b[..., :-1], a)
            dx = plain.cities[p[0]].dx
            want = (p[3] + np.arange(16) + 0.5) * dx / 1000.0
            # the same along z and y, mirrored or not: the distance from the west edge
            np.testing.assert_allclose(b[..., -1], np.broadcast_to(want, (16, 16, 16)),
                                       rtol=1e-6)
        with self.assertRaises(data.DatasetError):
            data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True,
                              extra_inputs=["fetch_m"])

    def test_band_is_fluid_in_30_to_120_m(self):
        s = data.PatchSampler(self.ds, "val", (16, 16, 16), mirror=False)
        c = s.cities[0]
        _, _, fl, band, _ = s.read((0, 4, 0, 0, False))
        zc = (np.arange(4, 20) + 0.5) * c.dz
        want = fl & ((zc >= 30) & (zc <= 120))[:, None, None]
        np.testing.assert_array_equal(band, want)
        self.assertTrue(band.any() and not band.all())

    def test_target_stats_brute_force(self):
        st = data.target_stats(self.ds, "train")
        v = np.concatenate([np.array(c.target)[np.array(c.fluid) != 0]
                            for c in self.ds.split("train")]).astype(np.float64)
        np.testing.assert_allclose(st["mean"], v.mean(0), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(st["std"], v.std(0), rtol=1e-8)
        self.assertEqual(st["cells"], len(v))


class TestBaseProfile(ToyCase):
    PROFILE = {"format": "geowind-profile/1", "z_m": [0.75, 2.25, 3.75, 5.25],
               "u_over_uref": [0.1, 0.4, float("nan"), 1.0], "w_over_uref": [0.0, 0.1, 0.2, 0.3]}

    def test_layers_interpolate_and_skip_nan(self):
        b = data.base_profile_layers(self.PROFILE, 1.5, 6)
        # u: NaN at 3.75 m is left out, so 3.75 m lies between 0.4 (2.25 m) and 1.0 (5.25 m)
        np.testing.assert_allclose(b[:, 0], [0.1, 0.4, 0.7, 1.0, 1.0, 1.0], rtol=1e-6)
        np.testing.assert_allclose(b[:, 2], [0.0, 0.1, 0.2, 0.3, 0.3, 0.3], rtol=1e-6)
        np.testing.assert_array_equal(b[:, 1], 0.0)
        with self.assertRaises(data.DatasetError):
            data.base_profile_layers({"format": "other"}, 1.5, 6)

    def test_sampler_takes_the_base_off_fluid_cells(self):
        nz = self.ds.cities[0].shape[0]
        base = np.stack([np.linspace(0.2, 1.4, nz), np.zeros(nz), np.linspace(0, 0.1, nz)],
                        axis=1).astype(np.float32)
        plain = data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True)
        res = data.PatchSampler(self.ds, "train", (16, 16, 16), mirror=True, base=base)
        for pos in [(0, 3, 2, 1, True), (1, 0, 4, 6, False)]:
            x, y, fl, band, b0 = plain.read(pos)
            xr, yr, flr, bandr, b = res.read(pos)
            np.testing.assert_array_equal(b0, 0.0)
            np.testing.assert_array_equal(b, base[pos[1]:pos[1] + 16])
            np.testing.assert_array_equal(x, xr)
            want = y - b[:, None, None, :] * fl[..., None]
            np.testing.assert_allclose(yr, want, rtol=0, atol=1e-7)
            np.testing.assert_array_equal(yr[~fl], 0.0)  # solid cells stay 0
        st = data.target_stats(self.ds, "train", base)
        v = np.concatenate([(np.array(c.target) - base[:, None, None, :])[np.array(c.fluid) != 0]
                            for c in self.ds.split("train")]).astype(np.float64)
        np.testing.assert_allclose(st["mean"], v.mean(0), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(st["std"], v.std(0), rtol=1e-6)


class TestLossAndMetrics(unittest.TestCase):
    def test_masked_rmse_ignores_solid_cells(self):
        g = torch.Generator().manual_seed(0)
        p, y = torch.randn(2, 4, 5, 6, 3, generator=g), torch.randn(2, 4, 5, 6, 3, generator=g)
        m = (torch.rand(2, 4, 5, 6, generator=g) < 0.7).float()
        want = np.sqrt(((p - y) ** 2).numpy()[m.numpy() > 0].mean())
        self.assertAlmostEqual(float(train.masked_rmse(p, y, m)), want, places=5)
        y2 = y.clone()
        y2[m == 0] = 1e3
        self.assertAlmostEqual(float(train.masked_rmse(p, y2, m)), want, places=5)

    def test_val_metrics_brute_force(self):
        rng = np.random.default_rng(0)
        p, t = rng.standard_normal((3, 4, 4, 4, 3)), rng.standard_normal((3, 4, 4, 4, 3))
        band = rng.random((3, 4, 4, 4)) < 0.5
        s = train.val_metrics(p, t, band)
        num = sum(((p[i] - t[i]) ** 2).sum() for i in np.ndindex(band.shape) if band[i])
        spd = sum((np.linalg.norm(p[i]) - np.linalg.norm(t[i])) ** 2
                  for i in np.ndindex(band.shape) if band[i])
        den = sum((t[i] ** 2).sum() for i in np.ndindex(band.shape) if band[i])
        np.testing.assert_allclose(s, [num, spd, den], rtol=1e-12)


class TestFastSpectral(unittest.TestCase):
    """fno.SpectralConv3d.forward (truncated DFTs) against the rfftn reference, with gradients."""

    def test_matches_reference(self):
        torch.manual_seed(0)
        for shape, modes, w in [((9, 10, 11), (2, 4, 3), 8), ((5, 6, 7), (4, 4, 4), 4),
                                ((8, 6, 10), (4, 3, 6), 5), ((16, 12, 16), (3, 4, 3), 6)]:
            sc = fno.SpectralConv3d(w, dict(zip("zyx", modes))).double()
            with torch.no_grad():
                sc.weight.mul_(w * w)
            h = torch.randn(2, *shape, w, dtype=torch.float64, requires_grad=True)
            a, b = sc(h), sc.forward_reference(h)
            a_, b_ = a.detach(), b.detach()
            ga = torch.autograd.grad(a.square().sum(), [h, sc.weight])
            gb = torch.autograd.grad(b.square().sum(), [h, sc.weight])
            self.assertLess(float((a_ - b_).abs().max() / b_.abs().max()), 1e-12, shape)
            for x, y in zip(ga, gb):
                self.assertLess(float((x - y).abs().max() / y.abs().max()), 1e-12, shape)

    def test_committed_fixtures(self):
        root = fno.REPO / "tests" / "fixtures" / "fno"
        for name in ("small", "clip", "wide"):
            model = fno.load_model(root / name).double()
            x = np.load(root / name / "input.npy")
            want = np.load(root / name / "output.npy").astype(np.float64)
            with torch.no_grad():
                got = model(torch.from_numpy(x).double()[None])[0].numpy()
            rel = np.linalg.norm(got - want) / np.linalg.norm(want)
            self.assertLess(rel, 1e-6, name)


class TestTrainResumeExport(ToyCase):
    PROFILE_DOC = {"format": "geowind-profile/1"}

    def params(self, run):
        return torch.load(run / "checkpoint.pt", weights_only=False)

    def log(self, run):
        with open(run / "log.csv") as f:
            return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]

    def assert_same_run(self, a, b):
        ca, cb = self.params(a), self.params(b)
        for k, v in ca["model"].items():
            self.assertTrue(torch.equal(v, cb["model"][k]), k)
        for sa, sb in zip(ca["optimizer"]["state"].values(), cb["optimizer"]["state"].values()):
            for k in sa:
                self.assertTrue(torch.equal(torch.as_tensor(sa[k]), torch.as_tensor(sb[k])), k)
        self.assertEqual(ca["rng_numpy"], cb["rng_numpy"])
        self.assertEqual(ca["scheduler"], cb["scheduler"])
        sa, sb = dict(ca["state"]), dict(cb["state"])
        sa.pop("elapsed_s")
        sb.pop("elapsed_s")
        self.assertEqual(sa, sb)
        self.assertEqual(self.log(a), self.log(b))

    def test_resume_is_bit_identical(self):
        straight = self.tmp / "straight"
        self.train(straight, "--epochs", "2")
        split = self.tmp / "split"
        self.train(split, "--epochs", "1")
        self.assertEqual(len(self.log(split)), 1)
        self.train(split, "--epochs", "2", "--resume")
        self.assert_same_run(straight, split)
        # stopped after every single step by --max-minutes (mid-epoch checkpoints)
        steps = self.tmp / "steps"
        self.train(steps, "--epochs", "2", "--max-minutes", "1e-9")
        for _ in range(10):
            if self.params(steps)["state"]["epoch"] == 2:
                break
            self.train(steps, "--epochs", "2", "--max-minutes", "1e-9", "--resume")
        self.assertEqual(self.params(steps)["state"]["epoch"], 2)
        self.assert_same_run(straight, steps)
        log = self.log(straight)
        self.assertEqual([r["epoch"] for r in log], ["1", "2"])
        self.assertEqual([float(r["lr"]) for r in log], [3e-3, 1.5e-3])  # StepLR halving
        for r in log:
            self.assertTrue(0 < float(r["val_rel_l2_velocity"]) < 10)

    def test_it_learns(self):
        """120 steps of a small model on the toy data: val rel-L2 of velocity falls well below
        that after the first epoch (0.33 -> 0.09 when this was written)."""
        cfg = self.tmp / "learn.toml"
        cfg.write_text(TOY_CONFIG.replace("batches_per_epoch = 3", "batches_per_epoch = 15")
                       .replace("epochs = 2", "epochs = 8").replace("lr_step_epochs = 1",
                                                                    "lr_step_epochs = 4")
                       .replace("width = 6", "width = 12").replace("modes = [3, 4, 3]",
                                                                  "modes = [4, 4, 4]")
                       .replace("batch_size = 2", "batch_size = 4")
                       .replace("projection_hidden = 8", "projection_hidden = 32"))
        run = self.tmp / "learn"
        rc = train.run(["--data", str(self.data), "--out", str(run), "--config", str(cfg),
                        "--threads", "1", "--device", "cpu", "--quiet"])
        self.assertEqual(rc, 0)
        v = [float(r["val_rel_l2_velocity"]) for r in self.log(run)]
        self.assertEqual(len(v), 8)
        self.assertLess(v[-1], 0.6 * v[0], v)
        self.assertLess(min(v), 0.2, v)

    def test_resume_ignores_cities_added_later(self):
        import json as _json
        grown = self.tmp / "grown"
        shutil.copytree(self.data, grown)
        straight = self.tmp / "grown_straight"
        self.train(straight, "--epochs", "2")
        run = self.tmp / "grown_split"
        self.train(run, "--epochs", "1")
        # a fourth city appears in the manifest (as the dataset build completes one)
        m = _json.loads((grown / "manifest.json").read_text())
        extra = dict(m["cities"][0], name="added_later")
        m["cities"].append(extra)
        (grown / "manifest.json").write_text(_json.dumps(m))
        rc = train.run(["--data", str(grown), "--out", str(run), "--config", str(self.config),
                        "--threads", "1", "--device", "cpu", "--quiet", "--epochs", "2",
                        "--resume"])
        self.assertEqual(rc, 0)
        self.assertNotIn("added_later", self.params(run)["cities"])
        self.assert_same_run(straight, run)

    @unittest.skipUnless(GEOWIND.is_file(), "target/release/geowind not built")
    def test_fetch_model_trains_exports_and_runs_in_rust(self):
        config = self.tmp / "train_fetch.toml"
        config.write_text(TOY_CONFIG.replace("patch = [16, 16, 16]",
                                             'patch = [16, 16, 16]\nextra_inputs = ["fetch_km"]'))
        run = self.tmp / "fetch_run"
        self.assertEqual(train.run(["--data", str(self.data), "--out", str(run), "--config",
                                    str(config), "--threads", "1", "--device", "cpu", "--quiet",
                                    "--epochs", "1"]), 0)
        out = self.tmp / "fetch_model"
        self.assertEqual(export.run(["--run", str(run), "--out", str(out), "--data",
                                     str(self.data)]), 0)
        cfg = json.loads((out / "config.json").read_text())
        self.assertEqual(cfg["extra_inputs"], ["fetch_km"])
        self.assertEqual(cfg["in_channels"], len(self.ds.channels) + 1)
        rep = json.loads((run / "export_fetch_model.json").read_text())
        self.assertTrue(rep["passed"])
        self.assertIn("val city", rep["parity_patch"])
        bad = self.tmp / "bad_fetch.toml"
        bad.write_text(TOY_CONFIG.replace("patch = [16, 16, 16]",
                                          'patch = [16, 16, 16]\nextra_inputs = ["fetch"]'))
        with self.assertRaises(train.TrainError):
            train.read_config(bad)

    def saved_model(self, name, extra_inputs=(), width=6):
        """A random exported-style model folder of the toy architecture (output in m/s)."""
        version, channels = fno.features_version()
        cfg = fno.FnoConfig(features_version=version, in_channels=channels + len(extra_inputs),
                            extra_inputs=list(extra_inputs), width=width,
                            modes={"z": 3, "y": 4, "x": 3}, n_layers=2, projection_hidden=8,
                            patch=[16, 16, 16],
                            output_norm={"mean": [4.0, 0.1, -0.2], "std": [2.0, 1.2, 0.8]})
        torch.manual_seed(11)
        model = fno.FNO(cfg)
        folder = self.tmp / name
        fno.save_model(model, folder)
        return folder, model

    def test_init_from_starts_at_the_model_and_fine_tunes(self):
        folder, old = self.saved_model("init_plain")
        cfg = train.model_config(train.read_config(self.config)[1] | {"extra_inputs":
                                                                       ["fetch_km"]},
                                 self.ds, None)
        state, norm, base = train.init_weights(str(folder), cfg)
        self.assertIsNone(base)
        np.testing.assert_allclose(norm["mean"], [1.0, 0.025, -0.05])
        np.testing.assert_allclose(norm["std"], [0.5, 0.3, 0.2])
        new = fno.FNO(cfg)
        new.load_state_dict(state, strict=True)
        x = torch.rand(2, 16, 16, 16, cfg.in_channels)
        with torch.no_grad():  # the new input's column is zero: same network whatever fetch
            a = old.forward_normalized(x[..., :-1])
            b = new.forward_normalized(x)
            x[..., -1] = 7.0
            c = new.forward_normalized(x)
        # equal up to float32 rounding (the wider matrix product may sum in another order)
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(c, a, rtol=1e-5, atol=1e-6)
        # a fine-tuning run from it: output_norm kept (training units), weights moved
        config = self.tmp / "finetune.toml"
        config.write_text(TOY_CONFIG.replace(
            "patch = [16, 16, 16]", 'patch = [16, 16, 16]\nextra_inputs = ["fetch_km"]')
            .replace("checkpoint_minutes = 5.0",
                     f"checkpoint_minutes = 5.0\ninit_from = {str(folder)!r}"))
        run = self.tmp / "finetune_run"
        self.assertEqual(train.run(["--data", str(self.data), "--out", str(run), "--config",
                                    str(config), "--threads", "1", "--device", "cpu", "--quiet",
                                    "--epochs", "1"]), 0)
        mc = json.loads((run / "model_config.json").read_text())
        np.testing.assert_allclose(mc["output_norm"]["mean"], norm["mean"])
        ck = self.params(run)
        self.assertFalse(torch.equal(ck["model"]["lift.weight"], state["lift.weight"]))
        self.assertEqual(ck["trainer"]["init_from"], str(folder))

    def test_shipped_configs_parse_and_the_fine_tune_fits_its_model(self):
        for path in sorted((fno.REPO / "configs").glob("*.toml")):
            if "[trainer]" in path.read_text():
                tr, m = train.read_config(path)
                self.assertGreater(tr["epochs"], 0, path)
        tr, m = train.read_config(fno.REPO / "configs" / "finetune_fetch.toml")
        cfg = train.model_config(m, self.ds, None)
        state, norm, _ = train.init_weights(tr["init_from"], cfg)
        self.assertEqual(tuple(state["lift.weight"].shape), (cfg.width, cfg.in_channels))

    def test_init_from_refusals(self):
        cfg = train.model_config(train.read_config(self.config)[1], self.ds, None)
        with self.assertRaisesRegex(train.TrainError, "missing"):
            train.init_weights(str(self.tmp / "no_such_model"), cfg)
        wide, _ = self.saved_model("init_wide", width=8)
        with self.assertRaisesRegex(train.TrainError, "width"):
            train.init_weights(str(wide), cfg)
        fetch, _ = self.saved_model("init_fetch", extra_inputs=["fetch_km"])
        with self.assertRaisesRegex(train.TrainError, "extra inputs"):
            train.init_weights(str(fetch), cfg)  # it needs an input the run does not give

    def test_refusals(self):
        run = self.tmp / "refuse"
        with self.assertRaises(train.TrainError):
            self.train(run, "--resume")
        self.train(run, "--epochs", "1")
        with self.assertRaises(train.TrainError):  # would overwrite a run
            self.train(run, "--epochs", "1")
        bad = self.tmp / "bad.toml"
        bad.write_text(TOY_CONFIG.replace("lr = 3e-3", "lr = 3e-3\nlearning_rate = 1"))
        with self.assertRaises(train.TrainError):
            train.read_config(bad)
        changed = self.tmp / "changed.toml"
        changed.write_text(TOY_CONFIG.replace("width = 6", "width = 7"))
        with self.assertRaises(train.TrainError):
            train.run(["--data", str(self.data), "--out", str(run), "--config", str(changed),
                       "--resume", "--quiet"])

    @unittest.skipUnless(GEOWIND.is_file(), "target/release/geowind not built")
    def test_export_parity_f32_and_f16(self):
        run = self.tmp / "export"
        self.train(run, "--epochs", "1")
        for f16 in (False, True):
            out = self.tmp / ("model_f16" if f16 else "model_f32")
            rc = export.run(["--run", str(run), "--out", str(out)] + (["--f16"] if f16 else []))
            self.assertEqual(rc, 0)
            rep = json.loads((run / f"export_{out.name}.json").read_text())
            self.assertTrue(rep["passed"])
            self.assertLess(rep["rel_l2_error"], 1e-4)
            self.assertIn("val city", rep["parity_patch"])
            self.assertEqual(sorted(p.name for p in out.iterdir()),
                             ["config.json", "weights.safetensors"])
            cfg = json.loads((out / "config.json").read_text())
            self.assertEqual(cfg["patch"], [16, 16, 16])
            self.assertIsNotNone(cfg["output_norm"])
            # the Python loader reads it back to the exported weights
            m = fno.load_model(out)
            ck = torch.load(run / "best.pt", weights_only=False)
            for k, v in ck["model"].items():
                got = m.state_dict()[k]
                if f16 and k.endswith("spectral.weight"):
                    v = v.half().float()
                self.assertTrue(torch.equal(got, v), k)
        # A residual model ([model] base = "profile"): the dataset's profile per layer, in the
        # config as velocity / u_ref during training and as m/s at u_ref once exported.
        nz = max(c.shape[0] for c in self.ds.cities)
        prof = dict(self.PROFILE_DOC, z_m=[(k + 0.5) * self.ds.cities[0].dz for k in range(nz)],
                    u_over_uref=[0.5 + 0.01 * k for k in range(nz)],
                    w_over_uref=[0.001 * k for k in range(nz)])
        rdata = self.tmp / "toy_profile"
        shutil.copytree(self.data, rdata)
        (rdata / "profile.json").write_text(json.dumps(prof))
        rconfig = self.tmp / "train_res.toml"
        rconfig.write_text(TOY_CONFIG.replace("patch = [16, 16, 16]",
                                              'patch = [16, 16, 16]\nbase = "profile"'))
        rrun = self.tmp / "export_res"
        self.assertEqual(train.run(["--data", str(rdata), "--out", str(rrun), "--config",
                                    str(rconfig), "--threads", "1", "--device", "cpu", "--quiet",
                                    "--epochs", "1"]), 0)
        mc = json.loads((rrun / "model_config.json").read_text())
        np.testing.assert_allclose(mc["base_profile"]["u"], prof["u_over_uref"], rtol=1e-6)
        self.assertLess(abs(mc["output_norm"]["mean"][0]), 0.5)  # the residual's, not u's
        rout = self.tmp / "model_res"
        self.assertEqual(export.run(["--run", str(rrun), "--out", str(rout)]), 0)
        cfg = json.loads((rout / "config.json").read_text())
        np.testing.assert_allclose(cfg["base_profile"]["u"],
                                   [4.0 * v for v in prof["u_over_uref"]], rtol=1e-6)
        self.assertTrue(json.loads((rrun / "export_model_res.json").read_text())["passed"])
        # A few toy steps leave the spectral weights near their small initial scale; make the
        # spectral path dominate (as in a trained model) so the parity check exercises it.
        strong = self.tmp / "export_strong"
        strong.mkdir()
        ck = torch.load(run / "best.pt", weights_only=False)
        for k in ck["model"]:
            if k.endswith("spectral.weight"):
                ck["model"][k] = ck["model"][k] * 4 * ck["model_config"]["width"]
        torch.save(ck, strong / "best.pt")
        for f16 in (False, True):
            out = self.tmp / ("strong_f16" if f16 else "strong_f32")
            rc = export.run(["--run", str(strong), "--out", str(out), "--data", str(self.data)]
                            + (["--f16"] if f16 else []))
            self.assertEqual(rc, 0)
            rep = json.loads((strong / f"export_{out.name}.json").read_text())
            self.assertLess(rep["rel_l2_error"], 1e-4)
            if f16:
                self.assertGreater(rep["f16_rounding_effect_rel_l2"], 1e-7)


if __name__ == "__main__":
    unittest.main()
