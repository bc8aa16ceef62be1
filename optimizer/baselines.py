"""The paper's baselines (Sec. VI-A) on the same channel, budgets and utility as PACP.

The paper describes each in one sentence and cites its source; neither source
defines a scheme for this exact problem, so each is read as follows (and every
allocation is scored by Eq. (13) with priorities evaluated at its own ratios and
rates, and checked by the same verifier):

* **DMDDA** (Lyu et al., "Distributed graph-based optimization of multicast data
  dissemination for internet of vehicles", IEEE T-ITS 2022; the paper: "seeks to
  optimize throughput in a decentralized fashion" and, in Fig. 1, the
  *subchannel-fairness* scheme): throughput-maximising link selection that knows
  neither priorities nor coverage, each link one equal sub-channel W/K, which
  it fills: every link is given the most rate it can carry, u = u_hi (its
  capacity, bounded as the scenario's reading bounds every link), or what its
  receiver's budgets (7), (9) leave if that is less, and never below the
  minimum rate. Links are taken in decreasing raw rate d (ties by capacity)
  while (2), (7) and (9) hold: for a modular throughput objective this greedy
  is the optimum under the cardinality constraint. Its **ratio rule**: in the
  paper's reading r = ρ_ij, the most compression (4)-(5) allow, which carries
  the most raw data per air bit (the throughput optimum of a link); in the codec
  reading the whole frame at the highest ratio the sub-channel carries,
  r = min(C_ij, r_max A_i, budget left)/A_i, never below the link's floor ρ_ij.
* **FTS** (Magsino and Ho, "An enhanced information sharing roadside unit
  allocation scheme for vehicular networks", IEEE T-ITS 2022; the paper:
  "allocation of subchannels in a manner that resonates with Jain index", and
  in Fig. 1 the *throughput-fairness* scheme that "equalizes transmission rates
  by allocating more resources to weaker channels"): sub-channels are dealt
  round-robin over receivers in index order, each taking the feasible sender
  with the fewest links so far (ties by capacity) whose minimum rate its
  budgets still allow, so link counts per vehicle are as equal as K allows
  (maximal Jain index); then every chosen link is given the same rate, the
  largest that every one of them can carry within its bound and its receiver's
  budgets. Its **ratio rule**: in the paper's reading the equal quantity is the
  raw rate d (the paper's "transmission rate"), at r = ρ_ij; in the codec
  reading every link sends its whole frame (d = A_i for all, already equal), and
  the equal quantity is the ratio r, the same image quality on every link. A
  link whose minimum rate (or floor ρ_ij) is above the equal rate gets its
  minimum.
* **No Fusion**: no link; by Eq. (13) its utility and throughput are 0 (the
  paper uses it for AP@IoU, where the ego's own perception still counts).

Both baselines choose only feasible links and keep every link at or above the
minimum rate, exactly as PACP must (:mod:`pacp_optimizer.problem`), so when
energy binds they establish the links the budgets allow at that rate instead of
none.
"""

from __future__ import annotations

import time

import numpy as np

from .problem import Allocation, Problem
from .verify import verify

_TOL = 1e-9


class _Budgets:
    """Running check of (2), (7), (9) while links are added one by one."""

    def __init__(self, problem: Problem):
        self.p = problem
        self.load = np.zeros(problem.n)
        self.energy = np.zeros(problem.n)
        self.count = 0

    def room(self, link: int) -> float:
        """The most compressed rate ``link`` can still be given by its receiver's budgets (7), (9) (−inf when (2) is full)."""
        p, j = self.p, int(self.p.rx[link])
        if self.count >= p.K:
            return -np.inf
        e_left = p.energy_for_links[j] - self.energy[j] - p.tau_t[j] * p.P_t[p.tx[link]]
        return min(p.phi[j] - self.load[j], e_left / (p.eps[j] * p.tau_c[j]))

    def fits(self, link: int, u: float) -> bool:
        return u <= self.room(link) + _TOL

    def add(self, link: int, u: float) -> None:
        p, j = self.p, int(self.p.rx[link])
        self.load[j] += u
        self.energy[j] += u * p.eps[j] * p.tau_c[j] + p.tau_t[j] * p.P_t[p.tx[link]]
        self.count += 1


