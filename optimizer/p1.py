"""Stage 1: the linear program P_{1-2} (Eq. (18)) in u = r ⊙ d for a fixed link set.

    max_u  Σ_j Σ_i s_ij P_ij u_ij / ρ_ij,   ρ_ij = max(r_min, η e^{-L_ij})
    s.t.   0 ≤ u_ij ≤ min(C_ij, ρ_ij A_i)                       (16a) with (17)
           Σ_i s_ij u_ij ≤ min(γ_j, φ_j)                        (16c)
           u_ij = 0 if s_ij = 0,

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

The LP separates per receiver into a fractional knapsack (items i with value
density P_ij/ρ_ij, size bound min(C_ij, ρ_ij A_i), one budget min(γ_j, φ_j)),
whose optimum fills items in decreasing density: :func:`solve_knapsack`, the
fast path, vectorised over all receivers at once. :func:`solve_lp` solves the
same LP with cvxpy (HiGHS, or Clarabel if HiGHS is missing) as the reference.
Items of zero density get u = 0 in both (they add nothing and would only use
budget).
"""

from __future__ import annotations

import numpy as np

from .problem import Problem


def budgets(problem: Problem, s: np.ndarray) -> np.ndarray:
    """min(γ_j, φ_j) per receiver (Mbit/s) for link set ``s``; negative means (9) fails with u = 0."""
    e_tx = problem.tau_t * np.bincount(problem.rx[s], weights=problem.P_t[problem.tx[s]], minlength=problem.n)
    gamma = (problem.E_T - e_tx) / (problem.eps * problem.tau_c) - problem.A
    return np.minimum(gamma, problem.phi)


def _items(problem: Problem, s: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the links the LP can use and their value densities P/ρ."""
    w = np.where(problem.ratio_ok, P / problem.rho, 0.0)
    idx = np.flatnonzero(s & problem.ratio_ok & (w > 0) & (problem.ub > 0))
    return idx, w


def solve_knapsack(problem: Problem, s: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Optimal u of P_{1-2} in closed form: per receiver, fill links in decreasing P/ρ up to the budget."""
    idx, w = _items(problem, s, P)
    u = np.zeros(problem.m)
    if idx.size == 0:
        return u
    order = idx[np.lexsort((-w[idx], problem.rx[idx]))]
    rx, cap = problem.rx[order], problem.ub[order]
    cum = np.cumsum(cap)
    first = np.r_[0, np.flatnonzero(np.diff(rx)) + 1]
    before = np.repeat(cum[first] - cap[first], np.diff(np.r_[first, order.size]))
    used_before = cum - cap - before  # budget taken by denser links of the same receiver
    room = np.maximum(budgets(problem, s), 0.0)[rx]
    u[order] = np.clip(room - used_before, 0.0, cap)
    return u


def solve_lp(problem: Problem, s: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Optimal u of P_{1-2} with cvxpy (HiGHS, else Clarabel); the reference for :func:`solve_knapsack`."""
    import cvxpy as cp
    import scipy.sparse as sp

    idx, w = _items(problem, s, P)
    u = np.zeros(problem.m)
    if idx.size == 0:
        return u
    rx = problem.rx[idx]
    groups, col = np.unique(rx, return_inverse=True)
    incidence = sp.csr_matrix((np.ones(idx.size), (col, np.arange(idx.size))), shape=(groups.size, idx.size))
    room = np.maximum(budgets(problem, s), 0.0)[groups]
    x = cp.Variable(idx.size)
    lp = cp.Problem(cp.Maximize(w[idx] @ x), [x >= 0, x <= problem.ub[idx], incidence @ x <= room])
    solver = cp.HIGHS if cp.HIGHS in cp.installed_solvers() else cp.CLARABEL
    lp.solve(solver=solver)
    if lp.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise RuntimeError(f"P1-2 LP: solver {solver} returned {lp.status}")
    sol = np.clip(np.asarray(x.value, dtype=float), 0.0, problem.ub[idx])
    # Solver tolerance can leave a budget exceeded by ~1e-9: scale that receiver back inside.
    load = np.bincount(col, weights=sol, minlength=groups.size)
    scale = np.where(load > room, room / np.maximum(load, 1e-300), 1.0)
    u[idx] = sol * scale[col]
    return u


SOLVERS = {"knapsack": solve_knapsack, "lp": solve_lp}
