"""Frames of one camera's video, for the RSU fine-tuning of the paper's appendix "Fine-tuning Phase".

The RSU adapts the MAE to one camera from "a few uncompressed images";
:func:`read_frames` takes them from a video file with OpenCV.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.image import check_size

#: File extensions that are read as videos (``pacp finetune --frames``, a training source).
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".ts")


def read_frames(video: str | Path, start: int = 0, step: int = 1, count: int = 8) -> dict[int, np.ndarray]:
    """Frames ``start``, ``start + step``, ... (``count`` of them) of ``video`` as (H, W, 3) uint8 RGB arrays by index.

    The frame size the container declares is checked (:func:`pacp_codec.image.check_size`)
    before any frame is decoded. Raises :class:`ImageError` for a missing or unreadable
    video, one of a size out of bounds, and one with too few frames.
    """
    import cv2

    video = Path(video)
    if not video.is_file():
        raise ImageError(f"{video}: no such video file")
    if start < 0 or step < 1 or count < 1:
        raise ConfigError("--start must be >= 0, --step and --count >= 1")
    try:
        cap = cv2.VideoCapture(str(video))
        try:
            width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            if not cap.isOpened() or width <= 0 or height <= 0:
                raise ImageError(f"{video}: not a video OpenCV can read")
            check_size(width, height, str(video))
            wanted = {start + i * step for i in range(count)}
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
    except cv2.error as exc:
        raise ImageError(f"{video}: not a video OpenCV can read ({' '.join(str(exc).split())})") from None
    if len(frames) < len(wanted):
        raise ImageError(f"{video}: has {index} frames, fewer than needed for --start {start} --step {step} --count {count}")
    return frames


def video_frames(video: str | Path) -> tuple[int, int, int]:
    """(frames, width, height) of ``video`` as its container declares them, the size checked
    (:func:`pacp_codec.image.check_size`); nothing is decoded. Raises :class:`ImageError` for a
    file OpenCV cannot open or one that declares no frame."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if not cap.isOpened() or width <= 0 or height <= 0 or count <= 0:
            raise ImageError(f"{video}: not a video OpenCV can read")
    finally:
        cap.release()
    check_size(width, height, str(video))
    return count, width, height


def read_frame(video: str | Path, index: int) -> np.ndarray:
    """Frame ``index`` of ``video`` as an (H, W, 3) uint8 RGB array, the frame :func:`read_frames`
    reads at that index (OpenCV seeks to it); :class:`ImageError` where it cannot be read."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened() or not cap.set(cv2.CAP_PROP_POS_FRAMES, index):
            raise ImageError(f"{video}: cannot seek to frame {index}")
        ok, frame = cap.read()
    except cv2.error as exc:
        raise ImageError(f"{video}#{index}: not readable ({' '.join(str(exc).split())})") from None
    finally:
        cap.release()
    if not ok:
        raise ImageError(f"{video}#{index}: not readable (past the end of the video?)")
    return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
