"""What ``pacp optimize`` writes: ``allocation.json`` (inputs and decisions), ``scenario.png``, atomically.

``allocation.json`` holds everything an independent checker needs to re-verify
every constraint of P and recompute the utility from the per-receiver coverage
areas: the parameters, every vehicle's budgets, every candidate link (chosen or
not) with its capacity, distance, ratio floor, priority and decisions, each
constraint's slack, and the baselines' allocations on the same instance.

With a λ table every link also carries the codec's λ for its ratio, the ratio
the codec will aim at and whether that had to be clamped (:func:`codec_rates`):
in a codec-coupled scenario (``compression.ratios: codec``) always, with the
scenario's table (or ``--lut``), and no chosen link is ever clamped (a ratio
outside the table is a violation the verifier raises); in a paper-reading one
with ``pacp optimize --lut``, where the paper's ratios lie far above any
learned codec's and are clamped and flagged. ``params`` records the reading
and the r_min, r_max and η in force. The table is read by the torch-free
:mod:`pacp_codec.lambda_table`, so this package still never imports torch.
"""

from __future__ import annotations

import io
import json
import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from pacp_codec.fileio import recorded_paths
from pacp_codec.lambda_table import RateTargetWarning, bpp_from_ratio, ratio_from_bpp

from .problem import Allocation, Problem

if TYPE_CHECKING:
    from pacp_codec.lambda_table import LambdaTable

FORMAT = "pacp-allocation/1"

UNITS = {
    "x": "m", "y": "m", "theta": "rad (counter-clockwise from +x, the eastbound direction)",
    "speed": "km/h", "A": "Mbit/s", "cpu": "GHz", "F_over_beta": "Mbit/s",
    "E_T": "J per period", "period": "s", "eps": "J/Mbit", "tau_c": "s", "tau_t": "s", "P_t": "W",
    "region_area": "m^2", "C": "Mbit/s (one sub-channel of W/K)", "snr": "dB (one sub-channel)",
    "distance": "m", "L": "1 (distance / comm range)", "rho": "1 (ratio floor max(r_min, eta e^-L))",
    "P": "1", "d": "Mbit/s (raw rate)", "u": "Mbit/s (compressed rate r*d)", "r": "1 (compressed / raw)",
    "omega1": "1/(Mbit/s)", "omega2": "1/m^2", "utility": "1", "U_r": "Mbit/s", "U_p": "m^2",
    "throughput": "Mbit/s (sum of d over chosen links)", "air_rate": "Mbit/s (sum of u over chosen links)",
    "W": "MHz", "comm_range": "m", "time": "s",
    "slack.subchannels_2": "links", "slack.rate_*_3": "Mbit/s", "slack.ratio_*_4": "1", "slack.ratio_distance_5": "1",
    "slack.compute_7": "Mbit/s", "slack.energy_9": "J per period",
    "u_min": "Mbit/s (r_min * A_i: one frame per interval at r_min, the minimum rate of a chosen link)",
    "lb": "Mbit/s (least u of a chosen link: paper r_min*A_i, codec rho*A_i; 0 if infeasible)",
    "ub": "Mbit/s (most u of a link: paper min(C, rho*A_i), codec min(C, r_max*A_i); 0 if infeasible)",
    "feasible": "bool (some rate lies between lb and ub: the link may be chosen)",
    "slack.rate_minimum": "Mbit/s", "slack.priority_gate": "1 (P - gate, PACP only)",
    "slack.whole_frame_abs": "Mbit/s (|d - A_i|, codec reading only)",
    "frame_interval": "s (T = 1 / frames_per_s)", "frame_Mbit": "Mbit (raw data of one frame interval, A_i * T)",
}

#: Units of the fields ``--lut`` adds (merged into ``units`` only when a table is given).
LUT_UNITS = {
    "lmbda": "1 (the codec's R-D trade-off λ = G(r_codec) from the λ table)",
    "r_codec": "1 (compressed bits / raw 8-bit RGB bits = bpp / 24: the ratio the codec aims at)",
    "clamped": "bool (r outside the table's ratio range; r_codec is the nearest end)",
    "psnr_predicted": "dB (mean PSNR of the table's calibration images at r_codec; null for a table without PSNR)",
    "lut.bpp_range": "bits per pixel",
}


def json_number(v, nd: int = 9):
    """JSON-safe number: rounded float, None for NaN/inf."""
    v = float(v)
    return round(v, nd) + 0.0 if math.isfinite(v) else None  # + 0.0 turns -0.0 into 0.0


