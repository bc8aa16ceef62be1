"""Scenario files: loading, strictness, rejection of infeasible scenarios, and the import hygiene of the package."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pacp_codec.errors import ConfigError, PacpError
from pacp_optimizer.scenario import ScenarioError, load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "configs" / "scenarios"


def _paper() -> dict:
    return yaml.safe_load((SCENARIOS / "paper_default.yaml").read_text())


@pytest.mark.parametrize("name", ["paper_default", "small"])
def test_shipped_scenarios_load(name):
    scn = load_scenario(SCENARIOS / f"{name}.yaml")
    assert scn.name == name
    assert scn.compute.A_Mbit_per_s == pytest.approx(400.0)
    # Every key of every section is written in the file (no silent defaults).
    raw = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    assert set(raw["compute"]) == {"local_data_Mbit_per_frame", "frames_per_s", "cpu_GHz", "cpu_cores", "beta_cycles_per_bit"}


def test_paper_default_keeps_the_printed_table():
    scn = load_scenario(SCENARIOS / "paper_default.yaml")
    assert (scn.traffic.vehicles, scn.channel.subchannels, scn.channel.bandwidth_MHz, scn.channel.tx_power_mW) == (10, 4, 200, 8)
    assert (scn.compute.local_data_Mbit_per_frame, scn.compute.cpu_GHz, scn.compute.beta_cycles_per_bit) == (40, (1, 3), 100)
    assert (scn.compression.r_min, scn.compression.r_max, scn.compression.eta) == (0.3, 0.95, 1)
    assert (scn.utility.omega1_per_Mbit_per_s, scn.utility.omega2_per_m2, scn.energy.threshold_J) == (0.01, 0.001, 1000)
    assert scn.channel.comm_range_m == 150 and scn.road.length_m == 200 and scn.road.lanes_per_direction == 3


def test_table_as_printed_is_rejected_naming_constraint_7():
    data = _paper()
    data["compute"]["cpu_cores"] = 1
    data["compute"]["frames_per_s"] = 1
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(data, "as_printed.yaml")
    msg = str(exc.value)
    assert "compute constraint (7)" in msg and "A_j = 40 Mbit/frame" in msg and "F_j/β = 10 Mbit/s" in msg
    assert "1 GHz" in msg and "100 cycles/bit" in msg
    assert isinstance(exc.value, ConfigError) and isinstance(exc.value, PacpError)


def test_energy_infeasible_is_rejected_naming_constraint_9():
    data = _paper()
    data["energy"]["threshold_J"] = 3
    with pytest.raises(ScenarioError, match=r"energy constraint \(9\).*= 4 J > E\^T_j = 3 J"):
        scenario_from_dict(data, "x.yaml")


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (lambda d: d["compression"].update(r_min=0.96), r"constraint \(4\) is empty: r_min = 0.96 > r_max = 0.95"),
        (lambda d: d["traffic"].update(vehicles=500), r"500 vehicles do not fit on 6 lanes of 200 m"),
        (lambda d: d["channel"].pop("tx_power_mW"), r"channel.tx_power_mW is missing \(unit: mW; P_t\)"),
        (lambda d: d["channel"].update(tx_power_W=0.008), r"unknown key\(s\) tx_power_W"),
        (lambda d: d["channel"].update(subchannels=2.5), r"channel.subchannels must be an integer"),
        (lambda d: d["channel"].update(tx_power_mW=-1), r"channel.tx_power_mW = -1 mW: must be > 0"),
        (lambda d: d["compute"].update(cpu_GHz=[3, 1]), r"min is above max"),
        (lambda d: d.update(extra={}), r"unknown section\(s\) extra"),
        (lambda d: d["energy"].update(tau_c_s=2), r"tau_c_s = 2 s is longer than the period"),
    ],
)
def test_malformed_scenarios_are_rejected(edit, pattern):
    data = _paper()
    edit(data)
    with pytest.raises(ScenarioError, match=pattern):
        scenario_from_dict(data, "x.yaml")


def test_unreadable_files(tmp_path):
    with pytest.raises(ScenarioError, match="missing.yaml: no such scenario"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("road: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)


def test_replace_is_checked_like_a_file():
    scn = load_scenario(SCENARIOS / "paper_default.yaml")
    assert scn.replace(channel__tx_power_mW=5).channel.tx_power_mW == 5
    assert scn.replace(seed=9).seed == 9
    with pytest.raises(ScenarioError, match="energy constraint"):
        scn.replace(energy__threshold_J=1)
    with pytest.raises(ScenarioError, match="no key channel.power"):
        scn.replace(channel__power=1)


@pytest.mark.slow
def test_package_never_imports_torch_and_cli_imports_nothing_heavy():
    code = (
        "import sys\n"
        "import pacp_cli.commands.optimize\n"
        "heavy = [m for m in ('cv2', 'cvxpy', 'matplotlib', 'numpy', 'torch') if m in sys.modules]\n"
        "assert heavy == [], heavy\n"
        "import pacp_optimizer.algorithm, pacp_optimizer.baselines, pacp_optimizer.sweep, pacp_optimizer.output\n"
        "import pacp_optimizer.optimality, pacp_optimizer.p1\n"
        "from pacp_optimizer.scenario import load_scenario\n"
        "from pacp_optimizer.problem import build_problem\n"
        "from pacp_optimizer.algorithm import pacp\n"
        "pb = build_problem(load_scenario(sys.argv[1]))\n"
        "pacp(pb, 'lp')\n"
        "assert 'torch' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code, str(SCENARIOS / "small.yaml")], check=True, capture_output=True)


def test_rasters_too_large_for_memory_are_refused_before_any_is_allocated(tmp_path):
    """A fine resolution over the road asked numpy for 119 GiB (a MemoryError traceback): now one line."""
    text = (SCENARIOS / "small.yaml").read_text().replace("resolution_m_per_px: 0.5", "resolution_m_per_px: 0.001")
    (tmp_path / "fine.yaml").write_text(text)
    with pytest.raises(ScenarioError, match="0.001 m/px makes rasters of 34,700,000,000 cells .* more than the 33,554,432 accepted"):
        load_scenario(tmp_path / "fine.yaml")
