"""The λ lookup table G(r) (pacp_codec.lambda_table.LambdaTable, ``pacp lut``)."""

import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from pacp_cli.main import main
from pacp_codec.image import load_image
from pacp_codec.lambda_table import (
    LambdaTable, LutError, RateTargetWarning, bpp_from_ratio, default_table_path, ratio_from_bpp,
)
from pacp_codec.rate_control import build_table, load_table_for

SYNTHETIC = LambdaTable("0123456789abcdef", (0.002, 0.008, 0.03, 0.09), (0.15, 0.35, 0.8, 1.6))


@pytest.fixture(scope="module")
def small_images():
    return [load_image("samples/cid22_val_0.png")[:96, :96].copy(), load_image("samples/dashcam_120.png")[:64, :112].copy()]


def test_ratio_is_bpp_over_24():
    assert ratio_from_bpp(2.4) == pytest.approx(0.1)
    assert bpp_from_ratio(0.1) == pytest.approx(2.4)
    assert SYNTHETIC.ratio_range == pytest.approx((0.15 / 24, 1.6 / 24))
    assert SYNTHETIC.lmbda_for_ratio(0.35 / 24) == pytest.approx(0.008)


def test_table_points_and_log_log_interpolation():
    for l, b in zip(SYNTHETIC.lmbdas, SYNTHETIC.bpps):
        assert SYNTHETIC.bpp_for_lmbda(l) == pytest.approx(b)
        assert SYNTHETIC.lmbda_for_bpp(b) == pytest.approx(l)
    # halfway in log λ between two points is halfway in log bpp
    assert SYNTHETIC.bpp_for_lmbda(math.sqrt(0.002 * 0.008)) == pytest.approx(math.sqrt(0.15 * 0.35))


@given(st.floats(min_value=math.log(0.002), max_value=math.log(0.09)))
def test_round_trip_lambda_rate_lambda(log_l):
    lmbda = math.exp(log_l)
    assert SYNTHETIC.lmbda_for_bpp(SYNTHETIC.bpp_for_lmbda(lmbda)) == pytest.approx(lmbda, rel=1e-9)
    assert SYNTHETIC.lmbda_for_ratio(SYNTHETIC.ratio_for_lmbda(lmbda)) == pytest.approx(lmbda, rel=1e-9)


def test_the_ends_of_the_table_are_inside_it():
    """The table's own range, after float round trips (r = bpp/24, exp of a log), raises no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for end in (0, 1):
            assert SYNTHETIC.lmbda_for_ratio(SYNTHETIC.ratio_range[end]) == pytest.approx(SYNTHETIC.lmbda_range[end])
            lmbda = SYNTHETIC.lmbda_for_bpp(SYNTHETIC.bpp_for_lmbda(SYNTHETIC.lmbda_range[end]))
            assert SYNTHETIC.bpp_for_lmbda(lmbda) == pytest.approx(SYNTHETIC.bpp_range[end])


def test_out_of_range_target_clamps_with_a_warning():
    with pytest.warns(RateTargetWarning, match=r"outside the model's range .* clamped to 1\.6 bpp"):
        assert SYNTHETIC.lmbda_for_bpp(5.0) == pytest.approx(0.09)
    with pytest.warns(RateTargetWarning, match="clamped to 0.15 bpp"):
        assert SYNTHETIC.lmbda_for_ratio(0.001) == pytest.approx(0.002)
    with pytest.raises(ValueError):
        SYNTHETIC.lmbda_for_bpp(-1.0)


def test_non_monotone_table_is_refused():
    with pytest.raises(LutError, match="strictly increasing"):
        LambdaTable("00", (0.002, 0.008, 0.03), (0.2, 0.5, 0.4))


# an under-trained model may be non-monotone: build_table then drops points with a warning
@pytest.mark.filterwarnings("ignore:rate does not increase with")
def test_built_table_is_monotone_and_matches_real_encodes(codec, small_images, tmp_path):
    lmbdas = list(np.geomspace(*codec.lmbda_range, 5))
    table = build_table(codec, small_images, lmbdas, note="test")
    assert table.model_id == codec.model_id.hex()
    assert all(b > a for a, b in zip(table.bpps, table.bpps[1:]))
    assert all(b > a for a, b in zip(table.lmbdas, table.lmbdas[1:]))
    # each kept point is the mean real bpp over the images
    l0 = table.lmbdas[0]
    mean = np.mean([8 * len(codec.compress(im, l0)) / (im.shape[0] * im.shape[1]) for im in small_images])
    assert table.bpps[0] == pytest.approx(mean)
    path = tmp_path / "t.json"
    table.save(path)
    loaded = LambdaTable.load(path)
    assert loaded == table and loaded.info["note"] == "test"
    assert loaded.lmbda_for_bpp(loaded.bpp_for_lmbda(0.01)) == pytest.approx(0.01, rel=1e-9)


def test_table_of_another_model_is_refused(codec, tmp_path):
    path = tmp_path / "other_lut.json"
    SYNTHETIC.save(path)
    with pytest.raises(LutError, match="measured with model 0123456789abcdef"):
        load_table_for(codec, path)


def test_load_errors(tmp_path):
    with pytest.raises(LutError, match="no such"):
        LambdaTable.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(LutError, match="unreadable"):
        LambdaTable.load(bad)
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(LutError, match="not a pacp λ table"):
        LambdaTable.load(bad)


def test_default_table_lives_beside_the_checkpoint(codec):
    assert default_table_path("x/model.safetensors").as_posix() == "x/model_lut.json"
    assert default_table_path(codec.checkpoint_path).name == "mae_default_lut.json"


def test_pacp_lut_command(codec, tmp_path, capsys):
    data = tmp_path / "cal"
    data.mkdir()
    Image.fromarray(load_image("samples/dashcam_180.png")[:80, :96]).save(data / "a.png")
    (data / "notes.txt").write_text("x")
    out = tmp_path / "lut.json"
    with pytest.warns(UserWarning):
        assert main(["lut", "--data", str(data), "--out", str(out), "--points", "4"]) == 0
    table = LambdaTable.load(out)
    assert table.model_id == codec.model_id.hex()
    assert json.loads(out.read_text())["calibration"]["images"] == ["a.png"]
    assert "lut.json" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["lut", "--data", str(empty), "--out", str(out)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
