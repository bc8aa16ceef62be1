"""BD-rate / BD-quality (pacp_eval.bd, ``pacp compare``) and crossovers (``pacp crossovers``) against hand-computed cases."""

import json
import math
import os
import subprocess
import sys

import pytest

from pacp_eval.bd import bd_delta

# PSNR rises 3 dB per doubling of rate: q = 28 + 3·log2(r / 0.2)
RATES = [0.2, 0.4, 0.8, 1.6, 3.2]
PSNR = [28.0, 31.0, 34.0, 37.0, 40.0]

#: the `pacp` command of this interpreter
PACP = [sys.executable, "-m", "pacp_cli"]


def test_curve_against_itself_is_zero():
    d = bd_delta(RATES, PSNR, RATES, PSNR)
    assert d["bd_rate"] == pytest.approx(0.0, abs=1e-9)
    assert d["bd_quality"] == pytest.approx(0.0, abs=1e-9)


def test_half_the_rate_is_minus_50_percent():
    d = bd_delta(RATES, PSNR, [r / 2 for r in RATES], PSNR)
    assert d["bd_rate"] == pytest.approx(-50.0, abs=1e-6)
    # at equal rate the half-rate curve is one doubling (3 dB) better
    assert d["bd_quality"] == pytest.approx(3.0, abs=1e-6)


def test_one_db_better_by_hand():
    # +1 dB at every rate = the same quality at 2^(-1/3) of the rate
    d = bd_delta(RATES, PSNR, RATES, [q + 1 for q in PSNR])
    assert d["bd_quality"] == pytest.approx(1.0, abs=1e-9)
    assert d["bd_rate"] == pytest.approx((2 ** (-1 / 3) - 1) * 100, abs=1e-6)


def test_order_of_points_does_not_matter():
    d = bd_delta(RATES[::-1], PSNR[::-1], [RATES[i] / 2 for i in (2, 0, 4, 1, 3)], [PSNR[i] for i in (2, 0, 4, 1, 3)])
    assert d["bd_rate"] == pytest.approx(-50.0, abs=1e-6)


def test_too_few_points_or_no_overlap_is_nan_with_a_note():
    d = bd_delta(RATES, PSNR, RATES[:3], PSNR[:3])
    assert math.isnan(d["bd_rate"]) and math.isnan(d["bd_quality"]) and "4 finite points" in d["note"]
    d = bd_delta(RATES, PSNR, [10, 20, 30, 40], [50, 51, 52, 53])
    assert math.isnan(d["bd_rate"]) and "share no quality range" in d["note"] and d["bd_rate_overlap"] == 0


def test_compare_runs_takes_another_codec_of_the_anchor_run(tmp_path):
    """compare_runs(anchor_codec=...): B's mae against A's jpeg (a run of the MAE alone against a full run)."""
    from pacp_eval.compare import compare_runs

    def curve(scale):
        return [{"bpp": r * scale, "psnr": q, "ms_ssim_db": q - 15} for r, q in zip(RATES, PSNR)]

    (tmp_path / "full.json").write_text(json.dumps({"codecs": {"mae": {"mean": curve(4.0)}, "jpeg": {"mean": curve(1.0)}}}))
    (tmp_path / "mae.json").write_text(json.dumps({"codecs": {"mae": {"mean": curve(0.5)}}}))
    rows = compare_runs(tmp_path / "full.json", tmp_path / "mae.json", "mae", anchor_codec="jpeg")
    assert [round(d["bd_rate"], 6) for d in rows] == [-50.0, -50.0]
    assert [round(d["bd_rate"], 6) for d in compare_runs(tmp_path / "full.json", tmp_path / "mae.json")] == [-87.5, -87.5]


