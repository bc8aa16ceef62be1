"""The two readings of the ratio bounds, the minimum rate, infeasible links, the gate on the returned allocation,
the priority blur re-based on r / r_max, and the baselines' ratio rules. Torch-free, a few seconds."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from pacp_codec.lambda_table import SHIPPED_TABLE, LambdaTable, bpp_from_ratio
from pacp_optimizer.algorithm import enforce_gate, pacp
from pacp_optimizer.baselines import BASELINES
from pacp_optimizer.output import codec_rates, lmbda_spread
from pacp_optimizer.p1 import solve_knapsack
from pacp_optimizer.priority import blur_std_m
from pacp_optimizer.problem import build_problem
from pacp_optimizer.scenario import ScenarioError, load_scenario, scenario_from_dict
from pacp_optimizer.verify import ConstraintViolation, verify

SCENARIOS = Path(__file__).resolve().parents[1] / "configs" / "scenarios"
V2V = SCENARIOS / "v2v_sidelink.yaml"
CODEC = load_scenario(V2V)
PAPER = load_scenario(SCENARIOS / "paper_default.yaml")
SMALL = load_scenario(SCENARIOS / "small.yaml")
TABLE = LambdaTable.load(SCENARIOS / "v2v_sidelink_lut.json")
TOL = 1e-9


def _v2v() -> dict:
    return yaml.safe_load(V2V.read_text())


def _hand_table(path: Path, r_lo: float, r_hi: float) -> LambdaTable:
    """A λ table spanning r in [r_lo, r_hi] (no model needed: the optimiser does not check the model)."""
    table = LambdaTable("0123456789abcdef", (1e-3, 1e-2, 1e-1), tuple(bpp_from_ratio(r) for r in (r_lo, (r_lo * r_hi) ** 0.5, r_hi)))
    table.save(path)
    return table


# --- the scenario file ------------------------------------------------------------------------------------------

def test_codec_scenario_takes_its_ratio_range_from_its_table():
    cm = CODEC.compression
    assert cm.ratios == "codec" and (cm.r_min, cm.r_max) == TABLE.ratio_range
    assert cm.eta_scale == cm.r_max and cm.table_model_id == TABLE.model_id
    assert CODEC.A_Mbit_per_s == pytest.approx(4 * 960 * 540 * 24 * 10 / 1e6)  # A_i follows from the cameras
    assert CODEC.compute.local_data_Mbit_per_frame == pytest.approx(4 * 960 * 540 * 24 / 1e6)
    assert PAPER.compression.ratios == "paper" and PAPER.compression.eta_scale == 1.0


def test_the_scenario_table_was_measured_with_the_shipped_model():
    """`pacp rebuild` rebuilds it when a new model ships (the pipeline refuses another model's table)."""
    assert TABLE.model_id == LambdaTable.load(SHIPPED_TABLE).model_id


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (lambda d: d["compression"].update(r_min=0.01), r"compression.r_min must not be given: ratios: codec takes it"),
        (lambda d: d["compression"].pop("table"), r"compression.table is missing"),
        (lambda d: d["compression"].pop("ratios"), r"compression.ratios is missing"),
        (lambda d: d["compression"].update(ratios="both"), r"compression.ratios is 'both'"),
        (lambda d: d["compression"].update(table="nowhere.json"), r"nowhere.json: no such λ table"),
        (lambda d: d.pop("cameras"), r"ratios: codec needs a cameras section"),
        (lambda d: d["compute"].update(local_data_Mbit_per_frame=40),
         r"compute.local_data_Mbit_per_frame must not be given: it follows from the cameras section"),
        (lambda d: d["cameras"].update(count=0), r"cameras.count = 0 cameras: must be ≥ 1"),
        (lambda d: d["cameras"].pop("width_px"), r"cameras.width_px is missing"),
        (lambda d: d["channel"].pop("bandwidth_MHz"), r"channel.bandwidth_MHz is missing"),
    ],
)
def test_malformed_codec_scenarios_are_refused_naming_the_key(edit, pattern):
    data = _v2v()
    edit(data)
    with pytest.raises(ScenarioError, match=pattern):
        scenario_from_dict(data, "x.yaml", base_dir=SCENARIOS)


def test_a_paper_scenario_refuses_a_table_and_needs_its_reading():
    data = yaml.safe_load((SCENARIOS / "small.yaml").read_text())
    data["compression"]["table"] = "shipped"
    with pytest.raises(ScenarioError, match="table goes with ratios: codec"):
        scenario_from_dict(data, "x.yaml")
    del data["compression"]["table"], data["compression"]["ratios"]
    with pytest.raises(ScenarioError, match="compression.ratios is missing"):
        scenario_from_dict(data, "x.yaml")


