"""Rate targeting: table mode and exact mode, through the API and ``pacp encode --ratio/--bpp``."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from pacp_cli.main import main
from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec, bits_per_pixel
from pacp_codec.context import context_path
from pacp_codec.image import load_image
from pacp_codec.lambda_table import LambdaTable, LutError, RateTargetWarning, default_table_path, ratio_from_bpp
from pacp_codec.rate_control import EXACT_TOLERANCE, compress_to_rate

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "samples"
SAMPLES = ["cid22_val_0.png", "cid22_val_1.png", "dashcam_000.png", "dashcam_060.png", "dashcam_120.png", "dashcam_180.png"]


@pytest.fixture(scope="module")
def table(codec, small_table):
    return small_table(codec, [SAMPLE_DIR / name for name in SAMPLES[::2]], 5)


@pytest.mark.slow
@pytest.mark.parametrize("name", SAMPLES)
def test_exact_mode_meets_the_byte_budget_on_the_samples(codec, name):
    image = load_image(f"samples/{name}")
    h, w = image.shape[:2]
    # a budget between the smallest and the largest file the model makes of this image
    lo, hi = (len(codec.compress(image, l)) for l in codec.lmbda_range)
    target = 8 * np.sqrt(lo * hi) / (h * w)
    result = compress_to_rate(codec, image, bpp=target, exact=True)
    budget = target * h * w / 8
    assert result.within_tolerance and not result.clamped
    assert abs(len(result.data) - budget) <= EXACT_TOLERANCE * budget
    assert result.bpp == bits_per_pixel(result.data, h, w)
    assert codec.read_header(result.data).lmbda == pytest.approx(result.lmbda)
    assert "within 2% of the byte budget" in result.describe()


def test_exact_mode_reports_the_closest_achievable_size(codec):
    image = load_image("samples/dashcam_000.png")[:128, :128].copy()
    smallest = len(codec.compress(image, codec.lmbda_range[0]))
    with pytest.warns(RateTargetWarning, match="closest achievable"):
        result = compress_to_rate(codec, image, bpp=0.01, exact=True)
    assert not result.within_tolerance and result.clamped
    assert len(result.data) == smallest and "closest achievable" in result.describe()


def test_table_mode_is_one_encode_at_g_of_r(codec, table):
    image = load_image("samples/dashcam_120.png")
    target = float(np.sqrt(table.bpp_range[0] * table.bpp_range[1]))
    result = compress_to_rate(codec, image, ratio=ratio_from_bpp(target), lut=table)
    assert result.mode == "table" and result.encodes == 1 and not result.clamped
    assert result.lmbda == pytest.approx(table.lmbda_for_bpp(target), rel=1e-6)
    assert result.data == codec.compress(image, result.lmbda)


def test_table_mode_clamps_out_of_range_targets_with_a_warning(codec, table):
    image = load_image("samples/dashcam_120.png")[:64, :64].copy()
    with pytest.warns(RateTargetWarning, match="outside the range the model's λ table offers"):
        result = compress_to_rate(codec, image, bpp=50.0, lut=table)
    assert result.clamped and result.lmbda == pytest.approx(table.lmbda_range[1], rel=1e-6)


def test_table_beside_the_checkpoint_is_found_and_a_missing_one_is_an_error(table, tmp_path):
    model = tmp_path / "m.safetensors"
    shutil.copy(DEFAULT_CHECKPOINT, model)
    shutil.copy(context_path(DEFAULT_CHECKPOINT), context_path(model))  # the table was measured with them
    codec = Codec.from_checkpoint(model)
    image = load_image("samples/cid22_val_0.png")[:64, :64].copy()
    with pytest.raises(LutError, match="no λ table beside the checkpoint"):
        compress_to_rate(codec, image, bpp=1.0)
    table.save(default_table_path(model))
    assert compress_to_rate(codec, image, bpp=table.bpp_range[0]).mode == "table"


def test_exactly_one_target(codec):
    image = np.zeros((32, 32, 3), np.uint8)
    with pytest.raises(ValueError, match="exactly one"):
        compress_to_rate(codec, image, bpp=1.0, ratio=0.04)
    with pytest.raises(ValueError, match="positive"):
        compress_to_rate(codec, image, ratio=-0.1, exact=True)


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pacp encode: error: "), err
    return err[0]


def test_encode_cli_table_and_exact(lut_file, table, tmp_path, capsys):
    out = tmp_path / "a.pacp"
    above_top = f"{1.5 * table.bpps[-1]:.4f}"
    with pytest.warns(RateTargetWarning, match="outside the range the model's λ table offers .* clamped to"):
        assert main(["encode", "samples/dashcam_180.png", str(out), "--bpp", above_top, "--lut", str(lut_file)]) == 0
    assert "table mode" in capsys.readouterr().out
    assert main(["decode", str(out), str(tmp_path / "a.png")]) == 0
    assert main(["encode", "samples/cid22_val_1.png", str(out), "--ratio", "0.045", "--exact", "--lut", str(lut_file)]) == 0
    assert "exact mode" in capsys.readouterr().out


def test_encode_cli_errors_exit_2(lut_file, table, tmp_path, capsys):
    other = tmp_path / "other.json"
    LambdaTable("0123456789abcdef", table.lmbdas, table.bpps).save(other)
    out = str(tmp_path / "a.pacp")
    assert "measured with model 0123456789abcdef" in _one_line_error(
        capsys, ["encode", "samples/dashcam_000.png", out, "--bpp", "1.0", "--lut", str(other)])
    assert "no such image file" in _one_line_error(capsys, ["encode", str(tmp_path / "none.png"), out, "--bpp", "1.0"])
    assert "go with --ratio or --bpp" in _one_line_error(capsys, ["encode", "samples/dashcam_000.png", out, "--lmbda", "0.01", "--exact"])
    assert "positive" in _one_line_error(capsys, ["encode", "samples/dashcam_000.png", out, "--ratio", "0", "--exact"])
    with pytest.raises(SystemExit) as exc:
        main(["encode", "samples/dashcam_000.png", out, "--lmbda", "0.01", "--bpp", "1.0"])
    assert exc.value.code == 2
