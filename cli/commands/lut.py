"""``pacp lut --data DIR --out lut.json``: measure the λ table G(r) of a model (paper, eq. "optimized multi R-D").

Encodes every calibration image at each λ of a log-spaced grid over the
model's trained range (real files, bpp = 8 · bytes / pixels), decodes each
file for its PSNR, averages both per λ and writes the table of
:class:`pacp_codec.lambda_table.LambdaTable`, stamped with the model's id: the
points that buy quality, cut where a step up buys less than ``--min-gain`` dB
per bpp (:func:`pacp_codec.lambda_table.efficient_points`). Calibrate on
held-out training-like data (the shipped table: CID22 val), never on the
benchmark set.

A codec-coupled scenario's table, ``pacp lut --scenario S --frames VIDEO|FOLDER
--out S_lut.json``, is measured on its cameras' own frames: ``--count`` frames
of the source (spaced evenly over a video), fitted to the scenario's camera size
as ``pacp pipeline`` fits them (:func:`pacp_pipeline.camera.camera_frames`),
on the grid less ``--trim`` points at the bottom, so that the table's smallest
mean rate lies above what every frame takes at the model's smallest λ (every
frame then fits a budget at r_min). It prints both ends' margins.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pacp_codec.lambda_table import MIN_GAIN_DB_PER_BPP, check_min_gain

from ..arguments import add_model_arguments, add_threads_argument

#: λ grid size of a table when --points is not given.
DEFAULT_POINTS = 16
#: A scenario table's calibration frames and the grid points left out at its bottom, when not given.
DEFAULT_COUNT, DEFAULT_TRIM = 16, 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", help="folder of calibration images")
    source.add_argument("--scenario", help="a codec-coupled scenario (YAML or shipped name): calibrate on --frames "
                                           "fitted to its cameras")
    p.add_argument("--frames", metavar="VIDEO|FOLDER", help="with --scenario: the cameras' video or folder of frames")
    p.add_argument("--count", type=int, default=DEFAULT_COUNT,
                   help=f"with --scenario: calibration frames (default {DEFAULT_COUNT})")
    p.add_argument("--trim", type=int, default=DEFAULT_TRIM,
                   help=f"with --scenario: grid points left out at the bottom (default {DEFAULT_TRIM})")
    p.add_argument("--out", required=True, help="table to write (JSON); ship it beside the model as NAME_lut.json")
    add_model_arguments(p)
    p.add_argument("--points", type=int, default=DEFAULT_POINTS, help=f"λ grid size, log-spaced (default {DEFAULT_POINTS})")
    p.add_argument("--limit", type=int, help="use only the first N images (in name order)")
    p.add_argument("--min-gain", type=float, default=MIN_GAIN_DB_PER_BPP, metavar="DB_PER_BPP",
                   help="cut the table above the first step that buys less PSNR than this per bpp "
                        f"(default {MIN_GAIN_DB_PER_BPP:g}; 0 keeps every step that buys quality)")
    add_threads_argument(p)


def _calibration(args: argparse.Namespace, codec) -> tuple[list, list[float], dict]:
    """The calibration images, the λ grid and what the table records of them."""
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import recorded_path
    from pacp_eval.evaluate import default_lmbdas

    grid = default_lmbdas(codec, args.points)
    if args.scenario is None:
        from pacp_eval.data import load_eval_images

        images, skipped = load_eval_images(args.data, args.limit)
        return ([im.array for im in images], grid,
                {"data": recorded_path(args.data), "images": [im.name for im in images], "skipped": skipped})
    from pacp_optimizer.scenario import scenario_cameras, scenario_path
    from pacp_pipeline.camera import camera_frames

    if args.frames is None or args.count < 1 or not 0 <= args.trim <= args.points - 2:
        raise ConfigError(f"--scenario needs --frames, --count >= 1 and 0 <= --trim <= --points - 2 ({args.points - 2})")
    cams = scenario_cameras(scenario_path(args.scenario))
    images, names = camera_frames(args.frames, args.count, cams.width_px, cams.height_px)
    return (images, grid[args.trim:],
            {"data": recorded_path(args.frames), "images": names, "size": [cams.width_px, cams.height_px],
             "grid": f"{args.points} log-spaced λ over the model's range, {args.trim} left out at the bottom"})


def _print_margins(codec, images: list, table) -> None:
    """What the calibration frames take at the model's smallest λ and at the table's top, beside its ends."""
    import warnings

    from pacp_codec.bitstream import bits_per_pixel

    lo, hi = table.bpp_range
    h, w = images[0].shape[:2]
    for name, lmbda, end in (("the model's smallest", codec.lmbda_range[0], lo), ("the table's top", table.lmbda_range[1], hi)):
        bpps = [bits_per_pixel(codec.compress(im, lmbda), h, w) for im in images]
        print(f"  at {name} λ the frames take {min(bpps):.4f}-{max(bpps):.4f} bpp (the table's end: {end:.4f})")
        if name.endswith("smallest") and max(bpps) >= lo:
            warnings.warn("some frame cannot fit a budget at the table's bottom; use a larger --trim", stacklevel=2)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pacp_codec.codec import Codec
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import recorded_path
    from pacp_codec.rate_control import build_table
    from pacp_codec.runtime import torch_threads

    if args.points < 2:
        raise ConfigError(f"--points must be at least 2, got {args.points}")
    check_min_gain(args.min_gain, "--min-gain")
    out = Path(args.out)
    if not out.parent.is_dir():
        raise ConfigError(f"{out}: folder {out.parent} does not exist")
    codec = Codec.from_checkpoint(args.checkpoint, args.precision)
    images, lmbdas, calibration = _calibration(args, codec)
    with torch_threads(args.threads), tqdm(total=len(images) * len(lmbdas), desc="lut", unit="encode") as bar:
        table = build_table(codec, images, lmbdas, progress=bar.update, min_gain=args.min_gain, calibration=calibration,
                            checkpoint=recorded_path(codec.checkpoint_path))
        if args.scenario is not None:
            _print_margins(codec, images, table)
    table.save(out)
    lo, hi = table.bpp_range
    rlo, rhi = table.ratio_range
    print(f"{out}: {len(table.lmbdas)} points over λ in [{table.lmbda_range[0]:.4g}, {table.lmbda_range[1]:.4g}], "
          f"{lo:.4f} to {hi:.4f} bpp (r from {rlo:.5f} to {rhi:.5f}), {table.psnrs[0]:.2f} to {table.psnrs[-1]:.2f} dB, "
          f"{len(images)} images, model {table.model_id}")
    for line in table.left_out_lines():
        print(f"  {line}")
    return 0