def test_table_paths_are_relative_to_the_scenario_file_shipped_names_the_shipped_one_and_lut_overrides(tmp_path):
    (tmp_path / "sub").mkdir()
    mine = _hand_table(tmp_path / "sub" / "t.json", 0.002, 0.05)
    data = _v2v()
    data["compression"]["table"] = "sub/t.json"
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    assert (load_scenario(path).compression.r_min, load_scenario(path).compression.r_max) == mine.ratio_range
    other = _hand_table(tmp_path / "other.json", 0.003, 0.04)
    override = load_scenario(path, table=tmp_path / "other.json")  # pacp optimize/pipeline --lut
    assert (override.compression.r_min, override.compression.r_max) == other.ratio_range
    assert load_scenario(SCENARIOS / "small.yaml", table=tmp_path / "other.json").compression.r_min == 0.3  # paper: ignored
    data["compression"]["table"] = "shipped"
    path.write_text(yaml.safe_dump(data))
    assert load_scenario(path).compression.r_max == LambdaTable.load(SHIPPED_TABLE).ratio_range[1]
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    shutil.copy(tmp_path / "s.yaml", moved / "s.yaml")
    assert load_scenario(moved / "s.yaml").compression.table == str(SHIPPED_TABLE)


def test_replace_keeps_a_codec_scenarios_reading_and_table():
    scn = CODEC.replace(seed=5, channel__tx_power_mW=50)
    assert scn.compression == CODEC.compression and scn.cameras == CODEC.cameras and scn.seed == 5
    with pytest.raises(ScenarioError, match="no key compression.r_min"):
        CODEC.replace(compression__r_min=0.01)


# --- allocations in the codec reading ---------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(3))
def test_codec_allocations_decide_ratios_the_codec_produces_on_whole_frames(seed):
    pb = build_problem(CODEC, seed=seed)
    cm = CODEC.compression
    allocs = [pacp(pb), *(f(pb) for f in BASELINES.values())]
    for a in allocs:
        verify(pb, a, gate=a.scheme == "PACP")
        s = a.s
        A = pb.A[pb.tx[s]]
        assert np.all((a.r[s] >= cm.r_min - TOL) & (a.r[s] <= cm.r_max + TOL))  # inside the table's range
        np.testing.assert_allclose(a.d[s], A)  # the whole frame, every interval
        assert np.all(a.u[s] <= pb.C[s] + 1e-9) and np.all(a.u[s] >= pb.rho[s] * A - 1e-9)  # (3) and (5)
        assert np.all(a.r[s] * np.exp(pb.L[s]) >= cm.eta * cm.r_max - TOL)  # (5) relative to the top ratio
        assert not any(link["clamped"] for link in codec_rates(TABLE, a.r[s]))
    pacp_alloc = allocs[0]
    assert pacp_alloc.s.sum() >= 2
    lo, hi = lmbda_spread(TABLE, pacp_alloc.r[pacp_alloc.s])
    # different λ on different links (×1.39, ×1.65, ×1.47 for seeds 0-2 with the shipped table: the context coder's
    # fewer bits put more links near the table's top λ than the factorized coder's table did)
    assert hi / lo > 1.25
    assert np.any(pacp_alloc.u[pacp_alloc.s] >= pb.C[pacp_alloc.s] - 1e-9)  # the channel binds


def test_capacity_below_the_smallest_frame_makes_a_link_infeasible_and_unchosen():
    # -10 dBm: the far links carry less than r_min * A_i per second; a low η keeps the near ones feasible
    scn = CODEC.replace(channel__tx_power_mW=0.1, compression__eta=0.2)
    found = False
    for seed in range(3):
        pb = build_problem(scn, seed=seed)
        below = pb.C < pb.u_min
        assert not np.any(pb.feasible & below)
        found |= bool(below.any()) and bool(pb.feasible.any())
        for a in [pacp(pb), *(f(pb) for f in BASELINES.values())]:
            assert not np.any(a.s & below) and not np.any(a.s & ~pb.feasible)
    assert found


def test_paper_reading_links_below_the_minimum_frame_are_infeasible_too():
    pb = build_problem(PAPER.replace(channel__tx_power_mW=0.05), seed=1)
    below = pb.C < pb.u_min
    assert below.any() and not np.any(pb.feasible & below)
    assert not np.any(pacp(pb).s & below)


# --- the minimum rate and the gate ------------------------------------------------------------------------------

@pytest.mark.parametrize("scn", [PAPER, SMALL, CODEC], ids=["paper_default", "small", "v2v_sidelink"])
def test_every_chosen_link_carries_at_least_one_frame_per_interval_at_r_min(scn):
    for seed in range(2):
        pb = build_problem(scn, seed=seed)
        for a in [pacp(pb), *(f(pb) for f in BASELINES.values())]:
            assert np.all(a.u[a.s] >= scn.compression.r_min * pb.A[pb.tx[a.s]] - 1e-9)


