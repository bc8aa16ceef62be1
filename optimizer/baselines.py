"""The paper's baselines (Sec. VI-A) on the same channel, budgets and utility as PACP.

The paper describes each in one sentence and cites its source; neither source
defines a scheme for this exact problem, so each is read as follows (and every
allocation is scored by Eq. (13) with priorities evaluated at its own ratios and
rates, and checked by the same verifier):

* **DMDDA** (Lyu et al., "Distributed graph-based optimization of multicast data
  dissemination for internet of vehicles", IEEE T-ITS 2022; the paper: "seeks to
  optimize throughput in a decentralized fashion" and, in Fig. 1, the
  *subchannel-fairness* scheme): throughput-maximising link selection that knows
  neither priorities nor coverage, each link one equal sub-channel W/K, and a
  fixed compression ratio r = r_max (the least compression (4) allows, which
  satisfies (5) on every link that has any admissible ratio). Links are taken in
  decreasing raw rate d_ij = min(A_i, C_ij/r), ties by capacity, while (2), (7)
  and (9) hold: for a modular throughput objective this greedy is the optimum
  under the cardinality constraint.
* **FTS** (Magsino and Ho, "An enhanced information sharing roadside unit
  allocation scheme for vehicular networks", IEEE T-ITS 2022; the paper:
  "allocation of subchannels in a manner that resonates with Jain index", and
  in Fig. 1 the *throughput-fairness* scheme that "equalizes transmission rates
  by allocating more resources to weaker channels"): sub-channels are dealt
  round-robin over receivers in index order, each taking the admissible sender
  with the fewest links so far (ties by capacity), so link counts per vehicle
  are as equal as K allows (maximal Jain index); then every chosen link is
  given the same raw rate, that of the weakest, d = min over chosen links of
  min(A_i, C_ij/r), at the fixed r = r_max (Jain index of the rates = 1).
* **No Fusion**: no link; by Eq. (13) its utility and throughput are 0 (the
  paper uses it for AP@IoU, where the ego's own perception still counts).
"""

from __future__ import annotations

import time

import numpy as np

from .problem import Allocation, Problem
from .verify import verify

_TOL = 1e-9


def _fixed_ratio_rates(problem: Problem) -> tuple[float, np.ndarray, np.ndarray]:
    """(r, u, d) of every link at the fixed ratio r = r_max: d = min(A_i, C/r), u = r d."""
    r = problem.scn.compression.r_max
    d = np.where(problem.ratio_ok, np.minimum(problem.A[problem.tx], problem.C / r), 0.0)
    return r, r * d, d


class _Budgets:
    """Running check of (2), (7), (9) while links are added one by one."""

    def __init__(self, problem: Problem):
        self.p = problem
        self.load = np.zeros(problem.n)
        self.energy = np.zeros(problem.n)
        self.count = 0

    def fits(self, link: int, u: float) -> bool:
        p, j = self.p, int(self.p.rx[link])
        e = u * p.eps[j] * p.tau_c[j] + p.tau_t[j] * p.P_t[p.tx[link]]
        return (
            self.count < p.K
            and self.load[j] + u <= p.phi[j] + _TOL
            and self.energy[j] + e <= p.energy_for_links[j] + _TOL
        )

    def add(self, link: int, u: float) -> None:
        p, j = self.p, int(self.p.rx[link])
        self.load[j] += u
        self.energy[j] += u * p.eps[j] * p.tau_c[j] + p.tau_t[j] * p.P_t[p.tx[link]]
        self.count += 1


def dmdda(problem: Problem) -> Allocation:
    """DMDDA as read above: greedy on raw rate, fixed ratio r_max, no priorities, no coverage."""
    t0 = time.perf_counter()
    r, u, d = _fixed_ratio_rates(problem)
    idx = np.flatnonzero(problem.ratio_ok & (d > 0))
    order = idx[np.lexsort((-problem.C[idx], -d[idx]))]
    budget, s = _Budgets(problem), np.zeros(problem.m, bool)
    for link in order:
        if budget.fits(link, u[link]):
            budget.add(link, u[link])
            s[link] = True
    alloc = problem.evaluate("DMDDA", s, np.where(s, u, 0.0), r=r, solver="throughput greedy, fixed r = r_max")
    verify(problem, alloc)
    alloc.time_s = time.perf_counter() - t0
    return alloc


def fts(problem: Problem) -> Allocation:
    """FTS as read above: round-robin sub-channels over receivers, then equal rates at r_max."""
    t0 = time.perf_counter()
    r, u, d = _fixed_ratio_rates(problem)
    budget, s = _Budgets(problem), np.zeros(problem.m, bool)
    sent = np.zeros(problem.n, int)
    ok = problem.ratio_ok & (d > 0)
    progress = True
    while progress and budget.count < problem.K:
        progress = False
        for j in range(problem.n):
            cand = np.flatnonzero(ok & ~s & (problem.rx == j))
            cand = [c for c in cand[np.lexsort((-problem.C[cand], sent[problem.tx[cand]]))] if budget.fits(c, u[c])]
            if not cand or budget.count >= problem.K:
                continue
            link = cand[0]
            budget.add(link, u[link])
            s[link] = True
            sent[problem.tx[link]] += 1
            progress = True
    d_equal = d[s].min() if s.any() else 0.0
    alloc = problem.evaluate("FTS", s, np.where(s, r * d_equal, 0.0), r=r, solver="round-robin Jain-fair links, equal rates, r = r_max")
    verify(problem, alloc)
    alloc.time_s = time.perf_counter() - t0
    return alloc


def no_fusion(problem: Problem) -> Allocation:
    """No Fusion: the empty link set."""
    alloc = problem.evaluate("No Fusion", np.zeros(problem.m, bool), np.zeros(problem.m), solver="none")
    verify(problem, alloc)
    return alloc


BASELINES = {"DMDDA": dmdda, "FTS": fts, "No Fusion": no_fusion}
