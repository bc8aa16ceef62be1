"""Stage 2: link selection P2 (Eq. (19)) by the greedy of Algorithm 1, with lazy evaluation.

    max_S  Σ_j ( ω1 Σ_i P_ij s_ij d_ij + ω2 I(S_j) )
    s.t.   Σ_i χ_ij s_ij ≤ E^T_j - τ^c_j ε_j A_j,   χ_ij = u_ij ε_j τ^c_j + τ^t_j P_t   (19a)
           Σ_i s_ij u_ij ≤ φ_j                                                     (19b)
           Σ_ij s_ij ≤ K                                                           (2)

for fixed rates (u, d). The objective is a modular term plus a coverage
(union-area) term, so it is normalised, monotone and submodular
(Proposition 2), and the greedy keeps a (1 - 1/e) guarantee under the
cardinality constraint (2) (Proposition 3; with the budget constraints (19a-b)
as well, the guarantee is not proven, which the benchmark measures).

Lazy evaluation (Minoux): a link's marginal gain can only fall as its
receiver's union grows, so a stale gain is an upper bound. The candidates sit
in a max-heap; the top is re-evaluated if its receiver's union changed since its
gain was computed, and taken if still on top. Only links into the receiver that
just got a link can be stale, so each step costs a few re-evaluations instead of
a pass over every link. A link that no longer fits its receiver's budgets is
dropped for good (budgets only shrink).
"""

from __future__ import annotations

import heapq

import numpy as np

from .problem import Problem

_TOL = 1e-9


def greedy(problem: Problem, P: np.ndarray, u: np.ndarray, d: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Algorithm 1 with lazy gains: the link set (bool per candidate link) for rates (u, d)."""
    ut = problem.scn.utility
    w1, w2 = ut.omega1_per_Mbit_per_s, ut.omega2_per_m2
    value = w1 * P * d
    chi = problem.chi(u)
    phi, e_room = problem.phi, problem.energy_for_links
    tx, rx = problem.tx, problem.rx
    cand = np.flatnonzero(allowed & (d > 0))
    gains = value[cand] + w2 * problem.coverage.region_area_m2[tx[cand]]
    heap = [(-g, int(l), 0) for g, l in zip(gains, cand)]
    heapq.heapify(heap)
    version = np.zeros(problem.n, np.int64)
    used_u = np.zeros(problem.n)
    used_e = np.zeros(problem.n)
    unions: dict[int, np.ndarray] = {}
    s = np.zeros(problem.m, bool)
    count = 0
    while heap and count < problem.K:
        neg, link, ver = heapq.heappop(heap)
        j = int(rx[link])
        if ver != version[j]:
            g = value[link] + w2 * problem.coverage.gain(unions[j], j, int(tx[link]))
            heapq.heappush(heap, (-g, link, int(version[j])))
            continue
        if used_u[j] + u[link] > phi[j] + _TOL or used_e[j] + chi[link] > e_room[j] + _TOL:
            continue
        if -neg <= 0:
            break
        s[link] = True
        count += 1
        used_u[j] += u[link]
        used_e[j] += chi[link]
        if j not in unions:
            unions[j] = problem.coverage.empty(j)
        problem.coverage.add(unions[j], j, int(tx[link]))
        version[j] += 1
    return s
