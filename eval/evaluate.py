"""Measuring R-D points: every codec on every image, from real bytes and real decoded pixels.

A point is one image coded at one setting (λ for the MAE, the sweep value for a
classical codec): the file size, bpp = 8 · bytes / pixels
(:func:`pacp_codec.codec.bits_per_pixel`), PSNR, MS-SSIM and MS-SSIM in dB
(:mod:`pacp_codec.metrics`) of the decoded image against the original, and the
wall-clock encode and decode times. For the MAE the decode time includes the
decoder's check that the payload re-encodes to the same bytes.

Mean curves (:func:`mean_curves`), one point per setting:

* bpp, PSNR, MS-SSIM, times: arithmetic means over the images (PSNR is the mean
  of per-image PSNR, as CompressAI reports it); MS-SSIM leaves out images too
  small for it (NaN);
* MS-SSIM (dB) = ``ms_ssim_db(mean MS-SSIM)``, the dB value of the mean, which
  is how curves published with a linear mean MS-SSIM are drawn in dB.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from tqdm import tqdm

from pacp_codec.codec import Codec, bits_per_pixel
from pacp_codec.metrics import MS_SSIM_MIN_SIDE, ms_ssim, ms_ssim_db, psnr

from .bd import bd_delta
from .codecs import ClassicalCodec
from .data import EvalImage

MAE = "mae"
MAE_LABEL = "MAE (pacp)"
#: Codecs every other codec is compared against in the BD table, when evaluated.
ANCHORS = ("jpeg", MAE)
#: (key in a point, label) of the two quality metrics of the BD table and the plots.
QUALITY_METRICS = (("psnr", "PSNR (dB)"), ("ms_ssim_db", "MS-SSIM (dB)"))


def default_lmbdas(codec: Codec, n: int = 8) -> list[float]:
    """``n`` λ evenly spaced in log scale over the model's trained range (ends included)."""
    return [codec.check_lmbda(float(v)) for v in np.geomspace(*codec.lmbda_range, n)]


@dataclass
class Evaluation:
    """The outcome of :func:`evaluate`: per-image points and the decoded images asked for."""

    images: list[EvalImage]
    points: list[dict]
    labels: dict[str, str]
    decoded: dict[tuple[str, float, str], np.ndarray] = field(default_factory=dict)


def _measure(image: EvalImage, encode: Callable[[np.ndarray], bytes],
             decode: Callable[[bytes], np.ndarray]) -> tuple[dict, np.ndarray]:
    t0 = time.perf_counter()
    data = encode(image.array)
    t1 = time.perf_counter()
    decoded = decode(data)
    t2 = time.perf_counter()
    if decoded.shape != image.array.shape:
        raise RuntimeError(f"{image.name}: decoder returned shape {decoded.shape}, expected {image.array.shape}")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MS-SSIM is undefined")  # said once per image by evaluate()
        ssim = ms_ssim(image.array, decoded)
    point = {
        "image": image.name, "width": image.width, "height": image.height, "bytes": len(data),
        "bpp": bits_per_pixel(data, image.height, image.width),
        "psnr": psnr(image.array, decoded), "ms_ssim": ssim, "ms_ssim_db": ms_ssim_db(ssim),
        "encode_s": t1 - t0, "decode_s": t2 - t1,
    }
    return point, decoded


def evaluate(
    images: list[EvalImage],
    classical: list[ClassicalCodec],
    codec: Codec | None = None,
    lmbdas: list[float] = (),
    keep: Callable[[str, int], bool] | None = None,
) -> Evaluation:
    """Codes every image with the MAE at each of ``lmbdas`` (if ``codec``) and each classical codec's sweep.

    ``keep(codec_name, image_index)`` selects the decoded images to hold on to
    (for crops and the demo's output); a progress bar runs over images × codecs.
    """
    labels = ({MAE: MAE_LABEL} if codec is not None else {}) | {c.name: c.label for c in classical}
    ev = Evaluation(images, [], labels)
    # (codec name, decoder, [(setting, encoder)])
    runs = [(c.name, c.decode, [(v, lambda a, c=c, v=v: c.encode(a, v)) for v in c.sweep]) for c in classical]
    if codec is not None:
        runs.insert(0, (MAE, codec.decompress, [(l, lambda a, l=l: codec.compress(a, l)) for l in lmbdas]))
    with tqdm(total=len(images) * len(runs), desc="eval", unit="image·codec") as bar:
        for index, image in enumerate(images):
            if min(image.height, image.width) < MS_SSIM_MIN_SIDE:
                note = f"MS-SSIM undefined: {image.width}x{image.height} is under {MS_SSIM_MIN_SIDE} px a side"
                image.notes.append(note)
                warnings.warn(f"{image.name}: {note}; left out of MS-SSIM means", stacklevel=2)
            for name, decode, settings in runs:
                bar.set_postfix_str(f"{image.name} {name}")
                for value, encode in settings:
                    point, decoded = _measure(image, encode, decode)
                    ev.points.append({"codec": name, "param": value, **point})
                    if keep is not None and keep(name, index):
                        ev.decoded[(name, value, image.name)] = decoded
                bar.update()
    return ev


def _mean(values: list[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return math.fsum(finite) / len(finite) if finite else math.nan


def mean_curves(points: list[dict]) -> dict[str, list[dict]]:
    """Per codec (in evaluation order), one mean point per setting, sorted by setting; see the module docstring."""
    groups: dict[tuple[str, float], list[dict]] = defaultdict(list)
    for p in points:
        groups[(p["codec"], p["param"])].append(p)
    curves: dict[str, list[dict]] = {}
    for (name, value), group in groups.items():
        mean = {key: _mean([p[key] for p in group]) for key in ("bpp", "psnr", "ms_ssim", "encode_s", "decode_s")}
        mean["ms_ssim_db"] = ms_ssim_db(mean["ms_ssim"])
        curves.setdefault(name, []).append({"param": value, "images": len(group), **mean})
    for curve in curves.values():
        curve.sort(key=lambda m: m["param"])
    return curves


def published_quality(curve: dict, metric: str) -> list[float]:
    """The ``metric`` (a key of :data:`QUALITY_METRICS`) of a published curve (``{bpp, psnr_rgb, ms_ssim}``, linear
    MS-SSIM as published): PSNR as it is, MS-SSIM in dB per point."""
    return list(curve["psnr_rgb"]) if metric == "psnr" else [ms_ssim_db(v) for v in curve["ms_ssim"]]


def bd_table(curves: dict[str, list[dict]], published: dict[str, dict] | None = None) -> list[dict]:
    """BD-rate and BD-quality of every codec against each anchor present (JPEG, the MAE), for both metrics, then of
    every measured codec against each ``published`` curve (``{name: {bpp, psnr_rgb, ms_ssim}}``, rows marked
    ``"published": True``)."""
    rows = []
    for metric, _ in QUALITY_METRICS:
        anchors = [(a, [p["bpp"] for p in curves[a]], [p[metric] for p in curves[a]], False)
                   for a in ANCHORS if a in curves]
        anchors += [(name, c["bpp"], published_quality(c, metric), True) for name, c in (published or {}).items()]
        for anchor, rate, quality, is_published in anchors:
            for test in (t for t in curves if t != anchor):
                t = curves[test]
                delta = bd_delta(rate, quality, [p["bpp"] for p in t], [p[metric] for p in t])
                rows.append({"metric": metric, "anchor": anchor, "test": test, "published": is_published, **delta})
    return rows
