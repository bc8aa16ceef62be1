"""Entropy coding: a λ-scaled entropy bottleneck and CompressAI's range coder, isolated.

:class:`ScaledEntropyBottleneck` is CompressAI's factorized entropy bottleneck
whose density follows the latent's λ-dependent scale (see its docstring).

CompressAI's rANS decoder (C++) reads its input without bounds checks: a
crafted payload can make it read past the end of the buffer and crash the
interpreter. :class:`IsolatedEntropyCoder` keeps CompressAI's coder for
encoding and decodes in forked child processes, one per range-coder stream of
the latent, that live across decodes: a crash or a hang there becomes a
:class:`~pacp_codec.errors.BitstreamError` in the caller, and the caller never
shares memory with a decoder that ran on hostile bytes. Its re-encoding check
makes every accepted payload one that the encoder could have produced, and
children that saw any other payload are ended.
"""

from __future__ import annotations

from . import compressai_import  # noqa: F401,I001  (first: the compressai imports below skip compressai/__init__.py)

import faulthandler
import os
import pickle
import resource
import select
import signal
import struct
import threading
import time
import weakref
from typing import Callable, TypeVar

import numpy as np
import torch
from compressai.entropy_models import EntropyBottleneck
from torch import Tensor

from .errors import BitstreamError

T = TypeVar("T")
R = TypeVar("R")

#: A decode may take this long plus DECODE_S_PER_SYMBOL per symbol before it is a hang
#: (a real payload decodes at well under a microsecond per symbol).
DECODE_BASE_S = 2.0
DECODE_S_PER_SYMBOL = 2e-6
#: Largest symbol magnitude coded. Real latents stay within a few hundred; the
#: bound keeps CompressAI's bypass coding away from its integer-overflow cases.
MAX_SYMBOL = 2**20
#: A latent channel with less than this share of a latent's bits counts as dead
#: (:meth:`ScaledEntropyBottleneck.channel_bits`).
DEAD_CHANNEL_SHARE = 1e-3


def _read_exactly(fd: int, n: int, deadline: float | None = None) -> bytes:
    """``n`` bytes from ``fd``; EOFError if it closes first, TimeoutError past ``deadline``."""
    chunks, got = [], 0
    while got < n:
        if deadline is not None:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
                raise TimeoutError
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _in_range(symbols: np.ndarray) -> bool:
    """Whether every symbol is within ±MAX_SYMBOL (min/max: no abs() overflow at -2³¹)."""
    return symbols.size == 0 or (int(symbols.min()) >= -MAX_SYMBOL and int(symbols.max()) <= MAX_SYMBOL)


def symbols_to_int32(values: list) -> bytes:
    """The range decoder's symbol list as little-endian int32 bytes (struct.pack: the quickest copy)."""
    return struct.pack(f"<{len(values)}i", *values)


def _serve(coder, requests: int, replies: int, indexes: list, tables: tuple) -> None:
    """The decoder process's loop: one request (pickled by the trusted parent) at a time.

    A request carries the payload and, when they changed since the last one
    (the first ones come with the fork), the CDF indexes and tables. The
    child replies in two parts, plain bytes that the parent parses without
    unpickling: a length and the symbols as int32 as soon as they are decoded
    (the parent checks them: the child's word is not trusted), then one byte,
    the verdict of the re-encoding check, so the caller can use the symbols
    meanwhile.
    """
    while True:
        try:
            (size,) = struct.unpack("<Q", _read_exactly(requests, 8))
        except EOFError:  # the parent closed the pipe or exited
            return
        string, new_indexes, new_tables, cpu_budget = pickle.loads(_read_exactly(requests, size))
        indexes = new_indexes if new_indexes is not None else indexes
        tables = new_tables if new_tables is not None else tables
        used = resource.getrusage(resource.RUSAGE_SELF)
        hard = resource.getrlimit(resource.RLIMIT_CPU)[1]
        limit = int(used.ru_utime + used.ru_stime + cpu_budget) + 1
        resource.setrlimit(resource.RLIMIT_CPU, (limit if hard == resource.RLIM_INFINITY else min(limit, hard), hard))
        values = coder.decode_with_indexes(string, indexes, *tables)
        symbols = symbols_to_int32(values)
        _write_all(replies, struct.pack("<Q", len(symbols)) + symbols)
        # Accept only payloads the encoder could have produced: re-encoding the
        # decoded symbols must give the same bytes back (trailing bytes, or a
        # stream no encoder writes, are refused).
        accepted = coder.encode_with_indexes(values, indexes, *tables) == string
        _write_all(replies, bytes([accepted]))


