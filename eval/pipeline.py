"""``pacp pipeline``: scenario → allocation → each sender's codec → each receiver's decoder, for PACP and the baselines.

    pacp pipeline [--scenario v2v_sidelink] [--out DIR] [--frames VIDEO|FOLDER] [--exact] [--lut lut.json]
                  [--checkpoint M] [--threads 1]
        -> DIR/pipeline.json, DIR/pipeline.csv, DIR/pipeline.png, DIR/links/METHOD/tx{i}_rx{j}_cam{c}.pacp

The chain the paper is about, closed and measured with real files:

1. The scenario must be **codec-coupled** (``compression.ratios: codec``, a
   ``cameras`` section): its r_min and r_max are the ratio range of the codec's
   λ table (the scenario's, or ``--lut``), checked against the model, so every
   ratio an allocation decides is one the codec produces. A paper-reading
   scenario (r in the paper's (0.3, 0.95), far above what a learned codec makes
   of a camera frame) is refused with a one-line error.
2. The scenario is optimised by PACP (Algorithm 2, knapsack P_{1-2}) and by
   each baseline (DMDDA, FTS, No Fusion) on the same instance; every
   allocation is verified against every constraint (a ratio outside the table
   is a violation).
3. Each sender i of a chosen link i→j codes its cameras' frames: camera c shows
   frame ``i · count + c`` of ``--frames`` (a video, frames spaced evenly over
   it; or a folder of images; default: the bundled dash-camera samples, in name
   order and repeated), fitted to the camera size
   (:mod:`pacp_eval.camera`). The link's budget per frame interval is
   u_ij · T bits, shared equally by the ``count`` frames (each at the link's
   ratio r_ij = u_ij / A_i). Each frame is coded by
   :func:`pacp_codec.rate_control.compress_to_budget`, so that **no frame
   exceeds its share**: exact mode (``--exact``) takes the largest λ whose file
   fits, within 3 % under the share; table mode (default) encodes at the
   table's λ = G(r) and corrects from the measured size when that is over.
4. The receiver j decodes every file; per link the pipeline reports (and
   writes to ``pipeline.json`` and ``pipeline.csv``) the budget
   ``allocated_bits`` = u_ij · T, the channel's ``channel_bits`` = C_ij · T,
   ``achieved_bits`` = 8 · bytes of the link's whole files, ``fits`` =
   achieved ≤ C_ij · T (measured directly on the frames as sent), the table's λ
   for r_ij and the λ coded, PSNR and MS-SSIM of the decoded frames (means over
   the link's frames), and ``clamped`` (the ratio lies outside the table: never,
   in a codec-coupled scenario).
5. Per method, what the receivers actually get: links, frames, total air bits
   per frame interval, the priority-weighted mean PSNR and MS-SSIM of the
   received frames (weights P_ij of the method's allocation), and the paper's
   utility (Eq. (13)): the measured counterpart of the utility comparison.
   ``pipeline.png`` plots, per link, budget against achieved bits and PSNR
   against budget, coloured by method.

Bad input (a scenario that is not codec-coupled or whose cameras or channel are
missing or contradictory, a table from another model, frames that cannot be
read) is a one-line error before anything is written; every output is written
atomically once every link is done.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

FORMAT = "pacp-pipeline/2"
METHODS = ("PACP", "DMDDA", "FTS", "No Fusion")
COLOURS = {"PACP": "C3", "DMDDA": "C0", "FTS": "C2", "No Fusion": "0.4"}
CSV_FIELDS = (
    "method", "tx", "rx", "distance", "C", "u", "r", "P", "allocated_bits", "channel_bits", "achieved_bits",
    "fill", "fits", "within_budget", "reached", "clamped", "lmbda_table", "lmbda", "psnr", "ms_ssim", "encodes", "files",
)
UNITS = {
    "distance": "m", "C": "Mbit/s (one sub-channel)", "u": "Mbit/s (the link's compressed rate)",
    "r": "1 (u / A_i: compressed / raw bits of the sender's frames)", "P": "1 (the link's priority in its allocation)",
    "allocated_bits": "bit (u * T: the link's budget per frame interval)",
    "channel_bits": "bit (C * T: what the sub-channel carries per frame interval)",
    "achieved_bits": "bit (8 * bytes of the link's .pacp files, one per camera, headers included)",
    "fill": "1 (achieved_bits / allocated_bits)", "frame_interval": "s",
    "lmbda_table": "1 (G(r) of the scenario's lambda table)", "lmbda": "1 (geometric mean of the lambdas coded in the link's files)",
    "psnr": "dB (RGB, peak 255; mean over the link's frames)", "ms_ssim": "1 (mean over the link's frames)",
    "air_bits": "bit per frame interval (sum of achieved_bits over a method's links)",
    "encode_s": "s per frame (rate control: every encode of the frame)", "decode_s": "s per frame",
}


def _csv(rows: list[dict]) -> str:
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({**row, "files": " ".join(row["files"])})
    return buf.getvalue()


def _weighted(values: list, weights: list[float], nd: int) -> float | None:
    """Σ w v / Σ w over the values that exist, rounded to ``nd`` places; None when there are none."""
    pairs = [(v, w) for v, w in zip(values, weights) if v is not None and math.isfinite(v)]
    total = sum(w for _, w in pairs)
    return round(sum(v * w for v, w in pairs) / total, nd) if pairs and total > 0 else None


def render(doc: dict) -> bytes:
    """``pipeline.png``: per link, budget against achieved bits (left) and PSNR against budget (right), by method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4), dpi=130)
    markers = {"PACP": "o", "DMDDA": "s", "FTS": "^"}
    seen: list[float] = []
    for name, method in doc["methods"].items():
        links = method["links"]
        if not links:
            continue
        budget = [l["allocated_bits"] / 1e6 for l in links]
        achieved = [l["achieved_bits"] / 1e6 for l in links]
        channel = [l["channel_bits"] / 1e6 for l in links]
        seen += budget + achieved + channel
        colour, marker = COLOURS.get(name, "k"), markers.get(name, "o")
        ax1.scatter(budget, achieved, s=26, color=colour, marker=marker, alpha=0.75, label=f"{name} ({len(links)} links)", zorder=3)
        ax1.scatter(budget, channel, s=30, marker="_", color=colour, zorder=2)
        ax2.scatter(budget, [l["psnr"] for l in links], s=26, color=colour, marker=marker, alpha=0.75, label=name, zorder=3)
    lo, top = (min(seen), max(seen)) if seen else (0.0, 1.0)
    pad = 0.05 * (top - lo or top or 1.0)
    ax1.plot([lo - pad, top + pad], [lo - pad, top + pad], color="0.5", lw=0.8, ls="--", zorder=1, label="achieved = budget")
    ax1.set_xlim(lo - pad, top + pad)
    ax1.set_ylim(lo - pad, top + pad)
    ax1.set_xlabel("budget u·T (Mbit per frame interval)")
    ax1.set_ylabel("achieved bits, whole files (Mbit); dash: channel C·T")
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
    ax2.set_xlabel("budget u·T (Mbit per frame interval)")
    ax2.set_ylabel("PSNR of the received frames (dB)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.suptitle(f"{doc['scenario']['name']}: {doc['mode']} mode, {doc['cameras']['count']} cameras of "
                 f"{doc['cameras']['width_px']}x{doc['cameras']['height_px']}, T = {doc['frame_interval']:g} s", fontsize=9)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def run_pipeline(scenario, out: Path, *, checkpoint=None, precision: str = "auto", lut=None, exact: bool = False,
                 threads: int = 1, frames=None, progress=None) -> dict:
    """Runs the pipeline on ``scenario`` (a YAML path) and writes ``out``/pipeline.json, pipeline.csv, pipeline.png
    and every link's files atomically once every link is done; returns the pipeline.json record.

    ``lut`` replaces the scenario's λ table, ``frames`` is the cameras' source (a video or a folder; None: the
    bundled samples), ``progress`` (optional) is called with a line of text after each link.
    """
    import warnings

    import numpy as np

    from pacp_codec.codec import Codec
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import atomic_write_bytes, atomic_write_text, recorded_path, recorded_paths
    from pacp_codec.metrics import ms_ssim, psnr
    from pacp_codec.rate_control import BUDGET_TOLERANCE, compress_to_budget, load_table_for
    from pacp_codec.runtime import torch_threads
    from pacp_optimizer.algorithm import pacp
    from pacp_optimizer.baselines import BASELINES
    from pacp_optimizer.output import json_bytes, json_number, reading_params
    from pacp_optimizer.problem import build_problem
    from pacp_optimizer.scenario import load_scenario
    from pacp_optimizer.verify import verify

    from .camera import camera_frames

    t_start = time.perf_counter()
    scn = load_scenario(scenario, table=lut)
    cm, cams = scn.compression, scn.cameras
    if cm.ratios != "codec":
        raise ConfigError(
            f"{scn.source or scn.name}: pacp pipeline needs a codec-coupled scenario (compression.ratios: codec, with a "
            f"λ table and a cameras section); this one reads ratios the paper's way, r in [{cm.r_min:g}, {cm.r_max:g}], "
            "which no learned codec produces for a camera frame (try --scenario v2v_sidelink)")
    codec = Codec.from_checkpoint(checkpoint, precision)
    table = load_table_for(codec, cm.table)  # the model check: a table from another model is refused here
    problem = build_problem(scn)
    allocations = {"PACP": pacp(problem)}
    for name, solve in BASELINES.items():
        allocations[name] = solve(problem)
    for name, alloc in allocations.items():
        verify(problem, alloc, gate=name == "PACP")
    T = scn.frame_interval_s
    images, names = camera_frames(frames, problem.n * cams.count, cams.width_px, cams.height_px)
    lo, hi = table.ratio_range

    coded: dict[tuple, tuple] = {}  # (sender, camera, share) -> (result, decoded, psnr, ms-ssim, decode s)
    methods, rows, files = {}, [], {}
    unreachable = 0
    with torch_threads(threads), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MS-SSIM is undefined")  # small test cameras: reported as null
        for name, alloc in allocations.items():
            links = []
            for l in np.flatnonzero(alloc.s):
                i, j = int(problem.tx[l]), int(problem.rx[l])
                u, r = float(alloc.u[l]), float(alloc.r[l])
                allocated = u * 1e6 * T
                share = int(allocated // (8 * cams.count))  # bytes per frame: the link's budget shared equally
                per_frame, link_files = [], []
                for c in range(cams.count):
                    k = i * cams.count + c
                    key = (i, c, share)
                    if key not in coded:
                        res = compress_to_budget(codec, images[k], share, exact=exact, lut=table)
                        t0 = time.perf_counter()
                        decoded = codec.decompress(res.data)
                        dt = time.perf_counter() - t0
                        coded[key] = (res, decoded, psnr(images[k], decoded), ms_ssim(images[k], decoded), dt)
                    res, _, p_db, ssim, dt = coded[key]
                    fname = f"links/{name.replace(' ', '_')}/tx{i}_rx{j}_cam{c}.pacp"
                    files[fname] = res.data
                    link_files.append(fname)
                    per_frame.append({
                        "camera": c, "frame": names[k], "budget_bits": 8 * share, "achieved_bits": 8 * res.size,
                        "lmbda": json_number(res.lmbda, 12), "encodes": res.encodes, "fits": res.fits,
                        "reached": res.reached, "psnr": json_number(p_db, 4), "ms_ssim": json_number(ssim, 6),
                        "encode_s": json_number(res.seconds, 4), "decode_s": json_number(dt, 4),
                    })
                achieved = sum(f["achieved_bits"] for f in per_frame)
                channel = float(problem.C[l]) * 1e6 * T
                reached = all(f["reached"] for f in per_frame)
                unreachable += not all(f["fits"] for f in per_frame)
                lmbdas = [f["lmbda"] for f in per_frame]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    lmbda_table = table.lmbda_for_ratio(r)
                link = {
                    "method": name, "tx": i, "rx": j, "distance": json_number(problem.distance[l], 3),
                    "C": json_number(problem.C[l]), "u": json_number(u), "r": json_number(r, 12), "P": json_number(alloc.P[l]),
                    "allocated_bits": json_number(allocated, 1), "channel_bits": json_number(channel, 1),
                    "achieved_bits": achieved, "fill": json_number(achieved / allocated, 6),
                    "fits": achieved <= channel, "within_budget": achieved <= allocated, "reached": reached,
                    "clamped": not (lo * (1 - 1e-9) <= r <= hi * (1 + 1e-9)),
                    "lmbda_table": json_number(lmbda_table, 12),
                    "lmbda": json_number(math.exp(sum(math.log(v) for v in lmbdas) / len(lmbdas)), 12),
                    "psnr": json_number(np.mean([f["psnr"] for f in per_frame]), 4),
                    "ms_ssim": (None if any(f["ms_ssim"] is None for f in per_frame)
                                else json_number(np.mean([f["ms_ssim"] for f in per_frame]), 6)),
                    "encodes": sum(f["encodes"] for f in per_frame), "files": link_files, "frames": per_frame,
                }
                links.append(link)
                rows.append(link)
                if progress is not None:
                    progress(f"{name} {i}→{j}: {achieved / 1e3:.1f} of {allocated / 1e3:.1f} kbit, PSNR {link['psnr']:.2f} dB")
            weights = [l["P"] for l in links]
            spread = [l["lmbda_table"] for l in links]
            methods[name] = {
                "solver": alloc.solver, "utility": json_number(alloc.utility), "links": links,
                "summary": {
                    "links": len(links), "frames": len(links) * cams.count,
                    "air_bits": sum(l["achieved_bits"] for l in links),
                    "allocated_bits": json_number(sum(l["allocated_bits"] for l in links), 1),
                    "psnr_weighted": _weighted([l["psnr"] for l in links], weights, 4),
                    "ms_ssim_weighted": _weighted([l["ms_ssim"] for l in links], weights, 6),
                    "psnr_mean": json_number(np.mean([l["psnr"] for l in links]), 4) if links else None,
                    "lmbda_range": [json_number(min(spread), 12), json_number(max(spread), 12)] if links else None,
                    "fits": sum(l["fits"] for l in links), "within_budget": sum(l["within_budget"] for l in links),
                    "reached": sum(l["reached"] for l in links), "clamped": sum(l["clamped"] for l in links),
                    "utility": json_number(alloc.utility),
                },
            }

    frames_coded = [v[0] for v in coded.values()]
    doc = {
        "format": FORMAT,
        "scenario": {"name": scn.name, "source": recorded_paths(scn.source), "seed": scn.seed},
        "ratios": cm.ratios,
        "params": reading_params(problem),
        "model": {"model_id": codec.model_id.hex(), "checkpoint": recorded_path(codec.checkpoint_path)},
        "mode": "exact" if exact else "table",
        "tolerance": BUDGET_TOLERANCE if exact else None,
        "lut": {"path": recorded_paths(table.info.get("path")), "model_id": table.model_id,
                "ratio_range": [json_number(lo, 12), json_number(hi, 12)],
                "lmbda_range": [json_number(v, 12) for v in table.lmbda_range]},
        "frames": {"source": recorded_path(frames) if frames is not None else "bundled samples (samples/dashcam_*.png)",
                   "names": names},
        "cameras": {"count": cams.count, "width_px": cams.width_px, "height_px": cams.height_px},
        "frame_interval": T,
        "A_Mbit_per_s": json_number(scn.A_Mbit_per_s),
        "definitions": {
            "frames": "sender i's camera c codes frame i * count + c of the source, fitted to the camera size",
            "allocated_bits": "u * T: the link's budget per frame interval, shared equally by its cameras' frames",
            "achieved_bits": "8 * bytes of the link's whole .pacp files (one per camera)",
            "fits": "achieved_bits <= channel_bits = C * T: the frames as sent fit the sub-channel in one frame interval",
            "within_budget": "achieved_bits <= allocated_bits (every frame at most its share: the rate control never exceeds)",
            "reached": "every frame within the tolerance under its share (exact mode: 3 %)",
            "clamped": "r outside the lambda table's ratio range (never in a codec-coupled scenario)",
            "psnr_weighted": "sum over links of P * psnr / sum of P (P from the method's allocation)",
        },
        "units": UNITS,
        "allocation": {"candidate_links": problem.m, "feasible_links": int(problem.feasible.sum()), "K": problem.K},
        "links": methods["PACP"]["links"],
        "methods": methods,
        "timing": {
            "frames_coded": len(frames_coded),
            "encode_s_per_frame": json_number(np.mean([r.seconds for r in frames_coded]), 4) if frames_coded else None,
            "encodes_per_frame": json_number(np.mean([r.encodes for r in frames_coded]), 3) if frames_coded else None,
            "decode_s_per_frame": json_number(np.mean([v[4] for v in coded.values()]), 4) if coded else None,
            "total_s": None,
        },
    }
    if unreachable:
        warnings.warn(f"{unreachable} link(s) have a frame whose smallest file is above its share of the budget "
                      "(frames unlike the λ table's); flagged within_budget = false", stacklevel=2)
    png = render(doc)
    doc["timing"]["total_s"] = json_number(time.perf_counter() - t_start, 3)
    for name, data in files.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / name, data)
    atomic_write_text(out / "pipeline.csv", _csv(rows))
    atomic_write_bytes(out / "pipeline.png", png)
    atomic_write_bytes(out / "pipeline.json", json_bytes(doc))
    return doc
