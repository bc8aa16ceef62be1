"""Training: config validation, loss decrease, exact resume, divergence guard, several processes (DDP)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from pacp_codec.errors import CheckpointError, ConfigError
from pacp_training.config import load_config
from pacp_training.losses import rate_distortion_loss
from pacp_training.train import CHECKPOINT_NAME, Trainer, TrainingDiverged, validate

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "configs" / "smoke.yaml"


def write_config(tmp_path, **sections) -> Path:
    cfg = yaml.safe_load(SMOKE.read_text())
    cfg["data"]["train"] = cfg["data"]["val"] = str(REPO / "samples")
    for section, values in sections.items():
        if values is None:
            cfg.pop(section, None)
        else:
            cfg.setdefault(section, {}).update(values)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.mark.parametrize(
    "sections, message",
    [
        ({"optim": {"lerning_rate": 1.0}}, "unknown key"),
        ({"optim": {"batch_size": "eight"}}, "must be an integer"),
        ({"optim": {"lr": -1.0}}, "optim.lr = -1: must be > 0"),
        ({"data": {"crop": 100}}, "multiple of 16"),
        ({"data": {"train": "/nonexistent/folder"}}, "does not exist"),
        ({"optim": {"lmbdas": [0.5]}}, "model's λ range"),
        ({"optim": {"distortion": "l1"}}, "'mse' or 'ms-ssim'"),
        ({"optim": {"distortion": "ms-ssim"}}, "needs data.crop >= 176"),
        ({"optim": {"distortion": "ms-ssim"}, "data": {"crop": 176, "val_crop": 128}}, "needs data.val_crop 0"),
        ({"optim": {"precision": "fp16"}}, "optim.precision must be 'auto', 'fp32' or 'bf16', got 'fp16'"),
        ({"model": {"N": 0}}, "positive integer"),
        ({"optim": {"warmup_steps": -1}}, "optim.warmup_steps must be >= 0"),
        ({"optim": {"warmup_steps": 10**6}}, "less than max_steps"),
        ({"optim": {"revived_rate_ramp": [5]}}, "optim.revived_rate_ramp must be"),
        ({"optim": {"revived_rate_ramp": [5, 2]}}, "0 <= start < end"),
        ({"optim": {"revived_rate_ramp": [0, 10**6]}}, "<= max_steps"),
        ({"optim": {"revived_rate_ramp": [0.5, 2]}}, "two whole steps"),
        ({"extra": {"a": 1}}, "unknown section"),
    ],
)
def test_config_errors_before_training(tmp_path, sections, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write_config(tmp_path, **sections))


def test_empty_data_folder_is_an_error(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("no images here")
    cfg = load_config(write_config(tmp_path, data={"train": str(empty)}, log={"out": str(tmp_path / "o")}))
    with pytest.raises(ConfigError, match=r"empty: no usable image \(.*; 1 file\(s\) left out\)$"), \
            pytest.warns(UserWarning, match="1 file.s. without an image suffix left out: readme.txt"):
        Trainer(cfg)

    (empty / "broken.png").write_text("not an image")
    cfg = load_config(write_config(tmp_path, data={"val": str(empty)}, log={"out": str(tmp_path / "o")}))
    with pytest.raises(ConfigError, match=r"no usable image \(need readable RGB/greyscale images; 2 file\(s\) left out\)$"), \
            pytest.warns(UserWarning, match="skipping .*broken.png: not a readable image"):
        Trainer(cfg)  # an MSE run asks nothing of the validation images' size
    cfg = load_config(write_config(tmp_path, data={"train": str(empty)}, log={"out": str(tmp_path / "o")}))
    with pytest.raises(ConfigError, match="of at least 64 px a side for the crop"), pytest.warns(UserWarning):
        Trainer(cfg)


@pytest.mark.slow
def test_cli_reports_config_error_without_traceback(tmp_path):
    bad = write_config(tmp_path, optim={"max_stepz": 3})
    proc = subprocess.run(
        [sys.executable, "-m", "pacp_cli", "train", "--config", str(bad)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert "unknown key" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_extends_merges_key_by_key_and_resolves_paths_per_file(tmp_path, monkeypatch):
    base_dir = tmp_path / "base"
    base_dir.mkdir()
    (base_dir / "samples").symlink_to(REPO / "samples")
    base = yaml.safe_load(SMOKE.read_text())
    base["data"].update(train="samples", val="samples")  # relative to base/, not to the child
    (base_dir / "base.yaml").write_text(yaml.safe_dump(base))
    child = tmp_path / "child.yaml"
    child.write_text("extends: base/base.yaml\noptim:\n  seed: 7\nlog:\n  out: elsewhere\n")
    cfg, ref = load_config(child), load_config(base_dir / "base.yaml")
    assert cfg.optim.seed == 7 and ref.optim.seed != 7
    assert cfg.data.train == str((base_dir / "samples").resolve()) == ref.data.train
    assert cfg.optim.lr == ref.optim.lr and cfg.model == ref.model
    assert cfg.log.out.endswith("elsewhere") and cfg.source == str(child)
    monkeypatch.chdir(REPO)  # a command-line data path is relative to the working directory
    no_val = load_config(child, {"data.val": "", "data.train": "samples"})  # "" switches validation off
    assert no_val.data.val == "" and no_val.data.train == str(REPO / "samples")


@pytest.mark.parametrize(
    "files, message",
    [
        ({"a.yaml": "extends: a.yaml\n"}, "makes a cycle"),
        ({"a.yaml": "extends: b.yaml\n", "b.yaml": "extends: a.yaml\n"}, "makes a cycle"),
        ({"a.yaml": "extends: missing.yaml\n"}, r"missing.yaml does not exist \(extended by"),
        ({"a.yaml": "extends: [b.yaml]\n"}, "'extends' must be the path"),
        ({"a.yaml": "extends: b.yaml\n", "b.yaml": "optim:\n  lerning_rate: 1\n"}, r"b.yaml: optim: unknown key"),
    ],
)
def test_extends_errors_name_the_file(tmp_path, files, message):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(tmp_path / "a.yaml")


SHIPPED_CONFIGS = sorted((REPO / "configs").glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED_CONFIGS, ids=[p.name for p in SHIPPED_CONFIGS])
def test_shipped_configs_load_and_print_as_complete_configs(path, tmp_path):
    samples = str(REPO / "samples")
    cfg = load_config(path, {"data.train": samples, "data.val": samples})
    printed = tmp_path / "printed.yaml"  # what --print-config writes: loads back to the same config
    printed.write_text(cfg.to_yaml())
    assert load_config(printed).to_dict() == cfg.to_dict()


def write_recipe(tmp_path, phases, name="recipe.yaml", **sections) -> Path:
    """A config with ``phases`` on the tiny model of configs/smoke.yaml and the bundled samples."""
    cfg = yaml.safe_load(SMOKE.read_text())
    cfg["data"]["train"] = cfg["data"]["val"] = str(REPO / "samples")
    del cfg["optim"]["max_steps"]
    cfg["log"]["out"] = str(tmp_path / "run")
    for section, values in sections.items():
        cfg.setdefault(section, {}).update(values)
    cfg["phases"] = phases
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_the_default_recipe_starts_from_scratch_and_ends_at_the_shipped_model():
    """configs/default.yaml trains from a fresh model; its last phase starts from the shipped model's
    architecture, so `--phases 27 --init` the shipped model continues it."""
    from pacp_codec.checkpoint import load_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT

    samples = str(REPO / "samples")
    cfg = load_config(REPO / "configs" / "default.yaml", {"data.train": samples, "data.val": samples})
    assert cfg.has_phases and (cfg.first_phase, cfg.last_phase) == (1, len(cfg.phases))
    assert cfg.phases[0].start_model == cfg.model and cfg.phases[0].revive is None
    assert cfg.phases[-1].start_model == load_model(DEFAULT_CHECKPOINT)[0].config
    assert [p.log.out for p in cfg.phases[:2]] == [str(Path(cfg.log.out) / "phase-01"), str(Path(cfg.log.out) / "phase-02")]


@pytest.mark.parametrize(
    "phases, message",
    [
        ("three", r"'phases' must be a non-empty list"),
        ([], r"'phases' must be a non-empty list"),
        ([{"seed": 1}], r"phase 1: steps is missing"),
        ([{"steps": 0}], r"phase 1: steps = 0: must be > 0"),
        ([{"steps": 2, "lerning_rate": 1.0}], r"phase 1: unknown key\(s\) lerning_rate \(known: "),
        ([{"steps": 2, "out": "elsewhere"}], r"phase 1: unknown key\(s\) out"),
        ([{"steps": 2, "max_steps": 3}], r"phase 1: unknown key\(s\) max_steps"),
        ([{"steps": 2}, {"steps": 2, "lr": "fast"}], r"phase 2: optim.lr must be a number"),
        ([{"steps": 2}, {"steps": 2, "lr": -1.0}], r"phase 2: optim.lr = -1: must be > 0"),
        ([{"steps": 2, "warmup_steps": 5}], r"phase 1: optim.warmup_steps must be >= 0 and less than max_steps \(2\)"),
        ([{"steps": 2}, {"steps": 2, "widen": {"N": 8}}], r"phase 2: widen.N must be larger than the model's N \(16\)"),
        ([{"steps": 2, "widen": {"M": 32}}], r"phase 1: widen: unknown key\(s\) M"),
        ([{"steps": 2, "reanchor": {}}], r"phase 1: 'reanchor' must give lmbda_min, lmbda_max or both"),
        ([{"steps": 2, "reanchor": {"lmbda_min": 0.5}}], r"phase 1: model λ range must satisfy"),
        ([{"steps": 2, "reanchor": {"lmbda_max": 0.05}}], r"phase 1: optim.lmbdas span .* but the model's λ range"),
        ([{"steps": 2, "revive": {"centre": 1}}], r"phase 1: revive.centre must be true or false"),
        ([{"steps": 2, "revive": {"dead_share": 2.0}}], r"phase 1: revive.dead_share = 2: must be < 1"),
        ([{"steps": 2}, {"steps": 5, "revived_rate_ramp": [1, 3]}],
         r"phase 2: optim.revived_rate_ramp needs a `revive` in the same phase"),
    ],
)
def test_bad_phases_are_config_errors_before_any_work(tmp_path, phases, message):
    path = write_recipe(tmp_path, phases)
    with pytest.raises(ConfigError, match=f"^{path}: {message}"):
        load_config(path)
    assert not (tmp_path / "run").exists()


def test_phases_give_the_steps_and_a_phase_range_must_lie_within_them(tmp_path):
    path = write_recipe(tmp_path, [{"steps": 2}], optim={"max_steps": 5})
    with pytest.raises(ConfigError, match="optim.max_steps: a config with phases gives each phase its `steps`"):
        load_config(path)
    path = write_recipe(tmp_path, [{"steps": 2}, {"steps": 3}])
    for spec, message in (("3", "the config has 2 phase"), ("2:1", "give 1 <= A <= B <= 2"), ("a:b", "give N, A:B")):
        with pytest.raises(ConfigError, match=message):
            load_config(path, phases=spec)
    with pytest.raises(ConfigError, match="the config has 1 phase"):
        load_config(write_config(tmp_path), phases="2")


@pytest.mark.slow
def test_print_config_shows_the_resolved_recipe(tmp_path):
    path = write_recipe(tmp_path, [{"steps": 2, "precision": "bf16"}, {"steps": 3, "seed": 4, "widen": {"N": 24}}])
    proc = subprocess.run(
        [sys.executable, "-m", "pacp_cli", "train", "--config", str(path), "--phases", "2", "--max-steps", "7",
         "--out", str(tmp_path / "elsewhere"), "--precision", "fp32", "--print-config"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    shown = yaml.safe_load(proc.stdout)
    assert "# phase 2\n" in proc.stdout
    assert shown["phases"] == [{"steps": 2}, {"steps": 7, "seed": 4, "widen": {"N": 24}}]  # --max-steps: phase 2's
    assert shown["optim"]["precision"] == "fp32" and "max_steps" not in shown["optim"]  # phase 1's bf16 overridden
    assert shown["log"]["out"] == str(tmp_path / "elsewhere") and not (tmp_path / "elsewhere").exists()
    printed = tmp_path / "printed.yaml"
    printed.write_text(proc.stdout)
    again = load_config(printed)
    assert again.to_dict() == shown  # the printout is a complete config of its own
    assert [p.to_dict() for p in again.phases] == [p.to_dict() for p in load_config(
        path, {"log.out": str(tmp_path / "elsewhere"), "optim.precision": "fp32", "optim.max_steps": 7},
        phases="2").phases]


TINY_RECIPE = [
    {"steps": 3},
    {"steps": 2, "seed": 5, "lr": 5.0e-4, "crop": 32, "reanchor": {"lmbda_min": 0.0009}, "lmbdas": [0.0009, 0.0932]},
    {"steps": 2, "seed": 6, "widen": {"N": 24}},
]


@pytest.mark.slow
def test_phases_run_in_order_with_their_settings_and_model_changes(tmp_path, monkeypatch):
    """Each phase trains with its own settings from the model the one before ended with, changed as
    the phase says at its start; each writes its model; part of the recipe run with --init from a
    phase's model gives what the whole run gave."""
    from pacp_codec.checkpoint import load_model
    from pacp_cli.main import main

    path = write_recipe(tmp_path, TINY_RECIPE, log={"val_every": 100}, optim={"lr_milestones": [1.0]})
    trainer = Trainer(load_config(path))
    seen, train_step = [], Trainer._train_step

    def recording(self, x, lmbda):
        adam = self.opt.state_dict()["state"].get(0)  # the steps this phase's Adam has taken
        seen.append((self.cfg.number, self.step, self._lr(), x.shape[-1], self.model.config.N,
                     self.model.config.lmbda_min, int(adam["step"]) if adam else 0))
        return train_step(self, x, lmbda)

    monkeypatch.setattr(Trainer, "_train_step", recording)
    final = trainer.run()
    assert seen == [(1, s, 1e-3, 64, 16, 0.0018, s) for s in range(3)] \
        + [(2, s, 5e-4, 32, 16, 0.0009, s) for s in range(2)] \
        + [(3, s, 5e-4, 32, 24, 0.0009, s) for s in range(2)]  # phase 2's lr and crop, kept
    assert final == tmp_path / "run" / "phase-03" / "model.safetensors"
    for number, (N, lmbda_min, step) in enumerate([(16, 0.0018, 3), (16, 0.0009, 2), (24, 0.0009, 2)], 1):
        model, provenance = load_model(tmp_path / "run" / f"phase-{number:02d}" / "model.safetensors")
        assert (model.config.N, model.config.lmbda_min, provenance["step"]) == (N, lmbda_min, step)
    state = torch.load(tmp_path / "run" / CHECKPOINT_NAME, weights_only=True)
    assert (state["phase"], state["step"]) == (3, 2)

    monkeypatch.setattr(Trainer, "_train_step", train_step)
    assert main(["train", "--config", str(path), "--phases", "3", "--init",
                 str(tmp_path / "run" / "phase-02" / "model.safetensors"), "--out", str(tmp_path / "part")]) == 0
    part, _ = load_model(tmp_path / "part" / "phase-03" / "model.safetensors")
    whole, _ = load_model(final)
    for (name, a), (_, b) in zip(whole.state_dict().items(), part.state_dict().items()):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-7), name
    with pytest.raises(CheckpointError, match=r"differs from the config's .* at the start of phase 2"):
        Trainer(load_config(path, phases="2"), init=str(final))


