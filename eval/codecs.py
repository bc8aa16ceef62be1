"""Classical codecs for the R-D comparison: real files out, real decoded pixels back.

Each :class:`ClassicalCodec` encodes an (H, W, 3) uint8 RGB image at one point
of its quality sweep into the bytes its library writes (the whole file is what
bpp counts, as for ``.pacp``) and decodes those bytes with the same library.

========== ============================ ======================= ==========================
name       library                      sweep                   settings
========== ============================ ======================= ==========================
jpeg       Pillow (libjpeg)             quality 5 … 95          4:2:0 chroma subsampling
jpeg-cv    OpenCV (its libjpeg)         quality 5 … 95          4:2:0 chroma subsampling
webp       Pillow (libwebp)             quality 5 … 95          lossy, method 4
avif       Pillow (libavif)             quality 5 … 95          4:2:0, speed 6
jxl        imagecodecs (libjxl)         quality 5 … 95          lossy (VarDCT), effort 7
jpeg2000   Pillow (OpenJPEG)            target bpp 0.1 … 2.0    9/7 wavelet + ICT, one layer
========== ============================ ======================= ==========================

A codec whose library is not installed (or was built without it) is skipped
with a warning by :func:`select`.

:func:`fit_quality` codes an image at the highest quality setting (of
:data:`QUALITY_RANGE`) whose file fits a byte budget, for every codec whose
sweep is over ``quality``: what a sender with a link budget would do with a
classical codec (``pacp pipeline --codecs``).
"""

from __future__ import annotations

import io
import time
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from pacp_codec.errors import ConfigError
from pacp_codec.lambda_table import ratio_from_bpp

QUALITIES = (5, 10, 20, 30, 40, 50, 60, 75, 90, 95)
#: The quality settings :func:`fit_quality` searches (the libraries' whole lossy scale; JPEG XL's 100 is lossless).
QUALITY_RANGE = (1, 100)
#: :func:`fit_quality`'s first step from a cold start (the middle of the range), doubled until the budget is bracketed.
COLD_STEP = 8
JPEG2000_BPPS = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)


@dataclass(frozen=True)
class ClassicalCodec:
    name: str
    label: str
    param: str  # what the sweep varies
    sweep: tuple[float, ...]
    encode: Callable[[np.ndarray, float], bytes]
    decode: Callable[[bytes], np.ndarray]
    missing: Callable[[], str | None]  # why it cannot run here, or None

    def settings(self) -> dict:
        return {"label": self.label, "param": self.param, "sweep": list(self.sweep)}


def _pillow_encoder(fmt: str, options: Callable[[float], dict]) -> Callable[[np.ndarray, float], bytes]:
    def encode(image: np.ndarray, value: float) -> bytes:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(image).save(buf, format=fmt, **options(value))
        return buf.getvalue()

    return encode


def _pillow_decode(data: bytes) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(data)) as img:
        return np.asarray(img.convert("RGB")).copy()


def _pillow_missing(feature: str) -> Callable[[], str | None]:
    def missing() -> str | None:
        from PIL import features

        return None if features.check(feature) else f"this Pillow was built without {feature}"

    return missing


def _cv_encode(image: np.ndarray, quality: float) -> bytes:
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality),
              cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]), params)
    if not ok:
        raise RuntimeError("OpenCV failed to encode JPEG")
    return buf.tobytes()


def _cv_decode(data: bytes) -> np.ndarray:
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr[..., ::-1])


def _jxl_encode(image: np.ndarray, quality: float) -> bytes:
    import imagecodecs

    return bytes(imagecodecs.jpegxl_encode(np.ascontiguousarray(image), level=int(quality), effort=7))


def _jxl_decode(data: bytes) -> np.ndarray:
    import imagecodecs

    return np.ascontiguousarray(imagecodecs.jpegxl_decode(data))


def _jxl_missing() -> str | None:
    try:
        import imagecodecs
    except ImportError as exc:
        return f"imagecodecs is not installed ({exc})"
    return None if imagecodecs.JPEGXL.available else "this imagecodecs was built without JPEG XL"


def _cv_missing() -> str | None:
    try:
        import cv2  # noqa: F401
    except ImportError as exc:
        return f"OpenCV is not installed ({exc})"
    return None


