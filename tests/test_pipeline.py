"""``pacp pipeline``: scenario → allocation → codec → decoder on the sample frames.

The outputs parse, every number is re-measured from the written ``.pacp`` files
(sizes, λ in the header, PSNR of the decoded frame), ratios the codec cannot
produce are clamped and flagged, and a missing λ table is a one-line error.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from pacp_codec.bitstream import bits_per_pixel
from pacp_cli.main import main
from pacp_codec.codec import DEFAULT_CHECKPOINT
from pacp_codec.image import load_image
from pacp_codec.lambda_table import RateTargetWarning
from pacp_codec.metrics import psnr

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "configs" / "scenarios" / "small.yaml"
FRAMES = sorted((ROOT / "samples").glob("dashcam_*.png"))


@pytest.fixture(scope="module")
def table(codec, small_table):
    """A small λ table of the shipped model, measured on crops of the frames."""
    return small_table(codec, FRAMES[::2], 4)


def run_pipeline(*args) -> tuple[int, str, str, list]:
    """Runs ``pacp pipeline ARGS`` in this process; returns (exit status, stdout, stderr, RateTargetWarnings)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        warnings.simplefilter("always")
        rc = main(["pipeline", *map(str, args)])
    return rc, stdout.getvalue(), stderr.getvalue(), [w for w in caught if issubclass(w.category, RateTargetWarning)]


@pytest.fixture(scope="module")
def clamped_run(lut_file, tmp_path_factory):
    """The small scenario: its ratios (r ≥ r_min = 0.3) are far above what the codec produces."""
    out = tmp_path_factory.mktemp("pipeline")
    rc, stdout, stderr, caught = run_pipeline("--scenario", SMALL, "--out", out, "--lut", lut_file)
    assert rc == 0, stderr
    return out, stdout, caught


def in_range_ratio(table) -> float:
    """A ratio in the middle (log scale) of the test table's range, whatever model ships."""
    lo, hi = table.ratio_range
    return round(float(np.sqrt(lo * hi)), 6)


@pytest.fixture(scope="module")
def in_range_run(lut_file, table, tmp_path_factory):
    """The small scenario with r_min = η inside the test table's range."""
    tmp = tmp_path_factory.mktemp("in_range")
    data = yaml.safe_load(SMALL.read_text())
    r = in_range_ratio(table)
    data["compression"].update(r_min=r, eta=r, blur_m=0.02)
    scenario = tmp / "low_ratio.yaml"
    scenario.write_text(yaml.safe_dump(data))
    rc, stdout, stderr, caught = run_pipeline("--scenario", scenario, "--out", tmp / "out", "--lut", lut_file)
    assert rc == 0, stderr
    return tmp / "out", stdout, caught


def _outputs(out: Path) -> tuple[dict, list[dict]]:
    return json.loads((out / "pipeline.json").read_text()), list(csv.DictReader((out / "pipeline.csv").open()))


def test_outputs_parse_and_agree(clamped_run):
    out, stdout, _ = clamped_run
    doc, rows = _outputs(out)
    assert doc["format"] == "pacp-pipeline/1" and doc["mode"] == "table"
    assert doc["frame_interval"] == pytest.approx(0.1)  # 1 / frames_per_s of small.yaml
    assert 0 < len(doc["links"]) == doc["allocation"]["links"] <= doc["allocation"]["K"]
    assert len(rows) == len(doc["links"])
    for link, row in zip(doc["links"], rows):
        assert int(row["tx"]) == link["tx"] and int(row["achieved_bits"]) == link["achieved_bits"]
        assert float(row["psnr"]) == pytest.approx(link["psnr"])
        assert f"{link['tx']}→{link['rx']}" in stdout
        assert link["frame"] == FRAMES[link["tx"] % len(FRAMES)].name
    assert {"bpp", "psnr", "requested_bits", "achieved_bits", "budget_bits"} <= set(doc["units"])


def test_achieved_bits_are_the_real_files(clamped_run, codec):
    out, _, _ = clamped_run
    doc, _ = _outputs(out)
    for link in doc["links"]:
        data = (out / link["file"]).read_bytes()
        image = load_image(ROOT / "samples" / link["frame"])
        h, w = image.shape[:2]
        assert (link["width"], link["height"]) == (w, h)
        assert link["achieved_bits"] == 8 * len(data)
        assert link["bpp"] == pytest.approx(bits_per_pixel(data, h, w), rel=1e-6)
        assert link["requested_bits"] == pytest.approx(link["r"] * 24 * h * w, rel=1e-6)
        assert codec.read_header(data).lmbda == pytest.approx(link["lmbda"], rel=1e-6)
        assert link["psnr"] == pytest.approx(psnr(image, codec.decompress(data)), abs=1e-4)
        assert link["budget_bits"] == pytest.approx(link["C"] * 1e6 * doc["frame_interval"], rel=1e-6)
        assert link["fits_frame"] == (link["achieved_bits"] <= link["budget_bits"])
        assert link["fits_scaled"] == (link["r_achieved"] * link["d"] * 1e6 * doc["frame_interval"] <= link["budget_bits"])


def test_ratios_outside_the_table_are_clamped_and_flagged(clamped_run, table):
    out, _, caught = clamped_run
    doc, rows = _outputs(out)
    lo, hi = table.ratio_range
    for link, row in zip(doc["links"], rows):
        assert link["r"] > hi and link["clamped"] is True and row["clamped"] == "True"
        assert link["lmbda"] == pytest.approx(table.lmbda_range[1], rel=1e-6)  # the top of the table
    assert doc["summary"]["clamped"] == len(doc["links"])
    assert len(caught) == 1  # one summary line, not one per link
    assert f"{len(doc['links'])} of {len(doc['links'])} links" in str(caught[0].message)


def test_ratios_inside_the_table_are_met_without_a_warning(in_range_run, table):
    out, _, caught = in_range_run
    doc, _ = _outputs(out)
    assert doc["links"] and not caught and doc["summary"]["clamped"] == 0
    r = in_range_ratio(table)
    for link in doc["links"]:
        assert link["clamped"] is False and link["r"] == pytest.approx(r)
        assert link["lmbda"] == pytest.approx(table.lmbda_for_ratio(r), rel=1e-6)
        assert abs(link["relative_error"]) < 0.5  # table mode: near the target, as the calibration crops predict


def test_exact_mode(lut_file, tmp_path):
    rc, _, stderr, caught = run_pipeline("--scenario", SMALL, "--out", tmp_path, "--lut", lut_file, "--exact")
    assert rc == 0, stderr
    doc, _ = _outputs(tmp_path)
    assert doc["mode"] == "exact" and all(link["mode"] == "exact" and link["clamped"] for link in doc["links"])
    assert len(caught) == 1 and "no λ of the model's range" in str(caught[0].message)


def test_missing_table_exits_2_with_one_line_and_writes_nothing(tmp_path):
    model = tmp_path / "m.safetensors"  # the shipped model without a table beside it
    shutil.copy(DEFAULT_CHECKPOINT, model)
    out = tmp_path / "out"
    rc, _, stderr, _ = run_pipeline("--checkpoint", model, "--out", out)
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("pacp pipeline: error: no λ table beside the checkpoint")
    assert "--exact" in lines[0] and not out.exists()