def _slack_record(sl: dict) -> dict:
    out = {}
    for k, v in sl.items():
        arr = np.atleast_1d(v)
        out[k] = [json_number(x) for x in arr] if np.ndim(v) else json_number(v)
    return out


def _utility(alloc: Allocation, problem: Problem) -> dict:
    ut = problem.scn.utility
    return {
        "total": json_number(alloc.utility), "quality": json_number(alloc.quality), "coverage": json_number(alloc.coverage),
        "U_r": json_number(alloc.quality / ut.omega1_per_Mbit_per_s) if ut.omega1_per_Mbit_per_s else None,
        "U_p": json_number(float(alloc.coverage_m2.sum())),
        "coverage_per_receiver_m2": [json_number(c) for c in alloc.coverage_m2],
        "throughput": json_number(alloc.throughput), "air_rate": json_number(alloc.air_rate),
    }


#: What each reading of the ratio bounds means, recorded in ``params.reading``.
READINGS = {
    "paper": "r_min, r_max from the scenario (the paper's abstract codec); (5): r e^L >= eta; a link's rate splits as "
             "r = rho, d = min(A_i, u/rho)",
    "codec": "r_min, r_max = the ratio range of the codec's lambda table; (5): r >= eta * r_max * e^-L; the sender codes "
             "its whole frame into the link's budget: d = A_i, r = u/A_i, the ratio the codec is asked for",
}


def reading_params(problem: Problem) -> dict:
    """``params`` entries on the ratio reading in force: which, r_min, r_max, η and what η multiplies, the table."""
    scn = problem.scn
    cm = scn.compression
    out = {
        "ratios": cm.ratios, "reading": READINGS[cm.ratios], "r_min": json_number(cm.r_min, 12), "r_max": json_number(cm.r_max, 12),
        "eta": cm.eta, "eta_scale": json_number(cm.eta_scale, 12), "blur_m": cm.blur_m,
        "frame_interval": json_number(scn.frame_interval_s), "frame_Mbit": json_number(scn.compute.local_data_Mbit_per_frame),
        "minimum_rate": "every chosen link carries u >= r_min * A_i (u_min per link)",
    }
    if cm.ratios == "codec":
        out["table"] = {"path": recorded_paths(cm.table), "model_id": cm.table_model_id}
    if scn.cameras is not None:
        out["cameras"] = {"count": scn.cameras.count, "width_px": scn.cameras.width_px, "height_px": scn.cameras.height_px}
    return out


def lmbda_spread(table: LambdaTable, r: np.ndarray) -> tuple[float, float] | None:
    """(smallest, largest) λ = G(r) over the finite ratios ``r``; None when there are none."""
    ratios = [float(v) for v in r if math.isfinite(v)]
    if not ratios:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RateTargetWarning)
        lmbdas = [table.lmbda_for_ratio(v) for v in ratios]
    return min(lmbdas), max(lmbdas)


def _chosen(problem: Problem, alloc: Allocation) -> list:
    return [
        {"tx": int(problem.tx[l]), "rx": int(problem.rx[l]), "u": json_number(alloc.u[l]), "d": json_number(alloc.d[l]), "r": json_number(alloc.r[l], 12), "P": json_number(alloc.P[l])}
        for l in np.flatnonzero(alloc.s)
    ]


def codec_rates(table: LambdaTable, r: np.ndarray) -> list[dict]:
    """Per link: the λ the codec uses for ratio ``r`` (G(r) of the table), the ratio it aims at, whether r was
    clamped, and the mean PSNR the table predicts at that ratio (None for a table without PSNR).

    The optimiser's r (compressed / raw size of the sender's data) and the
    codec's (bpp / 24 of an 8-bit RGB image) are the same quantity. A ratio
    outside the table's range is clamped to its nearest end exactly as
    :func:`pacp_codec.rate_control.compress_to_rate` clamps it in table mode (the
    per-link warnings are held back: the caller summarises them in one line).
    Links without a ratio (s = 0, r NaN) get ``None`` in every field.
    """
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RateTargetWarning)
        for ratio in r:
            if not math.isfinite(ratio):
                out.append({"lmbda": None, "r_codec": None, "clamped": None, "psnr_predicted": None})
                continue
            bpp, clamped = table.clamp_bpp(bpp_from_ratio(float(ratio)))
            quality = table.psnr_for_bpp(bpp)
            out.append({"lmbda": json_number(table.lmbda_for_bpp(bpp), 12), "r_codec": json_number(ratio_from_bpp(bpp)),
                        "clamped": clamped, "psnr_predicted": None if quality is None else json_number(quality, 4)})
    return out


