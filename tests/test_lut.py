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
    LEFT_OUT_RULES, LambdaTable, LutError, MeasuredPoint, RateTargetWarning, bpp_from_ratio, default_table_path, efficient_points,
    ratio_from_bpp,
)
from pacp_codec.metrics import psnr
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
    with pytest.warns(RateTargetWarning, match=r"outside the range the model's λ table offers .* clamped to 1\.6 bpp"):
        assert SYNTHETIC.lmbda_for_bpp(5.0) == pytest.approx(0.09)
    with pytest.warns(RateTargetWarning, match="clamped to 0.15 bpp"):
        assert SYNTHETIC.lmbda_for_ratio(0.001) == pytest.approx(0.002)
    with pytest.raises(ValueError):
        SYNTHETIC.lmbda_for_bpp(-1.0)


def test_non_monotone_table_is_refused():
    with pytest.raises(LutError, match="strictly increasing"):
        LambdaTable("00", (0.002, 0.008, 0.03), (0.2, 0.5, 0.4))


# an under-trained model may be non-monotone: build_table then drops points with a warning
@pytest.mark.filterwarnings("ignore:points left out of the λ table")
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


@pytest.mark.filterwarnings("ignore:points left out of the λ table")
def test_built_table_offers_the_measured_points_that_buy_quality(codec, small_images):
    lmbdas = list(np.geomspace(*codec.lmbda_range, 6))
    table = build_table(codec, small_images, lmbdas, min_gain=2.0)
    measured = table.info["measured"]
    left_out = table.info["cut"]["left_out"]
    assert [m["lmbda"] for m in measured] == pytest.approx(sorted(codec.check_lmbda(l) for l in lmbdas))
    assert len(table.lmbdas) + len(left_out) == len(measured) and table.info["cut"]["min_gain_db_per_bpp"] == 2.0
    assert all(d["rule"] in LEFT_OUT_RULES and d["why"] for d in left_out)
    # the PSNR of a kept point is the mean PSNR of the decoded real files
    l0 = table.lmbdas[0]
    assert table.psnrs[0] == pytest.approx(np.mean([psnr(im, codec.decompress(codec.compress(im, l0))) for im in small_images]))
    gains = [(q1 - q0) / (b1 - b0) for b0, b1, q0, q1 in zip(table.bpps, table.bpps[1:], table.psnrs, table.psnrs[1:])]
    assert min(gains) >= 2.0 and gains == sorted(gains, reverse=True)


def _points(*bpp_psnr):
    return [MeasuredPoint(0.001 * 2 ** i, b, q) for i, (b, q) in enumerate(bpp_psnr)]