class _DecoderProcess:
    """A forked child that runs :func:`_serve`; killed as soon as a payload fails in it."""

    def __init__(self, coder, indexes: list, tables: tuple) -> None:
        self.owner = os.getpid()  # a process forked from the owner must not use or end this child
        requests_r, self.requests = os.pipe()
        self.replies, replies_w = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:  # child: serve until the parent goes, exit without cleanup
            status = 1
            try:
                faulthandler.disable()  # a crash on hostile bytes is reported by the parent, not dumped
                os.close(self.requests)
                os.close(self.replies)
                _serve(coder, requests_r, replies_w, indexes, tables)
                status = 0
            finally:
                os._exit(status)
        os.close(requests_r)
        os.close(replies_w)
        self.sent: tuple | None = (indexes, tables)  # what the child holds, compared by identity

    def send(self, string: bytes, indexes: list, tables: tuple, cpu_budget: float) -> None:
        """Starts a decode; the indexes and tables travel only when they are new objects."""
        if self.sent is not None and self.sent[0] is indexes and all(a is b for a, b in zip(self.sent[1], tables)):
            request = (string, None, None, cpu_budget)
        else:
            request = (string, indexes, tables, cpu_budget)
        data = pickle.dumps(request, protocol=pickle.HIGHEST_PROTOCOL)
        self.sent = None
        _write_all(self.requests, struct.pack("<Q", len(data)) + data)
        self.sent = (indexes, tables)

    def symbols(self, count: int, deadline: float) -> bytes | None:
        """The decoded symbols (int32 bytes), or None if the child announces other than ``count`` of them."""
        (size,) = struct.unpack("<Q", _read_exactly(self.replies, 8, deadline))
        if size != 4 * count:  # bounds what is read before anything is allocated
            return None
        return _read_exactly(self.replies, size, deadline)

    def verdict(self, deadline: float) -> bool:
        """Whether the symbols re-encoded to exactly the payload."""
        return _read_exactly(self.replies, 1, deadline) == b"\x01"

    def close(self) -> None:
        if os.getpid() == self.owner:  # a forked copy of the owner leaves the owner's child alone
            try:
                os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
            except (ProcessLookupError, ChildProcessError):  # already gone, or reaped elsewhere
                pass
        os.close(self.requests)
        os.close(self.replies)


def _close_all(workers: list[_DecoderProcess]) -> None:
    for worker in workers:
        worker.close()
    workers.clear()


