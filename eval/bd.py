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
result is NaN with the reason in ``note``; a partial overlap under 75 % is
computed and noted.
"""

from __future__ import annotations

import math
import warnings

import bjontegaard

METHOD = "pchip"
MIN_POINTS = 4


def _clean(rates, quality) -> tuple[list[float], list[float]]:
    pairs = sorted({(float(r), float(q)) for r, q in zip(rates, quality)
                    if math.isfinite(r) and r > 0 and math.isfinite(q)})
    return [r for r, _ in pairs], [q for _, q in pairs]


def bd_delta(rate_anchor, quality_anchor, rate_test, quality_test) -> dict:
    """BD-rate (%) and BD-quality (dB) of test vs anchor: ``{"bd_rate", "bd_quality", "note"}``."""
    ra, qa = _clean(rate_anchor, quality_anchor)
    rt, qt = _clean(rate_test, quality_test)
    if min(len(ra), len(rt)) < MIN_POINTS:
        return {"bd_rate": math.nan, "bd_quality": math.nan,
                "note": f"needs {MIN_POINTS} finite points per curve (pchip fit), got {len(ra)} and {len(rt)}"}
    out, notes = {}, []
    for key, func, order in (("bd_rate", bjontegaard.bd_rate, 1), ("bd_quality", bjontegaard.bd_psnr, 0)):
        # bd_rate integrates over quality and bd_psnr over rate: sort by that variable
        a = sorted(zip(ra, qa), key=lambda p: p[order])
        t = sorted(zip(rt, qt), key=lambda p: p[order])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            value = func([p[0] for p in a], [p[1] for p in a], [p[0] for p in t], [p[1] for p in t],
                         method=METHOD, require_matching_points=False)
        notes += [f"{key}: " + str(w.message).split(" You can silence")[0] for w in caught]
        out[key] = float(value) if math.isfinite(value) else math.nan
    out["note"] = "; ".join(notes)
    return out
