"""The λ lookup table G(r): which λ gives a compression ratio or bpp, for one model. Imports no torch.

The paper's eq. "optimized multi R-D" trains one model for every trade-off and
picks the trade-off of a link from its compression ratio ``r`` through an R-D
mapping ``λ = G(r)`` "which utilizes a lookup table" and has no closed form.
:class:`LambdaTable` is that table, measured on a calibration set
(``pacp lut``) for one model.

Definitions, the same everywhere in the project:

* bpp = 8 · len(whole .pacp file) / (H · W)  (:func:`pacp_codec.bitstream.bits_per_pixel`);
* compression ratio r = compressed bits / raw bits of the 8-bit RGB image
  = bpp / 24 (:func:`ratio_from_bpp`, :func:`bpp_from_ratio`).

The table stores, for a grid of λ over the model's trained range, the mean bpp
and the mean PSNR of the decoded files over the calibration images, and is
interpolated piecewise linearly in (log λ, log bpp), so both directions - λ →
bpp and bpp (or r) → λ - are exact inverses of each other.

It offers only the rates that buy quality (:func:`efficient_points`, applied
when the table is built): a measured point is left out when it does not raise
the rate, when it does not raise the PSNR, when it lies under the upper
concave hull of (bpp, PSNR) (a mix of its neighbours gives more quality at its
rate: the convex part of the R-D curve, in distortion terms), and from the
first step up the hull that buys less than ``min_gain`` dB per bpp
(:data:`MIN_GAIN_DB_PER_BPP`, 1 dB: 0.1 dB for 0.1 bpp more) to the top. The
table's ends are therefore the range that rate control (``--ratio``,
``--bpp``, frame budgets) and the optimiser's codec-coupled ratios use; an
explicit λ may still be anything in the model's trained range.

Rate targeting with the table (one encode at λ = G(r), or a per-image search
of λ) is :mod:`pacp_codec.rate_control`; this module is what the optimiser
reads, and imports neither torch nor the codec.
"""

from __future__ import annotations

import bisect
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ConfigError, ValueOutOfRange
from .fileio import atomic_write_text
from .untrusted import excerpt, is_number, read_json

#: Raw bits per pixel of an 8-bit RGB image: the denominator of the compression ratio.
RAW_BITS_PER_PIXEL = 24
#: A step up the table must buy at least this much PSNR per bpp (dB/bpp); the steps above the first
#: that buys less are cut (:func:`efficient_points`).
MIN_GAIN_DB_PER_BPP = 1.0
LUT_FORMAT = "pacp-lut"
LUT_VERSION = 1


class LutError(ConfigError):
    """A λ table is missing, unreadable, or was measured with another model."""


class RateTargetWarning(UserWarning):
    """A rate target could not be met as asked: it was clamped to what is achievable."""


def ratio_from_bpp(bpp: float) -> float:
    """Compression ratio r = bpp / 24 (compressed bits over raw 8-bit RGB bits)."""
    return bpp / RAW_BITS_PER_PIXEL


def bpp_from_ratio(ratio: float) -> float:
    """Inverse of :func:`ratio_from_bpp`: bpp = 24 · r."""
    return ratio * RAW_BITS_PER_PIXEL