def test_widen_keeps_what_the_model_computes_and_the_new_weights_learn():
    from pacp_codec.models import MAEConfig, ModulatedAutoencoder
    from pacp_training.surgery import widen

    torch.manual_seed(0)
    base = ModulatedAutoencoder(MAEConfig(N=16, M=24, hidden=16)).eval()
    wide = widen(base, 24).eval()
    assert wide.config.N == 24 and wide.g_a[1].weight.shape == (24, 24, 5, 5)
    x = torch.rand(2, 3, 32, 48)
    with torch.no_grad():
        for lmbda in (0.0018, 0.01, 0.0932):
            new, old = wide(x, lmbda), base(x, lmbda)
            torch.testing.assert_close(new["x_hat"], old["x_hat"], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(new["likelihoods"]["y"], old["likelihoods"]["y"])
    wide.train()
    loss = ((wide(x, 0.01, "mixed")["x_hat"] - x) ** 2).mean()
    loss.backward()  # the zero weights from new channels into old ones can learn
    assert wide.g_a[1].weight.grad[:16, 16:].abs().sum() > 0
    assert wide.g_s[2].weight.grad[16:].abs().sum() > 0
    with pytest.raises(ValueError, match="can only widen"):
        widen(base, 8)


def test_a_revive_phase_revives_the_dead_channels_and_ramps_their_rate_in(tmp_path, monkeypatch):
    """A phase's `revive` revives the dead latent channels of the model the phase before ended with
    (here 0 to 7, killed at the phase boundary) without changing x̂, and its ramp applies to them."""
    revive = {"crops": 4, "crop": 64, "fit_steps": 5}
    path = write_recipe(tmp_path, [{"steps": 2}, {"steps": 3, "revive": revive, "revived_rate_ramp": [1, 3]}],
                        log={"val_every": 100})
    trainer = Trainer(load_config(path))
    x, dead = torch.rand(1, 3, 64, 64), torch.arange(8)
    begin, outputs = Trainer._begin, []

    def begin_with_dead_channels(self, phase, carried=None, revived=(), state=None):
        with torch.no_grad():  # the E-layer's output for m3 of channels 0-7 at e^-12: they carry nothing
            carried.modulation.out.bias[2 * 16 + dead] = -12.0
            outputs.append(carried.eval()(x, 0.0932)["x_hat"])
        begin(self, phase, carried, revived, state)
        with torch.no_grad():
            outputs.append(self.model.eval()(x, 0.0932)["x_hat"])

    monkeypatch.setattr(Trainer, "_begin", begin_with_dead_channels)
    trainer.run()
    assert trainer.cfg.number == 2 and trainer.revived_channels == dead.tolist()
    torch.testing.assert_close(outputs[1], outputs[0], rtol=1e-4, atol=1e-4)  # the revival keeps x̂
    trainer.step = 0
    share = trainer._rate_grad()
    assert share[dead].sum() == 0 and share[8:].min() == 1
    state = torch.load(tmp_path / "run" / CHECKPOINT_NAME, weights_only=True)
    assert (state["phase"], state["revived_channels"]) == (2, dead.tolist())


@pytest.mark.slow
@pytest.mark.parametrize("crash_at", [5, 7], ids=["at-the-phase-boundary", "mid-phase"])
def test_resume_mid_recipe_continues_exactly(tmp_path, monkeypatch, crash_at):
    """A recipe run killed after a checkpoint and resumed ends as an uninterrupted one: from the checkpoint
    at the end of phase 1 it starts phase 2 (widening), from one inside phase 2 it goes on there."""
    phases = [{"steps": 4}, {"steps": 6, "seed": 3, "widen": {"N": 24}}]

    def config(out):
        return load_config(write_recipe(tmp_path, phases, log={"out": str(tmp_path / out), "ckpt_every": 2,
                                                               "val_every": 100}))

    reference = Trainer(config("a"))
    reference.run()

    step, calls = Trainer._train_step, {"n": 0}

    def crash_on(self, x, lmbda):
        calls["n"] += 1
        if calls["n"] == crash_at:
            raise KeyboardInterrupt
        return step(self, x, lmbda)

    crashing = Trainer(config("b"))
    monkeypatch.setattr(Trainer, "_train_step", crash_on)
    with pytest.raises(KeyboardInterrupt):
        crashing.run()
    monkeypatch.setattr(Trainer, "_train_step", step)

    checkpoint = str(tmp_path / "b" / CHECKPOINT_NAME)
    resumed = Trainer(config("b"), resume=checkpoint)
    assert (resumed.cfg.number, resumed.step) == ((1, 4) if crash_at == 5 else (2, 2))
    resumed.run()
    assert resumed.model.config.N == 24
    for (name, a), (_, b) in zip(reference.model.state_dict().items(), resumed.model.state_dict().items()):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-7), name
    with pytest.raises(CheckpointError, match="saved in phase 2, not among the phases run"):
        cfg = config("b")
        cfg.first_phase = 1
        cfg.last_phase = 1
        Trainer(cfg, resume=checkpoint)


