"""Rate targeting: a compression ratio or bpp in, a ``.pacp`` file of that size out, and the measurement of λ tables.

Uses the codec's public API (:class:`pacp_codec.codec.Codec`) and the λ table
of :mod:`pacp_codec.lambda_table`.

* **table mode** (:func:`compress_to_rate`, ``exact=False``): λ = G(r) from
  the table, one encode; the size lands near the target on average over
  images like the calibration set.
* **exact mode** (``exact=True``): a per-image bisection on the continuous λ,
  in log λ, that stops as soon as the file is within ``tolerance`` (2 %) of
  the byte budget ``bpp · H · W / 8``; when no λ of the range gets there it
  returns the closest size it found and says so.
* **a budget never to exceed** (:func:`compress_to_budget`, what ``pacp
  pipeline`` uses: a frame must fit its link): exact mode takes the largest λ
  whose file is at most the budget, within 3 % under it; table mode encodes at
  G(r) and, when that file is over the budget, corrects from the measured size
  until it fits.

No search goes above the top of the model's table (:func:`search_range`), the
last rate that buys quality; only without a table (exact mode) does it use the
model's whole trained range. A target outside the range (of the table in
table mode, of what the range can produce for the image in exact mode) is
clamped to the nearest achievable point and reported by a
:class:`~pacp_codec.lambda_table.RateTargetWarning`, never silently. :func:`build_table` measures a model's table (``pacp lut``).
"""

from __future__ import annotations

import math
import os
import time
import warnings
from dataclasses import dataclass

import numpy as np

from .bitstream import bits_per_pixel
from .codec import Codec
from .errors import ValueOutOfRange
from .lambda_table import (
    MIN_GAIN_DB_PER_BPP,
    LambdaTable,
    LutError,
    MeasuredPoint,
    RateTargetWarning,
    bpp_from_ratio,
    check_min_gain,
    default_table_path,
    efficient_points,
    positive,
    ratio_from_bpp,
)
from .metrics import psnr

#: Exact mode's default tolerance on the byte budget (relative).
EXACT_TOLERANCE = 0.02
#: Exact mode stops after this many encodes and returns the closest size found.
EXACT_MAX_ENCODES = 16
#: Exact mode's first step from the table's guess, in log λ (×1.28 in λ), doubled until the budget is bracketed.
EXACT_FIRST_STEP = 0.25


def build_table(codec: Codec, images, lmbdas: list[float], progress=None, min_gain: float | None = MIN_GAIN_DB_PER_BPP,
                **info) -> LambdaTable:
    """Measures mean real bpp and PSNR over ``images`` at each λ and returns the table of the rates that buy quality.

    ``images`` are (H, W, 3) uint8 arrays; each is encoded at every λ and the
    file decoded for its PSNR; ``progress`` (optional) is called once per
    image and λ. :func:`~pacp_codec.lambda_table.efficient_points` with
    ``min_gain`` (dB per bpp) decides which points the table offers; the others
    are listed in its ``cut`` with the reason, and a point left out for not
    raising the rate or the PSNR is also warned about (an under-trained model
    may be non-monotone). ``info`` is stored in the table (e.g. the calibration
    folder).
    """
    check_min_gain(min_gain)  # before the encodes, not after them
    images = list(images)
    if not images:
        raise LutError("no calibration images")
    lmbdas = sorted({codec.check_lmbda(l) for l in lmbdas})
    if len(lmbdas) < 2:
        raise LutError("a λ table needs at least 2 distinct λ")
    measured = []
    for lmbda in lmbdas:
        rate = quality = 0.0
        for image in images:
            data = codec.compress(image, lmbda)
            rate += bits_per_pixel(data, *image.shape[:2])
            quality += psnr(image, codec.decompress(data))
            if progress is not None:
                progress()
        measured.append(MeasuredPoint(lmbda, rate / len(images), quality / len(images)))
    kept, dropped = efficient_points(measured, min_gain)
    if len(kept) < 2:
        raise LutError(f"only {len(kept)} of the {len(measured)} measured λ raise the rate and buy quality "
                       f"({', '.join(f'{p.bpp:.4f} bpp / {p.psnr:.2f} dB' for p in measured)}): no λ table for this model")
    not_monotone = [d for d in dropped if d.rule in ("rate", "psnr")]
    if not_monotone:
        warnings.warn("points left out of the λ table as the model is not monotone there: "
                      + "; ".join(f"λ={d.point.lmbda:.4g} ({d.point.bpp:.4f} bpp, {d.point.psnr:.3f} dB): {d.why}"
                                  for d in not_monotone),
                      stacklevel=2)
    return LambdaTable(
        model_id=codec.model_id.hex(),
        lmbdas=tuple(p.lmbda for p in kept),
        bpps=tuple(p.bpp for p in kept),
        psnrs=tuple(p.psnr for p in kept),
        info={
            "lmbda_range": list(codec.lmbda_range),
            "calibration_images": len(images),
            "measured": [{"lmbda": p.lmbda, "bpp": p.bpp, "psnr": p.psnr} for p in measured],
            "cut": {"min_gain_db_per_bpp": min_gain,
                    "left_out": [d.to_dict() for d in dropped]},
            **info,
        },
    )


