"""Exhaustive search over link sets, the yardstick for the greedy on small instances (N ≤ 6, K ≤ 4).

Two optima, both over every link set of at most K admissible links:

* :func:`best_p2`: problem P2 itself, rates (u, d) fixed as the greedy saw them,
  constraints (19a), (19b), (2): the setting of Proposition 3;
* :func:`best_joint`: P with P1 solved exactly for every link set (per receiver
  fractional knapsack with the links' least rates, budgets from the set's size),
  priorities fixed at the given P, links the knapsack gives no rate dropped: the
  optimum Algorithm 2's alternation aims at.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from .problem import Problem, build_problem
from .scenario import Scenario

_TOL = 1e-9


def small_instance(base: Scenario, k: int) -> Problem:
    """The k-th small random instance: N = 3..6, K = 2..4, a 60-100 m road, E^T = base + 0..10 J.

    With the ``small`` scenario as base, budgets (7) and (9) bind on the tighter
    instances and leave room for several links per receiver on the looser ones.
    """
    scn = base.replace(
        traffic__vehicles=3 + k % 4,
        channel__subchannels=2 + (k // 4) % 3,
        road__length_m=60 + 10 * (k % 5),
        energy__threshold_J=base.energy.threshold_J + 2 * (k % 6),
    )
    return build_problem(scn, seed=base.seed + 100 + k)


class _UnionCache:
    def __init__(self, problem: Problem):
        self._problem, self._memo = problem, {}

    def __call__(self, rx: int, senders: tuple) -> float:
        key = (rx, tuple(sorted(senders)))
        hit = self._memo.get(key)
        if hit is None:
            hit = self._memo[key] = self._problem.coverage.union_area(rx, key[1])
        return hit


def _search(problem: Problem, candidates: np.ndarray, score) -> tuple[float, tuple]:
    best, best_set = 0.0, ()
    cand = [int(c) for c in candidates]
    for k in range(1, min(problem.K, len(cand)) + 1):
        for links in combinations(cand, k):
            v = score(links)
            if v is not None and v > best + 1e-12:
                best, best_set = v, links
    return best, best_set


def _by_receiver(links, rx: np.ndarray) -> dict[int, list]:
    """Groups link indices by their receiving vehicle."""
    per_rx: dict[int, list] = {}
    for link in links:
        per_rx.setdefault(int(rx[link]), []).append(link)
    return per_rx


def best_p2(problem: Problem, P: np.ndarray, u: np.ndarray, d: np.ndarray, allowed: np.ndarray) -> tuple[float, tuple]:
    """(optimal value, link indices) of P2 for fixed rates, by enumeration."""
    ut = problem.scn.utility
    chi = problem.chi(u)
    union = _UnionCache(problem)
    tx, rx = problem.tx, problem.rx

    def score(links):
        value = 0.0
        for j, ls in _by_receiver(links, rx).items():
            if sum(u[l] for l in ls) > problem.phi[j] + _TOL or sum(chi[l] for l in ls) > problem.energy_for_links[j] + _TOL:
                return None
            value += ut.omega1_per_Mbit_per_s * sum(P[l] * d[l] for l in ls)
            value += ut.omega2_per_m2 * union(j, tuple(int(tx[l]) for l in ls))
        return value

    return _search(problem, np.flatnonzero(allowed & (d > 0)), score)


def best_joint(problem: Problem, P: np.ndarray, allowed: np.ndarray) -> tuple[float, tuple]:
    """(optimal utility, link indices) over link sets with P1 solved exactly for each, priorities fixed at P.

    P1 per receiver as :func:`pacp_optimizer.p1.solve_knapsack` solves it: links admitted in decreasing
    density P/ρ while their least rates fit the budget, each given its least rate, the rest of the budget
    filled in density order; r and d from :meth:`Problem.split`."""
    ut = problem.scn.utility
    union = _UnionCache(problem)
    tx, rx, A = problem.tx, problem.rx, problem.A
    dens = np.where(problem.feasible, P / problem.rho, 0.0)

    def score(links):
        value = 0.0
        for j, ls in _by_receiver(links, rx).items():
            e_tx = problem.tau_t[j] * sum(problem.P_t[tx[l]] for l in ls)
            room = min((problem.E_T[j] - e_tx) / (problem.eps[j] * problem.tau_c[j]) - A[j], problem.phi[j])
            if room < -_TOL:
                return None
            room = max(room, 0.0)
            admitted = []
            for l in sorted(ls, key=lambda l: -dens[l]):
                if dens[l] > 0 and problem.lb[l] <= room + _TOL:
                    admitted.append(l)
                    room -= problem.lb[l]
            used = []
            for l in admitted:
                ul = problem.lb[l] + min(problem.ub[l] - problem.lb[l], max(room, 0.0))
                room -= ul - problem.lb[l]
                if ul > _TOL:
                    used.append(l)
                    d = A[tx[l]] if problem.codec else min(A[tx[l]], ul / problem.rho[l])
                    value += ut.omega1_per_Mbit_per_s * P[l] * d
            value += ut.omega2_per_m2 * union(j, tuple(int(tx[l]) for l in used))
        return value

    return _search(problem, np.flatnonzero(allowed & problem.feasible & (problem.ub > 0)), score)