def _fixed_batch_loss(trainer: Trainer, lmbda: float = 0.01) -> float:
    gen = torch.Generator().manual_seed(99)
    from pacp_training.data import RandomCrops

    x = RandomCrops(trainer.train_images, trainer.cfg.data.crop, gen).batch(8)
    lmbdas = torch.full((8,), lmbda)
    trainer.model.eval()
    with torch.no_grad():
        out = trainer.model(x, lmbdas)
        loss = rate_distortion_loss(out, x, lmbdas, trainer.cfg.optim.distortion)["loss"].item()
    trainer.model.train()
    return loss


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_training_lowers_the_loss(tmp_path, precision):
    cfg = load_config(write_config(tmp_path, log={"out": str(tmp_path / "run")},
                                   optim={"max_steps": 60, "precision": precision}))
    trainer = Trainer(cfg)
    assert trainer.model.precision == precision
    before = _fixed_batch_loss(trainer)
    model_path = trainer.run()
    after = _fixed_batch_loss(trainer)
    assert after < 0.7 * before, (before, after)
    assert model_path.is_file() and (tmp_path / "run" / CHECKPOINT_NAME).is_file()
    assert any((tmp_path / "run" / "tb").iterdir())


@pytest.mark.slow
def test_ms_ssim_config_trains_and_validates_on_images_large_enough(tmp_path):
    """configs/msssim.yaml's loss, on a tiny model: the loss falls, validation skips an image too
    small for 5 MS-SSIM scales (whose NaN would stop any model becoming best.safetensors)."""
    from PIL import Image

    val = tmp_path / "val"
    val.mkdir()
    (val / "large.png").write_bytes((REPO / "samples" / "cid22_val_0.png").read_bytes())
    Image.open(REPO / "samples" / "cid22_val_1.png").crop((0, 0, 128, 128)).save(val / "small.png")
    shipped = load_config(REPO / "configs" / "msssim.yaml", {"data.train": str(REPO / "samples"), "data.val": str(val)})
    assert (shipped.optim.distortion, shipped.data.crop, shipped.model.lmbda_max) == ("ms-ssim", 256, 115.37)
    small_model = {"N": 16, "M": 24, "hidden": 16, "lmbda_min": shipped.model.lmbda_min,
                   "lmbda_max": shipped.model.lmbda_max}
    cfg = load_config(write_config(
        tmp_path, model=small_model, data={"val": str(val), "crop": 176, "val_crop": 0},
        optim={"distortion": "ms-ssim", "lmbdas": shipped.optim.lmbdas, "max_steps": 40},
        log={"out": str(tmp_path / "run"), "val_every": 20}))
    with pytest.warns(UserWarning, match="small.png: 128x128, a side below the 161 px of the 5 scales of the MS-SSIM"):
        trainer = Trainer(cfg)
    assert len(trainer.val_images) == 1
    before = _fixed_batch_loss(trainer, lmbda=16.64)
    trainer.run()
    assert _fixed_batch_loss(trainer, lmbda=16.64) < 0.9 * before
    assert trainer.best is not None and (tmp_path / "run" / "best.safetensors").is_file()

    (val / "large.png").unlink()
    with pytest.raises(ConfigError, match="at least 161 px a side for the 5 scales"), pytest.warns(UserWarning):
        Trainer(cfg)


