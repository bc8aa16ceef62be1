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
consecutive ``decode_stream`` calls, one per group of :data:`GROUP` channels
and anchor kind, each given only that stage's CDFs, with the stage's bins and
predictions computed from the symbols decoded before it (:class:`StreamPlan`);
the encoder computes the same from the whole block at once
(:func:`block_context`). Both, and the fit, take the arithmetic from one place,
the compiled kernels of :mod:`pacp_codec.context_kernels`.
"""

from __future__ import annotations

from . import compressai_import  # noqa: F401,I001  (first: `compressai.ans` without compressai/__init__.py, which imports torch)

import hashlib
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from compressai import ans

from . import context_kernels as kernels
from .context_kernels import CLIP, ENERGY_CLIP, MEAN_SHIFT, REFERENCES  # noqa: F401  (this module's contract too)
from .errors import BitstreamError, CheckpointError, ValueOutOfRange
from .isolated_coder import MAX_SYMBOL, IsolatedEntropyCoder, symbols_in_range

MAX_WEIGHT = 2**15 - 1
MAX_BIAS = 2**24
#: Scale features (each reference's 3x3 sum and its value, the energy, the anchors' sum) and a bias.
FEATURES = 2 * REFERENCES + 3
#: Mean features (each reference's signed value, the anchors' signed sum) and a bias.
MEAN_FEATURES = REFERENCES + 2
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
    """One band's tables, arranged for coding (:mod:`pacp_codec.context_kernels`' layout, int64): its order,
    reference rows (``ref_rows``: -1 stored, the zero row C here), integer weights and edges, and CDFs."""

    def __init__(self, tables: ContextTables, band: int) -> None:
        self.band = band
        self.channels = tables.channels
        self.order = tables.order[band].astype(np.int64)
        self.ref_rows = np.where(tables.refs[band] >= 0, tables.refs[band], self.channels).astype(np.int64)
        self.weights = tables.weights[band].astype(np.int64)
        self.mean_weights = tables.mean_weights[band].astype(np.int64)
        self.thresholds = tables.thresholds[band].astype(np.int64)
        self.bins = self.thresholds.shape[-1] + 1
        self.starts, self.lengths = tables.cdf_start[band], tables.cdf_length[band]
        self.offsets = tables.cdf_offset[band]
        self._cdf = tables.cdf

    def cdf_lists(self, keys: list[tuple[int, int, int]]) -> tuple[list, list, list]:
        """The CDFs, lengths and offsets of (channel, kind, bin) ``keys`` as CompressAI's coder takes them."""
        cdfs = [self._cdf[self.starts[k] : self.starts[k] + self.lengths[k]].tolist() for k in keys]
        return cdfs, [int(self.lengths[k]) for k in keys], [int(self.offsets[k]) for k in keys]


