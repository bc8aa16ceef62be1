"""RSU fine-tuning (``pacp finetune``, ``pacp apply``): the loss falls, the update reproduces the adapted model bit
for bit, only the chosen parameters change, a foreign base is refused, bad frames and budgets get clear errors.

A tiny model (configs/smoke.yaml's architecture) on two bundled dash-camera frames: each run takes a second or two.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pacp_codec.checkpoint import load_model, model_id, save_model
from pacp_codec.codec import Codec
from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.image import load_image, save_image
from pacp_codec.lambda_table import LambdaTable, default_table_path
from pacp_codec.models import MAEConfig, ModulatedAutoencoder
from pacp_codec.update import UPDATE_NAME, UpdateError, apply_update, decode_update, read_update
from pacp_training.finetune import SUMMARY_NAME, FineTuner, FineTuneSettings, finetune, load_frames
from pacp_training.losses import rate_distortion_loss

REPO = Path(__file__).resolve().parents[1]
FRAMES = [REPO / "samples" / "dashcam_000.png", REPO / "samples" / "dashcam_060.png"]
TINY = MAEConfig(N=16, M=24, hidden=16, lmbda_min=0.0018, lmbda_max=0.0932)


def tiny_settings(**kw) -> FineTuneSettings:
    """Settings for the tiny random base, whose quality does not rise with λ: its tables judge the rate alone."""
    return FineTuneSettings(**({"steps": 30, "crop": 64, "lr": 1e-3, "relative_step": 0.02, "lut_points": 3,
                                "lut_min_gain": None, "warmup_steps": 0} | kw))


@pytest.fixture(scope="module")
def base_file(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("base") / "base.safetensors"
    save_model(ModulatedAutoencoder(TINY), path)
    return path


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("frames")
    for f in FRAMES:
        save_image(load_image(f), folder / f.name)
    return folder


@pytest.fixture(scope="module")
def tuned(base_file, frames_dir, tmp_path_factory) -> Path:
    """An "all" fine-tuning of the tiny base: 30 steps on the two frames."""
    out = tmp_path_factory.mktemp("tuned") / "run"
    finetune(base_file, frames_dir, out, 2, tiny_settings())
    return out


def fixed_loss(model: ModulatedAutoencoder, lmbda: float = 0.01) -> float:
    """The R-D loss (rounded latent) on fixed 64x64 crops of the frames."""
    crops = [torch.from_numpy(load_image(f)[y : y + 64, x : x + 64].copy()).permute(2, 0, 1)
             for f in FRAMES for y, x in ((0, 0), (100, 200), (200, 400))]
    x = torch.stack(crops).float() / 255
    lmbdas = torch.full((len(crops),), lmbda)
    with torch.no_grad():
        return float(rate_distortion_loss(model.eval()(x, lmbdas), x, lmbdas)["loss"])


def test_a_few_steps_lower_the_loss_on_the_frames_and_write_every_output(tuned, base_file):
    base, _ = load_model(base_file)
    adapted, provenance = load_model(tuned / "model.safetensors")
    assert fixed_loss(adapted) < 0.8 * fixed_loss(base)
    summary = json.loads((tuned / SUMMARY_NAME).read_text())
    assert summary["steps"] == 30 and summary["base_model_id"] == model_id(base).hex()
    assert summary["adapted_model_id"] == model_id(adapted).hex() == summary["applied_model_id"]
    assert 0 < summary["changed_weights"] <= summary["adapted_weights"] == sum(p.numel() for p in base.parameters())
    assert summary["update_bytes"] == (tuned / UPDATE_NAME).stat().st_size
    assert provenance["base_model_id"] == model_id(base).hex() and provenance["adapted_sets"] == ["all"]
    table = LambdaTable.load(default_table_path(tuned / "model.safetensors"))
    table.check_model(model_id(adapted).hex())
    assert table.info["calibration"]["images"] == [f.name for f in FRAMES]
    assert any((tuned / "tb").iterdir())
    assert not (tuned / "checkpoint.pt").exists()


def test_the_update_applied_to_the_base_decodes_bit_for_bit(tuned, base_file, tmp_path):
    from pacp_cli.main import main

    base, _ = load_model(base_file)
    data = read_update(tuned / UPDATE_NAME)
    applied = apply_update(base, data)
    adapted, _ = load_model(tuned / "model.safetensors")
    for name, value in adapted.state_dict().items():
        assert value.numpy().tobytes() == applied.state_dict()[name].numpy().tobytes(), name
    image = load_image(FRAMES[1])[:96, :128].copy()
    a, b = Codec(adapted), Codec(applied)
    for lmbda in (0.002, 0.05):
        coded = a.compress(image, lmbda)
        assert b.compress(image, lmbda) == coded
        assert np.array_equal(b.decompress(coded), a.decompress(coded))

    # the CLI verb: the same model, its λ table beside it; --bpp works with --checkpoint
    out = tmp_path / "applied.safetensors"
    assert main(["apply", str(tuned / UPDATE_NAME), "--out", str(out), "--checkpoint", str(base_file)]) == 0
    assert model_id(load_model(out)[0]) == model_id(adapted)
    table = LambdaTable.load(default_table_path(out))
    tuned_table = LambdaTable.load(default_table_path(tuned / "model.safetensors"))
    assert table.bpps == tuned_table.bpps and table.psnrs == tuned_table.psnrs and table.psnrs is not None
    save_image(image, tmp_path / "frame.png")
    assert main(["encode", str(tmp_path / "frame.png"), str(tmp_path / "f.pacp"), "--checkpoint", str(out),
                 "--bpp", str(table.bpp_range[0] * 1.2)]) == 0
    assert Codec(adapted).decompress((tmp_path / "f.pacp").read_bytes()).shape == image.shape


def test_an_update_for_another_base_or_a_corrupt_one_is_refused(tuned, base_file, tmp_path, capsys):
    from pacp_cli.main import main

    torch.manual_seed(1)
    other = ModulatedAutoencoder(TINY)
    data = read_update(tuned / UPDATE_NAME)
    with pytest.raises(UpdateError, match="made for base model .* this base is"):
        apply_update(other, data)
    save_model(other, tmp_path / "other.safetensors")
    assert main(["apply", str(tuned / UPDATE_NAME), "--out", str(tmp_path / "x.safetensors"),
                 "--checkpoint", str(tmp_path / "other.safetensors")]) == 2
    assert "made for base model" in capsys.readouterr().err and not (tmp_path / "x.safetensors").exists()
    base, _ = load_model(base_file)
    corrupt = bytearray(data)
    corrupt[-5] ^= 0xFF
    with pytest.raises(UpdateError):
        apply_update(base, bytes(corrupt))
    with pytest.raises(UpdateError, match="not a pacp update"):
        decode_update(b"not an update at all, no", base)


def test_adapting_only_the_decoder_leaves_the_encoder_and_entropy_model_bit_identical(base_file, frames_dir, tmp_path):
    out = tmp_path / "dec"
    summary = finetune(base_file, frames_dir, out, 2, tiny_settings(adapt=["decoder"], steps=8))
    base, _ = load_model(base_file)
    adapted, _ = load_model(out / "model.safetensors")
    decoder = ("g_s.", "igdn.", "demodulation.")
    changed = []
    for name, value in adapted.state_dict().items():
        same = value.numpy().tobytes() == base.state_dict()[name].numpy().tobytes()
        if not name.startswith(decoder):
            assert same, name
        elif not same:
            changed.append(name)
    assert changed and summary["changed_weights"] > 0
    update = decode_update(read_update(out / UPDATE_NAME), base)
    assert update.sets == ["decoder"] and all(n.startswith(decoder) for n in update.tensors)
    # the encoder side is untouched: the same latent, so the same file size at every λ
    image = load_image(FRAMES[0])[:64, :64].copy()
    assert len(Codec(adapted).compress(image, 0.01)) == len(Codec(base).compress(image, 0.01))


@pytest.mark.slow
def test_a_time_budget_ends_the_training_and_one_too_short_for_a_step_is_an_error(base_file, tmp_path):
    frames, _ = load_frames(REPO / "samples", 2, start=2)
    tuner = FineTuner(base_file, frames, tmp_path / "b", tiny_settings(steps=None, budget_s=1.5))
    tuner.run()
    assert 1 <= tuner.step < 10**6 and tuner.timing["wall_s"] < 1.5 + 5
    with pytest.raises(ConfigError, match="too short for one training step"):
        finetune(base_file, REPO / "samples", tmp_path / "c", 2, tiny_settings(steps=None, budget_s=1e-4), start=2)
    assert not (tmp_path / "c").exists()


def test_unreadable_or_short_videos_and_mixed_frame_sizes_are_clear_errors(tmp_path):
    import cv2

    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00\x01 not a video" * 100)
    with pytest.raises(ImageError, match="not a video OpenCV can read"):
        load_frames(bad, 8)
    with pytest.raises(ImageError, match="no such video file or folder"):
        load_frames(tmp_path / "missing", 8)
    short = tmp_path / "short.avi"
    writer = cv2.VideoWriter(str(short), cv2.VideoWriter_fourcc(*"MJPG"), 10, (96, 80))
    for i in range(3):
        writer.write(np.full((80, 96, 3), 40 * i, np.uint8))
    writer.release()
    assert len(load_frames(short, 3)[0]) == 3
    with pytest.raises(ImageError, match="fewer than needed"):
        load_frames(short, 8)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    save_image(np.zeros((80, 96, 3), np.uint8), mixed / "a.png")
    save_image(np.zeros((64, 96, 3), np.uint8), mixed / "b.png")
    with pytest.raises(ImageError, match="frames of different sizes"):
        load_frames(mixed, 2)
    with pytest.raises(ImageError, match="fewer than the 3 asked for"):
        load_frames(mixed, 3)


def test_cli_errors_are_one_line_exit_2_and_write_nothing(tmp_path, capsys):
    from pacp_cli.main import main

    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"garbage" * 50)
    cases = [
        (["--frames", str(REPO / "samples"), "--num-frames", "2", "--adapt", "decoder,wheels"], "unknown parameter set"),
        (["--frames", str(REPO / "samples"), "--num-frames", "9"], "fewer than the 9 asked for"),
        (["--frames", str(bad), "--num-frames", "8"], "not a video OpenCV can read"),
    ]
    for extra, message in cases:
        assert main(["finetune", "--out", str(tmp_path / "o"), *extra]) == 2
        err = capsys.readouterr().err
        assert err.startswith("pacp finetune: error: ") and message in err and err.count("\n") == 1
        assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_the_command_reports_an_unreadable_video_without_traceback(tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"garbage" * 50)
    proc = subprocess.run([sys.executable, "-m", "pacp_cli", "finetune", "--frames", str(bad), "--num-frames", "8",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2 and "not a video OpenCV can read" in proc.stderr and "Traceback" not in proc.stderr


def test_heldout_frames_give_the_gain_net_of_the_update_and_its_break_even(tuned, base_file, tmp_path, capsys):
    """pacp finetune --heldout: both models on frames not adapted on; each figure is re-derived here from the curves
    (net = the update's bits spread over N frames added to every point's bpp; break-even: the net BD-rate crosses 0
    there) and one point's bpp from a real file; finetune.json gets the record."""
    import argparse
    import shutil

    from pacp_cli.commands.finetune import _report_heldout
    from pacp_codec.bitstream import bits_per_pixel
    from pacp_eval.adaptation import bd, json_safe

    held = tmp_path / "held"
    held.mkdir()
    for name in ("dashcam_120.png", "dashcam_180.png"):
        save_image(load_image(REPO / "samples" / name)[:176, :192], held / name)
    run = tmp_path / "run"
    shutil.copytree(tuned, run)
    summary = json.loads((run / SUMMARY_NAME).read_text())
    args = argparse.Namespace(out=str(run), heldout=str(held), heldout_frames=2, heldout_start=0, heldout_every=1,
                              heldout_lmbdas=4, over=[10, 1000])
    _report_heldout(args, str(base_file), summary)
    record = json.loads((run / SUMMARY_NAME).read_text())
    gain = record["heldout"]
    assert record["steps"] == summary["steps"] and gain["frames"] == ["dashcam_120.png", "dashcam_180.png"]
    bits, pixels = 8 * summary["update_bytes"], 176 * 192
    assert set(gain["vs_base"]) == {"psnr", "ms_ssim_db"} and gain["served"] == [10, 1000]
    for metric in gain["vs_base"]:
        for n, net in gain["net_vs_base"].items():
            assert net[metric] == json_safe(bd(gain["base"], gain["adapted"], metric, bits / (int(n) * pixels)))
    adapted = Codec.from_checkpoint(run / summary["model"], "fp32")
    frames = [load_image(held / name) for name in gain["frames"]]
    lmbda = gain["adapted"][0]["param"]
    real = np.mean([bits_per_pixel(adapted.compress(f, lmbda), 176, 192) for f in frames])
    assert gain["adapted"][0]["bpp"] == pytest.approx(real)
    assert "held-out frames" in capsys.readouterr().out