def default_table_path(checkpoint: str | os.PathLike) -> Path:
    """Where the table of a model file lives: ``NAME_lut.json`` beside ``NAME.safetensors``."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(f"{checkpoint.stem}_lut.json")


#: The λ table of the shipped default model (``pacp_codec/pretrained/mae_default.safetensors``), found
#: without importing the codec (and torch): what a scenario's ``compression.table: shipped`` names.
SHIPPED_TABLE = Path(__file__).resolve().parent / "pretrained" / "mae_default_lut.json"


def positive(value: float, what: str) -> float:
    """``value`` as a float; :class:`~pacp_codec.errors.ValueOutOfRange` naming ``what`` unless it is a finite
    positive number."""
    if not is_number(value) or value <= 0:
        raise ValueOutOfRange(f"{what} must be a positive number, got {value!r}")
    return float(value)


def _inside(x: float, lo: float, hi: float) -> bool:
    """``lo <= x <= hi`` up to a relative 1e-9: float round trips (exp of a log, r·24/24)
    land a hair outside the ends of a table, which is no reason to warn."""
    return lo * (1 - 1e-9) <= x <= hi * (1 + 1e-9)


def _interp(x: float, xs: list[float], ys: list[float]) -> float:
    """Piecewise linear interpolation of increasing ``xs``; ``x`` must lie in [xs[0], xs[-1]]."""
    i = min(max(bisect.bisect_right(xs, x) - 1, 0), len(xs) - 2)
    t = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + t * (ys[i + 1] - ys[i])


@dataclass(frozen=True)
class MeasuredPoint:
    """One λ of a table's grid as measured: mean bpp and mean PSNR (dB) over the calibration images."""

    lmbda: float
    bpp: float
    psnr: float


@dataclass(frozen=True)
class LeftOut:
    """A measured point a table does not offer: which rule of :func:`efficient_points` left it out, and why.

    ``rule`` is one of :data:`LEFT_OUT_RULES`: ``rate`` and ``psnr`` (it does not
    raise them: the model is not monotone there), ``hull`` (under the R-D hull),
    ``gain`` (the first step up that buys less than ``min_gain``) and ``above``
    (above that cut).
    """

    point: MeasuredPoint
    rule: str
    why: str

    def to_dict(self) -> dict:
        return {"lmbda": self.point.lmbda, "bpp": self.point.bpp, "psnr": self.point.psnr,
                "rule": self.rule, "why": self.why}


LEFT_OUT_RULES = ("rate", "psnr", "hull", "gain", "above")


def check_min_gain(min_gain: float | None, name: str = "min_gain") -> float | None:
    """``min_gain`` unchanged, or :class:`LutError` naming ``name`` unless it is None or a finite number ≥ 0."""
    if min_gain is not None and (not is_number(min_gain) or min_gain < 0):
        raise LutError(f"{name} must be a finite number >= 0 dB per bpp, got {min_gain!r}")
    return min_gain


def efficient_points(measured: list[MeasuredPoint], min_gain: float | None = MIN_GAIN_DB_PER_BPP
                     ) -> tuple[list[MeasuredPoint], list[LeftOut]]:
    """The points of ``measured`` (in increasing λ) a table offers, and the others (:class:`LeftOut`), in λ order.

    In order: a point that does not raise the rate or the PSNR over the last
    kept one; a point under the upper concave hull of (bpp, PSNR); then, up the
    hull, the first point whose step from the one before buys less than
    ``min_gain`` dB per bpp, and every point after it (the hull's steps buy less
    and less). ``min_gain = 0`` keeps every step that buys quality;
    ``min_gain = None`` judges the rate alone (every point that raises it),
    for a model whose quality is not yet worth judging.
    """
    check_min_gain(min_gain)
    kept: list[MeasuredPoint] = []
    dropped: list[LeftOut] = []
    for p in sorted(measured, key=lambda p: p.lmbda):
        if kept and p.bpp <= kept[-1].bpp:
            dropped.append(LeftOut(p, "rate", f"rate does not rise (λ={kept[-1].lmbda:.4g} gives {kept[-1].bpp:.4f} bpp)"))
        elif min_gain is None:
            kept.append(p)
        elif kept and p.psnr <= kept[-1].psnr:
            dropped.append(LeftOut(p, "psnr", f"PSNR does not rise (λ={kept[-1].lmbda:.4g} gives {kept[-1].psnr:.3f} dB)"))
        else:
            kept.append(p)
    if min_gain is None:
        return kept, dropped
    hull: list[MeasuredPoint] = []
    for p in kept:  # monotone chain: pop the last point while it lies on or under the chord to p
        while len(hull) >= 2 and _gain(hull[-2], p) >= _gain(hull[-2], hull[-1]):
            q = hull.pop()
            dropped.append(LeftOut(q, "hull", f"under the R-D hull (λ={hull[-1].lmbda:.4g} and λ={p.lmbda:.4g} "
                                              "mixed give more PSNR at its rate)"))
        hull.append(p)
    for i in range(1, len(hull)):
        gain = _gain(hull[i - 1], hull[i])
        if gain < min_gain:
            dropped.append(LeftOut(hull[i], "gain", f"the step up from {hull[i - 1].bpp:.4f} bpp buys {gain:.3f} dB "
                                                    f"per bpp, less than {min_gain:g}"))
            dropped += [LeftOut(q, "above", f"above the cut at λ={hull[i].lmbda:.4g}") for q in hull[i + 1:]]
            hull = hull[:i]
            break
    dropped.sort(key=lambda d: d.point.lmbda)
    return hull, dropped


