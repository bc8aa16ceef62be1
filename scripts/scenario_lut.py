"""The λ table of a codec-coupled scenario, measured on its cameras' own frames (a video, fitted to the camera size).

    .venv/bin/python scripts/scenario_lut.py --video ../shared/data/dashcam/solidWhiteRight.mp4 \
        --size 960x540 --out configs/scenarios/v2v_sidelink_lut.json

A codec-coupled scenario (``compression: {ratios: codec, table: ...}``) takes r_min and r_max from its
table, so every ratio the optimiser decides must be one the codec produces *for the sender's frames*. The
shipped table is a mean over CID22 photographs; dash-camera frames compress further, so its ratios are
not theirs. This script measures the table on ``--frames`` frames spaced evenly over the video, fitted to
the camera size as ``pacp pipeline`` fits them (:func:`pacp_pipeline.camera.fit_to_camera`), on the model's
λ grid of ``--points`` points less ``--trim`` points at the bottom: the table's smallest mean rate then
lies above what every frame takes at the model's smallest λ, so every frame fits a budget at r_min (the
clip's frames lie within -2 % / +5 % of their mean at every λ). The top is where the table's cut puts it
(the last step that buys ``--min-gain`` dB per bpp, :func:`pacp_codec.lambda_table.efficient_points`);
rate control never goes above that λ, so a frame easier than the mean sends less than a budget at r_max.
It prints both ends' margins: what the calibration frames take at the model's smallest λ and at the
table's top λ.

The table is stamped with the model's id; rebuild it when the shipped model changes (the scenario then
refuses to load with another model's table, and tests/test_optimizer_codec.py fails).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pacp_codec.lambda_table import MIN_GAIN_DB_PER_BPP, LutError, check_min_gain


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--video", required=True, help="the cameras' video (anything OpenCV reads)")
    p.add_argument("--size", default="960x540", help="camera size WIDTHxHEIGHT (default 960x540)")
    p.add_argument("--frames", type=int, default=16, help="calibration frames, spaced evenly (default 16)")
    p.add_argument("--points", type=int, default=16, help="λ grid over the model's range (default 16)")
    p.add_argument("--trim", type=int, default=1, help="grid points left out at the bottom (default 1)")
    p.add_argument("--min-gain", type=float, default=MIN_GAIN_DB_PER_BPP,
                   help=f"the table's cut, dB per bpp (default {MIN_GAIN_DB_PER_BPP:g})")
    p.add_argument("--checkpoint", help="model (default: the shipped one)")
    p.add_argument("--out", required=True, help="the table to write (JSON)")
    args = p.parse_args(argv)
    try:
        check_min_gain(args.min_gain, "--min-gain")
    except LutError as exc:
        p.error(str(exc))

    from pacp_codec.bitstream import bits_per_pixel
    from pacp_codec.codec import Codec
    from pacp_codec.fileio import recorded_path
    from pacp_codec.rate_control import build_table
    from pacp_codec.runtime import torch_threads
    from pacp_pipeline.camera import camera_frames

    width, height = (int(v) for v in args.size.lower().split("x"))
    codec = Codec.from_checkpoint(args.checkpoint)
    images, names = camera_frames(args.video, args.frames, width, height)
    grid = [float(v) for v in np.geomspace(*codec.lmbda_range, args.points)]
    lmbdas = grid[args.trim:]
    with torch_threads(1):
        table = build_table(
            codec, images, lmbdas, min_gain=args.min_gain,
            calibration={"data": recorded_path(args.video), "images": names, "size": [width, height],
                         "grid": f"{args.points} log-spaced λ over the model's range, {args.trim} left out at the bottom"},
            checkpoint=recorded_path(codec.checkpoint_path),
        )
        ends = {}
        for name, lmbda in (("smallest", codec.lmbda_range[0]), ("top", table.lmbda_range[1])):
            ends[name] = [bits_per_pixel(codec.compress(im, lmbda), height, width) for im in images]
    table.save(args.out)
    lo, hi = table.bpp_range
    print(f"{args.out}: {len(table.lmbdas)} points, λ in [{table.lmbda_range[0]:.4g}, {table.lmbda_range[1]:.4g}], "
          f"{lo:.4f}-{hi:.4f} bpp, r in [{table.ratio_range[0]:.5f}, {table.ratio_range[1]:.5f}], {len(images)} frames "
          f"{width}x{height}, model {table.model_id}")
    print(f"at the model's smallest λ the frames take {min(ends['smallest']):.4f}-{max(ends['smallest']):.4f} bpp "
          f"(the table's bottom {lo:.4f}: every frame reaches it if the largest is below)")
    print(f"at the table's top λ the frames take {min(ends['top']):.4f}-{max(ends['top']):.4f} bpp "
          f"(the table's top {hi:.4f}: a frame under it sends less than a budget at r_max)")
    for line in table.left_out_lines():
        print(f"  {line}")
    ok = max(ends["smallest"]) < lo
    if not ok:
        print("warning: some frame cannot fit a budget at the table's bottom; use a larger --trim", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
