"""Round trips, rate behaviour and determinism of the codec on the shipped model."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from PIL import Image

from pacp_codec import bitstream
from pacp_codec.codec import bits_per_pixel
from pacp_codec.errors import ImageError
from pacp_codec.image import load_image
from pacp_codec.metrics import psnr


def reference_decode(codec, image: np.ndarray, lmbda: float) -> np.ndarray:
    """The pixels a lossless entropy coder must give back: the image padded, analysed, its latent rounded around
    the medians as the coder rounds it, synthesised and cropped, with no range coding and no .pacp file."""
    import torch

    from pacp_codec.image import pad_to_multiple, to_tensor, to_uint8
    from pacp_codec.models import STRIDE

    model, h, w = codec.model, *image.shape[:2]
    with torch.no_grad():
        x, _ = pad_to_multiple(to_tensor(image), STRIDE)
        y, gain = model.analysis(x.contiguous(memory_format=torch.channels_last), lmbda)
        offsets = model.entropy_bottleneck._symbol_offsets(gain[0])
        y_hat = (torch.round(y - offsets) + offsets).contiguous(memory_format=torch.channels_last)
        return to_uint8(model.synthesis(y_hat, lmbda).clamp(0, 1)[..., :h, :w])


@pytest.mark.parametrize("size", [(270, 480), (17, 33), (1, 1), (16, 16), (100, 7)])
def test_round_trip_any_size(codec, sample_image, size):
    """Every size decodes to the reference decode's pixels (padding, range coding and cropping lose nothing) at a
    quality no size falls under (the shipped model at λ = 0.01: 31.2 to 41.5 dB on these crops)."""
    h, w = size
    image = np.ascontiguousarray(sample_image[:h, :w])
    data = codec.compress(image, 0.01)
    header = codec.read_header(data)
    assert (header.height, header.width) == (h, w)
    assert header.pad_bottom == (-h) % 16 and header.pad_right == (-w) % 16
    out = codec.decompress(data)
    assert np.array_equal(out, reference_decode(codec, image, header.lmbda))
    assert psnr(image, out) > 30.0


def _save(tmp_path, name, img: Image.Image):
    path = tmp_path / name
    img.save(path)
    return path


def test_every_input_kind_round_trips(codec, sample_image, tmp_path):
    rgb = Image.fromarray(sample_image[:64, :96])
    kinds = {
        "rgb.png": (rgb, None),
        "rgba.png": (rgb.convert("RGBA"), "alpha channel dropped"),
        "grey.png": (rgb.convert("L"), None),
        "palette.png": (rgb.convert("P", palette=Image.Palette.ADAPTIVE), None),
        "grey16.png": (Image.fromarray((np.asarray(rgb.convert("L")).astype(np.uint16) * 257)), "16-bit"),
        "photo.jpg": (rgb, None),
    }
    for name, (img, warning) in kinds.items():
        path = _save(tmp_path, name, img)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            array = load_image(path)
        messages = " ".join(str(w.message) for w in caught)
        if warning:
            assert warning in messages, name
        assert array.shape == (64, 96, 3) and array.dtype == np.uint8, name
        out = codec.decompress(codec.compress(array, 0.02))
        assert out.shape == array.shape, name
        assert psnr(array, out) > 20, name
    grey = load_image(tmp_path / "grey.png")
    assert np.array_equal(grey[..., 0], grey[..., 1]) and np.array_equal(grey[..., 1], grey[..., 2])
    with pytest.warns(UserWarning, match="16-bit greyscale reduced to 8-bit RGB"):
        assert np.array_equal(load_image(tmp_path / "grey16.png"), grey)


def test_bad_images_are_refused(codec, tmp_path):
    (tmp_path / "notes.png").write_text("not an image")
    with pytest.raises(ImageError, match="not a readable image"):
        load_image(tmp_path / "notes.png")
    with pytest.raises(ImageError, match="no such image"):
        load_image(tmp_path / "missing.png")
    with pytest.raises(ImageError, match="uint8 RGB array"):
        codec.compress(np.zeros((8, 8), dtype=np.uint8), 0.01)
    with pytest.raises(ImageError, match="uint8 RGB array"):
        codec.compress(np.zeros((8, 8, 3), dtype=np.float32), 0.01)


def test_bpp_is_whole_file(codec, sample_image):
    data = codec.compress(sample_image, 0.01)
    h, w = sample_image.shape[:2]
    assert bits_per_pixel(data, h, w) == 8 * len(data) / (h * w)
    header, streams = bitstream.unpack(data, 16)
    assert len(data) == bitstream.HEADER_SIZE + 4 * len(streams) + sum(map(len, streams)) + bitstream.CRC_SIZE


def test_same_file_decodes_identically(codec, sample_image):
    data = codec.compress(sample_image, 0.005)
    assert codec.compress(sample_image, 0.005) == data
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean decode says nothing
        first = codec.decompress(data)
    for _ in range(3):
        assert np.array_equal(codec.decompress(data), first)


@pytest.mark.slow
def test_rate_falls_with_lambda_including_untrained_values(codec, sample_image):
    lo, hi = codec.lmbda_range
    lmbdas = [lo * (hi / lo) ** (i / 7) for i in range(8)]  # mostly between trained values
    sizes = [len(codec.compress(sample_image, lm)) for lm in lmbdas]
    assert sizes == sorted(sizes), sizes
    assert sizes[-1] > 1.5 * sizes[0], sizes
    quality = [psnr(sample_image, codec.decompress(codec.compress(sample_image, lm))) for lm in (lo, hi)]
    assert quality[1] > quality[0] + 1.0, quality


def test_lambda_outside_range_is_clamped_with_warning(codec, sample_image):
    lo, hi = codec.lmbda_range
    with pytest.warns(UserWarning, match="outside the model's trained range"):
        high = codec.compress(sample_image, hi * 10)
    assert codec.read_header(high).lmbda == bitstream.float32(hi)
    with pytest.warns(UserWarning, match="outside the model's trained range"):
        low = codec.compress(sample_image, lo / 10)
    assert low == codec.compress(sample_image, lo)
    with pytest.raises(ValueError, match="positive number"):
        codec.compress(sample_image, float("nan"))


@pytest.mark.slow
def test_transform_ceiling_rounds_as_real_files_do(codec, sample_image, tmp_path):
    """pacp_eval.ceilings.ceiling: its 'rounded' PSNR is that of a real file; scripts/transform_ceiling.py refuses a
    missing folder cleanly."""
    import subprocess
    import sys
    from pathlib import Path

    from pacp_codec.metrics import psnr
    from pacp_eval import ceilings

    script = Path(__file__).resolve().parents[1] / "scripts" / "transform_ceiling.py"
    image = sample_image[:64, :96].copy()
    lo, hi = codec.lmbda_range
    rows = ceilings.ceiling(codec, [image], [lo, hi])
    for row in rows:
        real = psnr(image, codec.decompress(codec.compress(image, row["lmbda"])))
        assert abs(row["rounded_psnr"] - real) < 0.01, (row, real)
        # The 'unquantised' decode really bypasses rounding. Which of the two is better depends
        # on the model (a decoder trained on rounded latents can prefer them; see the script's doc).
        assert abs(row["unquantised_psnr"] - row["rounded_psnr"]) > 1e-3, row
    assert rows[1]["rounded_psnr"] > rows[0]["rounded_psnr"]
    assert all(1 <= row["live_channels"] <= codec.model.config.M for row in rows)
    # --fit-latent: a latent fitted to the image decodes better than the encoder's own
    fitted = ceilings.ceiling(codec, [image], [lo, hi], fit_steps=5)
    for row, plain in zip(fitted, rows):
        assert row["unquantised_psnr"] == plain["unquantised_psnr"]
        assert row["fitted_psnr"] > row["unquantised_psnr"], row
    assert ceilings.centre_crop(sample_image, 50).shape == (50, 50, 3)
    assert ceilings.centre_crop(image, 80).shape == (64, 80, 3)
    bad = subprocess.run([sys.executable, str(script), "--data", str(tmp_path / "none")], capture_output=True, text=True)
    assert bad.returncode == 2 and "none" in bad.stderr and "Traceback" not in bad.stderr
    bad = subprocess.run([sys.executable, str(script), "--data", "x", "--fit-latent", "-1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--fit-latent" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_klt_rebuilds_blocks_from_their_first_coefficients(tmp_path):
    """pacp_eval.ceilings' KLT: every coefficient rebuilds the blocks exactly, fewer cost PSNR; scripts/klt_ceiling.py
    refuses a bad --keep cleanly."""
    import subprocess
    import sys
    from pathlib import Path

    from pacp_codec.image import load_image
    from pacp_eval import ceilings

    repo = Path(__file__).resolve().parents[1]
    script = repo / "scripts" / "klt_ceiling.py"
    images = [load_image(path) for path in sorted((repo / "samples").glob("*.png"))]
    mean, vectors = ceilings.learn_klt(images[1:])
    held_out = images[0]
    psnrs = [ceilings.klt_psnr(held_out, mean, vectors, keep) for keep in (16, 96, 768)]
    assert psnrs[0] < psnrs[1] < psnrs[2] and psnrs[2] > 60, psnrs
    bad = subprocess.run([sys.executable, str(script), "--train", str(repo / "samples"), "--data", str(repo / "samples"),
                          "--keep", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--keep" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_files_do_not_depend_on_the_transforms_precision(sample_image):
    """bf16 and fp32 codecs read each other's files; x̂ differs by a few 8-bit levels at most."""
    from pacp_codec.codec import Codec

    fp32, bf16 = Codec.from_checkpoint(precision="fp32"), Codec.from_checkpoint(precision="bf16")
    assert (fp32.precision, bf16.precision) == ("fp32", "bf16")
    for lmbda in fp32.lmbda_range:
        from_fp32, from_bf16 = fp32.compress(sample_image, lmbda), bf16.compress(sample_image, lmbda)
        for data in (from_fp32, from_bf16):
            a, b = fp32.decompress(data), bf16.decompress(data)
            error = a.astype(int) - b.astype(int)
            assert np.abs(error).max() <= 8
            # bf16's error is about constant in size (RMS 0.50-0.76 levels at both ends of λ on the
            # six sample images for the stage-23 model), so its PSNR cost grows with the codec's
            # quality: 0.03-0.05 dB at the lowest λ, up to 0.21 dB for fp32 files and 0.39 dB
            # for bf16 ones at λ = 0.5 on the dash-camera frames (38-39 dB).
            assert np.sqrt(np.mean(error.astype(float) ** 2)) < 1.0
        assert abs(len(from_bf16) - len(from_fp32)) < 0.02 * len(from_fp32)