def _gain(a: MeasuredPoint, b: MeasuredPoint) -> float:
    """PSNR bought per bpp from ``a`` to ``b`` (dB/bpp)."""
    return (b.psnr - a.psnr) / (b.bpp - a.bpp)


@dataclass(frozen=True)
class LambdaTable:
    """G(r): a strictly increasing table of (λ, mean bpp) for one model, interpolated in log-log.

    ``model_id`` is the hex identity of the model it was measured with
    (:func:`pacp_codec.checkpoint.model_id`); ``psnrs`` the mean PSNR (dB) at
    each point, when it was measured; ``info`` records how it was measured.
    """

    model_id: str
    lmbdas: tuple[float, ...]
    bpps: tuple[float, ...]
    psnrs: tuple[float, ...] | None = None
    info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if len(self.lmbdas) != len(self.bpps) or len(self.lmbdas) < 2:
            raise LutError(f"a λ table needs at least 2 (λ, bpp) points, got {len(self.lmbdas)} λ and {len(self.bpps)} bpp")
        if self.psnrs is not None and len(self.psnrs) != len(self.lmbdas):
            raise LutError(f"λ table: {len(self.psnrs)} PSNR values for {len(self.lmbdas)} points")
        for name, values in (("λ", self.lmbdas), ("bpp", self.bpps)):
            if not all(is_number(v) and v > 0 for v in values):
                raise LutError(f"λ table: every {name} must be a positive number")
            if any(b <= a for a, b in zip(values, values[1:])):
                raise LutError(f"λ table: {name} values must be strictly increasing")
        if not all(map(is_number, self.psnrs or ())):
            raise LutError("λ table: every PSNR must be a finite number")
        object.__setattr__(self, "_log_l", [math.log(v) for v in self.lmbdas])
        object.__setattr__(self, "_log_b", [math.log(v) for v in self.bpps])

    @property
    def lmbda_range(self) -> tuple[float, float]:
        return self.lmbdas[0], self.lmbdas[-1]

    @property
    def bpp_range(self) -> tuple[float, float]:
        return self.bpps[0], self.bpps[-1]

    @property
    def ratio_range(self) -> tuple[float, float]:
        return ratio_from_bpp(self.bpps[0]), ratio_from_bpp(self.bpps[-1])

    def bpp_for_lmbda(self, lmbda: float) -> float:
        """Mean rate (bpp) the table predicts at ``lmbda``; λ outside the table is clamped with a warning."""
        lmbda = positive(lmbda, "λ")
        lo, hi = self.lmbda_range
        clamped = min(max(lmbda, lo), hi)
        if not _inside(lmbda, lo, hi):
            warnings.warn(f"λ={lmbda:g} is outside the table's range [{lo:g}, {hi:g}]; clamped to λ={clamped:g}",
                          RateTargetWarning, stacklevel=2)
        lmbda = clamped
        return math.exp(_interp(math.log(lmbda), self._log_l, self._log_b))

    def ratio_for_lmbda(self, lmbda: float) -> float:
        """Compression ratio r = bpp / 24 the table predicts at ``lmbda``."""
        return ratio_from_bpp(self.bpp_for_lmbda(lmbda))

    def psnr_for_bpp(self, bpp: float) -> float | None:
        """Mean PSNR (dB) the table predicts at ``bpp`` (linear in log bpp; clamped to the table's range,
        silently), or None for a table without PSNR."""
        if self.psnrs is None:
            return None
        lo, hi = self.bpp_range
        return _interp(math.log(min(max(positive(bpp, "bpp"), lo), hi)), self._log_b, list(self.psnrs))

    def clamp_bpp(self, bpp: float) -> tuple[float, bool]:
        """``bpp`` clamped to the table's range, and whether it had to be (with a warning that says so)."""
        bpp = positive(bpp, "target bpp")
        lo, hi = self.bpp_range
        clamped = min(max(bpp, lo), hi)
        if _inside(bpp, lo, hi):
            return clamped, False
        cut = self.info.get("cut", {})
        above = (f" (above it a step up buys less than {cut['min_gain_db_per_bpp']:g} dB per bpp)"
                 if bpp > hi and any(p.get("rule") == "gain" for p in cut.get("left_out", [])) else "")
        warnings.warn(
            f"target {bpp:.4g} bpp (r={ratio_from_bpp(bpp):.4g}) is outside the range the model's λ table offers "
            f"[{lo:.4g}, {hi:.4g}] bpp (r in [{ratio_from_bpp(lo):.4g}, {ratio_from_bpp(hi):.4g}]){above}; "
            f"clamped to {clamped:.4g} bpp",
            RateTargetWarning, stacklevel=3,
        )
        return clamped, True

    def lmbda_for_bpp(self, bpp: float) -> float:
        """λ whose mean rate is ``bpp``; a target outside the table is clamped with a :class:`RateTargetWarning`."""
        bpp, _ = self.clamp_bpp(bpp)
        return math.exp(_interp(math.log(bpp), self._log_b, self._log_l))

    def lmbda_for_ratio(self, ratio: float) -> float:
        """G(r) of eq. "optimized multi R-D": λ for compression ratio r = bpp / 24."""
        return self.lmbda_for_bpp(bpp_from_ratio(positive(ratio, "compression ratio")))

    def left_out_lines(self) -> list[str]:
        """One line per measured point the table does not offer, with its reason (``info["cut"]``)."""
        return [f"left out λ={d['lmbda']:.4g} ({d['bpp']:.4f} bpp, {d['psnr']:.2f} dB): {d['why']}"
                for d in self.info.get("cut", {}).get("left_out", [])]

    def check_model(self, model_id_hex: str) -> None:
        """Raises :class:`LutError` unless the table was measured with the model ``model_id_hex``."""
        if self.model_id != model_id_hex:
            source = self.info.get("path", "the λ table")
            raise LutError(
                f"{source} was measured with model {self.model_id}, this model is {model_id_hex}: "
                "build a table for this model with `pacp lut`"
            )

    def to_dict(self) -> dict:
        info = {k: v for k, v in self.info.items() if k != "path"}
        return {
            "format": LUT_FORMAT,
            "version": LUT_VERSION,
            "model_id": self.model_id,
            "definition": "bpp = 8 * bytes of the whole .pacp file / (H * W); compression ratio r = bpp / 24; "
                          "bpp and PSNR (RGB, peak 255, of the decoded file) are means over the calibration images; "
                          "interpolation is linear in (log λ, log bpp); the points are the rates that buy quality "
                          "(see 'cut')",
            "points": [{"lmbda": l, "bpp": b, "ratio": ratio_from_bpp(b)} | ({} if q is None else {"psnr": q})
                       for l, b, q in zip(self.lmbdas, self.bpps, self.psnrs or [None] * len(self.lmbdas))],
            **info,
        }

    def save(self, path: str | os.PathLike) -> None:
        """Writes the table as JSON, atomically."""
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> LambdaTable:
        """Reads a table written by :meth:`save` (:func:`pacp_codec.untrusted.read_json`: size and nesting
        bounded); raises :class:`LutError` naming the file and the first bad field on anything else."""
        path = Path(path)
        data = read_json(path, "λ table", LutError)
        try:
            return cls._from_dict(data, path)
        except LutError as exc:
            raise LutError(f"{path}: {exc}") from None

    @classmethod
    def _from_dict(cls, data: object, path: Path) -> LambdaTable:
        """The table of a parsed JSON file, every field it uses checked by type and range first."""
        if not isinstance(data, dict):
            raise LutError(f"not a pacp λ table (a JSON {type(data).__name__}, not an object)")
        if data.get("format") != LUT_FORMAT or data.get("version") != LUT_VERSION:
            raise LutError(f"not a pacp λ table (format {excerpt(data.get('format'))}, "
                           f"version {excerpt(data.get('version'))})")
        model = data.get("model_id")
        if not (isinstance(model, str) and 0 < len(model) <= 64 and all(c in "0123456789abcdef" for c in model)):
            raise LutError(f"model_id is {excerpt(model)}, expected a model id (hexadecimal digits)")
        points = _points(data.get("points"), "points", ("lmbda", "bpp"), ("psnr",))
        if "cut" in data:
            _check_cut(data["cut"])
        skip = ("format", "version", "model_id", "points", "definition")
        return cls(
            model_id=model,
            lmbdas=tuple(float(p["lmbda"]) for p in points),
            bpps=tuple(float(p["bpp"]) for p in points),
            psnrs=tuple(float(p["psnr"]) for p in points) if all("psnr" in p for p in points) else None,
            info={k: v for k, v in data.items() if k not in skip} | {"path": str(path)},
        )