def search_range(codec: Codec, table: LambdaTable | None) -> tuple[float, float]:
    """The λ range a rate search may use, as float32 values the codec accepts: from the model's smallest λ
    (a smaller file always helps a budget) to the table's top, the last rate that buys quality; without a
    table, the model's whole trained range."""
    lo, hi = codec.lmbda_range
    if table is not None:
        hi = min(hi, table.lmbda_range[1])
    return codec.check_lmbda(lo), codec.check_lmbda(hi)


@dataclass(frozen=True)
class RateResult:
    """The outcome of :func:`compress_to_rate`: the file and how close it came to the target."""

    data: bytes
    lmbda: float
    target_bpp: float
    bpp: float
    mode: str  # "table" or "exact"
    encodes: int
    seconds: float
    #: table mode: the target was outside the table and clamped; exact mode: the budget was not met
    clamped: bool
    #: exact mode only: the size is within ``tolerance`` of the byte budget
    within_tolerance: bool | None = None
    tolerance: float | None = None

    @property
    def ratio(self) -> float:
        return ratio_from_bpp(self.bpp)

    @property
    def relative_error(self) -> float:
        """(achieved - requested) / requested, on bpp (equivalently on bytes)."""
        return (self.bpp - self.target_bpp) / self.target_bpp

    def describe(self) -> str:
        """One human-readable line on how the target was met."""
        head = f"target {self.target_bpp:.4f} bpp (r={ratio_from_bpp(self.target_bpp):.5f}), achieved {self.bpp:.4f} bpp ({self.relative_error:+.1%})"
        if self.mode == "table":
            return f"table mode: {head}{', target clamped to the table range' if self.clamped else ''}"
        if self.within_tolerance:
            verdict = f"within {self.tolerance:.0%} of the byte budget"
        else:
            verdict = f"not reachable within {self.tolerance:.0%}: closest achievable size"
        return f"exact mode: {head}, {verdict} after {self.encodes} encode{'s' if self.encodes > 1 else ''}"


def _exact_search(codec: Codec, image, budget: float, tolerance: float, lmbda_range: tuple[float, float],
                  first_lmbda: float | None) -> tuple[bytes, float, int, bool]:
    """Bracketing bisection on log λ for a file within ``tolerance`` of ``budget`` bytes.

    Returns (data, λ, encodes, within tolerance). The model's rate rises with
    λ. The first probe is the table's guess when there is one (else the middle
    of the range in log λ); from there the search steps towards the budget,
    doubling the step (first :data:`EXACT_FIRST_STEP` in log λ after a table
    guess, a quarter of the range otherwise) and stopping at the ends of
    ``lmbda_range``, until two probes bracket the budget; it then bisects the
    bracket in log λ. If an end of the range is reached without bracketing the
    budget, that end is the closest achievable size. At most
    :data:`EXACT_MAX_ENCODES` encodes; the closest size found is returned.
    """
    lo_l, hi_l = lmbda_range
    lo, hi = math.log(lo_l), math.log(hi_l)
    tried: dict[float, bytes] = {}
    small, large = -math.inf, math.inf  # log λ of the largest too-small and the smallest too-large file

    def probe(x: float) -> bool:
        """Encodes at log λ ``x``, narrows the bracket, and says whether the budget is met."""
        nonlocal small, large
        lmbda = codec.check_lmbda(min(max(math.exp(x), lo_l), hi_l))
        if lmbda not in tried:
            tried[lmbda] = codec.compress(image, lmbda)
        size = len(tried[lmbda])
        if abs(size - budget) <= tolerance * budget:
            return True
        if size < budget:
            small = max(small, x)
        else:
            large = min(large, x)
        return False

    def closest() -> tuple[bytes, float, int, bool]:
        lmbda = min(tried, key=lambda l: abs(len(tried[l]) - budget))
        return tried[lmbda], lmbda, len(tried), abs(len(tried[lmbda]) - budget) <= tolerance * budget

    x = math.log(first_lmbda) if first_lmbda is not None else 0.5 * (lo + hi)
    step = EXACT_FIRST_STEP if first_lmbda is not None else 0.25 * (hi - lo)
    if probe(x):
        return closest()
    while not (math.isfinite(small) and math.isfinite(large)) and len(tried) < EXACT_MAX_ENCODES:
        x = min(x + step, hi) if math.isinf(large) else max(x - step, lo)
        if (x == hi and small == hi) or (x == lo and large == lo):
            return closest()  # the budget lies beyond this end of the range
        step *= 2
        if probe(x):
            return closest()
    while len(tried) < EXACT_MAX_ENCODES and large - small > 1e-6:  # 1e-6: finer than float32 resolves λ
        if probe(0.5 * (small + large)):
            break
    return closest()


