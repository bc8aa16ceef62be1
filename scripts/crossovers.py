#!/usr/bin/env python
"""Where one codec's R-D curve crosses another's in a ``pacp eval`` run, and both curves' values at chosen rates.

    .venv/bin/python scripts/crossovers.py results/kodak/rd.json [--codec mae] [--anchor jpeg] [--at 0.29 1.0]

For PSNR and MS-SSIM (dB), each codec's mean curve (one point per setting, as
in ``pacp eval``) is interpolated in log bpp with a piecewise cubic Hermite
(pchip) fit, the same kind of fit as the BD-rates (``pacp_eval.bd``). Over the
range both curves cover, the script prints the rates at which the codec's
curve crosses the anchor's, which of the two is ahead between them, and both
curves at each ``--at`` rate (and at the codec's highest rate) that lies in
that range.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from compare_rd import METRICS, mean_curve
from scipy.interpolate import PchipInterpolator

#: points per natural-log unit of bpp at which the difference of the curves is sampled
GRID_PER_LOG_UNIT = 2000


def fit(curve: list[dict], key: str) -> tuple[PchipInterpolator, float, float]:
    """pchip fit of ``key`` against log bpp, and the curve's bpp range."""
    points = sorted((m["bpp"], m[key]) for m in curve)
    if len(points) < 2 or points[0][0] <= 0:
        raise SystemExit(f"a {key} curve needs two or more points at positive bpp, got {points}")
    bpp, value = np.array(points).T
    return PchipInterpolator(np.log(bpp), value), float(bpp[0]), float(bpp[-1])


def sides(diff: np.ndarray) -> np.ndarray:
    """+1 where the codec is ahead, -1 where the anchor is; a point where both are equal takes the side before it.

    All zeros where the two curves are the same.
    """
    side = np.sign(diff)
    known = np.flatnonzero(side)
    if known.size == 0:
        return side
    last_known = np.maximum.accumulate(np.where(side != 0, np.arange(side.size), -1))
    return np.where(last_known >= 0, side[np.maximum(last_known, 0)], side[known[0]])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rd", help="rd.json of a pacp eval run holding both codecs")
    p.add_argument("--codec", default="mae", help="codec to test (default: mae)")
    p.add_argument("--anchor", default="jpeg", help="codec to compare with (default: jpeg)")
    p.add_argument("--at", type=float, nargs="*", default=[], metavar="BPP", help="rates at which to print both curves")
    args = p.parse_args()
    codec, anchor = mean_curve(args.rd, args.codec), mean_curve(args.rd, args.anchor)
    for key, label in METRICS:
        (f, f_lo, f_hi), (g, g_lo, g_hi) = fit(codec, key), fit(anchor, key)
        lo, hi = max(f_lo, g_lo), min(f_hi, g_hi)
        if lo >= hi:
            print(f"{label}: the curves share no range of rates ({args.codec} {f_lo:.3f}-{f_hi:.3f} bpp, "
                  f"{args.anchor} {g_lo:.3f}-{g_hi:.3f})")
            continue
        x = np.linspace(np.log(lo), np.log(hi), max(2, int(GRID_PER_LOG_UNIT * np.log(hi / lo))))
        diff = f(x) - g(x)
        side = sides(diff)
        cross = np.flatnonzero(side[1:] != side[:-1])
        roots = x[cross] - diff[cross] * (x[cross + 1] - x[cross]) / (diff[cross + 1] - diff[cross])
        at = ", ".join(f"{np.exp(r):.3f}" for r in roots)
        crossing = f"crosses {args.anchor} at {at} bpp" if at else f"does not cross {args.anchor}"
        ahead = [args.codec if d > 0 else args.anchor if d < 0 else "neither" for d in side[np.r_[0, cross + 1]]]
        print(f"{label}: both cover {lo:.3f}-{hi:.3f} bpp; {args.codec} {crossing}; "
              f"ahead from the low end: {' then '.join(ahead)}")
        for bpp in sorted({*args.at, f_hi}):
            if not lo <= bpp <= hi:
                print(f"  {bpp:.3f} bpp: outside the range both cover")
                continue
            a, b = float(f(np.log(bpp))), float(g(np.log(bpp)))
            print(f"  {bpp:.3f} bpp: {args.codec} {a:.2f}, {args.anchor} {b:.2f} ({a - b:+.2f})")


if __name__ == "__main__":
    from pacp_codec.cli import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