@pytest.mark.slow
def test_compare_reports_the_bd_rate_between_two_eval_runs(tmp_path):
    """pacp compare: the same curve at 2^(-1/3) of the rate (+1 dB at 3 dB/doubling) is BD-rate -20.6 %."""

    def write(name, scale):
        mean = [{"bpp": r * scale, "psnr": q, "ms_ssim_db": q - 15} for r, q in zip(RATES, PSNR)]
        path = tmp_path / name
        path.write_text(json.dumps({"codecs": {"mae": {"mean": mean}}}))
        return str(path)

    out = subprocess.run([*PACP, "compare", write("old.json", 1.0), write("new.json", 2 ** (-1 / 3))],
                         capture_output=True, text=True, check=True).stdout
    assert out.count("mae of B vs mae of A: BD-rate -20.6 %, BD-quality +1.00 dB") == 2
    bad = subprocess.run([*PACP, "compare", str(tmp_path / "none.json"), write("new.json", 1.0)],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "none.json" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_crossovers_finds_where_two_codecs_curves_cross(tmp_path):
    """pacp crossovers: 3 dB per doubling against 6 dB per doubling through (0.8 bpp, 34 dB) cross at 0.8."""
    anchor = [34.0 + 6 * math.log2(r / 0.8) for r in RATES]
    record = {"codecs": {
        "mae": {"mean": [{"bpp": r, "psnr": q, "ms_ssim_db": q - 15} for r, q in zip(RATES, PSNR)]},
        "jpeg": {"mean": [{"bpp": r, "psnr": q, "ms_ssim_db": q - 15} for r, q in zip(RATES, anchor)]},
    }}
    path = tmp_path / "rd.json"
    path.write_text(json.dumps(record))
    out = subprocess.run([*PACP, "crossovers", str(path), "--at", "0.4", "5"],
                         capture_output=True, text=True, check=True).stdout
    assert out.count("mae crosses jpeg at 0.800 bpp; ahead from the low end: mae then jpeg") == 2, out
    assert out.count("0.400 bpp: mae 31.00, jpeg 28.00 (+3.00)") == 1, out
    assert out.count("3.200 bpp: mae 40.00, jpeg 46.00 (-6.00)") == 1, out
    assert out.count("5.000 bpp: outside the range both cover") == 2, out
    (tmp_path / "mae.json").write_text(json.dumps({"codecs": {"mae": record["codecs"]["mae"]}}))
    (tmp_path / "jpeg.json").write_text(json.dumps({"codecs": {"jpeg": record["codecs"]["jpeg"]}}))
    split = subprocess.run([*PACP, "crossovers", str(tmp_path / "mae.json"), "--anchor-rd", str(tmp_path / "jpeg.json"),
                            "--at", "0.4", "5"], capture_output=True, text=True, check=True).stdout
    assert split == out  # the anchor's curve from another run
    read_end, write_end = os.pipe()
    os.close(read_end)  # `pacp crossovers ... | head -0` ends quietly
    with os.fdopen(write_end, "wb") as stdout:
        gone = subprocess.run([*PACP, "crossovers", str(path)], stdout=stdout, stderr=subprocess.PIPE, text=True)
    assert (gone.returncode, gone.stderr) == (141, "")
    record["codecs"]["jpeg"] = record["codecs"]["mae"]
    path.write_text(json.dumps(record))
    same = subprocess.run([*PACP, "crossovers", str(path)], capture_output=True, text=True, check=True).stdout
    assert same.count("mae does not cross jpeg; ahead from the low end: neither") == 2, same


def test_a_short_overlap_is_said_in_words():
    """Test curve over 34-40 dB against the anchor's 28-40 dB: BD-rate over 34.00–40.00 dB, half of the span."""
    d = bd_delta(RATES, PSNR, [r / 2 for r in RATES[2:]] + [RATES[-1]], PSNR[2:] + [41.5])
    assert d["bd_rate_overlap"] == pytest.approx(6 / 13.5)
    assert "BD-rate over 34.00–40.00 dB only, 44% of the quality range" in d["note"]
    assert "anchor covers 28.00–40.00 dB, the test 34.00–41.50 dB" in d["note"]
    assert "You can silence" not in d["note"] and math.isfinite(d["bd_rate"])
    full = bd_delta(RATES, PSNR, RATES, [q + 0.5 for q in PSNR])  # the same rates, qualities 28.5-40.5 of 28-40.5
    assert full["note"] == "" and full["bd_quality_overlap"] == 1.0 and full["bd_rate_overlap"] == pytest.approx(11.5 / 12.5)