CODECS: dict[str, ClassicalCodec] = {
    c.name: c
    for c in (
        ClassicalCodec("jpeg", "JPEG (Pillow, 4:2:0)", "quality", QUALITIES,
                       _pillow_encoder("JPEG", lambda q: {"quality": int(q), "subsampling": 2}),
                       _pillow_decode, _pillow_missing("jpg")),
        ClassicalCodec("jpeg-cv", "JPEG (OpenCV, 4:2:0)", "quality", QUALITIES, _cv_encode, _cv_decode, _cv_missing),
        ClassicalCodec("webp", "WebP (Pillow)", "quality", QUALITIES,
                       _pillow_encoder("WEBP", lambda q: {"quality": int(q), "method": 4}),
                       _pillow_decode, _pillow_missing("webp")),
        ClassicalCodec("avif", "AVIF (Pillow)", "quality", QUALITIES,
                       _pillow_encoder("AVIF", lambda q: {"quality": int(q), "subsampling": "4:2:0", "speed": 6}),
                       _pillow_decode, _pillow_missing("avif")),
        ClassicalCodec("jxl", "JPEG XL (imagecodecs, libjxl)", "quality", QUALITIES, _jxl_encode, _jxl_decode,
                       _jxl_missing),
        # OpenJPEG's "rates" are raw size / coded size = 1 / r.
        ClassicalCodec("jpeg2000", "JPEG 2000 (Pillow, OpenJPEG)", "target_bpp", JPEG2000_BPPS,
                       _pillow_encoder("JPEG2000", lambda bpp: {"quality_mode": "rates", "irreversible": True, "mct": 1,
                                                                "quality_layers": [1.0 / ratio_from_bpp(bpp)]}),
                       _pillow_decode, _pillow_missing("jpg_2000")),
    )
}


def select(names: list[str] | None) -> list[ClassicalCodec]:
    """The named classical codecs (all when ``names`` is None), less those this installation lacks."""
    unknown = [n for n in names or [] if n not in CODECS]
    if unknown:
        raise ConfigError(f"unknown codec(s) {', '.join(unknown)} (known: mae, {', '.join(CODECS)})")
    chosen = []
    for name in CODECS if names is None else names:
        reason = CODECS[name].missing()
        if reason:
            warnings.warn(f"codec {name} skipped: {reason}", stacklevel=2)
        else:
            chosen.append(CODECS[name])
    return chosen


@dataclass(frozen=True)
class QualityFit:
    """The outcome of :func:`fit_quality`: the file at the highest quality found to fit, or None when none does."""

    data: bytes | None
    quality: int | None
    budget_bytes: int
    encodes: int
    seconds: float

    @property
    def sent(self) -> bool:
        return self.data is not None


def fit_quality(codec: ClassicalCodec, image: np.ndarray, budget_bytes: int, start: int | None = None) -> QualityFit:
    """Codes ``image`` at the highest quality of :data:`QUALITY_RANGE` whose file is at most ``budget_bytes``.

    The file's size is taken to grow with the quality: from ``start`` (e.g. the quality the link's last frame
    got; default the middle of the range) the search steps up while the file fits and down while it does not,
    doubling the step (first 1 from ``start``, :data:`COLD_STEP` from a cold start), until a fitting quality q
    and an over-budget q + 1 (or the range's top) are known; then it bisects. A frame the same as the last one
    thus costs 2 encodes (q fits, q + 1 does not). The file returned was measured to fit; when even the lowest
    quality is over the budget, ``data`` and ``quality`` are None (the frame is not sent: a caller must not
    squeeze it). Raises :class:`ConfigError` for a codec without a quality scale.
    """
    if codec.param != "quality":
        raise ConfigError(f"codec {codec.name} has no quality setting to search (its sweep is over {codec.param})")
    budget_bytes = int(budget_bytes)
    lo, hi = QUALITY_RANGE
    t0 = time.perf_counter()
    files: dict[int, bytes] = {}
    fits, over = lo - 1, hi + 1  # highest quality known to fit, lowest known not to
    q = min(max(int(start), lo), hi) if start is not None else (lo + hi) // 2
    step = 1 if start is not None else COLD_STEP
    while True:
        files[q] = codec.encode(image, q)
        if len(files[q]) <= budget_bytes:
            fits = q
        else:
            over = q
        if over - fits <= 1:
            break
        if over > hi:
            q = min(fits + step, hi)
        elif fits < lo:
            q = max(over - step, lo)
        else:
            q = (fits + over) // 2
        step *= 2
    data = files.get(fits)
    return QualityFit(data, fits if data is not None else None, budget_bytes, len(files), time.perf_counter() - t0)