def dmdda(problem: Problem) -> Allocation:
    """DMDDA as read above: throughput greedy, each link filling its sub-channel as far as its budgets allow."""
    t0 = time.perf_counter()
    d_full = problem.split(problem.ub)[1]
    idx = np.flatnonzero(problem.feasible & (d_full > 0))
    order = idx[np.lexsort((-problem.C[idx], -d_full[idx]))]
    budget, u = _Budgets(problem), np.zeros(problem.m)
    for link in order:
        rate = min(problem.ub[link], budget.room(link))
        if rate >= problem.lb[link] - _TOL and rate > 0:
            rate = max(rate, problem.lb[link])
            budget.add(link, rate)
            u[link] = rate
    rule = "r = ρ (most compression)" if not problem.codec else "whole frame at the highest ratio the sub-channel carries"
    alloc = problem.evaluate("DMDDA", u > 0, u, solver=f"throughput greedy, sub-channels filled; {rule}")
    verify(problem, alloc)
    alloc.time_s = time.perf_counter() - t0
    return alloc


def _equal_rate(problem: Problem, s: np.ndarray) -> np.ndarray:
    """FTS's rates for link set ``s``: u_k = max(a_k q, lb_k) with the largest common q that every link's bound and
    every receiver's budget allow (a_k = ρ_k: q is the raw rate d, paper reading; a_k = A_i: q is the ratio r, codec)."""
    sel = np.flatnonzero(s)
    u = np.zeros(problem.m)
    if sel.size == 0:
        return u
    a = problem.A[problem.tx[sel]] if problem.codec else problem.rho[sel]
    lb, ub, rx = problem.lb[sel], problem.ub[sel], problem.rx[sel]
    e_tx = problem.tau_t * np.bincount(rx, weights=problem.P_t[problem.tx[sel]], minlength=problem.n)
    room = np.minimum((problem.E_T - e_tx) / (problem.eps * problem.tau_c) - problem.A, problem.phi)

    def rates(q: float) -> np.ndarray:
        return np.maximum(a * q, lb)

    def ok(q: float) -> bool:
        return bool(np.all(np.bincount(rx, weights=rates(q), minlength=problem.n) <= room + _TOL))

    lo, hi = 0.0, float(np.min(ub / a))
    if ok(hi):
        lo = hi
    else:
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    u[sel] = np.minimum(rates(lo), ub)
    return u


def fts(problem: Problem) -> Allocation:
    """FTS as read above: round-robin sub-channels over receivers at their minimum rates, then equal rates."""
    t0 = time.perf_counter()
    budget, s = _Budgets(problem), np.zeros(problem.m, bool)
    sent = np.zeros(problem.n, int)
    ok = problem.feasible & (problem.ub > 0)
    progress = True
    while progress and budget.count < problem.K:
        progress = False
        for j in range(problem.n):
            cand = np.flatnonzero(ok & ~s & (problem.rx == j))
            cand = [c for c in cand[np.lexsort((-problem.C[cand], sent[problem.tx[cand]]))] if budget.fits(c, problem.lb[c])]
            if not cand or budget.count >= problem.K:
                continue
            link = cand[0]
            budget.add(link, problem.lb[link])
            s[link] = True
            sent[problem.tx[link]] += 1
            progress = True
    u = _equal_rate(problem, s)
    rule = "equal raw rate d at r = ρ" if not problem.codec else "whole frames at an equal ratio r"
    alloc = problem.evaluate("FTS", s, u, solver=f"round-robin Jain-fair links; {rule}")
    verify(problem, alloc)
    alloc.time_s = time.perf_counter() - t0
    return alloc


def no_fusion(problem: Problem) -> Allocation:
    """No Fusion: the empty link set."""
    alloc = problem.evaluate("No Fusion", np.zeros(problem.m, bool), np.zeros(problem.m), solver="none")
    verify(problem, alloc)
    return alloc


BASELINES = {"DMDDA": dmdda, "FTS": fts, "No Fusion": no_fusion}
