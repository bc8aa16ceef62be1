"""Causal-context entropy coding of the MAE's quantised latent, from integers only.

The factorized bottleneck (:mod:`pacp_codec.entropy`) codes every latent symbol
independently. Here a symbol's CDF is chosen, and its value predicted, from what
is already decoded:

* **λ band.** The model's λ range is cut into bands; the band of a file is the
  position of its header's float32 λ *bits* among the stored band edges' bits
  (positive float32 values order like their bit patterns), so no float
  arithmetic picks it.
* **Streams.** The latent's rows are cut into :func:`row_blocks` (two halves),
  each coded as a latent of its own in its own stream (decoded in parallel
  child processes). Within a block the channels are coded in the band's stored
  order (most energetic first); inside a channel a checkerboard: first the
  *anchors* (row + column even), then the other half.
* **Context.** For channel ``c`` at a position, with ``a = min(|ŷ|, CLIP)`` and
  ``s = clip(ŷ, ±CLIP)``, and ``REFERENCES`` stored earlier *reference*
  channels ``r`` (those whose magnitudes best predicted ``c``'s in training):
  the *scale* features are the 3x3 sums of ``a`` in each ``r``, ``a`` of each
  ``r`` at the position, the *energy* ``Σ min(a, ENERGY_CLIP)`` over every
  earlier channel at the position, and, for non-anchors only, the sum of ``a``
  over the four (decoded) anchor neighbours in ``c``; the *mean* features are
  ``s`` of each ``r`` at the position and, for non-anchors, the sum of ``s``
  over the four anchor neighbours. With stored integer weights,
  ``v = w·scale + w0`` picks the bin among the channel's stored integer
  thresholds, and ``μ = (m·mean + m0 + 2^(MEAN_SHIFT-1)) >> MEAN_SHIFT`` is
  the prediction: the coder codes ``ŷ - μ`` with the stored 16-bit CDF of
  (band, channel, anchor kind, bin).

Every step is integer arithmetic on decoded symbols and integer tables (int64),
so the decoder reads the same CDFs on every machine, precision and thread
count. The tables are fitted by ``pacp context-fit``
(:mod:`pacp_training.context_fit`) and stored beside the model file as
``NAME_context.safetensors`` (:mod:`pacp_codec.context_file`), stamped with the
model's id; :attr:`ContextTables.coding_id` (model id and tables) is what a
version-3 file carries.

Decoding is stage-wise: CompressAI's ``RansDecoder`` reads one stream in
consecutive ``decode_stream`` calls, one per channel and anchor kind, each
given only that stage's CDFs, with the stage's bins and predictions computed
vectorised from the symbols decoded before it (:class:`StreamPlan`); the
encoder computes the same from the whole block at once (:func:`block_context`).
"""

from __future__ import annotations

from . import compressai_import  # noqa: F401,I001  (first: `compressai.ans` without compressai/__init__.py, which imports torch)

import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from compressai import ans

from .errors import BitstreamError, CheckpointError, ValueOutOfRange
from .isolated_coder import MAX_SYMBOL, IsolatedEntropyCoder, symbols_in_range

#: Magnitudes above this count as this much in a context, signed values are clipped to ±this.
CLIP = 255
#: A channel's share of the energy feature: min(|ŷ|, ENERGY_CLIP).
ENERGY_CLIP = 3
MAX_WEIGHT = 2**15 - 1
MAX_BIAS = 2**24
#: Reference channels per channel.
REFERENCES = 6
#: Scale features (each reference's 3x3 sum and its value, the energy, the anchors' sum) and a bias.
FEATURES = 2 * REFERENCES + 3
#: Mean features (each reference's signed value, the anchors' signed sum) and a bias; μ's fixed point.
MEAN_FEATURES = REFERENCES + 2
MEAN_SHIFT = 10
#: Anchor kinds: 0 anchors (row + column even), 1 the others.
KINDS = 2
#: Row blocks (streams) of a latent of 2 rows or more.
STREAMS = 2
#: Channels decoded together, in one stage per anchor kind: consecutive channels of the order; a channel's
#: references and energy come from the groups before its own.
GROUP = 2
_TENSORS = ("band_edges", "order", "refs", "weights", "mean_weights", "thresholds",
            "cdf", "cdf_start", "cdf_length", "cdf_offset")


def float32_bits(value: float) -> int:
    """The IEEE float32 bit pattern of ``value`` as an unsigned integer (how a header stores λ)."""
    return struct.unpack(">I", struct.pack(">f", value))[0]


def context_path(checkpoint: str | os.PathLike) -> Path:
    """Where a model file's context tables lie: ``NAME_context.safetensors`` beside ``NAME.safetensors``."""
    path = Path(checkpoint)
    return path.with_name(f"{path.stem}_context.safetensors")


