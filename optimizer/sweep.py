"""Parameter sweeps of the paper's Figs. "utility / throughput vs ...": PACP against DMDDA, FTS, No Fusion.

Each point is the mean over ``seeds`` seeded scenarios (seeds base, base+1, …;
the same seeds at every point, so the schemes and the points are compared on
the same worlds), with its standard deviation and 10th/90th percentiles.
Sweeps of channel and energy parameters reuse each seed's world and perception
across points; the vehicles and range sweeps draw a new world per point.
Throughput is Σ d over chosen links (raw-equivalent perception data delivered,
Mbit/s), the quantity the paper maximises ("the amount of perception data
transmitted").

``PAPER_GAINS`` lists the gains the paper reports in Sec. VI-C, each with the
sentence it comes from; the gains CSV puts the measured gain beside each.
"""

from __future__ import annotations

import csv
import io
import sys
import time
from dataclasses import dataclass

import numpy as np

from .algorithm import pacp
from .baselines import BASELINES
from .perception import perceive
from .problem import build_problem
from .scenario import Scenario
from .world import generate_world

SCHEMES = ("PACP", *BASELINES)
METRICS = ("utility", "throughput")


@dataclass(frozen=True)
class SweepSpec:
    key: str  # Scenario.replace keyword
    values: tuple
    label: str
    same_world: bool  # the parameter does not change the world or the perception


SWEEPS = {
    "power": SweepSpec("channel__tx_power_mW", (2, 5, 8, 11, 14), "transmit power P_t (mW)", True),
    "bandwidth": SweepSpec("channel__bandwidth_MHz", (80, 100, 120, 140, 160, 180, 200), "bandwidth W (MHz)", True),
    "vehicles": SweepSpec("traffic__vehicles", (2, 3, 4, 5, 6, 7, 8, 9, 10), "number of vehicles N", False),
    "range": SweepSpec("road__length_m", (80, 110, 140, 170, 210), "vehicle distribution range R_max = road length (m)", False),
    "energy": SweepSpec("energy__threshold_J", (5, 7.5, 10, 12.5, 15, 20, 30), "energy threshold E^T (J per 1 s period = W)", True),
    "noise": SweepSpec("channel__interference_dB", (0, 4, 8), "noise level above -174 dBm/Hz (dB)", True),
}

# (sweep, value, metric, baseline, gain %, the paper's sentence)
PAPER_GAINS = (
    ("power", 8, "utility", "DMDDA", 8.27, "at a typical power 8.0 mW, PACP is about 8.27% better than DMDDA"),
    ("vehicles", 9, "utility", "DMDDA", 17.79, "After deploying 9 vehicles, the PACP algorithm outstrips DMDDA by ... 17.79%"),
    ("bandwidth", 180, "utility", "DMDDA", 8.07, "PACP amplifies the utility value by 8.07% in comparison with DMDDA at a bandwidth of 180 MHz"),
    ("energy", 10, "utility", "DMDDA", 21.34, "at a typical constraint of 10 W, PACP achieves about 21.34% higher utility value than DMDDA"),
    ("noise", 8, "utility", "DMDDA", 78.79, "PACP ... compared to DMDDA in terms of utility value by increasing over 78.79% (level not stated)"),
    ("vehicles", 5, "throughput", "DMDDA", 20.39, "with five cooperative CAVs, the PACP algorithm augments the average throughput by 20.39% compared with DMDDA"),
    ("bandwidth", 180, "throughput", "DMDDA", 18.61, "a bandwidth of W=180 MHz elevates the average throughput by 18.61% using the PACP algorithm against other baselines"),
    ("bandwidth", 180, "throughput", "FTS", 18.61, "(same sentence: 'against other baselines')"),
)