def test_efficient_points_leave_out_what_buys_nothing():
    pts = _points((0.1, 25.0), (0.2, 27.0), (0.19, 27.5), (0.4, 29.0), (0.5, 28.9), (0.6, 29.6), (0.8, 30.0), (1.0, 30.1))
    kept, dropped = efficient_points(pts, min_gain=1.0)
    assert [p.bpp for p in kept] == [0.1, 0.2, 0.4, 0.6, 0.8]
    why = {d.point.bpp: d.why for d in dropped}
    assert {d.point.bpp: d.rule for d in dropped} == {0.19: "rate", 0.5: "psnr", 1.0: "gain"}
    assert "rate does not rise" in why[0.19] and "PSNR does not rise" in why[0.5]
    assert "the step up from 0.8000 bpp buys 0.500 dB per bpp, less than 1" in why[1.0]
    # every point above the first step that buys too little is cut with it
    kept, dropped = efficient_points(pts, min_gain=2.5)
    assert [p.bpp for p in kept] == [0.1, 0.2, 0.4, 0.6]
    why = {d.point.bpp: d.why for d in dropped}
    assert "buys 2.000 dB per bpp, less than 2.5" in why[0.8] and why[1.0].startswith("above the cut at λ=")
    # min_gain 0 keeps every step that buys quality; a higher one cuts lower
    assert [p.bpp for p in efficient_points(pts, min_gain=0)[0]] == [0.1, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert [p.bpp for p in efficient_points(pts, min_gain=5.0)[0]] == [0.1, 0.2, 0.4]
    # None judges the rate alone
    assert [p.bpp for p in efficient_points(pts, min_gain=None)[0]] == [0.1, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0]
    for bad in (-1, math.inf, math.nan):
        with pytest.raises(LutError, match="min_gain must be a finite number >= 0"):
            efficient_points(pts, min_gain=bad)


def test_efficient_points_keep_the_upper_hull():
    """A point under the chord of its neighbours is dominated: mixing them gives more PSNR at its rate."""
    kept, dropped = efficient_points(_points((0.1, 25.0), (0.2, 25.5), (0.3, 28.0), (0.5, 29.0)), min_gain=0)
    assert [p.bpp for p in kept] == [0.1, 0.3, 0.5]
    assert [(d.point.bpp, d.rule) for d in dropped] == [(0.2, "hull")] and "under the R-D hull" in dropped[0].why


def test_a_target_above_a_cut_table_says_why_it_is_clamped():
    kept, dropped = efficient_points(_points((0.1, 25.0), (0.2, 27.0), (0.4, 29.0), (0.6, 29.1)))
    table = LambdaTable("00", tuple(p.lmbda for p in kept), tuple(p.bpp for p in kept), tuple(p.psnr for p in kept),
              info={"cut": {"min_gain_db_per_bpp": 1.0, "left_out": [d.to_dict() for d in dropped]}})
    with pytest.warns(RateTargetWarning, match=r"\[0\.1, 0\.4\] bpp .*above it a step up buys less than 1 dB per bpp"):
        table.lmbda_for_bpp(0.6)
    assert table.left_out_lines() == [f"left out λ={d.point.lmbda:.4g} ({d.point.bpp:.4f} bpp, {d.point.psnr:.2f} dB): "
                                      f"{d.why}" for d in dropped] and len(dropped) == 1
    with pytest.warns(RateTargetWarning) as record:
        SYNTHETIC.lmbda_for_bpp(5.0)
    assert "buys less" not in str(record[0].message)


def test_table_with_psnr_round_trips_and_interpolates(tmp_path):
    table = LambdaTable("00", (0.002, 0.008, 0.03), (0.2, 0.4, 0.8), (26.0, 28.0, 30.0))
    path = tmp_path / "t.json"
    table.save(path)
    assert LambdaTable.load(path).psnrs == (26.0, 28.0, 30.0)
    assert table.psnr_for_bpp(math.sqrt(0.2 * 0.4)) == pytest.approx(27.0)
    assert table.psnr_for_bpp(5.0) == pytest.approx(30.0) and SYNTHETIC.psnr_for_bpp(0.5) is None
    with pytest.raises(LutError, match="PSNR must be a finite number"):
        LambdaTable("00", (0.002, 0.008), (0.2, 0.4), (28.0, math.nan))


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
    with pytest.raises(LutError, match="bad.json: not valid JSON"):
        LambdaTable.load(bad)
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(LutError, match="not a pacp λ table"):
        LambdaTable.load(bad)


def _table_json(**changes) -> str:
    data = SYNTHETIC.to_dict() | {"cut": {"min_gain_db_per_bpp": 1.0, "left_out": []}}
    return json.dumps(data | changes)


@pytest.mark.parametrize("text, message", [
    ("7", "not a pacp λ table \\(a JSON int"),
    ("[" * 100_000, "JSON nested 100000 deep, more than the 32"),
    ('{"a": NaN}', "not valid JSON|NaN is not a number JSON allows"),
    (_table_json(points=3), "points is 3, expected a list"),
    (_table_json(points=[{"lmbda": 0.01}, {"lmbda": 0.02, "bpp": 0.5}]), "points\\[0\\].bpp is None"),
    (_table_json(points=[{"lmbda": 0.01, "bpp": 1}, {"lmbda": 0.02, "bpp": 10**400}]), "points\\[1\\].bpp is 1000"),
    (_table_json(points=[{"lmbda": 0.01, "bpp": True}, {"lmbda": 0.02, "bpp": 2}]), "points\\[0\\].bpp is True"),
    (_table_json(model_id=["x"] * 1000), "model_id is \\['x', 'x', 'x', 'x', 'x', 'x', \\.\\.\\.\\], expected"),
    (_table_json(format="x" * 10**5), "format 'xxx.*\\.\\.\\., version 1\\)$"),
    (_table_json(cut=[]), "cut is \\[\\], expected"),
    (_table_json(cut={"min_gain_db_per_bpp": None, "left_out": [{"lmbda": 1, "bpp": 1, "psnr": 1, "rule": "gain",
                                                                  "why": "x"}]}), "not a number"),
    (_table_json(cut={"min_gain_db_per_bpp": 1, "left_out": [{"lmbda": 1, "bpp": 1, "psnr": 1}]}), "expected a rule"),
    (" " * (2 << 20), "more than the 1,048,576 bytes a λ table may have"),
])
def test_a_crafted_table_file_is_refused_with_one_short_line(tmp_path, text, message):
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    with pytest.raises(LutError, match=message) as info:
        LambdaTable.load(bad)
    assert str(info.value).startswith(f"{bad}: ") and "\n" not in str(info.value) and len(str(info.value)) < 300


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
    printed = capsys.readouterr().out
    assert "lut.json" in printed and all(line in printed for line in table.left_out_lines())
    assert main(["lut", "--data", str(data), "--out", str(out), "--points", "4", "--min-gain", "-1"]) == 2
    assert "--min-gain" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["lut", "--data", str(empty), "--out", str(out)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_the_shipped_table_is_cut_by_its_own_measurements(codec):
    """The shipped table offers exactly the points efficient_points keeps of what it measured, and says why not the rest."""
    table = load_table_for(codec)
    measured = [MeasuredPoint(m["lmbda"], m["bpp"], m["psnr"]) for m in table.info["measured"]]
    kept, dropped = efficient_points(measured, table.info["cut"]["min_gain_db_per_bpp"])
    assert table.lmbdas == tuple(p.lmbda for p in kept) and table.psnrs == tuple(p.psnr for p in kept)
    assert table.info["cut"]["left_out"] == [d.to_dict() for d in dropped]
    if any(d.rule == "gain" for d in dropped):
        with pytest.warns(RateTargetWarning, match="above it a step up buys less than"):
            table.lmbda_for_bpp(2 * table.bpp_range[1])