def test_precision_auto_and_bad_values():
    from pacp_codec.models import ModulatedAutoencoder
    from pacp_codec.precision import PRECISIONS, resolve_precision

    assert resolve_precision("auto") in PRECISIONS
    assert resolve_precision("fp32") == "fp32"
    assert resolve_precision("auto", "cuda") == "bf16"
    with pytest.raises(ValueError, match="precision must be one of"):
        resolve_precision("fp16")
    with pytest.raises(ValueError, match="precision must be one of"):
        ModulatedAutoencoder().set_precision("auto")


@pytest.mark.parametrize("native", [True, False])
def test_bf16_warns_where_the_cpu_would_emulate_it(monkeypatch, native):
    """An AVX2-only CPU emulates bf16 (6-22x slower than fp32, scripts/bench_codec.py): asking for it there warns."""
    import warnings

    from pacp_codec import models

    monkeypatch.setattr(models, "native_bf16", lambda device_type: native)
    model = models.ModulatedAutoencoder()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.set_precision("bf16")
        model.set_precision("fp32")
    assert [str(w.message) for w in caught if "emulates bf16" in str(w.message)] == ([] if native else [
        "bf16 was asked for, but this CPU has neither AMX nor AVX512-BF16: PyTorch emulates bf16 here, "
        "many times slower than fp32; use fp32 or auto (--precision)"])


@pytest.mark.parametrize("size", [(112, 16), (304, 16), (16, 304), (64, 48)])
def test_bf16_transforms_agree_with_fp32_on_thin_images(size):
    """oneDNN's bf16 strided convolutions return NaN or garbage for one-column outputs
    (PyTorch 2.14.1): latents that thin run in float32 (``MIN_BF16_LATENT_SIDE``)."""
    import torch

    from pacp_codec.codec import Codec

    model = Codec.from_checkpoint(precision="bf16").model
    x = torch.rand(1, 3, *size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        y, x_hat = {}, {}
        for precision in ("fp32", "bf16"):
            model.set_precision(precision)
            y[precision], _ = model.analysis(x, 0.01)
            x_hat[precision] = model.synthesis(torch.round(y["fp32"]), 0.01)
    assert torch.isfinite(y["bf16"]).all() and torch.isfinite(x_hat["bf16"]).all()
    assert (y["bf16"] - y["fp32"]).abs().max() < 1.0
    assert (x_hat["bf16"] - x_hat["fp32"]).abs().max() < 8 / 255