def load_table_for(codec: Codec, lut: LambdaTable | str | os.PathLike | None = None, required: bool = True) -> LambdaTable | None:
    """The λ table to use with ``codec``, checked against its model.

    ``lut`` may be a table, a path, or ``None`` for the table shipped beside the
    codec's checkpoint (:func:`default_table_path`). A missing default table is
    an error when ``required`` (table mode), else ``None`` (exact mode can
    search without one).
    """
    if isinstance(lut, LambdaTable):
        table = lut
    elif lut is not None:
        table = LambdaTable.load(lut)
    else:
        path = default_table_path(codec.checkpoint_path) if codec.checkpoint_path is not None else None
        if path is None or not path.is_file():
            if not required:
                return None
            where = f"beside the checkpoint (expected {path})" if path else "for a model not loaded from a file"
            raise LutError(
                f"no λ table {where}: build one with `pacp lut --data DIR --out {path or 'lut.json'}`, "
                "pass one with --lut, or use exact mode (--exact)"
            )
        table = LambdaTable.load(path)
    table.check_model(codec.model_id.hex())
    return table


def compress_to_rate(
    codec: Codec,
    image,
    *,
    bpp: float | None = None,
    ratio: float | None = None,
    exact: bool = False,
    lut: LambdaTable | str | os.PathLike | None = None,
    tolerance: float = EXACT_TOLERANCE,
) -> RateResult:
    """Compresses ``image`` to a target rate given as ``bpp`` or compression ``ratio`` (r = bpp / 24).

    ``lut`` is resolved by :func:`load_table_for` (default: the table beside the
    checkpoint) and must have been measured with the codec's model. Table mode
    (``exact=False``) needs it and encodes once at λ = G(r). Exact mode bisects
    λ per image until the file is within ``tolerance`` of the byte budget; the
    table, when there is one, gives the first guess. Out-of-range targets are
    clamped with a :class:`RateTargetWarning`.
    """
    if (bpp is None) == (ratio is None):
        raise ValueError("give exactly one of bpp= and ratio=")
    target = positive(bpp, "target bpp") if bpp is not None else bpp_from_ratio(positive(ratio, "compression ratio"))
    if not 0 < tolerance < 1:
        raise ValueError(f"tolerance must be in (0, 1), got {tolerance!r}")
    array = codec.as_array(image)
    h, w = array.shape[:2]
    table = load_table_for(codec, lut, required=not exact)
    start = time.perf_counter()
    if not exact:
        clamped_bpp, clamped = table.clamp_bpp(target)
        lmbda = codec.check_lmbda(table.lmbda_for_bpp(clamped_bpp))
        data = codec.compress(array, lmbda)
        return RateResult(data, lmbda, target, bits_per_pixel(data, h, w), "table", 1, time.perf_counter() - start, clamped)
    first = None
    if table is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RateTargetWarning)  # exact mode judges reachability itself
            first = table.lmbda_for_bpp(target)
    budget = target * h * w / 8
    data, lmbda, encodes, met = _exact_search(codec, array, budget, tolerance, search_range(codec, table), first)
    result = RateResult(data, lmbda, target, bits_per_pixel(data, h, w), "exact", encodes,
                        time.perf_counter() - start, not met, met, tolerance)
    if not met:
        warnings.warn(
            f"{w}x{h} image: no λ in the {'table' if table is not None else 'model'}'s range gives {budget:.0f} bytes ({target:.4g} bpp) within "
            f"{tolerance:.0%}; closest achievable is {len(data)} bytes ({result.bpp:.4g} bpp, "
            f"{result.relative_error:+.1%}) at λ={lmbda:.4g}",
            RateTargetWarning, stacklevel=2,
        )
    return result