class IsolatedEntropyCoder:
    """Drop-in for CompressAI's ``_EntropyCoder`` whose decoder runs in child processes.

    Each of the range-coder streams of a latent (see
    :class:`ScaledEntropyBottleneck`) is decoded by a child of its own, so the
    streams decode in parallel. The children are forked at the first decode
    and serve later ones, so a decode costs the range decoding and its
    re-encoding check, not a fork. A payload that crashes a child, hangs it,
    or fails the check ends every child (the next decode forks fresh ones): a
    decoder that ran on bytes the encoder could not have written is never used
    again, and the caller never shares memory with it.
    """

    def __init__(self, coder) -> None:
        self._coder = coder
        self.name = coder.name
        self._owner = os.getpid()
        self._workers: list[_DecoderProcess] = []  # worker i decodes stream i
        self._finalizer = weakref.finalize(self, _close_all, self._workers)
        self._lock = threading.Lock()

    def encode_with_indexes(self, symbols: np.ndarray, indexes, cdfs, cdf_lengths, offsets) -> bytes:
        """CompressAI's ``encode_with_indexes`` for an int32 array of symbols, range-checked first.

        A single symbol is refused: CompressAI 1.2.8's encoder aborts the
        interpreter ("double free or corruption") on a one-symbol stream.
        """
        if not _in_range(symbols):
            raise ValueError(f"latent symbol beyond ±{MAX_SYMBOL}: the input is not an image this model can code")
        if symbols.size < 2:
            raise ValueError("a range-coder stream needs at least 2 symbols (the latent is too small to code)")
        return self._coder.encode_with_indexes(symbols.tolist(), indexes, cdfs, cdf_lengths, offsets)

    def decode_with_indexes(self, string, indexes, cdfs, cdf_lengths, offsets) -> np.ndarray:
        """CompressAI's ``decode_with_indexes`` for one stream, checked; the symbols as an int32 array."""
        return self.decode_then([string], [indexes], (cdfs, cdf_lengths, offsets), lambda values: values)

    def decode_then(
        self, strings: list[bytes], indexes: list[list], tables: tuple, consume: Callable[[np.ndarray], T]
    ) -> T:
        """Decodes the streams ``strings`` in parallel and returns ``consume(symbols)`` once all have passed the check.

        ``indexes[i]`` are the CDF indexes of stream ``i``; ``consume`` gets
        the symbols of all streams, concatenated in order. It runs while the
        children re-encode the symbols (the decoder's synthesis transform,
        say, overlaps the check); its result is returned only if every stream
        re-encodes to itself, else BitstreamError.
        """
        budget = DECODE_BASE_S + DECODE_S_PER_SYMBOL * max(len(i) for i in indexes)
        with self._lock:
            checked = False
            try:
                deadline = self._start(strings, indexes, tables, budget)
                parts = [self._wait(lambda: worker.symbols(len(i), deadline)) for worker, i in zip(self._workers, indexes)]
                # the children's word is not trusted: sizes and ranges are checked here
                values = None if None in parts else np.frombuffer(b"".join(parts), dtype=np.int32)
                if values is None or not _in_range(values):
                    raise BitstreamError("corrupt payload: the range decoder returned symbols that do not fit")
                result = consume(values)
                deadline = time.monotonic() + budget
                if not all([self._wait(lambda: worker.verdict(deadline)) for worker in self._workers[: len(strings)]]):
                    raise BitstreamError("corrupt payload: it does not decode to a valid latent")
                checked = True
            finally:
                if not checked:
                    self._end_workers()
        return result

    def _start(self, strings: list[bytes], indexes: list[list], tables: tuple, budget: float) -> float:
        """Sends stream i to child i (forking fresh children when needed); returns the decodes' deadline."""
        if self._owner != os.getpid():  # inherited through a fork: the children belong to the parent
            self._finalizer.detach()
            self._owner, self._workers = os.getpid(), []
            self._finalizer = weakref.finalize(self, _close_all, self._workers)
        for i, (string, stream_indexes) in enumerate(zip(strings, indexes)):
            if i == len(self._workers):
                self._workers.append(_DecoderProcess(self._coder, stream_indexes, tables))
            try:
                self._workers[i].send(bytes(string), stream_indexes, tables, budget)
            except BrokenPipeError:  # the idle child had gone: fork a fresh one, once
                self._workers[i].close()
                self._workers[i] = _DecoderProcess(self._coder, stream_indexes, tables)
                try:
                    self._workers[i].send(bytes(string), stream_indexes, tables, budget)
                except BrokenPipeError:
                    raise BitstreamError("the range decoder process could not be started") from None
        return time.monotonic() + budget

    def _wait(self, read: Callable[[], R]) -> R:
        try:
            return read()
        except TimeoutError:
            raise BitstreamError("corrupt payload: the range decoder did not finish") from None
        except EOFError:
            raise BitstreamError("corrupt payload: the range decoder failed on it") from None

    def _end_workers(self) -> None:
        _close_all(self._workers)


