"""Comparing R-D curves of ``pacp eval`` runs: BD-rate between two runs, and where one codec's curve crosses another's.

Each codec's mean curve (one point per setting, as in ``pacp eval``) is used.
:func:`compare_runs` gives the BD-rate and BD-quality of one run's curve
against another's (:func:`pacp_eval.bd.bd_delta`, the method of the report).
:func:`crossovers` interpolates both curves in log bpp with a piecewise cubic
Hermite (pchip) fit, the same kind of fit as the BD-rates, and finds, over the
range both cover, the rates at which they cross and which one is ahead between
them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pacp_codec.errors import ConfigError
from pacp_codec.untrusted import MAX_RECORD_BYTES, excerpt, read_json

from .bd import bd_delta

#: (key in rd.json, label) of the two quality metrics compared.
METRICS = (("psnr", "PSNR"), ("ms_ssim_db", "MS-SSIM (dB)"))
#: points per natural-log unit of bpp at which the difference of two curves is sampled
GRID_PER_LOG_UNIT = 2000


def mean_curve(path: str | Path, codec: str) -> list[dict]:
    """The mean curve of ``codec`` in the ``rd.json`` at ``path``; :class:`ConfigError` if there is none."""
    record = read_json(path, "pacp eval rd.json", max_bytes=MAX_RECORD_BYTES)
    try:
        return record["codecs"][codec]["mean"]
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: no '{codec}' curve in a pacp eval rd.json ({excerpt(exc)})") from None


def compare_runs(anchor: str | Path, test: str | Path, codec: str = "mae", anchor_codec: str | None = None) -> list[dict]:
    """BD-rate and BD-quality of ``codec`` in run ``test`` against ``anchor_codec`` (default: the same codec) in run
    ``anchor``, one dict per metric of :data:`METRICS`."""
    old, new = mean_curve(anchor, anchor_codec or codec), mean_curve(test, codec)
    rows = []
    for key, label in METRICS:
        d = bd_delta([m["bpp"] for m in old], [m[key] for m in old], [m["bpp"] for m in new], [m[key] for m in new])
        rows.append({"metric": key, "label": label, **d})
    return rows


def _fit(curve: list[dict], key: str):
    """pchip fit of ``key`` against log bpp, and the curve's bpp range."""
    from scipy.interpolate import PchipInterpolator

    points = sorted((m["bpp"], m[key]) for m in curve if m.get(key) is not None)
    if len(points) < 2 or points[0][0] <= 0:
        raise ConfigError(f"a {key} curve needs two or more points at positive bpp, got {points}")
    bpp, value = np.array(points).T
    return PchipInterpolator(np.log(bpp), value), float(bpp[0]), float(bpp[-1])


def sides(diff: np.ndarray) -> np.ndarray:
    """+1 where the codec is ahead, -1 where the anchor is; a point where both are equal takes the side before it.

    All zeros where the two curves are the same.
    """
    side = np.sign(diff)
    known = np.flatnonzero(side)
    if known.size == 0:
        return side
    last_known = np.maximum.accumulate(np.where(side != 0, np.arange(side.size), -1))
    return np.where(last_known >= 0, side[np.maximum(last_known, 0)], side[known[0]])


@dataclass
class Crossing:
    """How ``codec``'s curve of one metric lies against ``anchor``'s over the rates both cover."""

    metric: str
    label: str
    codec_range: tuple[float, float]
    anchor_range: tuple[float, float]
    #: rates (bpp) where the curves cross, increasing
    crossings: list[float] = field(default_factory=list)
    #: which codec is ahead from the low end, one entry per stretch between crossings
    ahead: list[str] = field(default_factory=list)
    #: (bpp, codec's value, anchor's value), or (bpp, None, None) outside the shared range
    values: list[tuple[float, float | None, float | None]] = field(default_factory=list)

    @property
    def shared(self) -> tuple[float, float] | None:
        lo, hi = max(self.codec_range[0], self.anchor_range[0]), min(self.codec_range[1], self.anchor_range[1])
        return (lo, hi) if lo < hi else None


def crossovers(rd: str | Path, codec: str = "mae", anchor: str = "jpeg", at: list[float] = (),
               anchor_rd: str | Path | None = None) -> list[Crossing]:
    """For each metric of :data:`METRICS`: where ``codec`` of the run ``rd`` crosses ``anchor`` of the run ``anchor_rd``
    (default: ``rd``), and both at the rates ``at`` (and at the codec's highest rate) that lie in the range both cover."""
    test, ref = mean_curve(rd, codec), mean_curve(anchor_rd or rd, anchor)
    result = []
    for key, label in METRICS:
        (f, f_lo, f_hi), (g, g_lo, g_hi) = _fit(test, key), _fit(ref, key)
        c = Crossing(key, label, (f_lo, f_hi), (g_lo, g_hi))
        result.append(c)
        if c.shared is None:
            continue
        lo, hi = c.shared
        x = np.linspace(np.log(lo), np.log(hi), max(2, int(GRID_PER_LOG_UNIT * np.log(hi / lo))))
        diff = f(x) - g(x)
        side = sides(diff)
        cross = np.flatnonzero(side[1:] != side[:-1])
        roots = x[cross] - diff[cross] * (x[cross + 1] - x[cross]) / (diff[cross + 1] - diff[cross])
        c.crossings = [float(np.exp(r)) for r in roots]
        c.ahead = [codec if d > 0 else anchor if d < 0 else "neither" for d in side[np.r_[0, cross + 1]]]
        for bpp in sorted({*at, f_hi}):
            inside = lo <= bpp <= hi
            c.values.append((bpp, float(f(np.log(bpp))) if inside else None, float(g(np.log(bpp))) if inside else None))
    return result
