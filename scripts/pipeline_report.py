#!/usr/bin/env python
"""The figures of a ``pacp pipeline`` run over intervals, read from its ``pipeline.json``; prints them.

    .venv/bin/python scripts/pipeline_report.py out/pipeline/pipeline.json [--against mae]

Everything printed is computed from the record's ``records`` (one per coded
frame), ``delivered``, ``intervals`` and ``update``; nothing is measured here:

* per method × codec: frames sent of frames coded, P-weighted PSNR and MS-SSIM
  of the frames received, fill, encodes per frame (all, and after the first
  interval), encode and decode seconds per frame;
* where ``--against`` (the learned codec, default ``mae``) wins and loses: for
  each other codec, over the frame slots both sent (same interval, method, link
  and camera, so the same budget), how many the learned codec decodes at a
  higher PSNR and MS-SSIM, and the mean differences, split at the median
  budget (bits per pixel) into the smaller and the larger half;
* the optimiser's seconds per interval (building the instance included where
  the record says so) and, with an update, each method's break-even interval.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def _fmt(value, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def delivered_table(doc: dict) -> None:
    """Per method × codec: what the receivers got over every interval."""
    print(f"{'method':8} {'codec':12} {'sent':>9} {'PSNR_P':>7} {'MSSSIM_P':>8} {'fill':>6} {'enc/fr':>6} "
          f"{'enc/fr>0':>8} {'enc s':>6} {'dec s':>6}")
    for method, per in doc["delivered"].items():
        for codec, d in per.items():
            if not d["frames"]:
                continue
            print(f"{method:8} {codec:12} {d['frames_sent']:>4}/{d['frames']:<4} {_fmt(d['psnr_weighted'], '7.2f')} "
                  f"{_fmt(d['ms_ssim_weighted'], '8.4f')} {_fmt(d['fill'], '6.3f')} {_fmt(d['encodes_per_frame'], '6.3f')} "
                  f"{_fmt(d['encodes_per_frame_after_first'], '8.3f')} {_fmt(d['encode_s_per_frame'], '6.3f')} "
                  f"{_fmt(d['decode_s_per_frame'], '6.3f')}")


def _slots(doc: dict, codec: str) -> dict[tuple, dict]:
    return {(f["interval"], f["method"], f["tx"], f["rx"], f["camera"]): f for f in doc["records"]
            if f["codec"] == codec and f["sent"]}


def _half(pairs: list[tuple[dict, dict]], label: str, pixels: int) -> str:
    if not pairs:
        return f"{label}: none"
    dp = [a["psnr"] - b["psnr"] for a, b in pairs]
    both = [(a, b) for a, b in pairs if a["ms_ssim"] is not None and b["ms_ssim"] is not None]
    ds = [a["ms_ssim"] - b["ms_ssim"] for a, b in both]
    bpp = [a["budget_bits"] / pixels for a, _ in pairs]
    return (f"{label} ({min(bpp):.3f}-{max(bpp):.3f} bpp, {len(pairs)} frames): PSNR higher on {sum(d > 0 for d in dp)}, "
            f"mean {statistics.mean(dp):+.2f} dB; MS-SSIM higher on {sum(d > 0 for d in ds)} of {len(ds)}"
            + (f", mean {statistics.mean(ds):+.4f}" if ds else ""))


def wins_and_losses(doc: dict, against: str) -> None:
    """``against`` against every other codec on the frame slots both sent, split at the median budget."""
    mine = _slots(doc, against)
    pixels = doc["cameras"]["width_px"] * doc["cameras"]["height_px"]
    for codec in doc["codecs"]:
        if codec == against:
            continue
        other = _slots(doc, codec)
        pairs = sorted(((mine[k], other[k]) for k in mine.keys() & other.keys()), key=lambda p: p[0]["budget_bits"])
        if not pairs:
            print(f"{against} vs {codec}: no frame slot both sent")
            continue
        mid = len(pairs) // 2
        print(f"{against} vs {codec}: {_half(pairs[:mid], 'smaller budgets', pixels)}")
        print(f"{' ' * len(against)}    {' ' * len(codec)}  {_half(pairs[mid:], 'larger budgets', pixels)}")
        only = len(mine.keys() - other.keys()), len(other.keys() - mine.keys())
        if any(only):
            print(f"  sent by {against} only: {only[0]}, by {codec} only: {only[1]}")


def main() -> None:
    """Reads the record named on the command line and prints its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("record", type=Path, help="a pipeline.json")
    ap.add_argument("--against", default="mae", help="the codec compared with every other one (default mae)")
    args = ap.parse_args()
    doc = json.loads(args.record.read_text())
    cams = doc["cameras"]
    print(f"{doc['scenario']['name']}: {len(doc['intervals'])} intervals, {doc['mode']} mode, {cams['count']} camera(s) "
          f"of {cams['width_px']}x{cams['height_px']}, codecs {', '.join(doc['codecs'])}")
    delivered_table(doc)
    wins_and_losses(doc, args.against)
    opt = [e["optimiser_s"] for e in doc["intervals"]]
    print(f"optimiser: {statistics.mean(opt):.3f} s per interval (min {min(opt):.3f}, max {max(opt):.3f}); "
          f"whole run {doc['timing']['total_s']:.0f} s")
    for method, m in doc.get("update", {}).get("methods", {}).items():
        even = m["break_even_interval"]
        print(f"update on {method}: bits per interval {m['update_bits_per_interval']}, all links adapted from interval "
              f"{m['all_adapted_from']}, summed gain {m['cumulative_gain_db']} dB, break-even interval "
              f"{'not within the run' if even is None else even} (0-based)")


if __name__ == "__main__":
    main()
