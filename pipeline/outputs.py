"""What ``pacp pipeline`` writes beside ``pipeline.json``: the record's format, units and definitions, the CSV rows
(one per link) and the plot ``pipeline.png``."""

from __future__ import annotations

import csv
import io
import math

FORMAT = "pacp-pipeline/2"
COLOURS = {"PACP": "C3", "DMDDA": "C0", "FTS": "C2", "No Fusion": "0.4"}
MARKERS = {"PACP": "o", "DMDDA": "s", "FTS": "^"}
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
DEFINITIONS = {
    "frames": "sender i's camera c codes frame i * count + c of the source, fitted to the camera size",
    "allocated_bits": "u * T: the link's budget per frame interval, shared equally by its cameras' frames",
    "achieved_bits": "8 * bytes of the link's whole .pacp files (one per camera)",
    "fits": "achieved_bits <= channel_bits = C * T: the frames as sent fit the sub-channel in one frame interval",
    "within_budget": "achieved_bits <= allocated_bits (every frame at most its share: the rate control never exceeds)",
    "reached": "every frame within the tolerance under its share (exact mode: 3 %)",
    "clamped": "r outside the lambda table's ratio range (never in a codec-coupled scenario)",
    "psnr_weighted": "sum over links of P * psnr / sum of P (P from the method's allocation)",
}


def links_csv(rows: list[dict]) -> str:
    """``pipeline.csv``: one row per link of every method, the fields :data:`CSV_FIELDS`, files space-separated."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({**row, "files": " ".join(row["files"])})
    return buf.getvalue()


def weighted_mean(values: list, weights: list[float], nd: int) -> float | None:
    """Σ w v / Σ w over the values that exist, rounded to ``nd`` places; None when there are none."""
    pairs = [(v, w) for v, w in zip(values, weights) if v is not None and math.isfinite(v)]
    total = sum(w for _, w in pairs)
    return round(sum(v * w for v, w in pairs) / total, nd) if pairs and total > 0 else None


def _scatter_methods(doc: dict, ax1, ax2) -> list[float]:
    """Each method's links on both axes; returns every value plotted on the left (Mbit), for its limits."""
    seen: list[float] = []
    for name, method in doc["methods"].items():
        links = method["links"]
        if not links:
            continue
        budget = [l["allocated_bits"] / 1e6 for l in links]
        achieved = [l["achieved_bits"] / 1e6 for l in links]
        channel = [l["channel_bits"] / 1e6 for l in links]
        seen += budget + achieved + channel
        colour, marker = COLOURS.get(name, "k"), MARKERS.get(name, "o")
        ax1.scatter(budget, achieved, s=26, color=colour, marker=marker, alpha=0.75, label=f"{name} ({len(links)} links)", zorder=3)
        ax1.scatter(budget, channel, s=30, marker="_", color=colour, zorder=2)
        ax2.scatter(budget, [l["psnr"] if l["psnr"] is not None else float("nan") for l in links], s=26, color=colour, marker=marker, alpha=0.75, label=name, zorder=3)
    return seen


#: Line styles and markers of the codecs in the delivered-quality panels.
CODEC_STYLES = {"mae": ("-", "o"), "mae-adapted": ("-", "*"), "avif": ("--", "s"), "webp": ("-.", "^"),
                "jpeg": (":", "v"), "jxl": ("--", "D"), "jpeg-cv": (":", "x")}


def _delivered_panels(doc: dict, ax3, ax4) -> None:
    """Delivered P-weighted PSNR per method × codec over every interval (bars, left) and per interval (lines, right)."""
    methods = [m for m, per in doc["delivered"].items() if any(v["frames"] for v in per.values())]
    codecs = doc["codecs"]
    width = 0.8 / max(len(codecs), 1)
    for k, codec in enumerate(codecs):
        values = [doc["delivered"][m][codec]["psnr_weighted"] or 0.0 for m in methods]
        ax3.bar([i + (k - (len(codecs) - 1) / 2) * width for i in range(len(methods))], values, width,
                label=codec, hatch=["", "//", "..", "xx", "\\\\", "--"][k % 6], color=[COLOURS.get(m, "k") for m in methods],
                alpha=0.55 + 0.45 * (k == 0), edgecolor="k", linewidth=0.4)
    ax3.set_xticks(range(len(methods)), methods)
    top = [v["psnr_weighted"] for m in methods for v in doc["delivered"][m].values() if v["psnr_weighted"]]
    if top:
        ax3.set_ylim(min(top) - 2, max(top) + 1)
    ax3.set_ylabel("delivered PSNR, P-weighted (dB)")
    ax3.set_title("over every interval; bars: codecs in order " + ", ".join(codecs), fontsize=8)
    ax3.grid(alpha=0.3, axis="y")
    for m in methods:
        for codec in codecs:
            line, marker = CODEC_STYLES.get(codec, ("-", "o"))
            ys = [e["methods"][m]["codecs"][codec]["psnr_weighted"] for e in doc["intervals"]]
            ax4.plot(range(len(ys)), [y if y is not None else float("nan") for y in ys], ls=line, marker=marker,
                     markersize=3, color=COLOURS.get(m, "k"), label=f"{m} {codec}")
    ax4.set_xlabel("frame interval")
    ax4.set_ylabel("delivered PSNR, P-weighted (dB)")
    ax4.legend(fontsize=6, ncol=2)
    ax4.grid(alpha=0.3)


def render(doc: dict) -> bytes:
    """``pipeline.png``: per link of the first interval, budget against achieved bits and PSNR against budget, by
    method (top); the delivered quality per method × codec over every interval and per interval (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ((ax1, ax2), (ax3, ax4)) = plt.subplots(2, 2, figsize=(11, 8.8), dpi=130)
    _delivered_panels(doc, ax3, ax4)
    seen = _scatter_methods(doc, ax1, ax2)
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
                 f"{doc['cameras']['width_px']}x{doc['cameras']['height_px']}, T = {doc['frame_interval']:g} s, "
                 f"{len(doc['intervals'])} interval(s); top: the first interval, codec {doc['codecs'][0]}", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
