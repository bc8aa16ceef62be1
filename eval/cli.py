"""``pacp eval --data DIR --out OUT/``: R-D evaluation of the MAE against classical codecs.

Writes rd.json, rd.csv, rd_psnr.png, rd_msssim.png and report.html into OUT
(see :mod:`pacp_eval.report` and docs/evaluation.md).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from pacp_codec.commands import add_model_arguments

#: Names ``--codecs`` accepts (kept literal here: building the parser must not import torch).
CODEC_NAMES = ("mae", "jpeg", "jpeg-cv", "webp", "avif", "jpeg2000")


def add_threads_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=int, metavar="N",
                   default=1, help="CPU threads for PyTorch (default 1: on a shared CPU more threads contend and run several times slower)")


@contextlib.contextmanager
def torch_threads(threads: int):
    """Runs the block with PyTorch's intra-op thread count (the model and MS-SSIM) at ``threads``, then restores it."""
    import torch

    from pacp_codec.errors import ConfigError

    if threads < 1:
        raise ConfigError(f"--threads must be at least 1, got {threads}")
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="folder of images (PNG, JPEG, ...; any sizes, greyscale allowed)")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    add_model_arguments(p)
    p.add_argument("--limit", type=int, help="evaluate only the first N images (in name order)")
    p.add_argument("--codecs", nargs="+", metavar="NAME",
                   help=f"codecs to run (default: all available): {', '.join(CODEC_NAMES)}")
    p.add_argument("--lmbdas", nargs="+", type=float, metavar="L",
                   help="λ values for the MAE (default: 8 spanning the model's trained range, log-spaced)")
    p.add_argument("--reference", metavar="JSON",
                   help="published R-D curves to draw dashed for comparison, e.g. ../shared/reference/kodak_published_rd.json")
    p.add_argument("--crops", type=int, default=3, metavar="N", help="images with crop comparisons in report.html (default 3)")
    add_threads_argument(p)


def evaluate_folder(data, out, *, checkpoint=None, precision="auto", codecs=None, lmbdas=None, n_lmbdas: int = 8, limit=None,
                    reference=None, crops: int = 3, keep_mae: bool = False, report_non_images: bool = True):
    """Runs the whole evaluation and writes the report files; returns (Evaluation, rd.json record).

    Without ``lmbdas`` the MAE is run at ``n_lmbdas`` log-spaced λ over its range.
    ``keep_mae`` keeps every decoded MAE image in the returned evaluation (the
    demo writes them out); otherwise only those the crops need are kept.
    ``report_non_images`` is passed to :func:`pacp_eval.data.load_folder`;
    ``precision`` to :meth:`pacp_codec.codec.Codec.from_checkpoint`.
    """
    from pacp_codec.codec import Codec
    from pacp_codec.errors import ConfigError

    from .codecs import select
    from .data import load_folder
    from .evaluate import MAE, bd_table, default_lmbdas, evaluate, mean_curves
    from .report import CROP_JPEG, load_reference, write_outputs

    names = list(dict.fromkeys(codecs)) if codecs else list(CODEC_NAMES)
    classical = select([n for n in names if n != MAE])
    if lmbdas and MAE not in names:
        raise ConfigError("--lmbdas sets the MAE's λ, but mae is not among --codecs")
    if crops < 0:
        raise ConfigError(f"--crops must be 0 or more, got {crops}")
    ref = load_reference(reference) if reference else None
    images, skipped = load_folder(data, limit, report_non_images)
    codec = Codec.from_checkpoint(checkpoint, precision) if MAE in names else None
    if codec is not None:
        try:
            lmbdas = sorted({codec.check_lmbda(l) for l in lmbdas}) if lmbdas else default_lmbdas(codec, n_lmbdas)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create {out}: {exc}") from None

    def keep(name: str, index: int) -> bool:
        return (name == MAE and keep_mae) or (index < crops and name in (MAE, *CROP_JPEG))

    ev = evaluate(images, classical, codec, lmbdas or [], keep)
    curves = mean_curves(ev.points)
    settings = {
        "data": str(Path(data).resolve()), "limit": limit, "codecs": list(ev.labels),
        "lmbdas": lmbdas if codec is not None else None,
        "sweeps": {c.name: c.settings() for c in classical},
        "bd": {"method": "pchip (piecewise cubic Hermite, overlapping range)", "package": "bjontegaard",
               "curves": "mean over images per setting"},
        "metrics": {"bpp": "8 * bytes of the whole file / (H * W)", "psnr": "RGB, 8-bit, peak 255",
                    "ms_ssim": "pytorch-msssim, 5 scales, data_range 255; NaN under 161 px a side",
                    "ms_ssim_db": "-10 log10(1 - MS-SSIM); mean curve: dB of the mean MS-SSIM"},
        "command": sys.argv,
    }
    record = write_outputs(out, ev, curves, bd_table(curves), settings, skipped, codec, ref)
    return ev, record


def run(args: argparse.Namespace) -> int:
    with torch_threads(args.threads):
        ev, record = evaluate_folder(args.data, args.out, checkpoint=args.checkpoint, precision=args.precision, codecs=args.codecs,
                                     lmbdas=args.lmbdas, limit=args.limit, reference=args.reference, crops=args.crops)
    out = Path(args.out)
    print(f"{len(ev.images)} images, {len(ev.points)} R-D points; wrote "
          + ", ".join(str(out / f) for f in ("rd.json", "rd.csv", "rd_psnr.png", "rd_msssim.png", "report.html")))
    for row in record["bd"]:
        if row["anchor"] == "jpeg":
            rate = "n/a" if row["bd_rate"] is None else f"{row['bd_rate']:+.1f} %"
            quality = "n/a" if row["bd_quality"] is None else f"{row['bd_quality']:+.2f} dB"
            print(f"  {row['metric']:<10} {row['test']:<9} vs jpeg: BD-rate {rate}, BD-quality {quality}"
                  + (f"  ({row['note']})" if row["note"] else ""))
    return 0