def test_break_even_is_where_the_net_bd_rate_crosses_zero():
    """An adapted curve at 80 % of the base's bits (BD-rate -20 %) pays an update of B bits back after the N frames
    where B / (N · pixels) bpp more make up for that; one without a gross gain never does."""
    from pacp_eval.adaptation import bd, break_even

    base = [{"bpp": b, "psnr": 20 + 8 * np.log2(b)} for b in (0.1, 0.2, 0.4, 0.8)]
    adapted = [{"bpp": 0.8 * p["bpp"], "psnr": p["psnr"]} for p in base]
    assert bd(base, adapted, "psnr")["bd_rate"] == pytest.approx(-20.0, abs=1e-6)
    bits, pixels = 1e6, 1000 * 1000
    n = break_even(base, adapted, bits, pixels)
    assert bd(base, adapted, "psnr", bits / (n * pixels))["bd_rate"] == pytest.approx(0.0, abs=1e-6)
    assert bd(base, adapted, "psnr", bits / (0.9 * n * pixels))["bd_rate"] > 0
    assert break_even(base, base, bits, pixels) is None


def test_a_base_with_context_tables_gets_them_adapted_carried_and_applied(base_file, frames_dir, tmp_path, capsys):
    """BASE with context tables beside it: the run writes the adapted tables (the adapted model's id, the λ table
    measured with them), the update carries them, ``pacp apply`` writes the same tables, and the applied model
    codes the fine-tuned model's files byte for byte and decodes them to the same pixels."""
    import shutil

    from pacp_cli.main import main
    from pacp_codec.context import context_path
    from pacp_codec.context_file import load_tables, save_tables
    from pacp_codec.image import to_tensor
    from pacp_training.context_fit import fit_context_tables

    base_path = tmp_path / "base.safetensors"
    shutil.copy(base_file, base_path)
    base, _ = load_model(base_path)
    crops = [to_tensor(load_image(f)[:128, :128].copy()) for f in FRAMES]
    base_tables = fit_context_tables(base, model_id(base), crops, bands=2, bins=4)
    save_tables(base_tables, context_path(base_path))
    out = tmp_path / "run"
    s = finetune(base_path, frames_dir, out, 2, tiny_settings(steps=5, context_prior=4.0, context_min_saving=0.0))
    tables = load_tables(out / s["context_tables"])
    assert tables.model_id.hex() == s["adapted_model_id"] and tables.coding_id.hex() == s["context_coding_id"]
    assert s["context"]["refitted_cdfs"] > 0 and tables.coding_id != base_tables.coding_id
    assert LambdaTable.load(default_table_path(out / "model.safetensors")).model_id == tables.coding_id.hex()
    assert s["update_bytes"] > s["update_bytes_without_tables"]

    applied = tmp_path / "cam.safetensors"
    assert main(["apply", str(out / UPDATE_NAME), "--out", str(applied), "--checkpoint", str(base_path)]) == 0
    assert "context tables (carried by the update)" in capsys.readouterr().out
    written = load_tables(context_path(applied))
    for name, value in tables.stored_arrays().items():
        assert written.stored_arrays()[name].tobytes() == value.tobytes(), name
    tuned_codec, applied_codec = Codec.from_checkpoint(out / "model.safetensors"), Codec.from_checkpoint(applied)
    image = load_image(FRAMES[1])[:96, :128].copy()
    coded = tuned_codec.compress(image, 0.01)
    assert tuned_codec.read_header(coded).version == 3 and applied_codec.compress(image, 0.01) == coded
    assert np.array_equal(applied_codec.decompress(coded), tuned_codec.decompress(coded))
    assert LambdaTable.load(default_table_path(applied)).model_id == tables.coding_id.hex()