#: Most points a table file may list.
MAX_POINTS = 1024


def _points(value: object, where: str, numbers: tuple[str, ...], optional: tuple[str, ...] = ()) -> list[dict]:
    """``value`` as a list of at most :data:`MAX_POINTS` objects whose keys ``numbers`` (and ``optional``
    ones, where present) are finite numbers; :class:`LutError` naming ``where`` otherwise."""
    if not isinstance(value, list) or len(value) > MAX_POINTS:
        raise LutError(f"{where} is {excerpt(value)}, expected a list of at most {MAX_POINTS} points")
    for i, point in enumerate(value):
        if not isinstance(point, dict):
            raise LutError(f"{where}[{i}] is {excerpt(point)}, expected an object")
        for key in numbers + tuple(k for k in optional if k in point):
            if not is_number(point.get(key)):
                raise LutError(f"{where}[{i}].{key} is {excerpt(point.get(key))}, expected a number")
    return value


def _check_cut(cut: object) -> None:
    """The ``cut`` record of a table file (what :meth:`LambdaTable.clamp_bpp` and ``left_out_lines`` read)."""
    if not isinstance(cut, dict) or not (cut.get("min_gain_db_per_bpp") is None or is_number(cut["min_gain_db_per_bpp"])):
        raise LutError(f"cut is {excerpt(cut)}, expected {{min_gain_db_per_bpp: a number or null, left_out: [...]}}")
    left_out = _points(cut.get("left_out", []), "cut.left_out", ("lmbda", "bpp", "psnr"))
    for i, entry in enumerate(left_out):
        if entry.get("rule") not in LEFT_OUT_RULES or not isinstance(entry.get("why"), str):
            raise LutError(f"cut.left_out[{i}] is {excerpt(entry)}, expected a rule of {', '.join(LEFT_OUT_RULES)} "
                           "and a why")
        if entry["rule"] == "gain" and cut.get("min_gain_db_per_bpp") is None:
            raise LutError(f"cut.left_out[{i}] is cut by the gain rule, but cut.min_gain_db_per_bpp is not a number")
