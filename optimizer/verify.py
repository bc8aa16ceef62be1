"""The constraint verifier run on every allocation before it is returned.

It recomputes each constraint of problem P (Eq. (14)) from the allocation's
s, u, d, r and the problem's inputs and returns the slacks (right-hand side
minus left-hand side, in the constraint's unit); any slack below -tolerance
raises :class:`ConstraintViolation` (a bug in a solver, not a user error).

Besides the constraints as the paper prints them it checks the project's
rules: the minimum rate (every chosen link carries at least one frame per
interval at r_min, u ≥ r_min A_i), (5) in the scenario's reading
(r e^{L} ≥ η s, s = 1 or r_max), in the codec reading that a link carries its
sender's whole frame (d = A_i), so that r is the ratio the codec is asked for
and (4) keeps it inside the λ table's range (a ratio outside it is a
violation), that no infeasible link is chosen, and, for PACP (``gate=True``),
the priority gate on the allocation's own priorities.
"""

from __future__ import annotations

import numpy as np

from .problem import Allocation, Problem


class ConstraintViolation(RuntimeError):
    """An allocation breaks a constraint of problem P."""


def slacks(problem: Problem, alloc: Allocation, gate: bool = False) -> dict:
    """Per-constraint slacks: scalars for link constraints (worst link), per-receiver arrays for (7), (9);
    with ``gate`` also the priority gate's (P - gate, worst chosen link)."""
    s, u, d, r = alloc.s, alloc.u, alloc.d, alloc.r
    cm = problem.scn.compression
    sel = np.flatnonzero(s)
    tx, rx = problem.tx, problem.rx
    load = np.bincount(rx[sel], weights=u[sel], minlength=problem.n)
    e_tx = problem.tau_t * np.bincount(rx[sel], weights=problem.P_t[tx[sel]], minlength=problem.n)
    e_c = (problem.A + load) * problem.eps * problem.tau_c

    def worst(values: np.ndarray) -> float:
        return float(values.min()) if values.size else float("inf")

    out = {
        "subchannels_2": float(problem.K - sel.size),
        "rate_capacity_3": worst(problem.C[sel] - u[sel]),
        "rate_local_data_3": worst(problem.A[tx[sel]] - d[sel]),
        "rate_u_minus_r_times_d_abs": -worst(-np.abs(u[sel] - r[sel] * d[sel])),
        "rate_minimum": worst(u[sel] - problem.u_min[sel]),
        "ratio_min_4": worst(r[sel] - cm.r_min),
        "ratio_max_4": worst(cm.r_max - r[sel]),
        "ratio_distance_5": worst(r[sel] * np.exp(problem.L[sel]) - cm.eta * cm.eta_scale),
        "compute_7": problem.F_over_beta - (problem.A + load),
        "energy_9": problem.E_T - (e_tx + e_c),
        "unselected_zero": -float(np.abs(np.r_[u[~s], d[~s], 0.0]).max()),
    }
    if problem.codec:
        out["whole_frame_abs"] = -worst(-np.abs(d[sel] - problem.A[tx[sel]]))
    if gate:
        out["priority_gate"] = worst(alloc.P[sel] - problem.scn.solver.priority_gate)
    return out


#: Slacks that are absolute deviations (must be ≤ tolerance), with what they measure.
_DEVIATIONS = {"rate_u_minus_r_times_d_abs": "u ≠ r·d", "whole_frame_abs": "d ≠ A_i (codec reading: the whole frame)"}


def verify(problem: Problem, alloc: Allocation, tol: float = 1e-6, gate: bool = False) -> dict:
    """Slacks of ``alloc``; raises :class:`ConstraintViolation` naming every broken constraint."""
    sl = slacks(problem, alloc, gate)
    bad = []
    for name, value in sl.items():
        if name in _DEVIATIONS:
            if value > tol:
                bad.append(f"{_DEVIATIONS[name]} by {value:.3g}")
            continue
        arr = np.atleast_1d(value)
        if np.any(~np.isfinite(arr) & ~np.isposinf(arr)) or arr.min() < -tol:
            bad.append(f"{name}: slack {float(np.nanmin(arr)):.6g}")
    if np.any(alloc.s & ~problem.ratio_ok):
        bad.append("a link without an admissible ratio (ρ_ij > r_max) is established")
    elif np.any(alloc.s & ~problem.feasible):
        bad.append("an infeasible link (no rate between its minimum and its bound) is established")
    if np.any(alloc.s & ((alloc.d <= 0) | ~np.isfinite(alloc.r))):
        bad.append("an established link carries no data")
    if bad:
        raise ConstraintViolation(f"{alloc.scheme} allocation violates: " + "; ".join(bad))
    return sl