def scale_gradient(t: Tensor, w: Tensor | float) -> Tensor:
    """``t`` itself, whose gradient is multiplied by ``w`` (broadcast) on the way back."""
    return t.detach() + w * (t - t.detach())


class ScaledEntropyBottleneck(EntropyBottleneck):
    """CompressAI's ``EntropyBottleneck`` with a density that scales with the latent.

    The MAE multiplies its last GDN output ``z`` by the modulation vector
    ``s = m3(λ)`` before rounding, ``y = s·z``, so ``s`` sets the quantisation
    step (``1/s`` in units of ``z``). A plain entropy bottleneck learns one
    density of ``y`` per channel for every λ; a latent whose scale moves with λ
    then pays the mismatch in bits, and training learns to keep the scale, and
    so the rate, nearly the same for every λ. Here the learned per-channel
    density ``p_c`` (with CDF ``F_c``) is that of ``z``, and the coded symbol
    ``k = round(y - s·μ_c)`` has probability

        P(k) = F_c(μ_c + (k + ½)/s) - F_c(μ_c + (k - ½)/s),

    the mass of ``p_c`` over the quantisation bin: one density, quantised with
    a λ-dependent step, i.e. the prior of ``y`` is the scale family
    ``p_c(y/s)/s``. Training uses the same expression with ``y`` replaced by
    ``y + U(-½, ½)`` (additive-noise proxy of the paper's appendix).

    The range coder's CDF tables depend on λ, so they are built per call from
    the density instead of once by ``update()``. ``s`` is rounded to a grid of
    2^(1/64) first so that encoder and decoder build identical tables.

    Each latent is coded as up to ``streams`` independent range-coder
    streams, one per contiguous group of channels (:meth:`stream_channels`),
    so that its decoding runs on that many cores at once. Groups are
    never so small that a stream would hold a single symbol.
    """

    #: coding scales are rounded to multiples of 1/SCALE_GRID in log2
    SCALE_GRID = 64

    def __init__(self, channels: int, streams: int = 2, **kwargs) -> None:
        super().__init__(channels, **kwargs)
        if streams < 1:
            raise ValueError(f"streams must be at least 1, got {streams}")
        self.streams = streams
        self.entropy_coder = IsolatedEntropyCoder(self.entropy_coder)
        self._tables_cache: tuple | None = None
        self._indexes_cache: tuple | None = None

    def update(self, force: bool = False, update_quantiles: bool = False) -> bool:
        """Refreshes the quantiles if asked; CDF tables are per λ (see :meth:`tables`)."""
        if update_quantiles:
            self._update_quantiles()
        return False

    def medians(self, scale: Tensor) -> Tensor:
        """Medians of the latent ``y`` in its own (scaled) units, shaped like ``scale``."""
        return self.quantiles[:, 0, 1].detach().view(1, -1, 1, 1) * scale

    def forward(self, y: Tensor, scale: Tensor, training: bool | None = None,
                rate_grad: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """``y``: (B, C, H, W) latent; ``scale``: (B, C, 1, 1) its gain ``s``.

        Returns ``ỹ`` (``y`` plus uniform noise in training, rounded around
        the medians otherwise) and its likelihoods ``P(ỹ)``. ``rate_grad``
        (C,), if given, scales per channel the gradient that the likelihoods
        send back into ``y`` and ``s``, i.e. into the transforms, without
        changing any value; the densities' own gradients and the gradient
        through ``ỹ`` are untouched (:func:`scale_gradient`).
        """
        if training is None:
            training = self.training
        if training:
            y_tilde = y + torch.empty_like(y).uniform_(-0.5, 0.5)
        else:
            medians = self.medians(scale)
            y_tilde = torch.round(y - medians) + medians
        y_rate = y_tilde
        if rate_grad is not None:
            w = rate_grad.view(1, -1, 1, 1)
            y_rate = scale_gradient(y, w) + (y_tilde - y).detach()
            scale = scale_gradient(scale, w)
        scale = scale.expand_as(y)
        shape = y.transpose(0, 1).shape

        def per_channel(t: Tensor) -> Tensor:
            return t.transpose(0, 1).reshape(self.channels, 1, -1)

        likelihood, _, _ = self._bin_mass(per_channel(y_rate / scale), per_channel(0.5 / scale))
        if self.use_likelihood_bound:
            likelihood = self.likelihood_lower_bound(likelihood)
        return y_tilde, likelihood.reshape(shape).transpose(0, 1)

    @torch.no_grad()
    def channel_bits(self, y: Tensor, scale: Tensor) -> Tensor:
        """Bits of each channel (C,) of the rounded latent ``y``, summed over its batch and positions.

        The entropy model's estimate of what the range coder writes; a channel
        with under :data:`DEAD_CHANNEL_SHARE` of the total carries next to no
        information (see :meth:`ModulatedAutoencoder.revive_latents
        <pacp_codec.models.ModulatedAutoencoder.revive_latents>`).
        """
        _, likelihoods = self(y, scale, training=False)
        return -torch.log2(likelihoods).sum((0, 2, 3))

    def _bin_mass(self, z: Tensor, half: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """F(z + half) - F(z - half) per channel (inputs (C, 1, N)), and the two CDF logits."""
        lower = self._logits_cumulative(z - half, stop_gradient=False)
        upper = self._logits_cumulative(z + half, stop_gradient=False)
        return torch.sigmoid(upper) - torch.sigmoid(lower), lower, upper

    def coding_scale(self, scale: Tensor) -> Tensor:
        """The gain ``s`` (C,) rounded to the coding grid."""
        grid = self.SCALE_GRID
        log_s = torch.log2(scale.detach().reshape(-1).float().cpu())
        return torch.exp2(torch.round(log_s * grid) / grid)

    def tables(self, scale: Tensor) -> tuple[list, list, list]:
        """Range-coder tables (CDFs, CDF lengths, offsets) for one gain vector ``s`` (C,).

        The last tables are kept and reused while the gain and the parameters
        (their in-place version counters: optimiser steps, ``load_state_dict``)
        are unchanged, so decoding and its re-encoding check build them once.
        """
        s = self.coding_scale(scale)
        key = (s.numpy().tobytes(), tuple(p._version for p in self.parameters()))
        if self._tables_cache is None or self._tables_cache[0] != key:
            self._tables_cache = (key, self._build_tables(s))
        return self._tables_cache[1]

    @torch.no_grad()
    def _build_tables(self, s: Tensor) -> tuple[list, list, list]:
        q = self.quantiles[:, 0, :].detach()
        medians = q[:, 1]
        minima = torch.clamp(torch.ceil((medians - q[:, 0]) * s), min=0).long()
        maxima = torch.clamp(torch.ceil((q[:, 2] - medians) * s), min=0).long()
        pmf_length = minima + maxima + 1
        max_length = int(pmf_length.max())
        k = torch.arange(max_length, dtype=torch.float32)[None, :] - minima[:, None].float()
        z = (medians[:, None] + k / s[:, None])[:, None, :]
        half = (0.5 / s)[:, None, None]
        pmf, lower, upper = self._bin_mass(z, half)
        pmf = pmf[:, 0, :]
        tail_mass = torch.sigmoid(lower[:, 0, :1]) + torch.sigmoid(-upper[:, 0, -1:])
        cdf = self._pmf_to_cdf(pmf, tail_mass, pmf_length, max_length)
        return cdf.tolist(), (pmf_length + 2).tolist(), (-minima).tolist()

    def _symbol_offsets(self, scale: Tensor) -> Tensor:
        """Medians ``s·μ`` (C, 1, 1) at the coding scale: ``y = symbol + offset``."""
        return self.medians(self.coding_scale(scale).view(1, -1, 1, 1))[0]

    def stream_channels(self, size: tuple[int, int]) -> list[range]:
        """The channels of each range-coder stream of a latent of spatial ``size``.

        As many streams as ``self.streams`` allows while each keeps at least
        2 symbols (CompressAI's encoder fails on a stream of one), the channels
        split as evenly as possible, in order.
        """
        h, w = size
        count = max(1, min(self.streams, self.channels, (self.channels * h * w) // 2))
        bounds = np.linspace(0, self.channels, count + 1).round().astype(int).tolist()
        return [range(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]

    def _indexes(self, size: tuple[int, int]) -> list[list[int]]:
        """The CDF indexes (the channels) of each stream's symbols, for spatial ``size`` (last size kept)."""
        size = tuple(size)
        if self._indexes_cache is None or self._indexes_cache[0] != size:
            streams = [
                torch.arange(group.start, group.stop, dtype=torch.int32).view(-1, 1, 1).expand(-1, *size).reshape(-1).tolist()
                for group in self.stream_channels(size)
            ]
            self._indexes_cache = (size, streams)
        return self._indexes_cache[1]

    @torch.no_grad()
    def compress(self, y: Tensor, scale: Tensor) -> list[list[bytes]]:
        """Rounds and range-codes each latent of the batch ``y`` (B, C, H, W) at gains ``scale`` (B, C, 1, 1).

        Returns, per latent, its streams (:meth:`stream_channels`).
        """
        strings = []
        for y_i, s_i in zip(y, scale):
            symbols = torch.round(y_i - self._symbol_offsets(s_i)).int().numpy()  # (C, H, W), channel-major
            size = tuple(y_i.shape[-2:])
            tables = self.tables(s_i)
            strings.append([
                self.entropy_coder.encode_with_indexes(symbols[group.start : group.stop].reshape(-1), indexes, *tables)
                for group, indexes in zip(self.stream_channels(size), self._indexes(size))
            ])
        return strings

    @torch.no_grad()
    def decompress(
        self, strings: list[list[bytes]], size: tuple[int, int], scale: Tensor, then: Callable[[Tensor], T] | None = None
    ) -> Tensor | T:
        """Inverse of :meth:`compress`: the rounded latents ŷ, shape (B, C, *size), or ``then(ŷ)``.

        ``then`` runs while the last latent's re-encoding checks do
        (:meth:`IsolatedEntropyCoder.decode_then`); its result is returned
        only once every stream has passed.
        """
        indexes = self._indexes(size)
        if any(len(streams) != len(indexes) for streams in strings):
            raise BitstreamError(f"corrupt payload: a latent of this size is coded in {len(indexes)} streams")
        latents = []

        def finish(values: np.ndarray) -> Tensor | T:
            latents.append(self._latent(values, size, scale[-1]))
            y_hat = torch.stack(latents)
            return y_hat if then is None else then(y_hat)

        for streams, s_i in zip(strings[:-1], scale[:-1]):
            values = self.entropy_coder.decode_then(streams, indexes, self.tables(s_i), lambda v: v)
            latents.append(self._latent(values, size, s_i))
        return self.entropy_coder.decode_then(strings[-1], indexes, self.tables(scale[-1]), finish)

    def _latent(self, values: np.ndarray, size: tuple[int, int], scale: Tensor) -> Tensor:
        symbols = torch.from_numpy(values.astype(np.float32)).reshape(self.channels, *size)
        return symbols + self._symbol_offsets(scale)