def run_sweep(base: Scenario, kind: str, seeds: int, solver: str = "knapsack", progress=sys.stderr) -> dict:
    """{(value, scheme, metric): array over seeds} for sweep ``kind``."""
    spec = SWEEPS[kind]
    out: dict = {}
    cached: dict[int, tuple] = {}
    for value in spec.values:
        scn = base.replace(**{spec.key: value})
        t0 = time.perf_counter()
        vals = {(s, m): [] for s in SCHEMES for m in METRICS}
        for k in range(seeds):
            seed = base.seed + k
            if spec.same_world:
                if seed not in cached:
                    world = generate_world(scn, seed)
                    cached[seed] = (world, perceive(scn, world, seed))
                problem = build_problem(scn, seed, *cached[seed])
            else:
                problem = build_problem(scn, seed)
            allocs = {"PACP": pacp(problem, solver), **{name: f(problem) for name, f in BASELINES.items()}}
            for name, a in allocs.items():
                vals[(name, "utility")].append(a.utility)
                vals[(name, "throughput")].append(a.throughput)
        for (name, metric), v in vals.items():
            out[(value, name, metric)] = np.array(v)
        if progress is not None:
            print(f"sweep {kind}: {spec.key.replace('__', '.')} = {value:g}: {seeds} scenarios in {time.perf_counter() - t0:.1f} s", file=progress)
    return out


def gain_pct(a: float, b: float) -> float | None:
    """(a/b - 1)·100, None when b is 0."""
    return None if b == 0 else (a / b - 1.0) * 100.0


def summary_csv(kind: str, data: dict) -> str:
    """One row per (value, scheme, metric): mean, std, p10, p90, n."""
    spec = SWEEPS[kind]
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(["sweep", "parameter", "value", "scheme", "metric", "mean", "std", "p10", "p90", "n_seeds"])
    for value in spec.values:
        for scheme in SCHEMES:
            for metric in METRICS:
                v = data[(value, scheme, metric)]
                wr.writerow([kind, spec.key.replace("__", "."), value, scheme, metric,
                             f"{v.mean():.6g}", f"{v.std():.6g}", f"{np.percentile(v, 10):.6g}", f"{np.percentile(v, 90):.6g}", v.size])
    return buf.getvalue()


def gains_rows(kind: str, data: dict) -> list[dict]:
    """PACP's gain over each baseline at each point (ratio of means), with the paper's where it reports one."""
    spec = SWEEPS[kind]
    paper = {(v, m, b): (g, q) for (k, v, m, b, g, q) in PAPER_GAINS if k == kind}
    rows = []
    for value in spec.values:
        for metric in METRICS:
            for base in BASELINES:
                g = gain_pct(data[(value, "PACP", metric)].mean(), data[(value, base, metric)].mean())
                pg, quote = paper.get((value, metric, base), (None, ""))
                rows.append({"sweep": kind, "value": value, "metric": metric, "baseline": base,
                             "measured_gain_pct": g, "paper_gain_pct": pg, "paper_quote": quote})
    return rows


def gains_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    wr.writeheader()
    for r in rows:
        wr.writerow({**r, "measured_gain_pct": "" if r["measured_gain_pct"] is None else f"{r['measured_gain_pct']:.3f}",
                     "paper_gain_pct": "" if r["paper_gain_pct"] is None else r["paper_gain_pct"]})
    return buf.getvalue()


def render_sweep(kind: str, data: dict, rows: list[dict], seeds: int) -> bytes:
    """Utility and throughput against the swept parameter, mean ± std bands, paper gains annotated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = SWEEPS[kind]
    x = np.array(spec.values, float)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), dpi=130)
    styles = {"PACP": ("C3", "o"), "DMDDA": ("C0", "s"), "FTS": ("C2", "^"), "No Fusion": ("0.4", "x")}
    for ax, metric in zip(axes, METRICS):
        for scheme in SCHEMES:
            m = np.array([data[(v, scheme, metric)].mean() for v in spec.values])
            sd = np.array([data[(v, scheme, metric)].std() for v in spec.values])
            colour, marker = styles[scheme]
            ax.plot(x, m, marker=marker, color=colour, label=scheme, ms=4)
            ax.fill_between(x, m - sd, m + sd, color=colour, alpha=0.15, lw=0)
        ax.set_xlabel(spec.label)
        ax.set_ylabel("utility U_sum (Eq. 13)" if metric == "utility" else "throughput Σ d (Mbit/s)")
        ax.grid(alpha=0.3)
        notes = [
            f"{r['baseline']} @ {r['value']:g}: measured {r['measured_gain_pct']:+.1f}%, paper +{r['paper_gain_pct']:.2f}%"
            for r in rows if r["metric"] == metric and r["paper_gain_pct"] is not None and r["measured_gain_pct"] is not None
        ]
        if notes:
            ax.text(0.02, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=6.5, va="bottom",
                    bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
    axes[0].legend(fontsize=7)
    fig.suptitle(f"sweep '{kind}': mean ± std over {seeds} seeded scenarios", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