def block_context(band: BandTables, symbols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bins (C, H·W) and residuals ``ŷ - μ`` (C, H·W) int64 of a fully known block (C, H, W): the encoder's view,
    every channel at once, of what :meth:`StreamPlan.decode` finds stage by stage (the same kernels)."""
    c, h, w = symbols.shape
    flat = np.ascontiguousarray(symbols.reshape(c, -1), dtype=np.int64)
    return kernels.block_contexts(flat, band.order, GROUP, w, *anchor_masks((h, w)),
                                  band.ref_rows, band.weights, band.mean_weights, band.thresholds)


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
        groups = [band.order[i : i + GROUP] for i in range(0, band.channels, GROUP)]
        #: flat positions (C·H·W) of the block's symbols in coding order (per group, per kind, per channel), and
        #: per symbol j·bins, j its channel's place in its group (a stage's CDF index is j·bins + bin)
        order = [(j, c, k) for g in groups for k in range(KINDS) for j, c in enumerate(g)]
        self.perm = np.concatenate([c * h * w + self.positions[k] for _, c, k in order])
        self.stage_shift = np.concatenate([np.full(self.positions[k].size, j * band.bins, dtype=np.int64)
                                           for j, _, k in order])
        #: the stages, one per group and kind: (kind, group, the group after it, positions, the CDFs, lengths and
        #: offsets of the group's bins one after the other (one decode_stream call), where its symbols lie in
        #: coding order)
        self.schedule, at = [], 0
        for i, group in enumerate(groups):
            following = groups[i + 1] if i + 1 < len(groups) else group[:0]
            for kind, positions in enumerate(self.positions):
                tables = band.cdf_lists([(int(c), kind, b) for c in group for b in range(band.bins)])
                self.schedule.append((kind, group, following, positions, tables, at, at + group.size * positions.size))
                at += group.size * positions.size

    def __len__(self) -> int:
        return self.perm.size

    def place(self, values: np.ndarray, symbols: np.ndarray) -> None:
        """Writes a stream's decoded ``values`` (coding order) into the block's ``symbols`` (C, H, W)."""
        symbols.reshape(-1)[self.perm] = values

    def encode(self, encoder, symbols: np.ndarray) -> bytes:
        """The stream's bytes, from the block's ``symbols`` (C, H, W), with a fresh ``BufferedRansEncoder``."""
        bins, residuals = block_context(self.band, symbols)
        return self.encode_residuals(encoder, residuals.reshape(-1)[self.perm],
                                     bins.reshape(-1)[self.perm] + self.stage_shift)

    def encode_residuals(self, encoder, residuals: np.ndarray, stage_indexes: np.ndarray) -> bytes:
        """The stream's bytes from its residuals and their stages' CDF indexes (coding order), stage by stage with a
        fresh ``BufferedRansEncoder``: the bytes of one ``encode_with_indexes`` call over the whole stream
        (CompressAI's is that), with each stage's few CDFs converted, not the band's."""
        for _, _, _, _, tables, start, end in self.schedule:
            encoder.encode_with_indexes(residuals[start:end].tolist(), stage_indexes[start:end].tolist(), *tables)
        return encoder.flush()

    def decode(self, decoder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Decodes the stream from ``decoder`` (its bytes set) stage by stage (per group of channels, anchors, then
        the others; :func:`~pacp_codec.context_kernels.place_stage` builds the features as they come): the symbols,
        and the residuals and stage CDF indexes they were decoded with (coding order)."""
        band, c, (h, w) = self.band, self.band.channels, self.size
        features = np.zeros((kernels.PLANES, c + 1, h * w), dtype=np.int64)
        symbols, energy = np.zeros((c, h * w), dtype=np.int64), np.zeros(h * w, dtype=np.int64)
        residuals, stage_indexes = np.empty(len(self), dtype=np.int64), np.empty(len(self), dtype=np.int64)
        means = np.empty(GROUP * self.positions[0].size, dtype=np.int64)
        for kind, group, following, positions, tables, start, end in self.schedule:
            kernels.context_bins(features, group, kind, positions, band.ref_rows, band.weights, band.mean_weights,
                                 band.thresholds, band.bins, stage_indexes[start:end], means)
            residuals[start:end] = decoder.decode_stream(stage_indexes[start:end].tolist(), *tables)
            kernels.place_stage(features, symbols, energy, group, following, kind, positions, w, residuals[start:end],
                                means)
        return symbols.reshape(-1)[self.perm], residuals, stage_indexes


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
        return self.plan(key).encode(self._ans.BufferedRansEncoder(), symbols)

    def encode_with_indexes(self, values, key: tuple, *_unused) -> bytes:
        """Encodes a stream's symbols (coding order; a list or an array). The re-encoding check of a decode
        (``values`` the very array :meth:`decode_with_indexes` returned last) codes the residuals with the CDFs the
        decode used: what the encoder computes from those symbols (tests/test_context.py compares the two paths'
        bytes)."""
        plan = self.plan(key)
        last = self._last_decode
        if last is not None and last[0] is values and last[1] == key:
            return plan.encode_residuals(self._ans.BufferedRansEncoder(), last[2], last[3])
        symbols = np.zeros((plan.band.channels, *plan.size), dtype=np.int64)
        plan.place(np.asarray(values, dtype=np.int64), symbols)
        return self.encode_block(symbols, key)

    def decode_with_indexes(self, string: bytes, key: tuple, *_unused) -> np.ndarray:
        """Decodes a stream stage by stage (:meth:`StreamPlan.decode`): its symbols (coding order) as an int64
        array; BitstreamError if one lies beyond ±MAX_SYMBOL (no encoder writes it)."""
        decoder = self._ans.RansDecoder()
        decoder.set_stream(string)
        symbols, residuals, indexes = self.plan(key).decode(decoder)
        if not symbols_in_range(symbols):
            raise BitstreamError(f"corrupt payload: a decoded symbol lies beyond ±{MAX_SYMBOL}")
        self._last_decode = (symbols, key, residuals, indexes)
        return symbols


class ContextCoder:
    """Codes latents with :class:`ContextTables`: the row blocks encoded one after the other, decoded in isolated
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
        # one block after the other: most of a block's encoding holds the GIL (CompressAI's coder, the lists it
        # takes), so threads gained nothing measurable (docs/benchmarks.md)
        return [self._coder.encode_block(symbols[:, start:end], key)
                for (start, end), key in zip(row_blocks(symbols.shape[1]), self.keys(lmbda, symbols.shape[-2:]))]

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