def test_learning_rate_warms_up_then_steps_down(tmp_path):
    cfg = load_config(write_config(tmp_path, log={"out": str(tmp_path / "run")},
                                   optim={"max_steps": 100, "lr": 1e-3, "warmup_steps": 4,
                                          "lr_milestones": [0.5], "lr_gamma": 0.1}))
    trainer = Trainer(cfg)
    lrs = {}
    for step in (0, 1, 3, 49, 50):
        trainer.step = step
        lrs[step] = trainer._lr()
    assert lrs == pytest.approx({0: 2.5e-4, 1: 5e-4, 3: 1e-3, 49: 1e-3, 50: 1e-4})


def test_revived_rate_ramp_frees_the_revived_channels_then_ramps_them_in_and_survives_resume(tmp_path):
    from pacp_codec.checkpoint import save_model
    from pacp_codec.models import ModulatedAutoencoder

    def config(out):
        return load_config(write_config(tmp_path, log={"out": str(tmp_path / out), "ckpt_every": 4},
                                        optim={"max_steps": 8, "revived_rate_ramp": [2, 6]}))

    with pytest.raises(ConfigError, match="needs --init with a model written by `pacp revive`"):
        Trainer(config("plain"))
    cfg = config("a")
    save_model(ModulatedAutoencoder(cfg.model), tmp_path / "revived.safetensors", revived_channels=[0, 3])
    trainer = Trainer(cfg, init=str(tmp_path / "revived.safetensors"))
    shares = {}
    for step in (0, 2, 4, 5, 6):
        trainer.step = step
        shares[step] = trainer._rate_grad()
    assert shares[6] is None
    for step, share in ((0, 0.0), (2, 0.0), (4, 0.5), (5, 0.75)):
        expected = torch.ones(cfg.model.M)
        expected[[0, 3]] = share
        torch.testing.assert_close(shares[step], expected)
    trainer.step = 0
    trainer.run()
    resumed = Trainer(config("a"), resume=str(tmp_path / "a" / CHECKPOINT_NAME))
    assert resumed.revived_channels == [0, 3]
    save_model(ModulatedAutoencoder(cfg.model), tmp_path / "bad.safetensors", revived_channels=[0, 10**4])
    with pytest.raises(CheckpointError, match="'revived_channels' is not a list of latent channels"):
        Trainer(cfg, init=str(tmp_path / "bad.safetensors"))


