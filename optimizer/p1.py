"""Stage 1: the linear program P_{1-2} (Eq. (18)) in u = r ⊙ d for a fixed link set.

    max_u  Σ_j Σ_i s_ij P_ij u_ij / ρ_ij,   ρ_ij = max(r_min, η s e^{-L_ij})
    s.t.   lb_ij ≤ u_ij ≤ ub_ij                                 (16a) with (17), the minimum rate
           Σ_i s_ij u_ij ≤ min(γ_j, φ_j)                        (16c)
           u_ij = 0 if s_ij = 0,

with the bounds of the scenario's reading (:mod:`pacp_optimizer.problem`):
paper, lb = r_min A_i (one frame per interval at r_min) and ub = min(C_ij, ρ_ij A_i);
codec, lb = ρ_ij A_i and ub = min(C_ij, r_max A_i). A link set whose least rates
do not fit a receiver's budget is not feasible for P_{1-2}; its links are then
admitted in decreasing density while their least rates fit, and the others get
u = 0 (they are dropped, as links the LP gives no rate always were). Items of
zero density get u = 0 too.

with γ_j = (E^T_j - τ^t_j P_t n_j)/(ε_j τ^c_j) - A_j (n_j links into j; P_t summed
over the senders when they differ) and
φ_j = F_j/β - A_j; then d_ij = min(A_i, u_ij/ρ_ij) and r_ij = u_ij/d_ij.

Reading of (16a). In u alone, "u_ij ≤ min(C_ij, u_ij d_ij^{-1} A_i)" with d_ij
at its upper bound u_ij/ρ_ij of (17) is u_ij ≤ min(C_ij, ρ_ij A_i): d_ij ≤ A_i.
This is the form under which the paper's claim that P_{1-2}'s optimum is P_{1-1}'s
holds: a u above ρ_ij A_i would earn objective P u/ρ in the LP but no d (d is
capped at A_i), so a looser bound (r_max A_i) would let the LP spend budget on
value that does not exist. Hence r_ij = ρ_ij at the optimum: the most
compression constraints (4)-(5) allow, which is what maximises the raw data
delivered per compressed bit.

In the codec reading the same objective prices the air rate above each link's
floor ρ A_i at P/ρ: the whole frame is sent either way (d = A_i), and the LP
spends what the budgets leave on quality, priority-weighted, as the paper's
P_{1-2} does on raw data.

The LP separates per receiver into a fractional knapsack (items i with value
density P_ij/ρ_ij, bounds [lb_ij, ub_ij], one budget min(γ_j, φ_j)), whose
optimum gives every item its least rate and fills the rest in decreasing
density: :func:`solve_knapsack`, the fast path, vectorised over all receivers
at once. :func:`solve_lp` solves the same LP with cvxpy (HiGHS, or Clarabel if
HiGHS is missing) as the reference, after the same admission.
"""

from __future__ import annotations

import numpy as np

from .problem import Problem


def budgets(problem: Problem, s: np.ndarray) -> np.ndarray:
    """min(γ_j, φ_j) per receiver (Mbit/s) for link set ``s``; negative means (9) fails with u = 0."""
    e_tx = problem.tau_t * np.bincount(problem.rx[s], weights=problem.P_t[problem.tx[s]], minlength=problem.n)
    gamma = (problem.E_T - e_tx) / (problem.eps * problem.tau_c) - problem.A
    return np.minimum(gamma, problem.phi)


_TOL = 1e-9


def _items(problem: Problem, s: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices of the links the LP uses (admitted: their least rates fit), their value densities P/ρ, and the
    budget min(γ_j, φ_j) of every receiver (clipped at 0)."""
    w = np.where(problem.feasible, P / problem.rho, 0.0)
    idx = np.flatnonzero(s & problem.feasible & (w > 0) & (problem.ub > 0))
    room = np.maximum(budgets(problem, s), 0.0)
    rx, lb = problem.rx, problem.lb
    need = np.bincount(rx[idx], weights=lb[idx], minlength=problem.n)
    keep = np.ones(idx.size, bool)
    for j in np.flatnonzero(need > room + _TOL):
        mine = np.flatnonzero(rx[idx] == j)
        left = room[j]
        for k in mine[np.argsort(-w[idx[mine]], kind="stable")]:
            if lb[idx[k]] <= left + _TOL:
                left -= lb[idx[k]]
            else:
                keep[k] = False
    return idx[keep], w, room


def solve_knapsack(problem: Problem, s: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Optimal u of P_{1-2} in closed form: per receiver, every admitted link its least rate, then the rest of the
    budget in decreasing P/ρ up to each link's bound."""
    idx, w, room = _items(problem, s, P)
    u = np.zeros(problem.m)
    if idx.size == 0:
        return u
    order = idx[np.lexsort((-w[idx], problem.rx[idx]))]
    rx, lo = problem.rx[order], problem.lb[order]
    extra = np.maximum(problem.ub[order] - lo, 0.0)
    free = np.maximum(room - np.bincount(rx, weights=lo, minlength=problem.n), 0.0)[rx]
    cum = np.cumsum(extra)
    first = np.r_[0, np.flatnonzero(np.diff(rx)) + 1]
    before = np.repeat(cum[first] - extra[first], np.diff(np.r_[first, order.size]))
    used_before = cum - extra - before  # budget above their least rates taken by denser links of the same receiver
    u[order] = lo + np.clip(free - used_before, 0.0, extra)
    return u


def solve_lp(problem: Problem, s: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Optimal u of P_{1-2} with cvxpy (HiGHS, else Clarabel); the reference for :func:`solve_knapsack`."""
    import cvxpy as cp
    import scipy.sparse as sp

    idx, w, room_all = _items(problem, s, P)
    u = np.zeros(problem.m)
    if idx.size == 0:
        return u
    rx = problem.rx[idx]
    groups, col = np.unique(rx, return_inverse=True)
    incidence = sp.csr_matrix((np.ones(idx.size), (col, np.arange(idx.size))), shape=(groups.size, idx.size))
    room = room_all[groups]
    x = cp.Variable(idx.size)
    lp = cp.Problem(cp.Maximize(w[idx] @ x), [x >= problem.lb[idx], x <= problem.ub[idx], incidence @ x <= room])
    solver = cp.HIGHS if cp.HIGHS in cp.installed_solvers() else cp.CLARABEL
    lp.solve(solver=solver)
    if lp.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise RuntimeError(f"P1-2 LP: solver {solver} returned {lp.status}")
    lo = problem.lb[idx]
    sol = np.clip(np.asarray(x.value, dtype=float), lo, problem.ub[idx])
    # Solver tolerance can leave a budget exceeded by ~1e-9: take the excess back from the rate above the least rates.
    load = np.bincount(col, weights=sol, minlength=groups.size)
    above = np.bincount(col, weights=sol - lo, minlength=groups.size)
    scale = np.where(load > room, np.clip(1 - (load - room) / np.maximum(above, 1e-300), 0.0, 1.0), 1.0)
    u[idx] = lo + (sol - lo) * scale[col]
    return u


SOLVERS = {"knapsack": solve_knapsack, "lp": solve_lp}
