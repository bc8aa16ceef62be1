"""The frames a sender's cameras produce in ``pacp pipeline``: a video, a folder of images, or the bundled samples,
fitted to the scenario's camera size.

* :func:`fit_to_camera` scales an image so that it covers ``width`` x ``height``
  (OpenCV, area interpolation when shrinking, cubic when enlarging) and crops
  the middle: the aspect ratio is kept, nothing is stretched. An image of the
  camera's size is returned as it is.
* :func:`camera_frames` gives ``count`` frames: from a video (``.mp4``, ``.avi``,
  ... anything OpenCV reads), ``count`` frames spaced evenly over it; from a
  folder (or the bundled samples ``samples/dashcam_*.png`` when no source is
  given), its images in name order, repeated when there are fewer than
  ``count``.

Sender i's camera c shows frame number ``i · cameras + c`` of the list, so with
enough frames every camera of every sender sees a frame of its own.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.image import check_size, list_images, load_image
from pacp_samples import SAMPLES

#: What :func:`camera_frames` takes for a video rather than an image folder.
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v"}
#: The bundled frames used when no source is given (dash-camera frames of the clip, 480x270).
SAMPLE_GLOB = "dashcam_*.png"


def fit_to_camera(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """``image`` scaled to cover ``width`` x ``height`` and cropped to it, centred (uint8 RGB in and out)."""
    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image
    scale = max(width / w, height / h)
    size = (max(width, round(w * scale)), max(height, round(h * scale)))
    resized = cv2.resize(image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC)
    x0, y0 = (size[0] - width) // 2, (size[1] - height) // 2
    return np.ascontiguousarray(resized[y0 : y0 + height, x0 : x0 + width])


def _video_frames(video: Path, count: int) -> tuple[list[np.ndarray], list[str]]:
    cap = cv2.VideoCapture(str(video))
    try:
        width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if not cap.isOpened() or width <= 0 or height <= 0 or total <= 0:
            raise ImageError(f"{video}: not a video OpenCV can read")
        check_size(width, height, str(video))
        wanted = sorted({int(k * total / count) for k in range(count)})
        frames, names, index = {}, {}, 0
        for target in wanted:
            while index <= target:
                ok, frame = cap.read()
                if not ok:
                    break
                if index == target:
                    frames[target] = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
                    names[target] = f"{video.name}#{target}"
                index += 1
    finally:
        cap.release()
    if not frames:
        raise ImageError(f"{video}: no frame could be decoded")
    order = sorted(frames)
    return [frames[k] for k in order], [names[k] for k in order]


def camera_frames(source: str | Path | None, count: int, width: int, height: int) -> tuple[list[np.ndarray], list[str]]:
    """``count`` frames of ``width`` x ``height`` (see the module docstring) and a name for each.

    ``source`` is a video file, a folder of images, or ``None`` for the bundled samples. Raises
    :class:`~pacp_codec.errors.ConfigError` or :class:`~pacp_codec.errors.ImageError` for a missing or
    unreadable source.
    """
    if count < 1:
        raise ConfigError(f"camera_frames: count must be ≥ 1, got {count}")
    if source is None:
        paths = sorted(SAMPLES.glob(SAMPLE_GLOB))
        if not paths:
            raise ConfigError(f"{SAMPLES}: no bundled frames {SAMPLE_GLOB}")
    else:
        source = Path(source)
        if source.is_file() and source.suffix.lower() in VIDEO_SUFFIXES:
            images, names = _video_frames(source, count)
            images = [fit_to_camera(im, width, height) for im in images]
            return [images[k % len(images)] for k in range(count)], [names[k % len(names)] for k in range(count)]
        if not source.exists():
            raise ConfigError(f"--frames {source}: no such video file or folder")
        if not source.is_dir():
            raise ConfigError(f"--frames {source}: not a video ({', '.join(sorted(VIDEO_SUFFIXES))}) or a folder of images")
        paths = list_images(source)
    paths = [paths[k % len(paths)] for k in range(count)]
    cache: dict[Path, np.ndarray] = {}
    images = [cache.setdefault(p, fit_to_camera(load_image(p), width, height)) if p not in cache else cache[p] for p in paths]
    return images, [p.name for p in paths]