def test_links_at_a_trickle_are_not_links():
    """The issue's case: three links at 1 kbit/s added to Algorithm 2's answer raised U and passed verify."""
    pb = build_problem(SMALL.replace(channel__subchannels=10), seed=5)  # K = 10: room for three more links
    a = pacp(pb)
    spare = [int(l) for l in np.flatnonzero(pb.feasible & ~a.s)][:3]
    assert spare and a.s.sum() + len(spare) <= pb.K
    s = a.s.copy()
    s[spare] = True
    u = np.where(s, a.u, 0.0)
    u[spare] = 1e-3
    padded = pb.evaluate("PACP", s, u)
    with pytest.raises(ConstraintViolation, match="rate_minimum"):
        verify(pb, padded)


def test_the_gate_holds_on_the_returned_allocation():
    """The issue's instance: link 0→2 came back with P = 0.0425 under a gate of 0.1."""
    scn = SMALL.replace(seed=4, traffic__vehicles=3, road__length_m=60, channel__subchannels=6, energy__threshold_J=5.5)
    pb = build_problem(scn)
    a = pacp(pb)
    assert a.s.any() and np.all(a.P[a.s] >= scn.solver.priority_gate)
    np.testing.assert_allclose(a.P, pb.evaluate("PACP", a.s, a.u).P)  # priorities at the allocation itself
    verify(pb, a, gate=True)


def test_enforce_gate_drops_what_falls_below_it_and_re_solves_the_rest():
    pb = build_problem(PAPER, seed=0)
    a = pacp(pb)
    chosen = np.flatnonzero(a.s)
    order = chosen[np.argsort(a.P[chosen])]
    gate = 0.5 * (a.P[order[0]] + a.P[order[1]])  # between the weakest link and the next
    strict = build_problem(PAPER.replace(solver__priority_gate=float(gate)), seed=0)
    with pytest.raises(ConstraintViolation, match="priority_gate"):
        verify(strict, strict.evaluate("PACP", a.s, a.u), gate=True)
    kept = enforce_gate(strict, strict.evaluate("PACP", a.s, a.u), a.P, solve_knapsack)
    assert not kept.s[order[0]] and kept.s[order[1:]].all()
    assert np.all(kept.P[kept.s] >= gate)
    verify(strict, kept, gate=True)


# --- blur, baselines ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("r_max", [0.95, 0.042])
def test_the_blur_means_the_same_in_both_readings(r_max):
    assert blur_std_m(r_max, 0.5, r_max) == 0.0
    assert blur_std_m(r_max / 2, 0.5, r_max) == pytest.approx(0.5)
    assert blur_std_m(r_max / 3, 0.5, r_max) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", range(2))
def test_baselines_ratio_rules_in_the_codec_reading(seed):
    pb = build_problem(CODEC, seed=seed)
    dm, ft = BASELINES["DMDDA"](pb), BASELINES["FTS"](pb)
    A = pb.A[pb.tx]
    # DMDDA fills its sub-channels: a link gets all it can carry, unless its receiver's budget ran out.
    full = np.minimum(pb.C, CODEC.compression.r_max * A)
    assert dm.s.any() and np.all(dm.u[dm.s] <= full[dm.s] + 1e-9)
    assert np.any(np.isclose(dm.u[dm.s], full[dm.s]))
    # FTS: one ratio for every link, except a link whose floor ρ is above it.
    r, floor = ft.r[ft.s], pb.rho[ft.s]
    equal = r[r > floor + 1e-12]
    assert equal.size and np.allclose(equal, equal[0])
    assert np.all(r >= np.minimum(floor, equal[0]) - 1e-12)


def test_baselines_in_the_paper_reading_compress_to_the_floor_and_survive_a_tight_energy_budget():
    pb = build_problem(PAPER.replace(energy__threshold_J=6), seed=0)  # 2 J for links: r = 0.95 at full rate fits none
    for name in ("DMDDA", "FTS"):
        a = BASELINES[name](pb)
        assert a.s.any(), name
        np.testing.assert_allclose(a.r[a.s], pb.rho[a.s])
        verify(pb, a)


# PACP's allocations of paper_default before issue 31 (links, compressed rates in Mbit/s): the paper reading keeps them.
PAPER_BEFORE = {
    0: ([(1, 3), (1, 4), (6, 0), (6, 9)], [284.8879, 301.8266, 374.4012, 298.5134]),
    1: ([(1, 6), (1, 7), (4, 5), (9, 0)], [295.9601, 292.0429, 300.261, 353.1293]),
    2: ([(4, 0), (4, 1), (4, 5), (5, 4)], [268.3726, 254.7333, 283.3568, 283.3568]),
}


@pytest.mark.parametrize("seed", sorted(PAPER_BEFORE))
def test_the_paper_reading_keeps_paper_defaults_allocations(seed):
    pb = build_problem(PAPER, seed=seed)
    a = pacp(pb)
    links, rates = PAPER_BEFORE[seed]
    assert [(int(pb.tx[l]), int(pb.rx[l])) for l in np.flatnonzero(a.s)] == links
    np.testing.assert_allclose(a.u[a.s], rates, atol=1e-3)
