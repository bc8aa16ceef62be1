"""``pacp compare A/rd.json B/rd.json [--codec mae] [--anchor-codec NAME]``: BD-rate of a codec between two ``pacp eval`` runs.

Prints, for PSNR and MS-SSIM (dB), the BD-rate and BD-quality of B's curve
against A's (:func:`pacp_eval.compare.compare_runs`), with the fit's note when
the curves share less than 75 % of their range. ``--anchor-codec`` takes A's
curve of another codec (B's MAE against A's JPEG, say, when B ran the MAE
alone on the same images).
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("anchor", metavar="A", help="rd.json of the anchor run (e.g. the previous model)")
    p.add_argument("test", metavar="B", help="rd.json of the tested run")
    p.add_argument("--codec", default="mae", help="codec name in both files (default: mae)")
    p.add_argument("--anchor-codec", metavar="NAME", help="codec of A to compare against (default: --codec)")


def run(args: argparse.Namespace) -> int:
    from pacp_eval.compare import compare_runs

    anchor = args.anchor_codec or args.codec
    for d in compare_runs(args.anchor, args.test, args.codec, anchor):
        note = f"  ({d['note']})" if d["note"] else ""
        rate = "n/a" if d["bd_rate"] != d["bd_rate"] else f"{d['bd_rate']:+.1f} %"
        quality = "n/a" if d["bd_quality"] != d["bd_quality"] else f"{d['bd_quality']:+.2f} dB"
        print(f"{d['label']:<13} {args.codec} of B vs {anchor} of A: BD-rate {rate}, BD-quality {quality}{note}")
    return 0
