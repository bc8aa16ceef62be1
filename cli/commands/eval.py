"""``pacp eval --data DIR --out OUT/``: R-D evaluation of the MAE against classical codecs.

Writes rd.json, rd.csv, rd_psnr.png, rd_msssim.png and report.html into OUT
(:func:`pacp_eval.folder.evaluate_folder`; docs/evaluation.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pacp_eval.folder import CODEC_NAMES

from ..arguments import add_model_arguments, add_threads_argument


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="folder of images (PNG, JPEG, ...; any sizes, greyscale allowed)")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    add_model_arguments(p)
    p.add_argument("--factorized", action="store_true",
                   help="code the MAE without its context tables (format version 2): the same pixels, the bits the "
                        "context coder saves")
    p.add_argument("--limit", type=int, help="evaluate only the first N images (in name order)")
    p.add_argument("--codecs", nargs="+", metavar="NAME",
                   help=f"codecs to run (default: all available): {', '.join(CODEC_NAMES)}")
    p.add_argument("--lmbdas", nargs="+", type=float, metavar="L",
                   help="λ values for the MAE (default: 8 spanning the model's trained range, log-spaced)")
    p.add_argument("--reference", metavar="JSON",
                   help="published R-D curves to draw dashed beside the measured ones, with BD-rates against each, "
                        "e.g. ../shared/reference/kodak_published_rd.json")
    p.add_argument("--crops", type=int, default=3, metavar="N", help="images with crop comparisons in report.html (default 3)")
    add_threads_argument(p)


def run(args: argparse.Namespace) -> int:
    from pacp_codec.runtime import torch_threads
    from pacp_eval.folder import evaluate_folder

    with torch_threads(args.threads):
        ev, record = evaluate_folder(args.data, args.out, checkpoint=args.checkpoint, precision=args.precision,
                                     factorized=args.factorized, codecs=args.codecs,
                                     lmbdas=args.lmbdas, limit=args.limit, reference=args.reference, crops=args.crops)
    out = Path(args.out)
    print(f"{len(ev.images)} images, {len(ev.points)} R-D points; wrote "
          + ", ".join(str(out / f) for f in ("rd.json", "rd.csv", "rd_psnr.png", "rd_msssim.png", "report.html")))
    for row in record["bd"]:
        if (row["anchor"] == "jpeg" and not row["published"]) or (row["published"] and row["test"] == "mae"):
            rate = "n/a" if row["bd_rate"] is None else f"{row['bd_rate']:+.1f} %"
            quality = "n/a" if row["bd_quality"] is None else f"{row['bd_quality']:+.2f} dB"
            anchor = f"{row['anchor']} [published]" if row["published"] else row["anchor"]
            print(f"  {row['metric']:<10} {row['test']:<9} vs {anchor}: BD-rate {rate}, BD-quality {quality}"
                  + (f"  ({row['note']})" if row["note"] else ""))
    return 0
