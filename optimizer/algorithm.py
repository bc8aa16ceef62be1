"""Algorithm 2 (Priority Aware Collaborative Perception): alternate P_{1-2} and P2, updating priorities.

1. P^(0): priorities from initial frames sent over an equal share of the
   bandwidth (line 1, :meth:`Problem.initial_priorities`).
2. S^(0): every receiver links its K highest-capacity candidate senders
   (lines 2-5). This start is not feasible for (2) in general; it only seeds the
   first P_{1-2}.
3. Each iteration (lines 6-14): solve P_{1-2} for the current link set; give P2
   these rates for the links that kept some, and each other link the rate it
   would carry alone (capacity, local data and its receiver's budgets); select
   links with the lazy greedy (Algorithm 1), only among links whose priority
   passes the gate; re-solve
   P_{1-2} for the selected set (this is the iteration's allocation; links it
   gives no rate are dropped); update the priorities at this allocation
   (:meth:`Problem.priorities`: each link at its ratio and rate). The gate is
   then checked again on those updated priorities (:func:`enforce_gate`): a link
   whose priority at the allocation fell below it is dropped and P_{1-2}
   re-solved for the rest, until every chosen link passes, so the returned
   allocation holds the gate on its own priorities, not only on the stale ones
   it was selected with.
4. If the priorities moved by more than ε_P (max over links), the link set was
   chosen with stale priorities: restart from S^(0) with the new priorities
   (lines 10-12, at most ``max_reinitialisations`` times). Otherwise stop when
   the link set repeats and the priorities moved by at most
   ``convergence_tol``, or after ``max_iterations``.

The best allocation seen (by Eq. (13), with priorities evaluated at that
allocation) is verified against every constraint, the gate included, and
returned. Only feasible links (:attr:`Problem.feasible`: some rate between the
minimum and the link's bound) are ever candidates.
"""

from __future__ import annotations

import time

import numpy as np

from .p1 import SOLVERS
from .p2 import greedy
from .problem import RATE_EPS, Allocation, Problem
from .verify import verify

SOLVER_NAMES = {
    "knapsack": "P1-2: closed-form fractional knapsack; P2: lazy greedy (Algorithm 1)",
    "lp": "P1-2: cvxpy LP (HiGHS); P2: lazy greedy (Algorithm 1)",
}


def initial_links(problem: Problem) -> np.ndarray:
    """S^(0): for each receiver, its K feasible candidate links of largest capacity (Algorithm 2, lines 3-5)."""
    idx = np.flatnonzero(problem.feasible)
    order = idx[np.lexsort((-problem.C[idx], problem.rx[idx]))]
    rx = problem.rx[order]
    first = np.r_[0, np.flatnonzero(np.diff(rx)) + 1] if order.size else np.zeros(0, int)
    rank = np.arange(order.size) - np.repeat(first, np.diff(np.r_[first, order.size]))
    s = np.zeros(problem.m, bool)
    s[order[rank < problem.K]] = True
    return s


def p2_rates(problem: Problem, s_prev: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fixed rates (u, d) P2 selects with.

    P_{1-2}'s rates ``u_prev`` for the links of ``s_prev`` that kept some, the
    rate it would carry alone (:meth:`Problem.standalone`) for every other link;
    d from :meth:`Problem.split` (0 for infeasible links).
    """
    u_alone, _ = problem.standalone()
    u = np.where(s_prev & (u_prev > RATE_EPS), u_prev, u_alone)
    u = np.where(problem.feasible, u, 0.0)
    return u, problem.split(u)[1]


def enforce_gate(problem: Problem, alloc: Allocation, P: np.ndarray, p12) -> Allocation:
    """``alloc`` with every chosen link whose priority at the allocation is below the gate (or 0) dropped, P_{1-2}
    (``p12``, with priorities ``P``) re-solved for the rest, until all pass. Dropping a link never lowers another's
    priority (its rate can only grow), so this ends after a few rounds at most."""
    gate = problem.scn.solver.priority_gate
    while True:
        low = alloc.s & ((alloc.P < gate) | (alloc.P <= 0))
        if not low.any():
            return alloc
        s = alloc.s & ~low
        alloc = problem.evaluate(alloc.scheme, s, p12(problem, s, P))


def pacp(problem: Problem, solver: str = "knapsack") -> Allocation:
    """Runs Algorithm 2 on ``problem``; ``solver`` is "knapsack" (fast path) or "lp" (cvxpy) for P_{1-2}."""
    t0 = time.perf_counter()
    cfg = problem.scn.solver
    p12 = SOLVERS[solver]
    P = problem.initial_priorities()
    s0 = initial_links(problem)
    s_prev, best, history = s0, None, []
    reinit, converged, it = 0, False, 0
    for it in range(1, cfg.max_iterations + 1):
        u_in, d_in = p2_rates(problem, s_prev, p12(problem, s_prev, P))
        allowed = problem.feasible & (P > 0) & (P >= cfg.priority_gate)
        s_new = greedy(problem, P, u_in, d_in, allowed)
        alloc = enforce_gate(problem, problem.evaluate("PACP", s_new, p12(problem, s_new, P)), P, p12)
        history.append(alloc.utility)
        if best is None or alloc.utility > best.utility:
            best = alloc
        moved = float(np.max(np.abs(alloc.P - P), initial=0.0))
        repeated = bool(np.array_equal(alloc.s, s_prev))
        P = alloc.P
        if moved > cfg.eps_P and reinit < cfg.max_reinitialisations:
            reinit += 1
            s_prev = s0
            continue
        if repeated and moved <= cfg.convergence_tol:
            converged = True
            break
        s_prev = alloc.s
    best.iterations, best.reinitialisations, best.converged = it, reinit, converged
    best.solver, best.history = SOLVER_NAMES[solver], history
    verify(problem, best, gate=True)
    best.time_s = time.perf_counter() - t0
    return best
