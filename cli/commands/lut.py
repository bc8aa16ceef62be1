"""``pacp lut --data DIR --out lut.json``: measure the λ table G(r) of a model (paper, eq. "optimized multi R-D").

Encodes every calibration image at each λ of a log-spaced grid over the
model's trained range (real files, bpp = 8 · bytes / pixels), decodes each
file for its PSNR, averages both per λ and writes the table of
:class:`pacp_codec.lambda_table.LambdaTable`, stamped with the model's id: the
points that buy quality, cut where a step up buys less than ``--min-gain`` dB
per bpp (:func:`pacp_codec.lambda_table.efficient_points`). Calibrate on
held-out training-like data (the shipped table: CID22 val), never on the
benchmark set.
"""

from __future__ import annotations

import argparse

from pacp_codec.lambda_table import MIN_GAIN_DB_PER_BPP, check_min_gain

from ..arguments import add_model_arguments, add_threads_argument

#: λ grid size of a table when --points is not given.
DEFAULT_POINTS = 16


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="folder of calibration images")
    p.add_argument("--out", required=True, help="table to write (JSON); ship it beside the model as NAME_lut.json")
    add_model_arguments(p)
    p.add_argument("--points", type=int, default=DEFAULT_POINTS, help=f"λ grid size, log-spaced (default {DEFAULT_POINTS})")
    p.add_argument("--limit", type=int, help="use only the first N images (in name order)")
    p.add_argument("--min-gain", type=float, default=MIN_GAIN_DB_PER_BPP, metavar="DB_PER_BPP",
                   help="cut the table above the first step that buys less PSNR than this per bpp "
                        f"(default {MIN_GAIN_DB_PER_BPP:g}; 0 keeps every step that buys quality)")
    add_threads_argument(p)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from pacp_codec.codec import Codec
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import recorded_path
    from pacp_codec.rate_control import build_table
    from pacp_codec.runtime import torch_threads
    from pacp_eval.data import load_eval_images
    from pacp_eval.evaluate import default_lmbdas

    if args.points < 2:
        raise ConfigError(f"--points must be at least 2, got {args.points}")
    check_min_gain(args.min_gain, "--min-gain")
    out = Path(args.out)
    if not out.parent.is_dir():
        raise ConfigError(f"{out}: folder {out.parent} does not exist")
    images, skipped = load_eval_images(args.data, args.limit)
    codec = Codec.from_checkpoint(args.checkpoint, args.precision)
    lmbdas = default_lmbdas(codec, args.points)
    with torch_threads(args.threads), tqdm(total=len(images) * len(lmbdas), desc="lut", unit="encode") as bar:
        table = build_table(
            codec, [im.array for im in images], lmbdas, progress=bar.update, min_gain=args.min_gain,
            calibration={"data": recorded_path(args.data), "images": [im.name for im in images],
                         "skipped": skipped},
            checkpoint=recorded_path(codec.checkpoint_path),
        )
    table.save(out)
    lo, hi = table.bpp_range
    rlo, rhi = table.ratio_range
    print(f"{out}: {len(table.lmbdas)} points over λ in [{table.lmbda_range[0]:.4g}, {table.lmbda_range[1]:.4g}], "
          f"{lo:.4f} to {hi:.4f} bpp (r from {rlo:.5f} to {rhi:.5f}), {table.psnrs[0]:.2f} to {table.psnrs[-1]:.2f} dB, "
          f"{len(images)} images, model {table.model_id}")
    for line in table.left_out_lines():
        print(f"  {line}")
    return 0
