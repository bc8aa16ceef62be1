#!/usr/bin/env python
"""BD-rate of one codec between two ``pacp eval`` runs, e.g. a new model against the previous one.

    .venv/bin/python scripts/compare_rd.py OLD/rd.json NEW/rd.json [--codec mae]

Prints, for PSNR and MS-SSIM (dB), the BD-rate and BD-quality of NEW's curve
against OLD's (mean points per setting, as in ``pacp eval``; same method,
``pacp_eval.bd``), with the fit's note when the curves share less than 75 %
of their range.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pacp_eval.bd import bd_delta

METRICS = (("psnr", "PSNR"), ("ms_ssim_db", "MS-SSIM (dB)"))


def mean_curve(path: str, codec: str) -> list[dict]:
    try:
        record = json.loads(Path(path).read_text())
        return record["codecs"][codec]["mean"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"{path}: no '{codec}' curve in a pacp eval rd.json ({exc})") from None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", help="rd.json of the anchor run")
    p.add_argument("new", help="rd.json of the tested run")
    p.add_argument("--codec", default="mae", help="codec name in both files (default: mae)")
    args = p.parse_args()
    old, new = mean_curve(args.old, args.codec), mean_curve(args.new, args.codec)
    for key, label in METRICS:
        d = bd_delta([m["bpp"] for m in old], [m[key] for m in old], [m["bpp"] for m in new], [m[key] for m in new])
        note = f"  ({d['note']})" if d["note"] else ""
        print(f"{label:<13} {args.codec} new vs old: BD-rate {d['bd_rate']:+.1f} %, BD-quality {d['bd_quality']:+.2f} dB{note}")


if __name__ == "__main__":
    from pacp_codec.cli import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
