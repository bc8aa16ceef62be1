"""What an adapted model (``pacp finetune``) is worth on frames it never saw, the update's own bits counted.

The RSU sends the update once; each later frame of the camera is coded with the adapted model. Over N frames
the update costs ``8 · update bytes / (N · H · W)`` bits per pixel of each frame, so the net curve of the
adapted model is its R-D curve on the held-out frames with that added to every point's bpp
(:func:`heldout_gain`):

* ``vs_base``: BD-rate and BD-quality of the adapted model against the base on those frames, gross;
* ``net_vs_base``: the same, net of the update spread over each N of ``served``;
* ``break_even_frames``: the smallest N over which the net BD-rate against the base is at or below 0
  (:func:`break_even`; None when even the gross BD-rate is not negative).

Both for PSNR and for MS-SSIM in dB (where the frames are large enough for MS-SSIM's five scales).
"""

from __future__ import annotations

import math

import numpy as np

from pacp_codec.codec import Codec

from .bd import bd_delta
from .data import EvalImage
from .evaluate import MAE, default_lmbdas, evaluate, mean_curves

#: Frame counts over which the update's bits are spread, by default.
SERVED = (25, 100, 250)
METRICS = ("psnr", "ms_ssim_db")


def curve(points: list[dict], metric: str, extra_bpp: float = 0.0) -> tuple[list[float], list[float]]:
    """(bpp + ``extra_bpp``, ``metric``) of a mean R-D curve."""
    return [p["bpp"] + extra_bpp for p in points], [p[metric] for p in points]


def bd(anchor: list[dict], test: list[dict], metric: str, extra_bpp: float = 0.0) -> dict:
    """:func:`pacp_eval.bd.bd_delta` of ``test`` (its bpp raised by ``extra_bpp``) against ``anchor``."""
    return bd_delta(*curve(anchor, metric), *curve(test, metric, extra_bpp))


def break_even(anchor: list[dict], test: list[dict], bits: float, pixels: int, metric: str = "psnr") -> float | None:
    """The smallest number of frames over which ``bits``, spread, leave the net BD-rate against the anchor at or
    below 0 (bisection on a real count); None when the gross BD-rate is not negative."""
    gross = bd(anchor, test, metric)["bd_rate"]
    if not (math.isfinite(gross) and gross < 0):
        return None

    def net(n: float) -> float:
        return bd(anchor, test, metric, bits / (n * pixels))["bd_rate"]

    lo, hi = 1e-3, 1.0
    while not net(hi) <= 0:
        hi *= 2
        if hi > 1e9:
            return None
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if not net(mid) <= 0 else (lo, mid)
    return hi


def heldout_gain(base: Codec, adapted: Codec, frames: list[np.ndarray], names: list[str], update_bytes: int,
                 lmbdas: int = 6, served: tuple[int, ...] = SERVED) -> dict:
    """Both models on the held-out ``frames`` (real files at ``lmbdas`` λ over the base's range) and the figures of
    the module docstring; MS-SSIM ones only where every frame is large enough for it."""
    images = [EvalImage(name, frame) for name, frame in zip(names, frames)]
    grid = default_lmbdas(base, lmbdas)
    base_c, test_c = (mean_curves(evaluate(images, [], codec, grid).points)[MAE] for codec in (base, adapted))
    metrics = [m for m in METRICS if all(math.isfinite(p[m]) for p in base_c + test_c)]
    h, w = frames[0].shape[:2]
    bits, pixels = 8 * update_bytes, h * w
    return {
        "frames": names, "lmbdas": grid, "served": list(served), "update_bytes": update_bytes,
        "base": base_c, "adapted": test_c,
        "vs_base": {m: bd(base_c, test_c, m) for m in metrics},
        "net_vs_base": {str(n): {m: bd(base_c, test_c, m, bits / (n * pixels)) for m in metrics} for n in served},
        "break_even_frames": {m: break_even(base_c, test_c, bits, pixels, m) for m in metrics},
    }


def json_safe(obj):
    """``obj`` with every non-finite float as None (strict JSON)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return None if isinstance(obj, float) and not math.isfinite(obj) else obj