#: :func:`compress_to_budget`'s default: exact mode stops once the file is within 3 % under the budget.
BUDGET_TOLERANCE = 0.03
#: Table mode's safety factor on each correction step (the step aims this much below the budget).
BUDGET_CORRECTION_MARGIN = 0.98
#: Exact mode's first step from a guess made with a link's last frame, in log λ (×1.05 in λ, about 3.5 % in size).
MEMORY_STEP = 0.05


@dataclass(frozen=True)
class BudgetResult:
    """The outcome of :func:`compress_to_budget`: a file of at most ``budget_bytes`` bytes, when the model can make one."""

    data: bytes
    lmbda: float
    budget_bytes: int
    mode: str  # "table" or "exact"
    encodes: int
    seconds: float
    tolerance: float

    @property
    def size(self) -> int:
        return len(self.data)

    @property
    def fits(self) -> bool:
        """The file is at most the budget (False only when even the model's smallest file for the image is larger)."""
        return self.size <= self.budget_bytes

    @property
    def fill(self) -> float:
        """size / budget."""
        return self.size / self.budget_bytes

    @property
    def reached(self) -> bool:
        """Within ``tolerance`` under the budget: (1 - tolerance) · budget ≤ size ≤ budget."""
        return self.fits and self.fill >= 1 - self.tolerance


def compress_to_budget(
    codec: Codec,
    image,
    budget_bytes: int,
    *,
    exact: bool = True,
    lut: LambdaTable | str | os.PathLike | None = None,
    tolerance: float = BUDGET_TOLERANCE,
    last: BudgetResult | None = None,
) -> BudgetResult:
    """Compresses ``image`` into a file of at most ``budget_bytes`` bytes, never more when the model can help it.

    * **exact** (default): the largest λ of the range (:func:`search_range`) whose file fits, searched in log λ from the
      table's guess (when there is a table) by bracketing and bisection; it stops as soon as a fitting file is
      within ``tolerance`` (3 %) under the budget. When the range's top λ still fits, that is the answer (the
      budget is more than the image needs at the top quality: :attr:`BudgetResult.reached` is False).
    * **table**: one encode at λ = G(budget's bpp) of the table; if that file is over the budget, a correction
      step from the measured size (the target scaled by budget / size, and by a 2 % margin) and another encode,
      repeated until the file fits. A first file under the budget is kept as it is, however far under.

    Either way a file larger than the budget comes back only when the range's smallest λ is still too large
    (:attr:`BudgetResult.fits` is False); the caller decides what that means.

    **Memory** (``last``: the result of the same link's previous frame, of the same size and much like this one): the
    table is read as if it had been measured on that frame, its rates scaled by what the frame cost over what
    the table predicts at its λ (``last.size`` against ``bpp_for_lmbda(last.lmbda)``), and the first encode
    aims :data:`BUDGET_CORRECTION_MARGIN` under the budget (table mode) or at the middle of the tolerance
    window (exact mode, which then steps by :data:`MEMORY_STEP` in log λ). Without a table (exact mode) the
    first probe is ``last.lmbda``.
    """
    budget_bytes = int(budget_bytes)
    if budget_bytes <= 0:
        raise ValueOutOfRange(f"budget must be a positive number of bytes, got {budget_bytes!r}")
    if not 0 < tolerance < 1:
        raise ValueError(f"tolerance must be in (0, 1), got {tolerance!r}")
    search = _BudgetSearch(codec, codec.as_array(image), budget_bytes, load_table_for(codec, lut, required=not exact),
                           tolerance, last)
    return search.exact() if exact else search.table_mode()


