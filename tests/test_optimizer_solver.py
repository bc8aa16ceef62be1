"""P1-2 (LP vs closed form), P2 (lazy greedy vs naive greedy vs exhaustive), Algorithm 2, baselines, verifier."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pacp_optimizer.algorithm import initial_links, p2_rates, pacp
from pacp_optimizer.baselines import BASELINES
from pacp_optimizer.optimality import best_joint, best_p2, small_instance
from pacp_optimizer.p1 import solve_knapsack, solve_lp
from pacp_optimizer.p2 import greedy
from pacp_optimizer.problem import build_problem
from pacp_optimizer.scenario import load_scenario
from pacp_optimizer.verify import ConstraintViolation, verify

SCENARIOS = Path(__file__).resolve().parents[1] / "configs" / "scenarios"
PAPER = load_scenario(SCENARIOS / "paper_default.yaml")
SMALL = load_scenario(SCENARIOS / "small.yaml")

# Variations that make each constraint bind somewhere: slow CPUs (7), small energy budgets (9),
# little bandwidth (3: capacity), many links (2).
VARIANTS = [
    PAPER,
    SMALL,
    PAPER.replace(compute__cpu_GHz=[0.7, 1.2]),
    PAPER.replace(energy__threshold_J=6.5),
    PAPER.replace(channel__bandwidth_MHz=60, channel__tx_power_mW=2),
    PAPER.replace(channel__subchannels=12, traffic__vehicles=14),
]


def _check_from_scratch(pb, a, tol=1e-6):
    """An independent re-check of every constraint of P from the allocation's arrays."""
    cm, s = pb.scn.compression, a.s
    assert s.sum() <= pb.K  # (2)
    assert np.all(pb.ratio_ok[s])
    assert np.all(a.u[s] <= pb.C[s] + tol) and np.all(a.d[s] <= pb.A[pb.tx[s]] + tol)  # (3)
    np.testing.assert_allclose(a.u[s], a.r[s] * a.d[s], atol=tol)
    assert np.all((a.r[s] >= cm.r_min - tol) & (a.r[s] <= cm.r_max + tol))  # (4)
    assert np.all(a.r[s] * np.exp(pb.L[s]) >= cm.eta - tol)  # (5)
    for j in range(pb.n):
        into = s & (pb.rx == j)
        load = a.u[into].sum()
        assert pb.A[j] + load <= pb.F_over_beta[j] + tol  # (7)
        energy = pb.tau_t[j] * pb.P_t[pb.tx[into]].sum() + (pb.A[j] + load) * pb.eps[j] * pb.tau_c[j]
        assert energy <= pb.E_T[j] + tol  # (9)
    assert np.all(a.u[~s] == 0) and np.all(a.d[~s] == 0) and np.all(np.isnan(a.r[~s]))


@pytest.mark.parametrize("variant", range(len(VARIANTS)))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_allocation_satisfies_every_constraint(variant, seed):
    pb = build_problem(VARIANTS[variant], seed=seed)
    for a in [pacp(pb), *(f(pb) for f in BASELINES.values())]:
        verify(pb, a)
        _check_from_scratch(pb, a)
        assert a.utility >= 0 and math.isfinite(a.utility)


def test_the_variants_make_the_constraints_bind():
    """Guards the test above: somewhere (7), (9) and the capacity part of (3) are tight."""
    tight = set()
    for variant in VARIANTS:
        for seed in range(3):
            pb = build_problem(variant, seed=seed)
            a = pacp(pb)
            sl = verify(pb, a)
            if np.min(sl["compute_7"]) < 1e-6:
                tight.add("compute")
            if np.min(sl["energy_9"]) < 1e-6:
                tight.add("energy")
            if sl["rate_capacity_3"] < 1e-6:
                tight.add("capacity")
            if sl["subchannels_2"] == 0:
                tight.add("subchannels")
    assert tight == {"compute", "energy", "capacity", "subchannels"}


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_lp_and_closed_form_knapsack_agree(seed):
    rng = np.random.default_rng(seed)
    scn = [PAPER, SMALL, VARIANTS[2], VARIANTS[3]][seed % 4]
    pb = build_problem(scn, seed=seed)
    s = rng.random(pb.m) < 0.6
    P = rng.uniform(0.05, 1.0, pb.m)  # distinct densities: the LP optimum is unique
    u_fast = solve_knapsack(pb, s, P)
    u_lp = solve_lp(pb, s, P)
    w = P / pb.rho
    scale = max(1.0, float(np.abs(w @ u_fast)))
    assert abs(w @ u_fast - w @ u_lp) <= 1e-6 * scale
    np.testing.assert_allclose(u_fast, u_lp, atol=1e-5 * max(1.0, pb.ub.max()))
    assert np.all(u_fast[~s] == 0)


def test_knapsack_fills_in_density_order_within_the_budget():
    pb = build_problem(SMALL, seed=0)
    s = np.ones(pb.m, bool)
    P = np.linspace(0.2, 0.9, pb.m)
    u = solve_knapsack(pb, s, P)
    for j in range(pb.n):
        into = np.flatnonzero(s & (pb.rx == j) & (pb.ub > 0))
        if into.size == 0:
            continue
        order = into[np.argsort(-(P[into] / pb.rho[into]))]
        filled = u[order] >= pb.ub[order] - 1e-9
        # A full link never follows a link that got less than its bound.
        assert not np.any(filled[1:] & ~filled[:-1])