def test_auto_precision_trains_in_what_the_cpu_runs_natively(tmp_path):
    from pacp_codec.precision import resolve_precision

    cfg = load_config(write_config(tmp_path, log={"out": str(tmp_path / "run")}, optim={"precision": "auto"}))
    assert Trainer(cfg).model.precision == resolve_precision("auto")


def test_resume_continues_exactly(tmp_path):
    """A run killed after its step-4 checkpoint and resumed ends bit-identical to an uninterrupted run."""
    def config(out):
        return load_config(write_config(tmp_path, log={"out": str(tmp_path / out), "ckpt_every": 4},
                                        optim={"max_steps": 8}))

    reference = Trainer(config("a"))
    reference.run()

    crashing = Trainer(config("b"))
    step = crashing._train_step
    calls = {"n": 0}

    def crash_on_sixth_batch(x, lmbda):
        calls["n"] += 1
        if calls["n"] == 6:
            raise KeyboardInterrupt
        return step(x, lmbda)

    crashing._train_step = crash_on_sixth_batch
    with pytest.raises(KeyboardInterrupt):
        crashing.run()

    resumed = Trainer(config("b"), resume=str(tmp_path / "b" / CHECKPOINT_NAME))
    assert resumed.step == 4
    assert resumed.opt.state_dict()["state"][0]["step"] == 4
    resumed.run()
    # Same state restored; only oneDNN's floating-point summation order may differ (~1e-8),
    # while a random state or schedule restored wrongly shows as differences of ~1e-4.
    for (name, a), (_, b) in zip(reference.model.state_dict().items(), resumed.model.state_dict().items()):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-7), name
    for a, b in zip(reference.opt.state_dict()["state"].values(), resumed.opt.state_dict()["state"].values()):
        assert torch.allclose(a["exp_avg"], b["exp_avg"], rtol=1e-4, atol=1e-9)


def test_validation_cost_is_rate_plus_lambda_times_the_training_distortion(tmp_path):
    trainer = Trainer(load_config(write_config(tmp_path, log={"out": str(tmp_path / "run")}, data={"val_crop": 0})))
    images, lmbdas = trainer.val_images[:1], [0.0018, 0.0932]
    for lmbda, r in validate(trainer.model, images, lmbdas, "mse").items():
        assert r["cost"] == pytest.approx(r["bpp"] + lmbda * 255.0**2 / 10 ** (r["psnr"] / 10), rel=1e-9)
    for lmbda, r in validate(trainer.model, images, lmbdas, "ms-ssim").items():
        assert r["bpp"] < r["cost"] < r["bpp"] + lmbda  # 1 - MS-SSIM lies in (0, 1) for an untrained model


def test_best_model_is_the_lowest_validation_cost_and_resume_keeps_it(tmp_path, monkeypatch):
    """best.safetensors holds the weights of the validation with the lowest R-D cost, not the last."""
    import pacp_training.train as train_module
    from pacp_codec.checkpoint import load_model

    def config(steps):
        return load_config(write_config(tmp_path, log={"out": str(tmp_path / "run"), "val_every": 2, "ckpt_every": 2},
                                        optim={"max_steps": steps}))

    trainer = Trainer(config(6))
    rd_cost, real_costs = train_module.rd_cost, {}

    def cost_with_a_worse_last_validation(results):
        real_costs[trainer.step] = rd_cost(results)
        return real_costs[trainer.step] * (2.0 if trainer.step == 6 else 1.0)

    monkeypatch.setattr(train_module, "rd_cost", cost_with_a_worse_last_validation)
    trainer.run()
    assert sorted(real_costs) == [2, 4, 6]
    best_step = min((2, 4), key=real_costs.get)
    best, provenance = load_model(tmp_path / "run" / train_module.BEST_MODEL_NAME)
    assert provenance["step"] == best_step and provenance["val_rd_cost"] == pytest.approx(real_costs[best_step])
    assert trainer.best == {"rd_cost": pytest.approx(real_costs[best_step]), "step": best_step}
    # the file holds that step's weights: validating it again gives that step's cost, not the last one's
    again = rd_cost(validate(best, trainer.val_images, trainer.val_lmbdas))
    assert again == pytest.approx(real_costs[best_step], rel=1e-5)
    assert again != pytest.approx(real_costs[6], rel=1e-5)

    resumed = Trainer(config(8), resume=str(tmp_path / "run" / CHECKPOINT_NAME))
    assert resumed.step == 6 and resumed.best == trainer.best


def test_train_cli_names_the_last_and_the_best_model(tmp_path, capsys):
    from pacp_cli.main import main

    cfg = write_config(tmp_path, log={"val_every": 2}, optim={"max_steps": 2})
    assert main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--threads", "1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()[-2:]
    assert lines[0] == f"model written to {tmp_path / 'run' / 'model.safetensors'} (last step)"
    assert lines[1].startswith("lowest validation R-D cost ") and " at step 2: " in lines[1]
    assert lines[1].endswith(str(tmp_path / "run" / "best.safetensors"))


def test_divergence_guard_rolls_back_then_stops(tmp_path, monkeypatch):
    cfg = load_config(write_config(tmp_path, log={"out": str(tmp_path / "run"), "ckpt_every": 5},
                                   optim={"max_steps": 30, "max_bad_steps": 3, "max_rollbacks": 2}))
    trainer = Trainer(cfg)
    original = trainer.model.forward
    calls = {"n": 0}

    def poisoned(x, lmbda, quantization="noise", rate_grad=None):
        calls["n"] += 1
        out = original(x, lmbda, quantization, rate_grad)
        if calls["n"] > 10:
            out["x_hat"] = out["x_hat"] * float("nan")
        return out

    monkeypatch.setattr(trainer.model, "forward", poisoned)
    with pytest.raises(TrainingDiverged, match="diverged"):
        trainer.run()
    saved = torch.load(tmp_path / "run" / CHECKPOINT_NAME, weights_only=True)
    assert saved["step"] == 10
    assert all(torch.isfinite(v).all() for v in saved["model"].values() if v.is_floating_point())
    assert trainer.lr_scale == 0.25


# ------------------------------------------------------------------ several processes (gloo)
POSIX = pytest.mark.skipif(not hasattr(os, "fork"), reason="torchrun needs a POSIX system")
#: A 2-phase recipe of 12 steps in all (phase 2 with seeds of its own; each phase wraps the model anew), at a
#: learning rate low enough that the loss follows the data rather than amplifying the quantisation noise.
DDP_PHASES = [{"steps": 4}, {"steps": 8, "seed": 1}]
#: The tolerance on each step's loss between runs that see the same crops and λ: only the quantisation noise
#: (and summation order) differs. Measured on this recipe: at most 0.1 % between one-process runs that differ
#: in their noise only, 0.09 % between 2 processes of batch 4 and one of batch 8; a run on other crops (other
#: seeds) differs by 1-740 %, over 10 % at 11 of its 12 steps.
DDP_LOSS_RTOL = 0.01