class _BudgetSearch:
    """One :func:`compress_to_budget` call: the files tried (λ -> bytes) and the two ways of choosing λ."""

    def __init__(self, codec: Codec, array: np.ndarray, budget_bytes: int, table: LambdaTable | None,
                 tolerance: float, last: BudgetResult | None) -> None:
        self.codec, self.array, self.budget, self.table, self.tolerance, self.last = (
            codec, array, budget_bytes, table, tolerance, last)
        h, w = array.shape[:2]
        self.lo_l, self.hi_l = search_range(codec, table)
        self.target = budget_bytes * 8 / (h * w)
        self.start = time.perf_counter()
        self.tried: dict[float, bytes] = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RateTargetWarning)  # a λ or target beyond the table: its end
            # what the link's last frame cost over what the table predicts at its λ (1: the table as measured)
            self.scale = (bits_per_pixel(last.data, h, w) / table.bpp_for_lmbda(last.lmbda)
                          if last is not None and table is not None else 1.0)

    def clamp(self, lmbda: float) -> float:
        """``lmbda`` as coded, within the search range."""
        return self.codec.check_lmbda(min(max(lmbda, self.lo_l), self.hi_l))

    def encode(self, lmbda: float) -> int:
        lmbda = self.clamp(lmbda)
        if lmbda not in self.tried:
            self.tried[lmbda] = self.codec.compress(self.array, lmbda)
        return len(self.tried[lmbda])

    def guess(self, bpp: float) -> float:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RateTargetWarning)  # a target beyond the table: its end is the guess
            return self.table.lmbda_for_bpp(bpp / self.scale)

    def result(self, mode: str) -> BudgetResult:
        tried = self.tried
        fitting = [l for l, d in tried.items() if len(d) <= self.budget]
        lmbda = max(fitting, key=lambda l: len(tried[l])) if fitting else min(tried, key=lambda l: len(tried[l]))
        return BudgetResult(tried[lmbda], lmbda, self.budget, mode, len(tried), time.perf_counter() - self.start,
                            self.tolerance)

    def table_mode(self) -> BudgetResult:
        """The table's λ for the budget, corrected from the measured size while the file is over it."""
        aim = self.target * (BUDGET_CORRECTION_MARGIN if self.last is not None else 1.0)
        lmbda = self.clamp(self.guess(aim))
        size = self.encode(lmbda)
        while size > self.budget and len(self.tried) < EXACT_MAX_ENCODES and lmbda > self.lo_l:
            aim *= self.budget / size * BUDGET_CORRECTION_MARGIN
            nxt = self.clamp(self.guess(aim))
            if nxt >= lmbda:  # the table's bottom: it predicts no smaller λ, so halve
                nxt = self.codec.check_lmbda(max(self.lo_l, lmbda / 2))
            lmbda = nxt
            size = self.encode(lmbda)
        return self.result("table")

    def exact(self) -> BudgetResult:
        """The largest λ whose file fits, within the tolerance under the budget: bracketing, then bisection in log λ."""
        lo, hi = math.log(self.lo_l), math.log(self.hi_l)
        small, large = -math.inf, math.inf  # log λ of the largest fitting and the smallest too-large file

        def probe(x: float) -> bool:
            """Encodes at log λ ``x``, narrows the bracket; True when the file fits within the tolerance."""
            nonlocal small, large
            size = self.encode(math.exp(x))
            if size <= self.budget:
                small = max(small, x)
                return size >= (1 - self.tolerance) * self.budget
            large = min(large, x)
            return False

        last, table = self.last, self.table
        if table is not None:
            aim = self.target * (1 - self.tolerance / 2 if last is not None else 1.0)
            x = math.log(min(max(self.guess(aim), self.lo_l), self.hi_l))
        else:
            x = math.log(min(max(last.lmbda, self.lo_l), self.hi_l)) if last is not None else 0.5 * (lo + hi)
        step = MEMORY_STEP if last is not None else EXACT_FIRST_STEP if table is not None else 0.25 * (hi - lo)
        if probe(x):
            return self.result("exact")
        while not (math.isfinite(small) and math.isfinite(large)) and len(self.tried) < EXACT_MAX_ENCODES:
            if math.isinf(large):  # every file so far fits: go up
                if x >= hi:
                    return self.result("exact")  # the top λ fits: the budget is more than the image needs
                x = min(x + step, hi)
            else:  # every file so far is too large: go down
                if x <= lo:
                    return self.result("exact")  # even the smallest λ is too large
                x = max(x - step, lo)
            step *= 2
            if probe(x):
                return self.result("exact")
        while len(self.tried) < EXACT_MAX_ENCODES and large - small > 1e-6:
            if probe(0.5 * (small + large)):
                break
        return self.result("exact")
