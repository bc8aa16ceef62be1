"""Bjøntegaard deltas between two R-D curves, through the ``bjontegaard`` package.

* BD-rate: the mean difference in log rate at equal quality, as a percentage:
  negative means the test codec needs fewer bits than the anchor.
* BD-quality (BD-PSNR, or BD-MS-SSIM in dB): the mean quality difference at
  equal rate, in dB: positive means the test codec is better.

Both interpolate each curve piecewise with cubic Hermite polynomials
(``method="pchip"``), which pass through every point and stay monotone, and
integrate over the interval where the two curves overlap. The classic
VCEG-M33 fit, one third-degree polynomial through all points, bends where a
long sweep needs it to (JPEG at qualities 5–95 spans 0.15–5 bpp on Kodak), not
where the curves overlap. Each curve needs at least :data:`MIN_POINTS`
distinct points. Points are sorted by the integration variable before fitting. When a
delta cannot be computed (too few points, no overlap, a non-finite value) the
result is NaN with the reason in ``note``; an overlap under
:data:`MIN_OVERLAP` of the range the two curves span together is computed,
and ``note`` says in words over which range (of quality for BD-rate, of
rate for BD-quality) and what share of the span it is. ``bd_rate_overlap``
and ``bd_quality_overlap`` give those shares (0 to 1).
"""

from __future__ import annotations

import math
import warnings

import bjontegaard

METHOD = "pchip"
MIN_POINTS = 4
#: An overlap under this share of the span of the two curves is noted (the ``bjontegaard`` package's threshold).
MIN_OVERLAP = 0.75


def _clean(rates, quality) -> tuple[list[float], list[float]]:
    pairs = sorted({(float(r), float(q)) for r, q in zip(rates, quality)
                    if math.isfinite(r) and r > 0 and math.isfinite(q)})
    return [r for r, _ in pairs], [q for _, q in pairs]


def overlap(anchor: list[float], test: list[float]) -> tuple[float, float, float]:
    """(share, low, high): the interval both value lists cover and its share of the interval either covers."""
    low, high = max(min(anchor), min(test)), min(max(anchor), max(test))
    span = max(max(anchor), max(test)) - min(min(anchor), min(test))
    return (max(high - low, 0.0) / span if span > 0 else 0.0), low, high


def _overlap_words(key: str, share: float, low: float, high: float, anchor: list[float], test: list[float]) -> str:
    """What the delta ``key`` was integrated over, in words, when that is under :data:`MIN_OVERLAP` of the span."""
    if key == "bd_rate":
        what, fmt = "quality", lambda a, b: f"{a:.2f}–{b:.2f} dB"
    else:
        what, fmt = "rate", lambda a, b: f"{a:.3g}–{b:.3g} bpp"
    curves = f"(the anchor covers {fmt(min(anchor), max(anchor))}, the test {fmt(min(test), max(test))})"
    name = "BD-rate" if key == "bd_rate" else "BD-quality"
    if share <= 0:
        return f"{name} undefined: the curves share no {what} range {curves}"
    return (f"{name} over {fmt(low, high)} only, {share:.0%} of the {what} range the two curves span {curves}: "
            "a partial Bjøntegaard delta")


def bd_delta(rate_anchor, quality_anchor, rate_test, quality_test) -> dict:
    """BD-rate (%) and BD-quality (dB) of test vs anchor:
    ``{"bd_rate", "bd_quality", "bd_rate_overlap", "bd_quality_overlap", "note"}``."""
    ra, qa = _clean(rate_anchor, quality_anchor)
    rt, qt = _clean(rate_test, quality_test)
    if min(len(ra), len(rt)) < MIN_POINTS:
        return {"bd_rate": math.nan, "bd_quality": math.nan, "bd_rate_overlap": math.nan, "bd_quality_overlap": math.nan,
                "note": f"needs {MIN_POINTS} finite points per curve (pchip fit), got {len(ra)} and {len(rt)}"}
    out, notes = {}, []
    for key, func, order in (("bd_rate", bjontegaard.bd_rate, 1), ("bd_quality", bjontegaard.bd_psnr, 0)):
        # bd_rate integrates over quality and bd_psnr over rate (in log10): sort by that variable
        a = sorted(zip(ra, qa), key=lambda p: p[order])
        t = sorted(zip(rt, qt), key=lambda p: p[order])
        base_a, base_t = [p[order] for p in a], [p[order] for p in t]
        share, low, high = overlap(*([math.log10(v) for v in b] for b in (base_a, base_t))) if order == 0 \
            else overlap(base_a, base_t)
        if order == 0:
            low, high = 10**low, 10**high
        value = math.nan
        if share > 0:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the overlap is judged and worded here
                value = func([p[0] for p in a], [p[1] for p in a], [p[0] for p in t], [p[1] for p in t],
                             method=METHOD, require_matching_points=False, min_overlap=0)
        if share < MIN_OVERLAP:
            notes.append(_overlap_words(key, share, low, high, base_a, base_t))
        out[key] = float(value) if math.isfinite(value) else math.nan
        out[f"{key}_overlap"] = share
    out["note"] = "; ".join(notes)
    return out