def ddp_recipe(tmp_path, name: str, batch: int, phases: list = DDP_PHASES) -> Path:
    return write_recipe(tmp_path, phases, name=f"{name}.yaml", data={"val": ""},
                        optim={"batch_size": batch, "lr": 2.0e-4},
                        log={"out": str(tmp_path / name), "ckpt_every": 3, "log_every": 1})


def torchrun(*args: str, nproc: int = 2) -> subprocess.CompletedProcess:
    """``torchrun --standalone`` (a free port on localhost, so runs beside each other do not collide)."""
    return subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}", *args],
        capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )


def recorded(trainer: Trainer) -> dict:
    """Records, per step of ``trainer``, its crops, λ and loss (what tests/ddp_probe.py records per process)."""
    record = {"x": [], "lmbda": [], "loss": []}
    step = trainer._train_step

    def recording(x, lmbda):
        metrics = step(x, lmbda)
        if metrics is not None:
            record["x"].append(x.clone())
            record["lmbda"].append(lmbda.clone())
            record["loss"].append(metrics["loss"])
        return metrics

    trainer._train_step = recording
    return record


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory):
    """The recipe on 2 processes (gloo) of batch 4 each, through `pacp train` under torchrun, each decoding its
    share of the crops in a DataLoader worker, recorded by tests/ddp_probe.py (what each process trained on,
    its final weights, process 0's checkpoints)."""
    tmp = tmp_path_factory.mktemp("ddp")
    cfg = ddp_recipe(tmp, "two", batch=4)
    proc = torchrun(str(REPO / "tests" / "ddp_probe.py"), str(tmp), "train", "--config", str(cfg), "--threads", "1",
                    "--workers", "1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp, [torch.load(tmp / f"rank{r}.pt", weights_only=True) for r in (0, 1)]


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    """The recipe on one process of batch 8 (in this process, the crops cut in it too), recorded."""
    tmp = tmp_path_factory.mktemp("one")
    trainer = Trainer(load_config(ddp_recipe(tmp, "one", batch=8)), workers=0)
    record = recorded(trainer)
    trainer.run()
    return record


@POSIX
@pytest.mark.slow
def test_two_processes_keep_identical_parameters_and_train_on_distinct_crops(two_processes):
    tmp, (r0, r1) = two_processes
    assert (r0["world"], r0["step"], r1["step"], len(r0["loss"])) == (2, 8, 8, 12)
    for name, value in r0["state"].items():  # bit for bit, the quantiles (outside DDP) included
        assert torch.equal(value, r1["state"][name]), name
    saved = torch.load(tmp / "two" / CHECKPOINT_NAME, weights_only=True)  # written by process 0 only
    assert (saved["phase"], saved["step"], saved["world_size"], len(saved["torch_rng"])) == (2, 8, 2, 2)
    assert all(torch.equal(v, r0["state"][k]) for k, v in saved["model"].items())
    # and they trained: every parameter moved since the checkpoint at step 3 of phase 2
    before = torch.load(tmp / "checkpoint-3.pt", weights_only=True)["model"]
    from pacp_codec.models import ModulatedAutoencoder
    from pacp_training.config import load_config as load

    names = [n for n, _ in ModulatedAutoencoder(load(tmp / "two.yaml").model).named_parameters()]
    assert any(n.endswith(".quantiles") for n in names)
    assert all(not torch.equal(before[n], r0["state"][n]) for n in names)
    assert all(not torch.equal(a, b) for a, b in zip(r0["x"], r1["x"]))  # each process its own crops
    assert r0["loss"] == r1["loss"]  # the global batch's loss


@POSIX
@pytest.mark.slow
def test_two_processes_of_batch_4_follow_one_process_of_batch_8(two_processes, one_process, tmp_path):
    """Same crops and λ per global batch, bit for bit; the loss of every step within DDP_LOSS_RTOL."""
    _, (r0, r1) = two_processes
    assert len(one_process["loss"]) == 12
    for i in range(12):
        assert torch.equal(torch.cat([r0["x"][i], r1["x"][i]]), one_process["x"][i]), i
        assert torch.equal(torch.cat([r0["lmbda"][i], r1["lmbda"][i]]), one_process["lmbda"][i]), i
    gaps = [abs(a - b) / b for a, b in zip(r0["loss"], one_process["loss"])]
    assert max(gaps) < DDP_LOSS_RTOL, gaps
    # the tolerance tells runs apart: one process on other crops (other seeds) is far outside it
    other_seeds = [{**phase, "seed": phase.get("seed", 0) + 10} for phase in DDP_PHASES]
    cfg = load_config(ddp_recipe(tmp_path, "other", batch=8, phases=other_seeds))
    assert [phase.optim.seed for phase in cfg.phases] == [10, 11]
    other = Trainer(cfg)
    record = recorded(other)
    other.run()
    assert max(abs(a - b) / b for a, b in zip(record["loss"], one_process["loss"])) > 10 * DDP_LOSS_RTOL


@POSIX
@pytest.mark.slow
def test_a_two_process_checkpoint_resumed_by_one_process_continues_from_its_step(two_processes, one_process,
                                                                                tmp_path, capsys):
    """Saved at step 3 of phase 2 by 2 processes of batch 4, resumed by one of batch 8: it goes on from that
    step, on the crops and λ the uninterrupted runs trained on (the generator is shared by the processes)."""
    tmp, (r0, _) = two_processes
    resumed = Trainer(load_config(ddp_recipe(tmp_path, "resumed", batch=8)), resume=str(tmp / "checkpoint-3.pt"))
    assert (resumed.cfg.number, resumed.step, resumed.opt.state_dict()["state"][0]["step"]) == (2, 3, 3)
    assert "saved by 2 process(es), resumed with 1 at step 3" in capsys.readouterr().out
    record = recorded(resumed)
    resumed.run()
    assert resumed.step == 8 and len(record["loss"]) == 5
    for i, j in enumerate(range(7, 12)):  # global steps 8 to 12 (phase 2's steps 4 to 8)
        assert torch.equal(record["x"][i], one_process["x"][j]) and torch.equal(record["lmbda"][i], one_process["lmbda"][j])
        for reference in (one_process["loss"][j], r0["loss"][j]):
            assert abs(record["loss"][i] - reference) / reference < DDP_LOSS_RTOL, (i, record["loss"][i], reference)
    saved = torch.load(tmp_path / "resumed" / CHECKPOINT_NAME, weights_only=True)
    assert (saved["phase"], saved["step"], saved["world_size"]) == (2, 8, 1)


@POSIX
@pytest.mark.slow
def test_pacp_train_nproc_resumes_a_one_process_run_on_two(tmp_path):
    """`pacp train --nproc 2` (torchrun's agent in the command) continues a checkpoint of one process from its step;
    only process 0 writes (one TensorBoard log)."""
    cfg = write_config(tmp_path, log={"out": str(tmp_path / "one"), "ckpt_every": 2}, optim={"max_steps": 2},
                       data={"val": ""})
    Trainer(load_config(cfg)).run()
    proc = subprocess.run(
        [sys.executable, "-m", "pacp_cli", "train", "--nproc", "2", "--config", str(cfg), "--out", str(tmp_path / "two"),
         "--resume", str(tmp_path / "one" / CHECKPOINT_NAME), "--max-steps", "4", "--threads", "1"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "saved by 1 process(es), resumed with 2 at step 2" in proc.stdout
    assert proc.stdout.count("model written to") == 1
    state = torch.load(tmp_path / "two" / CHECKPOINT_NAME, weights_only=True)
    assert (state["step"], state["world_size"], len(state["torch_rng"])) == (4, 2, 2)
    assert len(list((tmp_path / "two" / "tb").glob("events.*"))) == 1


@POSIX
@pytest.mark.slow
def test_torchrun_two_processes(tmp_path):
    """The same entry point under a plain torchrun."""
    cfg = write_config(tmp_path, log={"out": str(tmp_path / "ddp")}, optim={"max_steps": 4},
                       data={"val": ""})
    proc = torchrun("-m", "pacp_cli", "train", "--config", str(cfg), "--threads", "1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    state = torch.load(tmp_path / "ddp" / CHECKPOINT_NAME, weights_only=True)
    assert state["step"] == 4 and state["world_size"] == 2 and len(state["torch_rng"]) == 2
    assert isinstance(state["generator"], torch.Tensor)  # one for all processes


@pytest.mark.parametrize("quantization", ["noise", "mixed"])
def test_every_parameter_of_the_rd_loss_gets_a_gradient_at_every_step(tmp_path, quantization):
    """Why DDP needs no find_unused_parameters: the R-D loss reaches every parameter of its optimiser, even with
    every channel's rate gradient ramped to 0; it reaches no quantile (those are averaged apart)."""
    trainer = Trainer(load_config(write_config(tmp_path, log={"out": str(tmp_path / "run")},
                                               optim={"quantization": quantization})))
    x, lmbda = trainer._next_batch()
    for rate_grad in (None, torch.zeros(trainer.cfg.model.M)):
        trainer.model.zero_grad(set_to_none=True)
        out = trainer._forward(x, lmbda, rate_grad)
        rate_distortion_loss(out, x, lmbda)["loss"].backward()
        assert all(p.grad is not None for g in trainer.opt.param_groups for p in g["params"])
        assert all(p.grad is None for g in trainer.aux_opt.param_groups for p in g["params"])


def test_the_processes_parts_of_a_global_batch_are_one_process_batch(tmp_path):
    cfg = load_config(write_config(tmp_path, log={"out": str(tmp_path / "run")}, optim={"batch_size": 6}))
    one = Trainer(cfg, workers=0)
    x, lmbda = one._next_batch()
    parts = []
    per_process = load_config(write_config(tmp_path, log={"out": str(tmp_path / "run")}, optim={"batch_size": 2}))
    for rank in range(3):
        trainer = Trainer(per_process, workers=1)
        trainer.world, trainer.rank = 3, rank  # as torchrun's 3 processes would have it, without them
        trainer._start_batches()
        parts.append(trainer._next_batch())
        assert trainer.batches.state().equal(one.batches.state())
        trainer.batches.close()
    assert torch.equal(torch.cat([p[0] for p in parts]), x) and torch.equal(torch.cat([p[1] for p in parts]), lmbda)


def test_nproc_and_torchrun_errors(tmp_path, capsys, monkeypatch):
    from pacp_cli.main import main

    cfg = str(write_config(tmp_path))
    assert main(["train", "--config", cfg, "--nproc", "0"]) == 2
    assert capsys.readouterr().err.strip() == "pacp train: error: --nproc must be a positive number of processes, got 0"
    assert main(["train", "--config", cfg, "--nproc", "2", "--resume", str(tmp_path / "none.pt")]) == 2
    assert capsys.readouterr().err.strip() == f"pacp train: error: --resume {tmp_path / 'none.pt'}: no such file"
    monkeypatch.setenv("WORLD_SIZE", "2")
    assert main(["train", "--config", cfg, "--nproc", "2"]) == 2
    assert "under torchrun" in capsys.readouterr().err

    class OwnPass(Trainer):  # a training pass that bypasses DDP would never average its gradients
        def _forward(self, x, lmbda, rate_grad):
            return self.model(x, lmbda)

    with pytest.raises(ConfigError, match="trains in one process only"):
        OwnPass(load_config(cfg))


def test_frames_then_fine_tune_from_weights(tmp_path):
    """RSU fine-tuning: frames cut from one camera's video, training started from given weights."""
    import cv2
    import numpy as np

    from pacp_codec.checkpoint import load_model, save_model
    from pacp_cli.main import main

    video = tmp_path / "cam.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (96, 80))
    rng = np.random.default_rng(0)
    for i in range(12):
        frame = np.full((80, 96, 3), 40 + 10 * i, np.uint8)
        frame[20:60, 10 + i : 50 + i] = rng.integers(0, 255, (40, 40, 3), dtype=np.uint8)
        writer.write(frame)
    writer.release()
    assert main(["frames", str(video), str(tmp_path / "frames"), "--count", "4", "--step", "3"]) == 0
    assert len(list((tmp_path / "frames").glob("*.png"))) == 4
    assert main(["frames", str(video), str(tmp_path / "nope"), "--start", "50"]) == 2
    assert not (tmp_path / "nope").exists()

    cfg = load_config(write_config(tmp_path, log={"out": str(tmp_path / "ft")}, optim={"max_steps": 3},
                                   data={"train": str(tmp_path / "frames"), "val": ""}))
    base = Trainer(cfg).model
    torch.manual_seed(5)
    for p in base.parameters():
        p.data.add_(0.01 * torch.randn_like(p))
    save_model(base, tmp_path / "base.safetensors")
    tuned = Trainer(cfg, init=str(tmp_path / "base.safetensors"))
    assert tuned.step == 0
    assert torch.equal(tuned.model.g_a[0].weight, base.g_a[0].weight)
    tuned.run()
    model, _ = load_model(tmp_path / "ft" / "model.safetensors")
    assert not torch.equal(model.g_a[0].weight, base.g_a[0].weight)

    reanchored = load_config(write_recipe(tmp_path, [{"steps": 1, "reanchor": {"lmbda_min": 0.0009}}],
                                          log={"out": str(tmp_path / "w")}, data={"val": ""}))
    rebased = Trainer(reanchored, init=str(tmp_path / "base.safetensors")).model.eval()
    assert rebased.config.lmbda_min == 0.0009
    lmbdas = torch.tensor([base.config.lmbda_min, 0.01, base.config.lmbda_max])
    for network in ("modulation", "demodulation"):
        for new, old in zip(getattr(rebased, network)(lmbdas), getattr(base, network)(lmbdas)):
            torch.testing.assert_close(new, old, rtol=1e-5, atol=1e-6)

    other = load_config(write_config(tmp_path, log={"out": str(tmp_path / "x")}, model={"N": 8}))
    with pytest.raises(CheckpointError, match="differs from the config's"):
        Trainer(other, init=str(tmp_path / "base.safetensors"))


@pytest.mark.slow
def test_revive_gives_dead_channels_bits_without_changing_the_decoded_image(tmp_path):
    """pacp revive: dead latent channels get bits again, x̂ stays; no dead channel or a
    missing folder is a clean error; --centre moves only the dead channels' bias, to mean zero."""
    from pacp_codec.checkpoint import load_model, save_model
    from pacp_codec.models import MAEConfig, ModulatedAutoencoder

    torch.manual_seed(0)
    model = ModulatedAutoencoder(MAEConfig(N=16, M=24, hidden=8)).eval()
    from pacp_cli.main import main
    from pacp_training.revive import centre_channels
    from pacp_training.surgery import revive_latents

    script = "pacp_cli"
    samples = str(REPO / "samples")
    save_model(model, tmp_path / "alive.safetensors")
    small = ["--data", samples, "--crops", "4", "--crop", "64", "--fit-steps", "5", "--threads", "1"]
    none = subprocess.run([sys.executable, "-m", script, "revive", "--init", str(tmp_path / "alive.safetensors"),
                           "--out", str(tmp_path / "x.safetensors"), *small], capture_output=True, text=True)
    assert none.returncode == 2 and "no dead latent channel" in none.stderr and "Traceback" not in none.stderr
    missing = subprocess.run([sys.executable, "-m", script, "revive", "--init", str(tmp_path / "alive.safetensors"),
                              "--out", str(tmp_path / "x.safetensors"), *small, "--data", str(tmp_path / "no")],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and str(tmp_path / "no") in missing.stderr and "Traceback" not in missing.stderr
    assert not (tmp_path / "x.safetensors").exists()

    dead = torch.arange(8)
    with torch.no_grad():  # the E-layer's output for m3 of channels 0-7 at e^-12: they carry nothing
        model.modulation.out.bias[2 * 16 + dead] = -12.0
    save_model(model, tmp_path / "dead.safetensors")
    assert main(["revive", "--init", str(tmp_path / "dead.safetensors"), "--out", str(tmp_path / "revived.safetensors"),
                        *small]) == 0
    revived, _ = load_model(tmp_path / "revived.safetensors")
    revived.eval()
    x = torch.rand(2, 3, 64, 64)
    lo, hi = model.lmbda_range
    with torch.no_grad():
        for lmbda in (lo, hi):
            before, after = model(x, lmbda), revived(x, lmbda)
            torch.testing.assert_close(after["x_hat"], before["x_hat"], rtol=1e-4, atol=1e-4)
            bits = -torch.log2(after["likelihoods"]["y"]).sum((0, 2, 3))
            old_bits = -torch.log2(before["likelihoods"]["y"]).sum((0, 2, 3))
            assert float(old_bits[dead].sum()) < 1e-2
            torch.testing.assert_close(bits[8:], old_bits[8:])
        assert float(bits[dead].sum()) > 1.0  # at the largest λ the revived channels are coded
    revived.train()
    loss = ((revived(x, hi, "mixed")["x_hat"] - x) ** 2).mean()
    loss.backward()  # the zero weights out of the revived channels can learn
    assert revived.g_s[0].weight.grad[dead].abs().sum() > 0
    with pytest.raises(ValueError, match="revived like a revived one"):
        revive_latents(model, dead, dead, torch.ones(8))

    # --centre: the dead channels' activations before the last GDN get mean zero, nothing else moves
    with torch.no_grad():
        model.g_a[-1].bias[dead] += 5.0  # dead channels far from zero, as in the stage-21 model
    crops, lmbdas = torch.rand(3, 3, 64, 64), torch.tensor([lo, hi, hi])
    activations = []
    hook = model.g_a[-1].register_forward_hook(lambda _, __, out: activations.append(out))
    weights = {name: p.clone() for name, p in model.named_parameters()}
    centre_channels(model, crops, lmbdas, dead)
    with torch.no_grad():
        model.analysis(crops, lmbdas)
    hook.remove()
    assert float(activations[0][:, dead].mean((0, 2, 3)).abs().max()) > 4.0
    assert float(activations[-1][:, dead].mean((0, 2, 3)).abs().max()) < 1e-4
    for name, p in model.named_parameters():
        if name != "g_a.2.bias":
            torch.testing.assert_close(p, weights[name], rtol=0, atol=0)
    torch.testing.assert_close(model.g_a[-1].bias[8:], weights["g_a.2.bias"][8:], rtol=0, atol=0)
    save_model(model, tmp_path / "far.safetensors")
    centred = subprocess.run([sys.executable, "-m", script, "revive", "--init", str(tmp_path / "far.safetensors"), "--out",
                              str(tmp_path / "centred.safetensors"), *small, "--centre"], capture_output=True, text=True)
    assert centred.returncode == 0, centred.stderr
    assert centred.stdout.count("dB before") == 3
    recentred, _ = load_model(tmp_path / "centred.safetensors")
    assert float((recentred.g_a[-1].bias.detach()[dead] - model.g_a[-1].bias.detach()[dead]).abs().min()) > 0


def test_pacp_revive_defaults_are_a_phase_revive_defaults():
    import argparse

    from pacp_cli.commands import revive as command
    from pacp_codec.entropy import DEAD_CHANNEL_SHARE
    from pacp_training.config import ReviveConfig

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    args = vars(parser.parse_args(["--init", "m", "--data", "d", "--out", "o"]))
    args["dead_share"] = DEAD_CHANNEL_SHARE if args["dead_share"] is None else args["dead_share"]
    defaults = ReviveConfig().model_dump()
    assert {name: args[name] for name in defaults} == defaults