def lut_summary(table: LambdaTable, links: list[dict]) -> dict:
    """The ``lut`` section of ``allocation.json``: which table, its ranges, how many of PACP's chosen ``links`` were clamped."""
    flags = [link["clamped"] for link in links if link["s"]]
    return {
        "path": recorded_paths(table.info.get("path")), "model_id": table.model_id,
        "ratio_range": [json_number(v) for v in table.ratio_range], "bpp_range": [json_number(v) for v in table.bpp_range],
        "lmbda_range": [json_number(v, 12) for v in table.lmbda_range],
        "selected_links": len(flags), "clamped_links": sum(flags),
        "definition": "r = compressed bits / raw bits; for the codec raw = 24 bits per pixel of 8-bit RGB, so r = bpp / 24; "
                      "lmbda = G(r_codec), interpolated in (log λ, log bpp); a ratio outside ratio_range is clamped to its "
                      "nearest end (clamped = true); psnr_predicted: the mean PSNR (dB) of the table's calibration images at r_codec. "
                      "Encode with the model model_id: λ is meaningless for another model",
    }


def allocation_record(problem: Problem, alloc: Allocation, slack: dict, baselines: dict[str, tuple[Allocation, dict]],
                      table: LambdaTable | None = None) -> dict:
    """The ``allocation.json`` document for PACP's allocation and the baselines'.

    With ``table`` every link of PACP and of the baselines gets the fields of
    :func:`codec_rates`, and the document a ``lut`` section (:func:`lut_summary`).
    """
    scn = problem.scn
    ch, ut, en = scn.channel, scn.utility, scn.energy
    w = problem.world
    vehicles = [
        {
            "id": i, "x": json_number(w.x[i], 4), "y": json_number(w.y[i], 4), "theta": json_number(w.theta[i], 6), "speed": json_number(w.speed_kmh[i], 3),
            "A": json_number(problem.A[i]), "cpu": json_number(problem.cpu_GHz[i]), "F_over_beta": json_number(problem.F_over_beta[i]),
            "E_T": json_number(problem.E_T[i]), "eps": json_number(problem.eps[i]), "tau_c": json_number(problem.tau_c[i]),
            "tau_t": json_number(problem.tau_t[i]), "P_t": json_number(problem.P_t[i]), "region_area": json_number(problem.coverage.region_area_m2[i], 4),
        }
        for i in range(problem.n)
    ]
    links = [
        {
            "tx": int(problem.tx[l]), "rx": int(problem.rx[l]), "s": int(alloc.s[l]),
            "C": json_number(problem.C[l]), "snr": json_number(problem.snr_db[l], 4), "distance": json_number(problem.distance[l], 4),
            "L": json_number(problem.L[l]), "rho": json_number(problem.rho[l]), "P": json_number(alloc.P[l]),
            "d": json_number(alloc.d[l]), "r": json_number(alloc.r[l], 12), "u": json_number(alloc.u[l]),
            "u_min": json_number(problem.u_min[l]), "lb": json_number(problem.lb[l]), "ub": json_number(problem.ub[l]),
            "feasible": bool(problem.feasible[l]),
        }
        for l in range(problem.m)
    ]
    chosen = {name: _chosen(problem, b) for name, (b, _) in baselines.items()}
    extra = {}
    if table is not None:
        for link, codec in zip(links, codec_rates(table, alloc.r)):
            link.update(codec)
        for name, (b, _) in baselines.items():
            for link, codec in zip(chosen[name], codec_rates(table, b.r[b.s])):
                link.update(codec)
        extra["lut"] = lut_summary(table, links)
    return {
        "format": FORMAT,
        "scenario": {"name": scn.name, "source": recorded_paths(scn.source), "seed": scn.seed},
        "units": UNITS if table is None else UNITS | LUT_UNITS,
        "params": {
            "K": ch.subchannels, **reading_params(problem),
            "omega1": ut.omega1_per_Mbit_per_s, "omega2": ut.omega2_per_m2,
            "W": ch.bandwidth_MHz, "comm_range": ch.comm_range_m, "period": en.period_s,
            "priority_gate": scn.solver.priority_gate, "eps_P": scn.solver.eps_P,
            "constraint_numbers": "paper equations: (2) sub-channels, (3) rate, (4)-(5) ratio, (7) compute, (9) energy",
        },
        "vehicles": vehicles,
        "links": links,
        "utility": _utility(alloc, problem),
        "slack": _slack_record(slack),
        "iterations": alloc.iterations,
        "reinitialisations": alloc.reinitialisations,
        "converged": alloc.converged,
        "utility_history": [json_number(h) for h in alloc.history],
        "solver": alloc.solver,
        "time": json_number(alloc.time_s, 6),
        "baselines": {
            name: {"solver": b.solver, "utility": _utility(b, problem), "slack": _slack_record(sl), "links": chosen[name]}
            for name, (b, sl) in baselines.items()
        },
        **extra,
    }


