"""Adapts a model's causal-context tables (:mod:`pacp_codec.context`) to one camera's frames, for ``pacp finetune``.

The structure of the base's tables stays: λ bands, channel orders,
reference channels, integer weights and thresholds, and where each CDF lies
(``cdf_start``, ``cdf_length``, ``cdf_offset``). Only the CDFs' values are
refitted, on the adapted model's symbols of the adaptation frames:

* each frame's symbols are taken at every band's centre λ (the geometric mean
  of the band's edges, the model's λ range closing the first and the last),
  and binned and predicted by the tables themselves, block by block
  (:func:`~pacp_codec.context.block_context`, the encoder's view), so each
  residual is counted in the CDF that will code it (residuals outside a
  CDF's range count as its escape); CDFs shared by several
  (band, channel, kind, bin) pool their counts;
* a CDF's new pmf is ``(counts + prior · base_pmf) / (n + prior)``: the base's
  pmf weighs as ``prior`` symbols, so that a few frames do not overfit;
  quantised to 16 bits with CompressAI's ``pmf_to_quantized_cdf``, as
  :mod:`pacp_training.context_fit` does;
* a refitted CDF is kept only where it saves at least ``min_saving`` bits per
  CDF entry on the adaptation frames (what it costs to send, roughly); the
  others stay the base's, so the update (:mod:`pacp_codec.update`) carries
  only the CDFs that pay.

Deterministic: the same model, frames and base tables give the same tables.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from pacp_codec.context import ContextTables, anchor_masks, block_context, row_blocks
from pacp_codec.image import pad_to_multiple, to_tensor
from pacp_codec.models import STRIDE

from .context_fit import latent_symbols

#: pseudo-counts of the base's pmf in a refitted CDF (pacp finetune's default)
DEFAULT_PRIOR = 64.0
#: bits a refitted CDF must save on the adaptation frames per CDF entry to replace the base's
DEFAULT_MIN_SAVING = 16.0


def band_centres(tables: ContextTables, lmbda_range: tuple[float, float]) -> list[float]:
    """The centre λ of each band of ``tables``: the geometric mean of its edges (float32 bits), the range's ends outside."""
    edges = tables.band_edges.astype(">u4").tobytes()
    inner = np.frombuffer(edges, dtype=">f4").astype(np.float64).tolist()
    cuts = [float(lmbda_range[0]), *inner, float(lmbda_range[1])]
    return [math.sqrt(a * b) for a, b in zip(cuts[:-1], cuts[1:])]


def cdf_counts(tables: ContextTables, model, frames: list[np.ndarray]) -> np.ndarray:
    """Per entry of ``tables.cdf``, how many of ``model``'s coded residuals of ``frames`` ((H, W, 3) uint8) it codes.

    A CDF at ``s`` of length ``L`` codes ``L - 2`` values and an escape:
    the count of its value ``i`` is at ``s + i``, of its escape at ``s + L - 2``.
    """
    images = [pad_to_multiple(to_tensor(f), STRIDE)[0] for f in frames]
    counts = np.zeros(tables.cdf.size, dtype=np.int64)
    channels = np.arange(tables.channels)[:, None]
    for band, centre in enumerate(band_centres(tables, model.lmbda_range)):
        coder = tables.band_coder(band)
        start, length, offset = (a[band] for a in (tables.cdf_start, tables.cdf_length, tables.cdf_offset))
        for symbols in latent_symbols(model, images, centre):
            for a, b in row_blocks(symbols.shape[1]):
                block = symbols[:, a:b]
                kind = np.zeros(block.shape[1] * block.shape[2], dtype=np.int64)
                kind[anchor_masks(block.shape[1:])[1]] = 1
                bins, residuals = block_context(coder, block)
                key = (channels, kind[None, :], bins)
                v = residuals - offset[key]
                escape = length[key].astype(np.int64) - 2
                index = start[key] + np.where((v >= 0) & (v < escape), v, escape)
                counts += np.bincount(index.ravel(), minlength=counts.size)
    return counts


def refit_cdfs(tables: ContextTables, counts: np.ndarray, prior: float = DEFAULT_PRIOR,
               min_saving: float = DEFAULT_MIN_SAVING) -> tuple[np.ndarray, dict]:
    """The CDF values (int32, ``tables.cdf``'s layout) refitted to ``counts`` (:func:`cdf_counts`), and what it did:
    how many CDFs were refitted of how many, and the bits saved on the counted symbols."""
    from compressai._CXX import pmf_to_quantized_cdf

    cdf = tables.cdf.copy()
    spans = sorted(set(zip(tables.cdf_start.ravel().tolist(), tables.cdf_length.ravel().tolist())))
    kept, saved = 0, 0.0
    for s, n in spans:
        c = counts[s : s + n - 1].astype(np.float64)
        if not c.any():
            continue
        base = np.diff(tables.cdf[s : s + n]).astype(np.float64)
        pmf = (c + prior * base / 65536) / (c.sum() + prior)
        new = np.asarray(pmf_to_quantized_cdf(pmf.tolist(), 16), dtype=np.int32)
        gain = float(c @ (np.log2(np.diff(new)) - np.log2(base)))
        if gain >= min_saving * n:
            cdf[s : s + n] = new
            kept, saved = kept + 1, saved + gain
    return cdf, {"refitted_cdfs": kept, "cdfs": len(spans), "bits_saved_on_frames": saved}


def adapt_tables(tables: ContextTables, model, frames: list[np.ndarray], model_id: bytes,
                 prior: float = DEFAULT_PRIOR, min_saving: float = DEFAULT_MIN_SAVING,
                 info: dict | None = None) -> ContextTables:
    """``tables`` (the base's) with CDFs refitted to ``model``'s symbols of ``frames``, stamped with ``model_id``
    (``model``'s), validated; ``info`` says how they were made (with the refit's figures added)."""
    if not (math.isfinite(prior) and prior > 0 and math.isfinite(min_saving) and min_saving >= 0):
        raise ValueError(f"need prior > 0 and min_saving ≥ 0, got {prior}, {min_saving}")
    with torch.no_grad():
        counts = cdf_counts(tables, model, frames)
    cdf, done = refit_cdfs(tables, counts, prior, min_saving)
    settings = {"prior": prior, "min_saving": min_saving, "frames": len(frames)}
    adapted = dataclasses.replace(tables, cdf=cdf, model_id=model_id,
                                  info={**(info or {}), "adapted_from": tables.coding_id.hex(),
                                        "adaptation": settings | done})
    adapted.validate("adapted context tables")
    return adapted
