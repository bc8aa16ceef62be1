"""``pacp frames VIDEO OUT_DIR``: cut frames of one camera's video into PNGs (:func:`pacp_training.frames.read_frames`).

These are the "few uncompressed images" of the paper's RSU fine-tuning, and
held-out frames for validation, for ``pacp train --init``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("video", help="video file (anything OpenCV reads: mp4, avi, ...)")
    p.add_argument("out", help="folder for the PNG frames (created if missing)")
    p.add_argument("--start", type=int, default=0, help="first frame index (default 0)")
    p.add_argument("--step", type=int, default=1, help="take every STEP-th frame (default 1)")
    p.add_argument("--count", type=int, default=8, help="number of frames (default 8)")


def run(args: argparse.Namespace) -> int:
    from pacp_codec.image import save_image
    from pacp_training.frames import read_frames

    video = Path(args.video)
    frames = read_frames(video, args.start, args.step, args.count)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for i, rgb in sorted(frames.items()):
        save_image(rgb, out / f"{video.stem}_{i:05d}.png")
    print(f"{len(frames)} frames of {video.name} ({rgb.shape[1]}x{rgb.shape[0]}) written to {out}")
    return 0
