"""The constraint verifier run on every allocation before it is returned.

It recomputes each constraint of problem P (Eq. (14)) from the allocation's
s, u, d, r and the problem's inputs and returns the slacks (right-hand side
minus left-hand side, in the constraint's unit); any slack below -tolerance
raises :class:`ConstraintViolation` (a bug in a solver, not a user error).
"""

from __future__ import annotations

import numpy as np

from .problem import Allocation, Problem


class ConstraintViolation(RuntimeError):
    """An allocation breaks a constraint of problem P."""


def slacks(problem: Problem, alloc: Allocation) -> dict:
    """Per-constraint slacks: scalars for link constraints (worst link), per-receiver arrays for (7), (9)."""
    s, u, d, r = alloc.s, alloc.u, alloc.d, alloc.r
    cm = problem.scn.compression
    sel = np.flatnonzero(s)
    tx, rx = problem.tx, problem.rx
    load = np.bincount(rx[sel], weights=u[sel], minlength=problem.n)
    e_tx = problem.tau_t * np.bincount(rx[sel], weights=problem.P_t[tx[sel]], minlength=problem.n)
    e_c = (problem.A + load) * problem.eps * problem.tau_c

    def worst(values: np.ndarray) -> float:
        return float(values.min()) if values.size else float("inf")

    return {
        "subchannels_2": float(problem.K - sel.size),
        "rate_capacity_3": worst(problem.C[sel] - u[sel]),
        "rate_local_data_3": worst(problem.A[tx[sel]] - d[sel]),
        "rate_u_minus_r_times_d_abs": -worst(-np.abs(u[sel] - r[sel] * d[sel])),
        "ratio_min_4": worst(r[sel] - cm.r_min),
        "ratio_max_4": worst(cm.r_max - r[sel]),
        "ratio_distance_5": worst(r[sel] * np.exp(problem.L[sel]) - cm.eta),
        "compute_7": problem.F_over_beta - (problem.A + load),
        "energy_9": problem.E_T - (e_tx + e_c),
        "unselected_zero": -float(np.abs(np.r_[u[~s], d[~s], 0.0]).max()),
    }


def verify(problem: Problem, alloc: Allocation, tol: float = 1e-6) -> dict:
    """Slacks of ``alloc``; raises :class:`ConstraintViolation` naming every broken constraint."""
    sl = slacks(problem, alloc)
    bad = []
    for name, value in sl.items():
        if name == "rate_u_minus_r_times_d_abs":
            if value > tol:
                bad.append(f"u ≠ r·d by {value:.3g}")
            continue
        arr = np.atleast_1d(value)
        if np.any(~np.isfinite(arr) & ~np.isposinf(arr)) or arr.min() < -tol:
            bad.append(f"{name}: slack {float(np.nanmin(arr)):.6g}")
    if np.any(alloc.s & ~problem.ratio_ok):
        bad.append("a link without an admissible ratio (ρ_ij > r_max) is established")
    if np.any(alloc.s & ((alloc.d <= 0) | ~np.isfinite(alloc.r))):
        bad.append("an established link carries no data")
    if bad:
        raise ConstraintViolation(f"{alloc.scheme} allocation violates: " + "; ".join(bad))
    return sl
