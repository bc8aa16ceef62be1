"""``pacp optimize``: exit codes, one-line errors, output files that parse and re-verify from the JSON alone."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "configs" / "scenarios" / "small.yaml"


def pacp(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "pacp_cli", "optimize", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def allocation(tmp_path_factory):
    out = tmp_path_factory.mktemp("opt")
    res = pacp("--scenario", SMALL, "--out", out)
    assert res.returncode == 0, res.stderr
    return out, json.loads((out / "allocation.json").read_text())


@pytest.mark.slow
def test_outputs_exist_and_parse(allocation):
    out, doc = allocation
    assert (out / "scenario.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert doc["format"] == "pacp-allocation/1"
    assert {"K", "r_min", "r_max", "eta", "omega1", "omega2"} <= set(doc["params"])
    assert {"id", "x", "y", "theta", "A", "F_over_beta", "E_T", "eps", "tau_c", "tau_t", "P_t"} <= set(doc["vehicles"][0])
    assert {"tx", "rx", "s", "C", "L", "P", "d", "r", "u"} <= set(doc["links"][0])
    assert {"total", "quality", "coverage"} <= set(doc["utility"])
    assert {"iterations", "solver", "time", "slack", "units", "baselines"} <= set(doc)
    for key in ("A", "C", "d", "u", "E_T", "P_t", "F_over_beta"):
        assert key in doc["units"]
    assert set(doc["baselines"]) == {"DMDDA", "FTS", "No Fusion"}
    # Every candidate link is listed: every ordered pair of vehicles in range.
    n, rng = len(doc["vehicles"]), yaml.safe_load(SMALL.read_text())["channel"]["comm_range_m"]
    pairs = sum(
        1 for a in doc["vehicles"] for b in doc["vehicles"]
        if a["id"] != b["id"] and math.hypot(a["x"] - b["x"], a["y"] - b["y"]) <= rng
    )
    assert len(doc["links"]) == pairs and n == 5


def test_an_independent_checker_can_reverify_the_json(allocation):
    _, doc = allocation
    p, veh, tol = doc["params"], {v["id"]: v for v in doc["vehicles"]}, 1e-6
    chosen = [l for l in doc["links"] if l["s"]]
    assert 0 < len(chosen) <= p["K"]
    for l in chosen:
        assert l["u"] <= l["C"] + tol and l["d"] <= veh[l["tx"]]["A"] + tol
        assert abs(l["u"] - l["r"] * l["d"]) <= tol
        assert p["r_min"] - tol <= l["r"] <= p["r_max"] + tol
        assert l["r"] * math.exp(l["L"]) >= p["eta"] - tol
    for l in doc["links"]:
        if not l["s"]:
            assert l["u"] == 0 and l["d"] == 0 and l["r"] is None
    for j, v in veh.items():
        into = [l for l in chosen if l["rx"] == j]
        load = sum(l["u"] for l in into)
        assert v["A"] + load <= v["F_over_beta"] + tol
        energy = sum(v["tau_t"] * veh[l["tx"]]["P_t"] for l in into) + (v["A"] + load) * v["eps"] * v["tau_c"]
        assert energy <= v["E_T"] + tol
    quality = p["omega1"] * sum(l["P"] * l["d"] for l in chosen)
    coverage = p["omega2"] * sum(doc["utility"]["coverage_per_receiver_m2"])
    assert quality == pytest.approx(doc["utility"]["quality"], rel=1e-6)
    assert coverage == pytest.approx(doc["utility"]["coverage"], rel=1e-6)
    assert doc["utility"]["total"] == pytest.approx(quality + coverage, rel=1e-6)


def test_infeasible_scenario_exits_2_with_one_line_and_writes_nothing(tmp_path):
    data = yaml.safe_load(SMALL.read_text())
    data["compute"]["cpu_cores"] = 1
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    res = pacp("--scenario", bad, "--out", out)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "compute constraint (7)" in lines[0] and "Traceback" not in res.stderr
    assert not out.exists()


def test_user_errors_exit_2(tmp_path):
    assert pacp("--out", tmp_path / "x").returncode == 2  # neither --scenario nor --sweep
    assert pacp("--scenario", tmp_path / "missing.yaml", "--out", tmp_path / "x").returncode == 2
    f = tmp_path / "file"
    f.write_text("")
    res = pacp("--scenario", SMALL, "--out", f)
    assert res.returncode == 2 and "not a folder" in res.stderr
    assert pacp("--sweep", "noise", "--seeds", "0", "--scenario", SMALL, "--out", tmp_path / "y").returncode == 2


@pytest.mark.slow
def test_sweep_writes_csv_and_png_beside_the_paper_gains(tmp_path):
    res = pacp("--sweep", "noise", "--seeds", "2", "--scenario", SMALL, "--out", tmp_path)
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader((tmp_path / "sweep_noise.csv").open()))
    assert {r["value"] for r in rows} == {"0", "4", "8"}
    assert {r["scheme"] for r in rows} == {"PACP", "DMDDA", "FTS", "No Fusion"}
    assert all(int(r["n_seeds"]) == 2 and float(r["std"]) >= 0 for r in rows)
    gains = list(csv.DictReader((tmp_path / "sweep_noise_gains.csv").open()))
    paper = [g for g in gains if g["paper_gain_pct"]]
    assert paper and paper[0]["baseline"] == "DMDDA" and float(paper[0]["paper_gain_pct"]) == 78.79
    assert "paper +78.79%" in res.stdout
    assert (tmp_path / "sweep_noise.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_lp_solver_gives_the_same_allocation(allocation, tmp_path):
    _, doc = allocation
    res = pacp("--scenario", SMALL, "--out", tmp_path, "--solver", "lp")
    assert res.returncode == 0, res.stderr
    lp = json.loads((tmp_path / "allocation.json").read_text())
    assert [l["s"] for l in lp["links"]] == [l["s"] for l in doc["links"]]
    assert lp["utility"]["total"] == pytest.approx(doc["utility"]["total"], rel=1e-6)
    assert "cvxpy" in lp["solver"]


def pacp_without_torch(*args):
    """``pacp optimize ARGS`` in a fresh interpreter that fails if anything imported torch."""
    code = (
        "import sys\n"
        "from pacp_cli.main import main\n"
        "rc = main(sys.argv[1:])\n"
        "assert 'torch' not in sys.modules, 'pacp optimize imported torch'\n"
        "sys.exit(rc)\n"
    )
    return subprocess.run([sys.executable, "-c", code, "optimize", *map(str, args)], capture_output=True, text=True, cwd=ROOT)


def _table(path, r_lo, r_hi):
    """A hand-made λ table (no model needed: the optimiser does not check the model) spanning r in [r_lo, r_hi]."""
    from pacp_codec.lambda_table import LambdaTable, bpp_from_ratio

    table = LambdaTable("0123456789abcdef", (1e-3, 1e-2, 1e-1), tuple(bpp_from_ratio(r) for r in (r_lo, (r_lo * r_hi) ** 0.5, r_hi)),
                        (26.0, 30.0, 33.0))
    table.save(path)
    return LambdaTable.load(path)


@pytest.mark.slow
def test_lut_gives_every_chosen_link_its_lambda_without_torch(allocation, tmp_path):
    _, plain = allocation
    table = _table(tmp_path / "wide.json", 0.01, 0.99)
    res = pacp_without_torch("--scenario", SMALL, "--out", tmp_path / "out", "--lut", tmp_path / "wide.json")
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr
    doc = json.loads((tmp_path / "out" / "allocation.json").read_text())
    assert [l["s"] for l in doc["links"]] == [l["s"] for l in plain["links"]]  # the table changes no decision
    assert {"lmbda", "r_codec", "clamped", "psnr_predicted"} <= set(doc["units"])
    assert doc["lut"]["model_id"] == "0123456789abcdef" and doc["lut"]["clamped_links"] == 0
    assert doc["lut"]["selected_links"] == sum(l["s"] for l in doc["links"])
    for l in doc["links"]:
        if l["s"]:
            assert l["clamped"] is False and l["r_codec"] == pytest.approx(l["r"], rel=1e-9)
            assert l["lmbda"] == pytest.approx(table.lmbda_for_ratio(l["r"]), rel=1e-9)
            assert l["psnr_predicted"] == pytest.approx(table.psnr_for_bpp(24 * l["r"]), abs=1e-4)
            assert 26.0 <= l["psnr_predicted"] <= 33.0
        else:
            assert l["lmbda"] is None and l["r_codec"] is None and l["clamped"] is None and l["psnr_predicted"] is None


@pytest.mark.slow
def test_lut_clamps_and_flags_ratios_the_codec_cannot_produce(tmp_path):
    table = _table(tmp_path / "narrow.json", 0.01, 0.06)  # a learned codec's range: every r of P (≥ r_min = 0.3) is above it
    res = pacp_without_torch("--scenario", SMALL, "--out", tmp_path / "out", "--lut", tmp_path / "narrow.json")
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "out" / "allocation.json").read_text())
    chosen = [l for l in doc["links"] if l["s"]]
    assert chosen and doc["lut"]["clamped_links"] == len(chosen)
    for l in chosen:
        assert l["clamped"] is True and l["r"] > 0.06
        assert l["r_codec"] == pytest.approx(0.06, rel=1e-9) and l["lmbda"] == pytest.approx(table.lmbda_range[1], rel=1e-9)
    warning = [line for line in res.stderr.splitlines() if line.startswith("warning:")]
    assert len(warning) == 1 and f"{len(chosen)} of {len(chosen)} chosen links" in warning[0] and "clamped" in warning[0]


def test_lut_user_errors_exit_2(tmp_path):
    res = pacp("--scenario", SMALL, "--out", tmp_path / "a", "--lut", tmp_path / "missing.json")
    assert res.returncode == 2 and "no such λ table" in res.stderr and not (tmp_path / "a").exists()
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert pacp("--scenario", SMALL, "--out", tmp_path / "b", "--lut", bad).returncode == 2
    _table(tmp_path / "t.json", 0.01, 0.06)
    res = pacp("--sweep", "noise", "--scenario", SMALL, "--out", tmp_path / "c", "--lut", tmp_path / "t.json")
    assert res.returncode == 2 and "not with --sweep" in res.stderr


V2V = ROOT / "configs" / "scenarios" / "v2v_sidelink.yaml"


@pytest.mark.slow
def test_a_codec_coupled_allocation_records_its_reading_and_lambdas_without_torch(tmp_path):
    from pacp_codec.lambda_table import LambdaTable

    res = pacp_without_torch("--scenario", "v2v_sidelink", "--out", tmp_path)
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr and "none clamped" in res.stdout and "λ from" in res.stdout
    doc = json.loads((tmp_path / "allocation.json").read_text())
    table = LambdaTable.load(V2V.with_name("v2v_sidelink_lut.json"))
    predicted = [l["psnr_predicted"] for l in doc["links"] if l["s"]]
    assert f"predicted PSNR {min(predicted):.2f}-{max(predicted):.2f} dB" in res.stdout
    assert table.psnrs[0] <= min(predicted) <= max(predicted) <= table.psnrs[-1]
    p = doc["params"]
    assert p["ratios"] == "codec" and p["eta_scale"] == pytest.approx(p["r_max"])
    assert (p["r_min"], p["r_max"]) == pytest.approx(table.ratio_range)
    assert p["table"] == {"path": "configs/scenarios/v2v_sidelink_lut.json", "model_id": table.model_id}
    assert p["cameras"] == {"count": 4, "width_px": 960, "height_px": 540} and p["frame_interval"] == 0.1
    assert doc["lut"]["clamped_links"] == 0
    chosen = [l for l in doc["links"] if l["s"]]
    assert chosen and len({round(l["lmbda"], 9) for l in chosen}) > 1  # different λ on different links
    for l in chosen:
        assert l["clamped"] is False and p["r_min"] <= l["r"] <= p["r_max"] and l["feasible"]
        assert l["u"] >= l["lb"] - 1e-6 and l["u"] <= min(l["ub"], l["C"]) + 1e-6 and l["u"] >= l["u_min"] - 1e-6
        assert l["d"] == pytest.approx(doc["vehicles"][l["tx"]]["A"])  # the whole frame
    for name in ("DMDDA", "FTS"):
        assert all(link["clamped"] is False for link in doc["baselines"][name]["links"])
    assert doc["slack"]["priority_gate"] >= 0 and doc["slack"]["rate_minimum"] >= 0


def test_a_paper_allocation_records_the_paper_reading(allocation):
    """The allocation records the scenario's own compression reading (read from the file, not restated)."""
    from pacp_optimizer.output import READINGS
    from pacp_optimizer.scenario import load_scenario

    _, doc = allocation
    p, cm = doc["params"], load_scenario(SMALL).compression
    assert cm.ratios == "paper" and p["ratios"] == cm.ratios and p["reading"] == READINGS["paper"]
    assert (p["r_min"], p["r_max"], p["eta"], p["eta_scale"]) == (cm.r_min, cm.r_max, cm.eta, cm.eta_scale)
    assert "table" not in p
