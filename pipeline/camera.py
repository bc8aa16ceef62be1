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

Over several frame intervals (:func:`camera_streams`) each camera shows a stream
of consecutive frames of its own: stream k of S starts at frame
``floor(k · (total - N + 1) / S)`` of the source's ``total`` and runs N frames
(for N = 1, the frames :func:`camera_frames` spaces evenly). A source with fewer
than N frames is refused.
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


def _video_frames(video: Path, pick) -> tuple[list[np.ndarray], list[str]]:
    """The frames ``pick(total)`` (sorted frame numbers) of ``video``, in order, and their names."""
    cap = cv2.VideoCapture(str(video))
    try:
        width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if not cap.isOpened() or width <= 0 or height <= 0 or total <= 0:
            raise ImageError(f"{video}: not a video OpenCV can read")
        check_size(width, height, str(video))
        wanted = pick(total)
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
            images, names = _video_frames(source, lambda total: sorted({int(k * total / count) for k in range(count)}))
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


def _stream_starts(total: int, streams: int, intervals: int, what: str) -> list[int]:
    if total < intervals:
        raise ConfigError(f"--intervals {intervals}: {what} has only {total} frames, and each camera shows "
                          f"{intervals} consecutive ones")
    return [k * (total - intervals + 1) // streams for k in range(streams)]


def camera_streams(source: str | Path | None, streams: int, intervals: int, width: int,
                   height: int) -> tuple[list[list[np.ndarray]], list[list[str]]]:
    """``streams`` streams of ``intervals`` consecutive frames of ``width`` x ``height`` each (``[stream][interval]``,
    see the module docstring) and their names; one interval is :func:`camera_frames`'s frames.

    Raises :class:`~pacp_codec.errors.ConfigError` when the source has fewer frames than ``intervals``, or as
    :func:`camera_frames` does.
    """
    if intervals < 1:
        raise ConfigError(f"--intervals must be at least 1, got {intervals}")
    if intervals == 1:
        images, names = camera_frames(source, streams, width, height)
        return [[im] for im in images], [[n] for n in names]
    source = Path(source) if source is not None else None
    if source is not None and source.is_file() and source.suffix.lower() in VIDEO_SUFFIXES:
        starts: list[int] = []

        def pick(total: int) -> list[int]:
            starts.extend(_stream_starts(total, streams, intervals, f"--frames {source}"))
            return sorted({s + t for s in starts for t in range(intervals)})

        images, names = _video_frames(source, pick)
        wanted = sorted({s + t for s in starts for t in range(intervals)})
        if len(images) < len(wanted):
            raise ImageError(f"{source}: only {len(images)} of the {len(wanted)} frames asked for could be decoded")
        fitted = dict(zip(wanted, (fit_to_camera(im, width, height) for im in images)))
        label = dict(zip(wanted, names))
    else:
        if source is not None and not source.is_dir():
            camera_frames(source, 1, width, height)  # the same one-line error for a missing or unreadable source
        paths = sorted(SAMPLES.glob(SAMPLE_GLOB)) if source is None else list_images(source)
        starts = _stream_starts(len(paths), streams, intervals, "the bundled samples" if source is None else f"--frames {source}")
        wanted = sorted({s + t for s in starts for t in range(intervals)})
        fitted = {k: fit_to_camera(load_image(paths[k]), width, height) for k in wanted}
        label = {k: paths[k].name for k in wanted}
    return ([[fitted[s + t] for t in range(intervals)] for s in starts],
            [[label[s + t] for t in range(intervals)] for s in starts])
