"""Causal-context entropy coding of the MAE's quantised latent, from integers only.

The factorized bottleneck (:mod:`pacp_codec.entropy`) codes every latent symbol
independently. Here a symbol's CDF is chosen by what is already decoded:

* **λ band.** The model's λ range is cut into bands; the band of a file is the
  position of its header's float32 λ *bits* among the stored band edges' bits
  (positive float32 values order like their bit patterns), so no float
  arithmetic picks it.
* **Order.** Within a band the channels are coded in a stored order (most
  energetic first) and split into independent streams (decoded in parallel
  child processes); inside a channel a checkerboard: first the *anchors*
  (row + column even), then the other half.
* **Context.** For channel ``c`` at a position, with ``a = min(|ŷ|, CLIP)``:
  ``f1, f2`` = the 3x3 sums of ``a`` in two stored *reference* channels (earlier
  channels of the same stream, those whose magnitudes best predicted ``c``'s
  in training), and, for non-anchors only, ``f3`` = the sum of ``a`` over the
  four (decoded) anchor neighbours in channel ``c``. The integer
  ``v = w1·f1 + w2·f2 + w3·f3 + w0`` (stored integer weights, bounded so that it fits int32) is compared with
  the channel's stored integer thresholds: its bin picks one of the stored
  16-bit CDFs of (band, channel, anchor kind, bin).

Every step is integer arithmetic on decoded symbols and integer tables, so the
decoder reads the same CDFs on every machine, precision and thread count. The
tables are fitted by ``pacp context-fit`` (:mod:`pacp_training.context_fit`)
and stored beside the model file as ``NAME_context.safetensors`` (:mod:`pacp_codec.context_file`), stamped with
the model's id; :attr:`ContextTables.coding_id` (model id and tables) is what a
version-3 file carries.

Decoding is stage-wise: CompressAI's ``RansDecoder`` reads one stream in
consecutive ``decode_stream`` calls, one per channel and anchor kind, each
given only that stage's CDFs, with the stage's context bins computed
vectorised from the symbols decoded before it (:class:`ContextStreamCoder`).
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

from .errors import BitstreamError, CheckpointError, ValueOutOfRange
from .isolated_coder import MAX_SYMBOL, IsolatedEntropyCoder, symbols_in_range

#: Magnitudes above this count as this much in a context; with the weights' and bias' bounds
#: it keeps every context value inside int32 (3·2^15·9·255 + 2^24 < 2^31).
CLIP = 255
MAX_WEIGHT = 2**15 - 1
MAX_BIAS = 2**24
#: Reference channels per channel, and the features of a context (two references, the anchors, a bias).
REFERENCES = 2
FEATURES = 4
#: Anchor kinds: 0 anchors (row + column even), 1 the others.
KINDS = 2
_TENSORS = ("band_edges", "order", "stream", "refs", "weights", "thresholds",
            "cdf", "cdf_start", "cdf_length", "cdf_offset")


def float32_bits(value: float) -> int:
    """The IEEE float32 bit pattern of ``value`` as an unsigned integer (how a header stores λ)."""
    return struct.unpack(">I", struct.pack(">f", value))[0]


def context_path(checkpoint: str | os.PathLike) -> Path:
    """Where a model file's context tables lie: ``NAME_context.safetensors`` beside ``NAME.safetensors``."""
    path = Path(checkpoint)
    return path.with_name(f"{path.stem}_context.safetensors")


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
    """``min(|symbols|, CLIP)`` as int32: what a context counts (symbols are within ±2^20)."""
    return np.minimum(np.abs(symbols.astype(np.int32)), CLIP)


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
    the coding order of the channels; ``stream`` (B, C) each channel's stream;
    ``refs`` (B, C, 2) reference channels (-1: none); ``weights`` (B, C, 2, 4)
    and ``thresholds`` (B, C, 2, K-1) the context's integer weights and bin
    edges; ``cdf`` the 16-bit CDFs, one after the other, with ``cdf_start``,
    ``cdf_length`` and ``cdf_offset`` (B, C, 2, K) where each lies, its
    length and its lowest symbol (CompressAI's tables).
    """

    band_edges: np.ndarray
    order: np.ndarray
    stream: np.ndarray
    refs: np.ndarray
    weights: np.ndarray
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
    def streams(self) -> int:
        return int(self.stream.max()) + 1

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

    def stream_channels(self, band: int) -> list[np.ndarray]:
        """The channels of each stream of ``band``, in coding order."""
        order = self.order[band]
        return [order[self.stream[band, order] == s] for s in range(self.streams)]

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
            raise CheckpointError(f"{where}: not pacp context tables (no {missing[0]})")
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
        if b < 1 or c < 1 or len(self.model_id) != 8:
            fail("no bands, channels or model id")
        bins = self.thresholds.shape[-1] + 1 if self.thresholds.ndim == 4 else 0
        shapes = {"band_edges": (b - 1,), "stream": (b, c), "refs": (b, c, REFERENCES),
                  "weights": (b, c, KINDS, FEATURES), "thresholds": (b, c, KINDS, bins - 1),
                  "cdf_start": (b, c, KINDS, bins), "cdf_length": (b, c, KINDS, bins), "cdf_offset": (b, c, KINDS, bins)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                fail(f"{name} has shape {getattr(self, name).shape}, expected {shape}")
        if np.any(np.diff(self.band_edges.astype(np.int64)) <= 0):
            fail("band edges not increasing")
        if any(sorted(self.order[k].tolist()) != list(range(c)) for k in range(b)):
            fail("a band's order is not a permutation of the channels")
        if self.stream.min() < 0 or self.stream.max() >= 16:
            fail("stream index out of range")
        counts = [np.bincount(self.stream[k], minlength=self.streams) for k in range(b)]
        if min(int(n.min()) for n in counts) < 2:  # so that a stream never holds one symbol (CompressAI aborts on it)
            fail("a stream of fewer than 2 channels")
        if (np.abs(self.weights[..., :3]).max(initial=0) > MAX_WEIGHT or np.abs(self.weights[..., 3]).max(initial=0) > MAX_BIAS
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
                    if r == -1:
                        continue
                    if not (0 <= r < self.channels and rank[r] < rank[ch] and self.stream[k, r] == self.stream[k, ch]):
                        fail(f"band {k} channel {ch}: reference {r} is not an earlier channel of its stream")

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
        """The band's CDFs as the Python lists that CompressAI's coder takes (built once per band)."""
        cache = self.__dict__.setdefault("_band_cache", {})
        if band not in cache:
            cache[band] = BandTables(self, band)
        return cache[band]


class BandTables:
    """One band's tables, arranged for coding: integer weights and edges, CDF lists per (channel, kind)."""

    def __init__(self, tables: ContextTables, band: int) -> None:
        self.band = band
        self.channels = tables.channels
        self.refs = tables.refs[band]
        self.weights = tables.weights[band].astype(np.int32)
        self.thresholds = tables.thresholds[band].astype(np.int32)
        self.bins = self.thresholds.shape[-1] + 1
        #: per channel and kind: the context's (weight, reference channel, -1 for the anchors) terms, and its bias
        self.terms = [[([(int(w[i]), int(r)) for i, r in enumerate(self.refs[ch]) if r >= 0 and w[i]]
                        + ([(int(w[2]), -1)] if kind == 1 and w[2] else []), int(w[3]))
                       for kind, w in enumerate(self.weights[ch])] for ch in range(tables.channels)]
        self.starts, self.lengths = tables.cdf_start[band], tables.cdf_length[band]
        self.offsets = tables.cdf_offset[band]
        self._cdf = tables.cdf
        self.streams = tables.stream_channels(band)

    def cdf_lists(self, keys: list[tuple[int, int, int]]) -> tuple[list, list, list]:
        """The CDFs, lengths and offsets of (channel, kind, bin) ``keys`` as CompressAI's coder takes them."""
        cdfs = [self._cdf[self.starts[k] : self.starts[k] + self.lengths[k]].tolist() for k in keys]
        return cdfs, [int(self.lengths[k]) for k in keys], [int(self.offsets[k]) for k in keys]

    def bins_of(self, channel: int, kind: int, boxes: np.ndarray, own: np.ndarray | None) -> np.ndarray:
        """Context bins of ``channel``'s symbols of ``kind``.

        ``boxes[r]`` holds the 3x3 magnitude sums of decoded channel ``r`` at
        the positions of ``kind``; ``own`` the four-neighbour sums of the
        channel's anchors there (kind 1 only).
        """
        terms, bias = self.terms[channel][kind]
        v = np.full(boxes.shape[-1], bias, dtype=np.int32)
        for weight, r in terms:
            v += weight * (own if r < 0 else boxes[r])
        return np.searchsorted(self.thresholds[channel, kind], v, side="right")

    def all_bins(self, symbols: np.ndarray, channels: np.ndarray | None = None) -> np.ndarray:
        """Context bins (C, H·W) of the symbols of ``channels`` (default all; the other rows 0) in a fully
        known latent (C, H, W), vectorised: the encoder's view of what :meth:`bins_of` computes stage by stage.
        """
        c, h, w = symbols.shape
        rows = np.arange(c) if channels is None else np.asarray(channels)
        refs = self.refs[rows]
        used = np.unique(refs[refs >= 0])
        a = magnitudes(symbols)
        box = np.zeros((c + 1, h * w), dtype=np.int32)  # row c: no reference
        box[used] = box3(a[used]).reshape(used.size, h * w)
        own = four_sum(a[rows]).reshape(rows.size, -1)
        refs = np.where(refs >= 0, refs, c)
        bins = np.zeros((c, h * w), dtype=np.int64)
        offset = (np.arange(rows.size, dtype=np.int64) << 32)[:, None]
        for kind, positions in enumerate(anchor_masks((h, w))):
            wk = self.weights[rows, kind, :, None]
            at = box[:, positions]
            v = wk[:, 3] + wk[:, 0] * at[refs[:, 0]] + wk[:, 1] * at[refs[:, 1]]
            if kind == 1:
                v += wk[:, 2] * own[:, positions]
            # per-row searchsorted in one call: row r's values and edges shifted by r·2^32
            edges = self.thresholds[rows, kind]
            found = np.searchsorted((edges + offset).ravel(), (v + offset).ravel(), side="right")
            bins[rows[:, None], positions[None, :]] = found.reshape(rows.size, -1) - np.arange(rows.size)[:, None] * edges.shape[1]
        return bins


class StreamPlan:
    """One stream of one band at one latent size: its coding order, its CDF lists, the encoder and the decode loop.

    ``len()`` is the stream's symbol count (:class:`~pacp_codec.isolated_coder.IsolatedEntropyCoder`
    bounds its decode time and checks its output by it).
    """

    def __init__(self, band: BandTables, stream: int, size: tuple[int, int]) -> None:
        self.band, self.stream, self.size = band, stream, tuple(size)
        self.channels = band.streams[stream].tolist()
        h, w = self.size
        self.positions = anchor_masks(self.size)
        #: flat positions (C·H·W) of the stream's symbols in coding order, and where their (channel, kind)'s
        #: bins start in ``uid`` (flat)
        self.perm = np.concatenate([c * h * w + p for c in self.channels for p in self.positions])
        self.base = np.concatenate([np.full(p.size, (c * KINDS + k) * band.bins, dtype=np.int64)
                                    for c in self.channels for k, p in enumerate(self.positions)])
        # the stream's distinct CDFs, and uid[c, kind, bin], the index of each (channel, kind, bin)'s among them
        keys = [(c, k, b) for c in self.channels for k in range(KINDS) for b in range(band.bins)]
        ids = {}
        self.uid = np.zeros((band.channels, KINDS, band.bins), dtype=np.int64)
        for key in keys:
            self.uid[key] = ids.setdefault((int(band.starts[key]), int(band.offsets[key])), len(ids))
        firsts = {}
        for key in keys:
            firsts.setdefault(int(self.uid[key]), key)
        self.tables = band.cdf_lists([firsts[i] for i in range(len(ids))])
        #: per (channel, kind): the CDFs, lengths and offsets of its bins, for one decode_stream call
        self.stages = {(c, k): tuple([t[i] for i in self.uid[c, k]] for t in self.tables)
                       for c in self.channels for k in range(KINDS)}
        referenced = set(band.refs[self.channels].ravel().tolist())
        self.referenced = [c in referenced for c in range(band.channels)]
        padded = np.arange((h + 2) * (w + 2)).reshape(h + 2, w + 2)[1:-1, 1:-1].ravel()
        self.padded_positions = [padded[p] for p in self.positions]
        others = self.padded_positions[1]
        self.neighbours = np.stack([others - 1, others + 1, others - (w + 2), others + (w + 2)])

    def __len__(self) -> int:
        return self.perm.size

    def place(self, values: np.ndarray, symbols: np.ndarray) -> None:
        """Writes a stream's decoded ``values`` (coding order) into the latent ``symbols`` (C, H, W)."""
        symbols.reshape(-1)[self.perm] = values

    def encode(self, encoder, symbols: np.ndarray, bins: np.ndarray) -> bytes:
        """The stream's bytes, from the latent ``symbols`` (C, H, W) and every symbol's bin (C, H·W)."""
        indexes = self.uid.reshape(-1)[self.base + bins.reshape(-1)[self.perm]]
        return encoder.encode_with_indexes(symbols.reshape(-1)[self.perm].tolist(), indexes.tolist(), *self.tables)

    def decode(self, decoder) -> list[int]:
        """Decodes the stream from ``decoder`` (its bytes set) stage by stage: per channel, anchors, then the others."""
        h, w = self.size
        band = self.band
        boxes = [np.zeros((band.channels, p.size), dtype=np.int32) for p in self.positions]
        padded = np.zeros((h + 2, w + 2), dtype=np.int32)  # the channel's magnitudes, zero outside
        flat = padded.reshape(-1)
        decoded = []
        for c in self.channels:
            for kind in range(KINDS):
                own = flat[self.neighbours].sum(0) if kind == 1 else None
                bins = band.bins_of(c, kind, boxes[kind], own)
                values = decoder.decode_stream(bins.tolist(), *self.stages[(c, kind)])
                flat[self.padded_positions[kind]] = magnitudes(np.asarray(values, dtype=np.int32))
                decoded.extend(values)
            if self.referenced[c]:
                rows = padded[:h] + padded[1 : h + 1] + padded[2:]
                box = (rows[:, :w] + rows[:, 1 : w + 1] + rows[:, 2:]).reshape(-1)
                for kind, positions in enumerate(self.positions):
                    boxes[kind][c] = box[positions]
        return decoded


#: Stream plans a :class:`ContextStreamCoder` keeps: both streams of a few sizes and bands.
KEPT_PLANS = 8


class ContextStreamCoder:
    """CompressAI's rANS coder driven by the context model: the coder that an IsolatedEntropyCoder wraps.

    Its ``encode_with_indexes``/``decode_with_indexes`` take, in place of the
    index list, a stream's key ``(band, stream, height, width)`` (plain
    integers: what a request to a decoder child carries) and no tables: the
    coder holds the tables, and builds and keeps each key's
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

    def plan(self, key: tuple[int, int, int, int]) -> StreamPlan:
        """The plan of stream ``key`` = (band, stream, height, width), built once and kept while it is among the
        :data:`KEPT_PLANS` used last (a plan holds arrays of the latent's size: files of ever new sizes, hostile or
        not, must not grow a long-lived decoder's memory without bound)."""
        plan = self._plans.pop(key, None)
        if plan is None:
            band, stream, h, w = key
            plan = StreamPlan(self.tables.band_coder(band), stream, (h, w))
        self._plans[key] = plan  # the most recently used last
        while len(self._plans) > KEPT_PLANS:
            self._plans.pop(next(iter(self._plans)))
        return plan

    def symbol_count(self, key: tuple[int, int, int, int]) -> int:
        """How many symbols stream ``key`` holds (IsolatedEntropyCoder bounds and checks a decode by it)."""
        return len(self.plan(key))

    def encode_latent(self, symbols: np.ndarray, key: tuple, bins: np.ndarray) -> bytes:
        """Encodes stream ``key`` of a latent (C, H, W) whose bins (C, H·W) are known."""
        return self.plan(key).encode(self._ans.RansEncoder(), symbols, bins)

    def encode_with_indexes(self, values: list[int], key: tuple, *_unused) -> bytes:
        """Encodes a stream's symbols (coding order), the other streams' channels taken as zero."""
        plan = self.plan(key)
        symbols = np.zeros((plan.band.channels, *plan.size), dtype=np.int32)
        plan.place(np.asarray(values, dtype=np.int32), symbols)
        return self.encode_latent(symbols, key, plan.band.all_bins(symbols, plan.channels))

    def decode_with_indexes(self, string: bytes, key: tuple, *_unused) -> list[int]:
        """Decodes a stream stage by stage (:meth:`StreamPlan.decode`)."""
        decoder = self._ans.RansDecoder()
        decoder.set_stream(string)
        return self.plan(key).decode(decoder)


class ContextCoder:
    """Codes latents with :class:`ContextTables`; decodes in isolated child processes, one per stream.

    The symbols are ``round(y - median)`` of the factorized bottleneck
    (:meth:`~pacp_codec.entropy.ScaledEntropyBottleneck.symbols`): the same
    symbols, so the same reconstruction, in other bits.
    """

    def __init__(self, tables: ContextTables) -> None:
        self.tables = tables
        self._coder = ContextStreamCoder(tables)
        self.entropy_coder = IsolatedEntropyCoder(self._coder)
        self._keys: dict = {}

    def keys(self, lmbda: float, size: tuple[int, int]) -> list[tuple[int, int, int, int]]:
        """The stream keys of a latent of spatial ``size`` at float32 ``lmbda`` (the same list each time)."""
        band = self.tables.band(lmbda)
        h, w = size
        if (band, h, w) not in self._keys:
            self._keys[(band, h, w)] = [(band, s, h, w) for s in range(self.tables.streams)]
        return self._keys[(band, h, w)]

    def plans(self, lmbda: float, size: tuple[int, int]) -> list[StreamPlan]:
        """The stream plans of a latent of spatial ``size`` at float32 ``lmbda``."""
        return [self._coder.plan(key) for key in self.keys(lmbda, size)]

    def compress(self, symbols: np.ndarray, lmbda: float) -> list[bytes]:
        """The streams of one latent's symbols (C, H, W) int32 at float32 ``lmbda``."""
        if not symbols_in_range(symbols):
            raise ValueOutOfRange(f"latent symbol beyond ±{MAX_SYMBOL}: the input is not an image this model can code")
        keys = self.keys(lmbda, symbols.shape[-2:])
        bins = self._coder.plan(keys[0]).band.all_bins(symbols)
        return [self._coder.encode_latent(symbols, key, bins) for key in keys]

    def decompress_then(self, strings: list[bytes], size: tuple[int, int], lmbda: float, then):
        """The symbols (C, H, W) int32 of one latent's streams, handed to ``then``; its result once every stream passed."""
        plans = self.plans(lmbda, size)
        if len(strings) != len(plans):
            raise BitstreamError(f"corrupt payload: a latent at this λ is coded in {len(plans)} streams")

        def consume(values: np.ndarray):
            symbols = np.zeros((self.tables.channels, *size), dtype=np.int32)
            at = 0
            for plan in plans:
                plan.place(values[at : at + len(plan)], symbols)
                at += len(plan)
            return then(symbols)

        return self.entropy_coder.decode_then(strings, self.keys(lmbda, size), (), consume)