def _naive_greedy(pb, P, u, d, allowed):
    """Algorithm 1 without lazy evaluation: every step recomputes every gain."""
    w1, w2 = pb.scn.utility.omega1_per_Mbit_per_s, pb.scn.utility.omega2_per_m2
    chosen: list[int] = []
    chi = pb.chi(u)
    while len(chosen) < pb.K:
        best, best_gain = None, 0.0
        for link in np.flatnonzero(allowed & (d > 0)):
            if link in chosen:
                continue
            j = pb.rx[link]
            same = [l for l in chosen if pb.rx[l] == j]
            if sum(u[l] for l in same) + u[link] > pb.phi[j] + 1e-9 or sum(chi[l] for l in same) + chi[link] > pb.energy_for_links[j] + 1e-9:
                continue
            senders = [int(pb.tx[l]) for l in same]
            gain = w1 * P[link] * d[link] + w2 * (pb.coverage.union_area(j, senders + [int(pb.tx[link])]) - pb.coverage.union_area(j, senders))
            if gain > best_gain + 1e-12:
                best, best_gain = link, gain
        if best is None:
            break
        chosen.append(int(best))
    s = np.zeros(pb.m, bool)
    s[chosen] = True
    return s


def _p2_inputs(pb):
    """The P2 instance of Algorithm 2's first iteration."""
    P = pb.initial_priorities()
    s0 = initial_links(pb)
    u, d = p2_rates(pb, s0, solve_knapsack(pb, s0, P))
    return P, u, d, pb.ratio_ok & (P >= pb.scn.solver.priority_gate)


@pytest.mark.parametrize("seed", range(4))
def test_lazy_greedy_equals_naive_greedy(seed):
    pb = build_problem(VARIANTS[seed % len(VARIANTS)], seed=seed)
    P, u, d, allowed = _p2_inputs(pb)
    np.testing.assert_array_equal(greedy(pb, P, u, d, allowed), _naive_greedy(pb, P, u, d, allowed))


@pytest.mark.parametrize("k", range(12))
def test_greedy_is_within_1_minus_1_over_e_of_the_optimum(k):
    pb = small_instance(SMALL, k)
    P, u, d, allowed = _p2_inputs(pb)
    s = greedy(pb, P, u, d, allowed)
    w1, w2 = pb.scn.utility.omega1_per_Mbit_per_s, pb.scn.utility.omega2_per_m2
    value = w1 * float(np.sum(P[s] * d[s])) + w2 * sum(pb.coverage.union_area(j, pb.tx[s & (pb.rx == j)]) for j in range(pb.n))
    opt, _ = best_p2(pb, P, u, d, allowed)
    assert value <= opt + 1e-9
    assert value >= (1 - 1 / math.e) * opt - 1e-9


@pytest.mark.parametrize("k", range(4))
def test_algorithm2_against_the_joint_optimum(k):
    pb = small_instance(SMALL, k)
    a = pacp(pb)
    opt, links = best_joint(pb, a.P, pb.ratio_ok & (a.P >= pb.scn.solver.priority_gate))
    assert a.utility <= opt + 1e-6
    assert a.utility >= (1 - 1 / math.e) * opt - 1e-9


def test_algorithm2_bookkeeping():
    pb = build_problem(PAPER, seed=4)
    a = pacp(pb)
    assert 1 <= a.iterations <= PAPER.solver.max_iterations
    assert len(a.history) == a.iterations and a.utility == pytest.approx(max(a.history))
    assert a.reinitialisations <= PAPER.solver.max_reinitialisations
    assert np.all((a.P >= 0) & (a.P <= 1))
    # The selected links use the most compression constraints (4)-(5) allow: r = ρ.
    np.testing.assert_allclose(a.r[a.s], pb.rho[a.s], rtol=1e-9)
    np.testing.assert_array_equal(pacp(pb, "lp").s, a.s)


def test_initial_links_are_each_receivers_top_k_by_capacity():
    pb = build_problem(PAPER, seed=0)
    s0 = initial_links(pb)
    for j in range(pb.n):
        cand = np.flatnonzero(pb.ratio_ok & (pb.rx == j))
        top = cand[np.argsort(-pb.C[cand])][: pb.K]
        assert set(np.flatnonzero(s0 & (pb.rx == j))) == set(top)


def test_verifier_rejects_broken_allocations():
    pb = build_problem(PAPER, seed=0)
    a = pacp(pb)
    link = int(np.flatnonzero(a.s)[0])
    a.u[link] = pb.C[link] + 1.0
    with pytest.raises(ConstraintViolation, match="rate_capacity_3"):
        verify(pb, a)
    b = pacp(pb)
    b.s[:] = pb.ratio_ok
    b.u[:] = np.where(b.s, 1.0, 0.0)
    b.d[:] = np.where(b.s, 1.0 / pb.rho, 0.0)
    b.r[:] = np.where(b.s, pb.rho, np.nan)
    with pytest.raises(ConstraintViolation, match="subchannels_2"):
        verify(pb, b)


def test_no_fusion_is_zero_and_pacp_beats_it():
    pb = build_problem(PAPER, seed=2)
    nf = BASELINES["No Fusion"](pb)
    assert nf.utility == 0 and nf.throughput == 0 and not nf.s.any()
    assert pacp(pb).utility > 0