def render_scenario(problem: Problem, alloc: Allocation) -> bytes:
    """``scenario.png``: road, objects, coverage of each receiver, chosen links drawn by rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, Polygon

    from .world import KIND_PARKED, KIND_PEDESTRIAN

    w, per = problem.world, problem.perception
    res = per.resolution_m
    width_in = min(max(8.0, w.length_m / 14), 24.0)
    fig, ax = plt.subplots(figsize=(width_in, 1.4 + width_in * (2 * w.half_width_m + 6) / (w.length_m + 4)), dpi=130)
    ax.add_patch(Polygon([[0, -w.half_width_m], [w.length_m, -w.half_width_m], [w.length_m, w.half_width_m], [0, w.half_width_m]], color="#d9d9d9", zorder=0))
    carriage = w.lanes_per_direction * w.lane_width_m
    ax.add_patch(Polygon([[0, -carriage], [w.length_m, -carriage], [w.length_m, carriage], [0, carriage]], color="#8c8c8c", zorder=0))
    for k in range(-w.lanes_per_direction + 1, w.lanes_per_direction):
        ax.plot([0, w.length_m], [k * w.lane_width_m] * 2, color="white" if k else "gold", lw=0.8 if k else 1.4, ls=(0, (6, 6)) if k else "-", zorder=1)

    receivers = np.unique(problem.rx[alloc.s])
    cmap = plt.get_cmap("tab10")
    overlay = np.zeros((*per.grid_shape, 4))
    for n_rx, j in enumerate(receivers):
        c0, union = problem.coverage.union_raster(int(j), problem.tx[alloc.s & (problem.rx == j)])
        colour = np.array(cmap(n_rx % 10))
        colour[3] = 0.28
        sub = overlay[:, c0 : c0 + union.shape[1]]
        sub[union] = np.maximum(sub[union], colour)
    ax.imshow(overlay, extent=(0, per.grid_shape[1] * res, -w.half_width_m, w.half_width_m), origin="upper", zorder=2, interpolation="nearest")

    corners = w.corners()
    for k in range(w.n_objects):
        if k < w.n_vehicles:
            face = cmap(int(np.flatnonzero(receivers == k)[0]) % 10) if k in receivers else "#1f3b73"
        else:
            face = "#555555" if w.kind[k] == KIND_PARKED else "#d62728"
        ax.add_patch(Polygon(corners[k], closed=True, facecolor=face, edgecolor="black", lw=0.5, zorder=4))
        if k < w.n_vehicles:
            ax.text(w.x[k], w.y[k], str(k), color="white", fontsize=6, ha="center", va="center", zorder=6)
        elif w.kind[k] == KIND_PEDESTRIAN:
            ax.plot(w.x[k], w.y[k], "o", ms=2.5, color="#d62728", zorder=5)

    chosen = np.flatnonzero(alloc.s)
    d_max = max(float(alloc.d[chosen].max()), 1e-9) if chosen.size else 1.0
    for l in chosen:
        i, j = int(problem.tx[l]), int(problem.rx[l])
        arrow = FancyArrowPatch(
            (w.x[i], w.y[i]), (w.x[j], w.y[j]), arrowstyle="-|>", mutation_scale=8,
            lw=0.6 + 2.4 * alloc.d[l] / d_max, color="#ff7f0e", connectionstyle="arc3,rad=0.18", zorder=5,
        )
        ax.add_patch(arrow)
        mx, my = (w.x[i] + w.x[j]) / 2, (w.y[i] + w.y[j]) / 2
        ax.text(mx, my + 1.2, f"{alloc.u[l]:.3g}|{alloc.d[l]:.0f} Mb/s r={alloc.r[l]:.3g}", fontsize=5, ha="center", color="#7f3b08", zorder=7)
    ax.set_xlim(-2, w.length_m + 2)
    ax.set_ylim(-w.half_width_m - 1, w.half_width_m + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{problem.scn.name}: {alloc.scheme} U = {alloc.utility:.3f} (quality {alloc.quality:.3f} + coverage {alloc.coverage:.3f}), "
        f"{chosen.size}/{problem.K} links, labels u|d",
        fontsize=8,
    )
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def json_bytes(doc: dict) -> bytes:
    """Strict JSON (no NaN), indented, UTF-8."""
    return (json.dumps(doc, indent=1, ensure_ascii=False, allow_nan=False) + "\n").encode("utf-8")