def row_blocks(height: int) -> list[tuple[int, int]]:
    """The row ranges [start, end) of a latent of ``height`` rows that are coded as separate streams."""
    if height < STREAMS:
        return [(0, height)]
    cuts = [height * k // STREAMS for k in range(STREAMS + 1)]
    return list(zip(cuts[:-1], cuts[1:]))


def anchor_masks(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Flat positions of the anchors and of the others in a latent of ``size`` (row-major)."""
    h, w = size
    rows, cols = np.indices((h, w))
    flat = ((rows + cols) % 2).ravel()
    return np.flatnonzero(flat == 0), np.flatnonzero(flat == 1)


def box3(a: np.ndarray) -> np.ndarray:
    """3x3 sums of ``a`` (..., H, W), zero outside."""
    p = np.pad(a, [(0, 0)] * (a.ndim - 2) + [(1, 1), (1, 1)])
    h, w = a.shape[-2:]
    rows = p[..., :h, :] + p[..., 1 : h + 1, :] + p[..., 2:, :]
    return rows[..., :w] + rows[..., 1 : w + 1] + rows[..., 2:]


def four_sum(a: np.ndarray) -> np.ndarray:
    """Sums of ``a`` (..., H, W) over the four edge neighbours, zero outside."""
    p = np.pad(a, [(0, 0)] * (a.ndim - 2) + [(1, 1), (1, 1)])
    h, w = a.shape[-2:]
    return p[..., :h, 1:-1] + p[..., 2:, 1:-1] + p[..., 1:-1, :w] + p[..., 1:-1, 2:]


def magnitudes(symbols: np.ndarray) -> np.ndarray:
    """``min(|symbols|, CLIP)`` as int64: what a scale feature counts (symbols are within ±2^20)."""
    return np.minimum(np.abs(symbols.astype(np.int64)), CLIP)


def clipped(symbols: np.ndarray) -> np.ndarray:
    """``clip(symbols, ±CLIP)`` as int64: what a mean feature counts."""
    return np.clip(symbols.astype(np.int64), -CLIP, CLIP)


@dataclass
class LatentFeatures:
    """What the context of every symbol of equally sized latents (N, C, H, W) is made of, as (C + 1, N·H·W) int64
    arrays (row C is zero: the row of a missing reference): ``box`` 3x3 magnitude sums, ``value`` magnitudes,
    ``signed`` clipped values, ``energy`` the energy of the channels before each in ``order``, ``own`` and
    ``own_signed`` the four-neighbour sums of magnitudes and of clipped values."""

    box: np.ndarray
    value: np.ndarray
    signed: np.ndarray
    energy: np.ndarray
    own: np.ndarray
    own_signed: np.ndarray

    @classmethod
    def of(cls, symbols: np.ndarray, order: np.ndarray) -> LatentFeatures:
        n, c, h, w = symbols.shape
        a, s = magnitudes(symbols), clipped(symbols)
        shares = np.minimum(a[:, order], ENERGY_CLIP)
        before = np.cumsum(shares, axis=1) - shares  # the channels before each in the order
        energy = np.empty_like(a)
        energy[:, order] = before[:, np.arange(c) // GROUP * GROUP]  # those before its group

        def rows(x: np.ndarray) -> np.ndarray:
            out = np.zeros((c + 1, n * h * w), dtype=np.int64)
            out[:c] = x.transpose(1, 0, 2, 3).reshape(c, -1)
            return out

        return cls(rows(box3(a)), rows(a), rows(s), rows(energy), rows(four_sum(a)), rows(four_sum(s)))

    def stage(self, channel: int, refs: np.ndarray, kind: int, positions: np.ndarray) -> np.ndarray:
        """The features (:func:`stage_features`) of ``channel``'s symbols of ``kind`` at (flat) ``positions``;
        ``refs`` its references (-1: none)."""
        r = np.where(refs >= 0, refs, self.box.shape[0] - 1)
        own = channel if kind == 1 else self.box.shape[0] - 1
        rows = np.stack([self.box[r][:, positions], self.value[r][:, positions], self.signed[r][:, positions]], axis=1)
        return stage_features(rows, self.energy[channel, positions], self.own[own, positions],
                              self.own_signed[own, positions])


#: Rows of a stage's features (:func:`stage_features`) that the scale weights and the mean weights take, in the
#: order of their stored weights (the bias last, not a row).
SCALE_ROWS = np.array([3 * r for r in range(REFERENCES)] + [3 * r + 1 for r in range(REFERENCES)]
                      + [3 * REFERENCES, 3 * REFERENCES + 1])
MEAN_ROWS = np.array([3 * r + 2 for r in range(REFERENCES)] + [3 * REFERENCES + 2])


def stage_features(rows: np.ndarray, energy: np.ndarray, own: np.ndarray, own_signed: np.ndarray) -> np.ndarray:
    """The features (3·REFERENCES + 3, P) int64 of one stage's P symbols: per reference (``rows``, (REFERENCES, 3, P))
    its 3x3 magnitude sum, magnitude and clipped value; then the energy and the anchors' magnitude and value sums."""
    return np.concatenate([rows.reshape(-1, rows.shape[-1]), energy[None], own[None], own_signed[None]]).astype(
        np.int64, copy=False)


def stage_matrix(weights: np.ndarray, mean_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One (channel, kind)'s stored scale and mean weights as a matrix (2, 3·REFERENCES + 3) over its features and
    a bias (2,), int64: row 0 gives the scale value, row 1 the mean's numerator."""
    matrix = np.zeros((2, 3 * REFERENCES + 3), dtype=np.int64)
    matrix[0, SCALE_ROWS], matrix[1, MEAN_ROWS] = weights[:-1], mean_weights[:-1]
    return matrix, np.array([weights[-1], mean_weights[-1] + (1 << (MEAN_SHIFT - 1))], dtype=np.int64)


def stage_context(matrix: np.ndarray, bias: np.ndarray, thresholds: np.ndarray,
                  features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bins and the predictions μ (int64) of one stage's symbols from their features (:func:`stage_features`)
    and the (channel, kind)'s integer tables (:func:`stage_matrix`): ``v = w·scale + w0`` among
    the thresholds, and ``μ = (m·mean + m0 + 2^(MEAN_SHIFT-1)) >> MEAN_SHIFT``. (The thresholds lie within int32,
    so ``v`` clipped to int32 falls in the same bin: :func:`block_context` clips.)"""
    total = matrix @ features + bias[:, None]
    return np.searchsorted(thresholds, total[0], side="right"), total[1] >> MEAN_SHIFT


def _stored_cdfs(stored: np.ndarray, start: np.ndarray, length: np.ndarray) -> np.ndarray:
    """The int32 CDFs from their uint16 storage: each CDF's last value, stored as 0, is 2^16 (checked in validate)."""
    if stored.dtype != np.uint16 or start.dtype != np.int64 or length.dtype != np.int32:
        raise ValueError("CDF tensors of the wrong type")
    cdf = stored.astype(np.int32)
    ends = (start.astype(np.int64) + length - 1).ravel()
    if ends.size and (ends.min() < 0 or ends.max() >= cdf.size):
        raise ValueError("CDF index out of range")
    cdf[ends[cdf[ends] == 0]] = 1 << 16
    return cdf


@dataclass(frozen=True)
class ContextTables:
    """The integer tables of the context model (shapes for B bands, C channels, K bins).

    ``band_edges`` (B-1,) float32 bits of λ where a band ends; ``order`` (B, C)
    the coding order of the channels; ``refs`` (B, C, REFERENCES) reference
    channels (-1: none); ``weights`` (B, C, 2, FEATURES), ``mean_weights``
    (B, C, 2, MEAN_FEATURES) and ``thresholds`` (B, C, 2, K-1) the context's
    integer weights and bin edges; ``cdf`` the 16-bit CDFs, one after the
    other, with ``cdf_start``, ``cdf_length`` and ``cdf_offset`` (B, C, 2, K)
    where each lies, its length and its lowest symbol (CompressAI's tables).
    """

    band_edges: np.ndarray
    order: np.ndarray
    refs: np.ndarray
    weights: np.ndarray
    mean_weights: np.ndarray
    thresholds: np.ndarray
    cdf: np.ndarray
    cdf_start: np.ndarray
    cdf_length: np.ndarray
    cdf_offset: np.ndarray
    model_id: bytes
    info: dict

    @property
    def bands(self) -> int:
        return self.order.shape[0]

    @property
    def channels(self) -> int:
        return self.order.shape[1]

    @property
    def coding_id(self) -> bytes:
        """8 bytes naming the model and these tables together: the id a version-3 file carries."""
        digest = hashlib.sha256(self.model_id)
        for name in _TENSORS:
            digest.update(np.ascontiguousarray(getattr(self, name)).tobytes())
        return digest.digest()[:8]

    def band(self, lmbda: float) -> int:
        """The band of a float32 λ, by integer comparison of its bits with the edges' bits."""
        return int(np.searchsorted(self.band_edges, float32_bits(lmbda), side="right"))

    def stored_arrays(self) -> dict[str, np.ndarray]:
        """The tensors as stored (the safetensors file, an export's npz): the CDFs as uint16, each CDF's
        last value (2^16) as 0 (:meth:`from_stored` restores it)."""
        arrays = {name: np.ascontiguousarray(getattr(self, name)) for name in _TENSORS}
        arrays["cdf"] = self.cdf.astype(np.uint16)
        return arrays

    @classmethod
    def from_stored(cls, arrays, model_id: bytes, info: dict, where: object) -> ContextTables:
        """Tables from :meth:`stored_arrays`' tensors, validated; :class:`CheckpointError` names what is wrong."""
        missing = [name for name in _TENSORS if name not in arrays]
        if missing:
            raise CheckpointError(f"{where}: not pacp context tables of this version (no {missing[0]}): "
                                  "refit them with pacp context-fit")
        try:
            stored = {name: np.asarray(arrays[name]) for name in _TENSORS}
            stored["cdf"] = _stored_cdfs(stored["cdf"], stored["cdf_start"], stored["cdf_length"])
            tables = cls(**stored, model_id=model_id, info=info)
        except (ValueError, TypeError) as exc:
            raise CheckpointError(f"{where}: unreadable context tables ({exc})") from None
        tables.validate(where)
        return tables

    def validate(self, where: object = "context tables") -> None:
        """Checks every shape, index and CDF, so that coding can trust them; CheckpointError otherwise."""
        def fail(what: str) -> None:
            raise CheckpointError(f"{where}: invalid context tables ({what})")

        b, c = self.order.shape if self.order.ndim == 2 else (0, 0)
        if b < 1 or c < 2 or len(self.model_id) != 8:  # 2 channels or more: a stream never holds one symbol
            fail("no bands, fewer than 2 channels or no model id")
        bins = self.thresholds.shape[-1] + 1 if self.thresholds.ndim == 4 else 0
        shapes = {"band_edges": (b - 1,), "refs": (b, c, REFERENCES), "weights": (b, c, KINDS, FEATURES),
                  "mean_weights": (b, c, KINDS, MEAN_FEATURES), "thresholds": (b, c, KINDS, bins - 1),
                  "cdf_start": (b, c, KINDS, bins), "cdf_length": (b, c, KINDS, bins), "cdf_offset": (b, c, KINDS, bins)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                fail(f"{name} has shape {getattr(self, name).shape}, expected {shape}")
        if np.any(np.diff(self.band_edges.astype(np.int64)) <= 0):
            fail("band edges not increasing")
        if any(sorted(self.order[k].tolist()) != list(range(c)) for k in range(b)):
            fail("a band's order is not a permutation of the channels")
        weights = np.concatenate([self.weights[..., :-1].ravel(), self.mean_weights[..., :-1].ravel()])
        biases = np.concatenate([self.weights[..., -1].ravel(), self.mean_weights[..., -1].ravel()])
        if (np.abs(weights).max(initial=0) > MAX_WEIGHT or np.abs(biases).max(initial=0) > MAX_BIAS
                or np.abs(self.thresholds).max(initial=0) >= 2**31 or np.any(np.diff(self.thresholds, axis=-1) < 0)):
            fail("weights or thresholds out of range, or thresholds not sorted")
        self._validate_refs(fail)
        self._validate_cdfs(fail)

    def _validate_refs(self, fail) -> None:
        for k in range(self.bands):
            rank = np.empty(self.channels, dtype=np.int64)
            rank[self.order[k]] = np.arange(self.channels)
            for ch in range(self.channels):
                for r in self.refs[k, ch]:
                    if r != -1 and not (0 <= r < self.channels and rank[r] // GROUP < rank[ch] // GROUP):
                        fail(f"band {k} channel {ch}: reference {r} is not a channel of an earlier group")

    def _validate_cdfs(self, fail) -> None:
        start, length = self.cdf_start.astype(np.int64), self.cdf_length.astype(np.int64)
        if self.cdf.ndim != 1 or length.min() < 3 or start.min() < 0 or (start + length).max() > self.cdf.size:
            fail("CDF index out of range")
        if np.abs(self.cdf_offset).max() > 2**20:
            fail("CDF offset out of range")
        for s, n in set(zip(start.ravel().tolist(), length.ravel().tolist())):
            cdf = self.cdf[s : s + n]
            if cdf[0] != 0 or cdf[-1] != 1 << 16 or np.any(np.diff(cdf) <= 0):
                fail(f"CDF at {s} is not a 16-bit CDF")

    def band_coder(self, band: int) -> BandTables:
        """The band's tables arranged for coding (built once per band)."""
        cache = self.__dict__.setdefault("_band_cache", {})
        if band not in cache:
            cache[band] = BandTables(self, band)
        return cache[band]


class BandTables:
    """One band's tables, arranged for coding: its order, references, integer weights and edges, and CDFs."""

    def __init__(self, tables: ContextTables, band: int) -> None:
        self.band = band
        self.channels = tables.channels
        self.order = tables.order[band]
        self.refs = tables.refs[band].astype(np.int64)
        self.weights = tables.weights[band].astype(np.int64)
        self.mean_weights = tables.mean_weights[band].astype(np.int64)
        self.thresholds = tables.thresholds[band].astype(np.int64)
        self.bins = self.thresholds.shape[-1] + 1
        self.matrices = [[stage_matrix(self.weights[c, k], self.mean_weights[c, k]) for k in range(KINDS)]
                         for c in range(self.channels)]
        self.starts, self.lengths = tables.cdf_start[band], tables.cdf_length[band]
        self.offsets = tables.cdf_offset[band]
        self._cdf = tables.cdf

    def cdf_lists(self, keys: list[tuple[int, int, int]]) -> tuple[list, list, list]:
        """The CDFs, lengths and offsets of (channel, kind, bin) ``keys`` as CompressAI's coder takes them."""
        cdfs = [self._cdf[self.starts[k] : self.starts[k] + self.lengths[k]].tolist() for k in keys]
        return cdfs, [int(self.lengths[k]) for k in keys], [int(self.offsets[k]) for k in keys]


def block_context(band: BandTables, symbols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bins (C, H·W) and residuals ``ŷ - μ`` (C, H·W) int64 of a fully known block (C, H, W): the encoder's view,
    every channel at once, of what :meth:`StreamPlan.decode` computes stage by stage (:func:`stage_context`)."""
    c, h, w = symbols.shape
    features = LatentFeatures.of(symbols[None], band.order)
    refs = np.where(band.refs >= 0, band.refs, c)
    bins = np.zeros((c, h * w), dtype=np.int64)
    residuals = symbols.reshape(c, -1).astype(np.int64)
    shift = (np.arange(c, dtype=np.int64) << 32)[:, None]  # row r's values and edges moved by r·2^32: one searchsorted
    for kind, positions in enumerate(anchor_masks((h, w))):
        at = {name: getattr(features, name)[:, positions] for name in ("box", "value", "signed", "energy")}
        own, own_signed = (features.own[:c, positions], features.own_signed[:c, positions]) if kind else (0, 0)
        wk, mk = band.weights[:, kind], band.mean_weights[:, kind]
        v = (np.einsum("crp,cr->cp", at["box"][refs], wk[:, :REFERENCES])
             + np.einsum("crp,cr->cp", at["value"][refs], wk[:, REFERENCES : 2 * REFERENCES])
             + wk[:, -3, None] * at["energy"][:c] + wk[:, -2, None] * own + wk[:, -1, None])
        mu = (np.einsum("crp,cr->cp", at["signed"][refs], mk[:, :REFERENCES]) + mk[:, -2, None] * own_signed
              + (mk[:, -1, None] + (1 << (MEAN_SHIFT - 1)))) >> MEAN_SHIFT
        edges = band.thresholds[:, kind] + shift
        found = np.searchsorted(edges.ravel(), (np.clip(v, -(2**31), 2**31 - 1) + shift).ravel(), side="right")
        bins[:, positions] = found.reshape(c, -1) - np.arange(c)[:, None] * edges.shape[1]
        residuals[:, positions] -= mu
    return bins, residuals


class StreamPlan:
    """One block (stream) of one band at one block size: its coding order, CDF lists, the encoder and decode loop.

    ``len()`` is the stream's symbol count (:class:`~pacp_codec.isolated_coder.IsolatedEntropyCoder`
    bounds its decode time and checks its output by it).
    """

    def __init__(self, band: BandTables, size: tuple[int, int]) -> None:
        self.band, self.size = band, tuple(size)
        h, w = self.size
        self.positions = anchor_masks(self.size)
        #: the groups of channels decoded together (:data:`GROUP`), in coding order
        self.groups = [band.order[i : i + GROUP] for i in range(0, band.channels, GROUP)]
        #: flat positions (C·H·W) of the block's symbols in coding order (per group, per kind, per channel), and
        #: where their (channel, kind)'s bins start in ``uid`` (flat)
        order = [(c, k) for g in self.groups for k in range(KINDS) for c in g]
        self.perm = np.concatenate([c * h * w + self.positions[k] for c, k in order])
        self.base = np.concatenate([np.full(self.positions[k].size, (c * KINDS + k) * band.bins, dtype=np.int64)
                                    for c, k in order])
        # the distinct CDFs, and uid[c, kind, bin], the index of each (channel, kind, bin)'s among them
        keys = [(c, k, b) for c in range(band.channels) for k in range(KINDS) for b in range(band.bins)]
        ids = {}
        self.uid = np.zeros((band.channels, KINDS, band.bins), dtype=np.int64)
        for key in keys:
            self.uid[key] = ids.setdefault((int(band.starts[key]), int(band.offsets[key])), len(ids))
        firsts = {}
        for key in keys:
            firsts.setdefault(int(self.uid[key]), key)
        self.tables = band.cdf_lists([firsts[i] for i in range(len(ids))])
        #: per (group, kind): the CDFs, lengths and offsets of its channels' bins one after the other, for one
        #: decode_stream call (a symbol of the group's j-th channel in bin b takes entry j·bins + b)
        self.stages = {(i, k): tuple([t[u] for c in g for u in self.uid[c, k]] for t in self.tables)
                       for i, g in enumerate(self.groups) for k in range(KINDS)}
        #: per (group, kind): its channels' stage matrices (n, 2, F), biases (n, 2, 1) and thresholds (n, K-1),
        #: each channel's thresholds moved by j·2^32 (j its row: one searchsorted for the group)
        self.row_shift = (np.arange(GROUP, dtype=np.int64) << 32)[:, None]
        self.row_base = (np.arange(GROUP, dtype=np.int64) * (band.bins - 1))[:, None]
        self.bin_shift = (np.arange(GROUP, dtype=np.int64) * band.bins)[:, None]
        self.group_tables = {
            (i, k): (np.stack([band.matrices[c][k][0] for c in g]), np.stack([band.matrices[c][k][1] for c in g])[..., None],
                     band.thresholds[g, k] + self.row_shift[: len(g)])
            for i, g in enumerate(self.groups) for k in range(KINDS)}
        #: per channel, the rows of its references in a decode's feature arrays (row C: none)
        self.ref_rows = np.where(band.refs >= 0, band.refs, band.channels)
        padded = np.arange((h + 2) * (w + 2)).reshape(h + 2, w + 2)[1:-1, 1:-1].ravel()
        self.padded_positions = [padded[p] for p in self.positions]

    def __len__(self) -> int:
        return self.perm.size

    def place(self, values: np.ndarray, symbols: np.ndarray) -> None:
        """Writes a stream's decoded ``values`` (coding order) into the block's ``symbols`` (C, H, W)."""
        symbols.reshape(-1)[self.perm] = values

    def encode(self, encoder, symbols: np.ndarray) -> bytes:
        """The stream's bytes, from the block's ``symbols`` (C, H, W)."""
        bins, residuals = block_context(self.band, symbols)
        indexes = self.uid.reshape(-1)[self.base + bins.reshape(-1)[self.perm]]
        return self.encode_residuals(encoder, residuals.reshape(-1)[self.perm], indexes)

    def encode_residuals(self, encoder, residuals: np.ndarray, indexes: np.ndarray) -> bytes:
        """The stream's bytes from its residuals and their CDF indexes (coding order)."""
        return encoder.encode_with_indexes(residuals.tolist(), indexes.tolist(), *self.tables)

    def decode(self, decoder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Decodes the stream from ``decoder`` (its bytes set) stage by stage (per group of channels, anchors, then
        the others): the symbols, and the residuals and CDF indexes they were decoded with (coding order)."""
        state = _DecodeState(self)
        residuals, indexes = [], []
        for i, group in enumerate(self.groups):
            for kind in range(KINDS):
                bins, mu = self.group_context(i, kind, state.stage(group, kind))
                stage = np.asarray(decoder.decode_stream((bins + self.bin_shift[: len(group)]).ravel().tolist(),
                                                         *self.stages[(i, kind)]), dtype=np.int64)
                residuals.append(stage)
                indexes.append(self.uid[group[:, None], kind, bins].ravel())
                state.add(kind, stage.reshape(mu.shape) + mu)
            state.close(group)
        return np.concatenate(state.decoded), np.concatenate(residuals), np.concatenate(indexes)

    def group_context(self, group: int, kind: int, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bins and predictions (n, P) of a group's n channels of ``kind`` from their features (n, F, P):
        :func:`stage_context` of each channel, in one matrix product."""
        matrices, bias, edges = self.group_tables[(group, kind)]
        total = np.matmul(matrices, features) + bias
        v = np.clip(total[:, 0], -(2**31), 2**31 - 1) + self.row_shift[: len(edges)]
        found = np.searchsorted(edges.ravel(), v.ravel(), side="right").reshape(v.shape)
        return found - self.row_base[: len(edges)], total[:, 1] >> MEAN_SHIFT


class _DecodeState:
    """What :meth:`StreamPlan.decode` knows of its block so far: per anchor kind, each decoded channel's 3x3
    magnitude sums, magnitudes and clipped values at that kind's positions (C + 1, 3, P) (row C zero); the energy
    of the groups decoded; and the current group's padded magnitudes and clipped values."""

    def __init__(self, plan: StreamPlan) -> None:
        c = plan.band.channels
        h, w = plan.size
        self.plan = plan
        self.rows = [np.zeros((c + 1, 3, p.size), dtype=np.int64) for p in plan.positions]
        self.energy = [np.zeros(p.size, dtype=np.int64) for p in plan.positions]
        self.grid = (h + 2, w + 2)
        # per channel of the group: magnitudes, clipped values; zero outside
        self.padded = np.zeros((GROUP, 2, (h + 2) * (w + 2)), dtype=np.int64)
        self.none = np.zeros((GROUP, 2, plan.positions[0].size), dtype=np.int64)
        self.decoded: list[np.ndarray] = []

    def stage(self, group: np.ndarray, kind: int) -> np.ndarray:
        """The features (n, F, P) (:func:`stage_features`, per channel) of ``group``'s n channels at ``kind``'s positions."""
        n = len(group)
        rows = self.rows[kind][self.plan.ref_rows[group]]  # (n, REFERENCES, 3, P)
        if kind == 0:
            own = self.none[:n]
        else:
            a = self.padded[:n].reshape(n, 2, *self.grid)  # the four anchors' sums, from shifted views
            own = (a[..., :-2, 1:-1] + a[..., 2:, 1:-1] + a[..., 1:-1, :-2] + a[..., 1:-1, 2:]).reshape(
                n, 2, -1)[..., self.plan.positions[1]]
        energy = np.broadcast_to(self.energy[kind], (n, 1, rows.shape[-1]))
        return np.concatenate([rows.reshape(n, 3 * REFERENCES, rows.shape[-1]), energy, own], axis=1)

    def add(self, kind: int, values: np.ndarray) -> None:
        """The decoded ``values`` (n, P) of the group's channels at the positions of ``kind``."""
        self.decoded.append(values.ravel())
        where = self.plan.padded_positions[kind]
        n = len(values)
        self.padded[:n, 0, where], self.padded[:n, 1, where] = magnitudes(values), clipped(values)

    def close(self, group: np.ndarray) -> None:
        """After both kinds of ``group``: its channels' features for the groups after it; the padding is then reset."""
        n = len(group)
        a = self.padded[:n].reshape(n, 2, *self.grid)
        inner = a[:, 0, 1:-1, 1:-1].reshape(n, -1)
        rows = a[:, 0, :-2] + a[:, 0, 1:-1] + a[:, 0, 2:]  # the 3x3 sums, from the zero-padded magnitudes
        box = (rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]).reshape(n, -1)
        stacked = np.stack([box, inner, a[:, 1, 1:-1, 1:-1].reshape(n, -1)], axis=1)  # (n, 3, H·W)
        share = np.minimum(inner, ENERGY_CLIP).sum(0)
        for kind, positions in enumerate(self.plan.positions):
            self.rows[kind][group] = stacked[..., positions]
            self.energy[kind] += share[positions]
        self.padded[:] = 0


#: Stream plans a :class:`ContextStreamCoder` keeps: both blocks of a few sizes and bands.
KEPT_PLANS = 8


class ContextStreamCoder:
    """CompressAI's rANS coder driven by the context model: the coder that an IsolatedEntropyCoder wraps.

    Its ``encode_with_indexes``/``decode_with_indexes`` take, in place of the
    index list, a stream's key ``(band, height, width)`` (plain integers: what
    a request to a decoder child carries; height and width the block's) and no
    tables: the coder holds the tables, and builds and keeps each key's
    :class:`StreamPlan`, on either side of the fork. So the isolated decoder
    runs the whole stage-wise decode, and its re-encoding check, in the child.
    """

    name = "rangecoder-context"
    #: decode-time budget per symbol in the isolated child (IsolatedEntropyCoder uses it in place of
    #: DECODE_S_PER_SYMBOL): the stage-wise decode and its check cost some 10x the factorized coder's
    #: CPU per symbol, and on a loaded 2-core machine a decode of 768x512 took up to 2.6 s of wall time
    seconds_per_symbol = 2e-5
    #: and a longer fixed part: a child builds the plan of a latent size or λ band it has not decoded yet (tenths
    #: of a second of CPU), and with 2 s a 48x32 decode missed its deadline on the 2-core machine at load 7
    seconds_base = 10.0

    def __init__(self, tables: ContextTables) -> None:
        self._ans = ans
        self.tables = tables
        self._plans: dict = {}
        self._last_decode: tuple | None = None

    def plan(self, key: tuple[int, int, int]) -> StreamPlan:
        """The plan of stream ``key`` = (band, height, width), built once and kept while it is among the
        :data:`KEPT_PLANS` used last (a plan holds arrays of the block's size: files of ever new sizes, hostile or
        not, must not grow a long-lived decoder's memory without bound)."""
        plan = self._plans.pop(key, None)
        if plan is None:
            band, h, w = key
            plan = StreamPlan(self.tables.band_coder(band), (h, w))
        self._plans[key] = plan  # the most recently used last
        while len(self._plans) > KEPT_PLANS:
            self._plans.pop(next(iter(self._plans)))
        return plan

    def symbol_count(self, key: tuple[int, int, int]) -> int:
        """How many symbols stream ``key`` holds (IsolatedEntropyCoder bounds and checks a decode by it)."""
        return len(self.plan(key))

    def encode_block(self, symbols: np.ndarray, key: tuple) -> bytes:
        """Encodes a block (C, H, W) as stream ``key``."""
        return self.plan(key).encode(self._ans.RansEncoder(), symbols)

    def encode_with_indexes(self, values: list[int], key: tuple, *_unused) -> bytes:
        """Encodes a stream's symbols (coding order). The re-encoding check of a decode (``values`` the very list
        :meth:`decode_with_indexes` returned last) codes the residuals with the CDFs the decode used: what the encoder
        computes from those symbols (tests/test_context.py compares the two paths' bytes)."""
        plan = self.plan(key)
        last = self._last_decode
        if last is not None and last[0] is values and last[1] == key:
            return plan.encode_residuals(self._ans.RansEncoder(), last[2], last[3])
        symbols = np.zeros((plan.band.channels, *plan.size), dtype=np.int64)
        plan.place(np.asarray(values, dtype=np.int64), symbols)
        return self.encode_block(symbols, key)

    def decode_with_indexes(self, string: bytes, key: tuple, *_unused) -> list[int]:
        """Decodes a stream stage by stage (:meth:`StreamPlan.decode`)."""
        decoder = self._ans.RansDecoder()
        decoder.set_stream(string)
        symbols, residuals, indexes = self.plan(key).decode(decoder)
        values = symbols.tolist()
        self._last_decode = (values, key, residuals, indexes)
        return values


class ContextCoder:
    """Codes latents with :class:`ContextTables`: the row blocks encoded in parallel threads, decoded in isolated
    child processes, one per block.

    The symbols are ``round(y - median)`` of the factorized bottleneck
    (:meth:`~pacp_codec.entropy.ScaledEntropyBottleneck.symbols`): the same
    symbols, so the same reconstruction, in other bits.
    """

    def __init__(self, tables: ContextTables) -> None:
        self.tables = tables
        self._coder = ContextStreamCoder(tables)
        self.entropy_coder = IsolatedEntropyCoder(self._coder)

    def keys(self, lmbda: float, size: tuple[int, int]) -> list[tuple[int, int, int]]:
        """The stream keys (band, block height, width) of a latent of spatial ``size`` at float32 ``lmbda``."""
        band = self.tables.band(lmbda)
        return [(band, end - start, size[1]) for start, end in row_blocks(size[0])]

    def compress(self, symbols: np.ndarray, lmbda: float) -> list[bytes]:
        """The streams of one latent's symbols (C, H, W) int32 at float32 ``lmbda``."""
        if not symbols_in_range(symbols):
            raise ValueOutOfRange(f"latent symbol beyond ±{MAX_SYMBOL}: the input is not an image this model can code")
        jobs = list(zip(row_blocks(symbols.shape[1]), self.keys(lmbda, symbols.shape[-2:])))

        def encode(job) -> bytes:
            (start, end), key = job
            return self._coder.encode_block(symbols[:, start:end], key)

        if len(jobs) == 1:
            return [encode(jobs[0])]
        # the blocks in threads of their own (numpy lets go of the GIL): independent, so the same bytes in any order;
        # the threads end with the call (none is left to a later fork of the isolated decoder)
        with ThreadPoolExecutor(len(jobs)) as pool:
            return list(pool.map(encode, jobs))

    def decompress_then(self, strings: list[bytes], size: tuple[int, int], lmbda: float, then):
        """The symbols (C, H, W) int32 of one latent's streams, handed to ``then``; its result once every stream passed."""
        keys = self.keys(lmbda, size)
        if len(strings) != len(keys):
            raise BitstreamError(f"corrupt payload: a latent of this size is coded in {len(keys)} streams")
        plans = [self._coder.plan(key) for key in keys]

        def consume(values: np.ndarray):
            symbols = np.zeros((self.tables.channels, *size), dtype=np.int32)
            at = 0
            for plan, (start, end) in zip(plans, row_blocks(size[0])):
                block = np.zeros((self.tables.channels, end - start, size[1]), dtype=np.int32)
                plan.place(values[at : at + len(plan)], block)
                symbols[:, start:end] = block
                at += len(plan)
            return then(symbols)

        return self.entropy_coder.decode_then(strings, keys, (), consume)
