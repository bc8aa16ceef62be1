"""``pacp frames VIDEO OUT_DIR``: cut frames of one camera's video into PNGs.

The paper's RSU fine-tuning (appendix "Fine-tuning Phase") adapts the MAE to one
camera from "a few uncompressed images"; this command produces those frames
(and held-out ones for validation) for ``pacp train --init``.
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
    import cv2

    from pacp_codec.errors import ConfigError, ImageError
    from pacp_codec.image import save_image

    video = Path(args.video)
    if not video.is_file():
        raise ImageError(f"{video}: no such video file")
    if args.start < 0 or args.step < 1 or args.count < 1:
        raise ConfigError("--start must be >= 0, --step and --count >= 1")
    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            raise ImageError(f"{video}: not a video OpenCV can read")
        wanted = {args.start + i * args.step for i in range(args.count)}
        frames, index = {}, 0
        while len(frames) < len(wanted):
            ok, frame = cap.read()
            if not ok:
                break
            if index in wanted:
                frames[index] = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            index += 1
    finally:
        cap.release()
    if len(frames) < len(wanted):
        raise ImageError(
            f"{video}: has {index} frames, fewer than needed for --start {args.start} --step {args.step} "
            f"--count {args.count}"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for i, rgb in sorted(frames.items()):
        save_image(rgb, out / f"{video.stem}_{i:05d}.png")
    print(f"{len(frames)} frames of {video.name} ({rgb.shape[1]}x{rgb.shape[0]}) written to {out}")
    return 0
