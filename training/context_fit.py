"""Fits the causal-context tables (:mod:`pacp_codec.context`) of a model to training images.

Used by ``pacp context-fit``. The model's λ range is cut into ``bands``
log-uniform bands; for each, the latents of every image are taken at the
band's geometric centre, cut into the coder's row blocks, and

* the channels are ordered by their mean magnitude (largest first);
* each channel's reference channels are the earlier channels whose 3x3
  magnitude sums correlate best with its magnitude;
* per channel and anchor kind, a least-squares fit of ``ŷ`` on the mean
  features gives the mean weights (rounded to integers, 2^MEAN_SHIFT per
  unit), then one of ``|ŷ - μ|`` on the scale features the scale weights
  (2^10 per unit), and the quantiles of the integer context value the
  ``bins`` bin edges;
* per bin, the residuals' counts, smoothed towards the channel's marginal with
  ``prior`` pseudo-counts, give a pmf, quantised to a 16-bit CDF with
  CompressAI's ``pmf_to_quantized_cdf`` (residuals outside the channel's
  training range are escape-coded).

Deterministic: the same model and images give the same tables (tested at
one and two PyTorch threads).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from pacp_codec import context_kernels as kernels
from pacp_codec.context import (
    CLIP, ENERGY_CLIP, FEATURES, GROUP, KINDS, MAX_BIAS, MAX_WEIGHT, MEAN_FEATURES, MEAN_SHIFT, REFERENCES,
    ContextTables, anchor_masks, float32_bits, row_blocks,
)

#: fixed-point scale of the context weights
WEIGHT_SCALE = 1 << 10
#: smallest probability of the escape (out-of-range) symbol
ESCAPE_MASS = 2.0**-14
#: widest symbol range a CDF covers; beyond it symbols are escape-coded
MAX_SUPPORT = 511


def band_edges(lmbda_range: tuple[float, float], bands: int) -> tuple[list[float], list[float]]:
    """The λ where each band ends (``bands - 1`` values) and each band's centre, log-uniform over the range."""
    lo, hi = (math.log(v) for v in lmbda_range)
    cuts = [math.exp(lo + (hi - lo) * k / bands) for k in range(bands + 1)]
    return cuts[1:-1], [math.sqrt(a * b) for a, b in zip(cuts[:-1], cuts[1:])]


@torch.no_grad()
def latent_symbols(model, images: list[torch.Tensor], lmbda: float) -> np.ndarray:
    """The coded symbols (N, C, H, W) int32 of equally sized images (1, 3, H, W) at ``lmbda``."""
    eb = model.entropy_bottleneck
    out = []
    for x in images:
        y, gain = model.analysis(x, lmbda)
        out.append(eb.symbols(y[0], gain[0]))
    return np.stack(out)


def coded_blocks(symbols: np.ndarray) -> np.ndarray:
    """Latents (N, C, H, W) cut into the coder's row blocks (:func:`~pacp_codec.context.row_blocks`), stacked
    (N·blocks, C, h, W); blocks of unequal height are cut to the smaller one's."""
    blocks = row_blocks(symbols.shape[2])
    height = min(end - start for start, end in blocks)
    return np.concatenate([symbols[:, :, start : start + height] for start, _ in blocks])


def choose_order(symbols: np.ndarray) -> np.ndarray:
    """Coding order: largest mean magnitude first, ties by index."""
    mean = np.abs(symbols).mean(axis=(0, 2, 3))
    return np.argsort(-mean, kind="stable").astype(np.int32)


def choose_refs(features: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Per channel, the REFERENCES channels of earlier groups whose 3x3 sums best correlate with its magnitude,
    from the blocks' features (:func:`block_features`)."""
    c = order.size

    def standardised(a: np.ndarray) -> np.ndarray:
        flat = a.astype(np.float64)
        flat -= flat.mean(1, keepdims=True)
        return flat / np.maximum(np.linalg.norm(flat, axis=1, keepdims=True), 1e-12)

    corr = standardised(features[kernels.VALUE, :c]) @ standardised(features[kernels.BOX, :c]).T  # corr[c, r]
    refs = np.full((c, REFERENCES), -1, dtype=np.int32)
    for rank, ch in enumerate(order):
        earlier = [r for r in order[: rank // GROUP * GROUP] if corr[ch, r] > 0]
        best = sorted(earlier, key=lambda r: (-corr[ch, r], r))[:REFERENCES]
        refs[ch, : len(best)] = best
    return refs


def block_features(blocks: np.ndarray, order: np.ndarray) -> np.ndarray:
    """The features (PLANES, C + 1, N·h·w) of blocks (N, C, h, w) coded in ``order``, block after block
    (:func:`~pacp_codec.context_kernels.block_features`: what the coder sees)."""
    n, c, h, w = blocks.shape
    anchors, others = anchor_masks((h, w))
    features = np.empty((kernels.PLANES, c + 1, n * h * w), dtype=np.int64)
    order = order.astype(np.int64)
    for i, block in enumerate(blocks):
        flat = np.ascontiguousarray(block.reshape(c, -1), dtype=np.int64)
        features[..., i * h * w : (i + 1) * h * w] = kernels.block_features(flat, order, GROUP, w, anchors, others)
    return features


def regression_features(features: np.ndarray, channel: int, refs: np.ndarray, kind: int,
                        positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scale features (FEATURES - 1, P) and mean features (MEAN_FEATURES - 1, P) of ``channel``'s symbols of
    ``kind`` at ``positions``, in the order of their weights; ``refs`` its reference rows (C: none)."""
    own = channel if kind == 1 else features.shape[1] - 1  # the anchors' own-channel features count as 0
    at = (refs[:, None], positions[None])
    energy, own_sum = features[kernels.ENERGY, channel, positions], features[kernels.OWN, own, positions]
    scale = np.concatenate([features[kernels.BOX][at], features[kernels.VALUE][at], energy[None], own_sum[None]])
    mean = np.concatenate([features[kernels.SIGNED][at], features[kernels.OWN_SIGNED, own, positions][None]])
    return scale, mean


def _least_squares(features: np.ndarray, target: np.ndarray, scale: int) -> np.ndarray:
    """Integer weights (features + 1,) of a least-squares fit of ``target`` on ``features`` (F, n) and a bias,
    ``scale`` per unit; the weights of features that never vary are 0."""
    used = features.std(axis=1) > 0
    x = np.concatenate([features[used].T.astype(np.float64), np.ones((features.shape[1], 1))], axis=1)
    w = np.linalg.lstsq(x, target.astype(np.float64), rcond=None)[0]
    weights = np.zeros(features.shape[0] + 1, dtype=np.int64)
    weights[:-1][used] = np.clip(np.round(w[:-1] * scale), -MAX_WEIGHT, MAX_WEIGHT)
    weights[-1] = np.clip(round(w[-1] * scale), -MAX_BIAS, MAX_BIAS)
    return weights


class BandFit:
    """One band's tables as the fit fills them, channel after channel (:mod:`pacp_codec.context_kernels`' layout)."""

    def __init__(self, features: np.ndarray, refs: np.ndarray, bins: int) -> None:
        c = refs.shape[0]
        self.features, self.refs = features, refs
        self.ref_rows = np.where(refs >= 0, refs, c).astype(np.int64)
        self.weights = np.zeros((c, KINDS, FEATURES), dtype=np.int64)
        self.mean_weights = np.zeros((c, KINDS, MEAN_FEATURES), dtype=np.int64)
        self.thresholds = np.zeros((c, KINDS, bins - 1), dtype=np.int64)

    def _values(self, channel: int, kind: int, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        values, means = np.empty((2, positions.size), dtype=np.int64)
        kernels.context_values(self.features, np.array([channel]), kind, positions, self.ref_rows, self.weights,
                               self.mean_weights, values, means)
        return values, means

    def fit(self, channel: int, kind: int, positions: np.ndarray, symbols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fits (channel, kind)'s mean weights (a least-squares fit of ``ŷ``, 2^MEAN_SHIFT per unit), then its scale
        weights (of ``|ŷ - μ|``, WEIGHT_SCALE per unit) and its bin edges (quantiles of the context value), from its
        ``symbols`` at ``positions``; each symbol's bin and residual ``ŷ - μ``, as the coder finds them."""
        scale, mean = regression_features(self.features, channel, self.ref_rows[channel], kind, positions)
        self.mean_weights[channel, kind] = _least_squares(mean, symbols, 1 << MEAN_SHIFT)
        residuals = symbols.astype(np.int64) - self._values(channel, kind, positions)[1]
        self.weights[channel, kind] = _least_squares(scale, np.abs(residuals), WEIGHT_SCALE)
        values = self._values(channel, kind, positions)[0]
        bins = self.thresholds.shape[-1] + 1
        self.thresholds[channel, kind] = np.floor(np.quantile(values, np.arange(1, bins) / bins, method="lower"))
        bin_of, means = np.empty((2, positions.size), dtype=np.int64)
        kernels.context_bins(self.features, np.array([channel]), kind, positions, self.ref_rows, self.weights,
                             self.mean_weights, self.thresholds, 0, bin_of, means)
        return bin_of, residuals


def quantised_cdfs(symbols: np.ndarray, bin_of: np.ndarray, bins: int, prior: float) -> tuple[list[list[int]], int]:
    """One 16-bit CDF per bin (with an escape symbol) for ``symbols`` in bins ``bin_of``, and the lowest symbol."""
    from compressai._CXX import pmf_to_quantized_cdf

    lo, hi = int(symbols.min()), int(symbols.max())
    mid = (lo + hi) // 2
    lo, hi = max(lo, mid - MAX_SUPPORT // 2), min(hi, mid + MAX_SUPPORT // 2)
    inside = (symbols >= lo) & (symbols <= hi)
    counts = np.zeros((bins, hi - lo + 1))
    np.add.at(counts, (bin_of[inside], symbols[inside] - lo), 1)
    escapes = np.bincount(bin_of[~inside], minlength=bins)
    marginal = counts.sum(0) + 0.5
    marginal /= marginal.sum()
    cdfs = []
    for k in range(bins):
        total = counts[k].sum() + escapes[k]
        pmf = (counts[k] + prior * marginal) / (total + prior)
        escape = max(ESCAPE_MASS, escapes[k] / max(total, 1))
        pmf = pmf * (1 - escape)
        cdfs.append(pmf_to_quantized_cdf(pmf.tolist() + [escape], 16))
    return cdfs, lo


def fit_band(symbols: np.ndarray, bins: int, prior: float) -> dict:
    """The tables of one band from the training symbols (N, C, H, W) at its centre λ."""
    blocks = coded_blocks(symbols)
    n, c, h, w = blocks.shape
    order = choose_order(blocks)
    features = block_features(blocks, order)
    band = BandFit(features, choose_refs(features, order), bins)
    cdfs, offsets = [], np.zeros((c, KINDS, bins), dtype=np.int32)
    tiled = [(np.arange(n)[:, None] * (h * w) + p[None]).ravel() for p in anchor_masks((h, w))]
    for ch in range(c):
        per_kind = []
        for kind, positions in enumerate(tiled):
            bin_of, residuals = band.fit(ch, kind, positions, blocks[:, ch].reshape(-1)[positions])
            kind_cdfs, offsets[ch, kind] = quantised_cdfs(residuals, bin_of, bins, prior)
            per_kind.append(kind_cdfs)
        cdfs.append(per_kind)
    return {"order": order, "refs": band.refs, "weights": band.weights, "mean_weights": band.mean_weights,
            "thresholds": band.thresholds, "cdfs": cdfs, "cdf_offset": offsets}


def pack_tables(bands: list[dict], edges: list[float], model_id: bytes, info: dict) -> ContextTables:
    """The fitted bands as one :class:`ContextTables` (CDFs laid end to end, identical ones stored once)."""
    flat, where = [], {}
    shape = bands[0]["cdf_offset"].shape
    starts = np.zeros((len(bands), *shape), dtype=np.int64)
    lengths = np.zeros((len(bands), *shape), dtype=np.int32)
    for b, band in enumerate(bands):
        for index in np.ndindex(*shape):
            ch, kind, k = index
            cdf = tuple(band["cdfs"][ch][kind][k])
            if cdf not in where:
                where[cdf] = sum(map(len, flat))
                flat.append(cdf)
            starts[(b, *index)], lengths[(b, *index)] = where[cdf], len(cdf)
    tables = ContextTables(
        band_edges=np.array([float32_bits(e) for e in edges], dtype=np.int64),
        order=np.stack([b["order"] for b in bands]), refs=np.stack([b["refs"] for b in bands]),
        weights=np.stack([b["weights"] for b in bands]), mean_weights=np.stack([b["mean_weights"] for b in bands]),
        thresholds=np.stack([b["thresholds"] for b in bands]),
        cdf=np.array([v for cdf in flat for v in cdf], dtype=np.int32), cdf_start=starts, cdf_length=lengths,
        cdf_offset=np.stack([b["cdf_offset"] for b in bands]), model_id=model_id, info=info,
    )
    tables.validate("fitted tables")
    return tables


def fit_context_tables(model, model_id: bytes, images: list[torch.Tensor], bands: int = 16, bins: int = 16,
                       prior: float = 8.0, info: dict | None = None,
                       progress: Callable[[int], None] | None = None) -> ContextTables:
    """Context tables of ``model`` fitted to ``images`` (equally sized (1, 3, H, W) tensors in [0, 1])."""
    if model.config.M < 2:
        raise ValueError(f"the context model needs 2 latent channels or more, the model has {model.config.M}")
    if bands < 1 or bins < 2 or prior <= 0:
        raise ValueError(f"need bands ≥ 1, bins ≥ 2 and prior > 0, got {bands}, {bins}, {prior}")
    edges, centres = band_edges(model.lmbda_range, bands)
    fitted = []
    for centre in centres:
        fitted.append(fit_band(latent_symbols(model, images, centre), bins, prior))
        if progress:
            progress(1)
    settings = {"bands": bands, "bins": bins, "prior": prior, "clip": CLIP, "references": REFERENCES, "group": GROUP,
                "energy_clip": ENERGY_CLIP, "band_centres": centres}
    return pack_tables(fitted, edges, model_id, {**(info or {}), "settings": settings})
