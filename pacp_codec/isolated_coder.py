"""CompressAI's range coder with its decoder isolated in child processes.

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

from .errors import BitstreamError, ValueOutOfRange

T = TypeVar("T")
R = TypeVar("R")

#: A decode may take this long plus DECODE_S_PER_SYMBOL per symbol before it is a hang
#: (a real payload decodes at well under a microsecond per symbol); a wrapped coder may set its own
#: ``seconds_base`` and ``seconds_per_symbol`` (the context coder does).
DECODE_BASE_S = 2.0
DECODE_S_PER_SYMBOL = 2e-6
#: Largest symbol magnitude coded. Real latents stay within a few hundred; the
#: bound keeps CompressAI's bypass coding away from its integer-overflow cases.
MAX_SYMBOL = 2**20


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


def symbols_in_range(symbols: np.ndarray) -> bool:
    """Whether every symbol is within ±MAX_SYMBOL (min/max: no abs() overflow at -2³¹)."""
    return symbols.size == 0 or (int(symbols.min()) >= -MAX_SYMBOL and int(symbols.max()) <= MAX_SYMBOL)


def symbols_to_int32(values: list | np.ndarray) -> bytes:
    """The range decoder's symbols, a list (struct.pack: the quickest copy; it fails on a value beyond int32) or an
    integer array already checked to lie within ±MAX_SYMBOL, as little-endian int32 bytes."""
    if isinstance(values, np.ndarray):
        return values.astype("<i4").tobytes()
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


class RansCoder:
    """CompressAI's rANS encoder and decoder (the C++ module ``compressai.ans``) as one coder, with the interface of
    CompressAI's ``_EntropyCoder``: what an export's standalone scripts isolate (they load no CompressAI Python)."""

    name = "ans"

    def __init__(self, ans) -> None:
        self._encoder, self._decoder = ans.RansEncoder(), ans.RansDecoder()

    def encode_with_indexes(self, *args) -> bytes:
        return self._encoder.encode_with_indexes(*args)

    def decode_with_indexes(self, *args) -> list:
        return self._decoder.decode_with_indexes(*args)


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
        if not symbols_in_range(symbols):
            raise ValueOutOfRange(f"latent symbol beyond ±{MAX_SYMBOL}: the input is not an image this model can code")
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
        base = getattr(self._coder, "seconds_base", DECODE_BASE_S)
        per_symbol = getattr(self._coder, "seconds_per_symbol", DECODE_S_PER_SYMBOL)
        count = getattr(self._coder, "symbol_count", len)  # a coder may take a key in place of the index list
        budget = base + per_symbol * max(count(i) for i in indexes)
        with self._lock:
            checked = False
            try:
                deadline = self._start(strings, indexes, tables, budget)
                parts = [self._wait(lambda: worker.symbols(count(i), deadline)) for worker, i in zip(self._workers, indexes)]
                # the children's word is not trusted: sizes and ranges are checked here
                values = None if None in parts else np.frombuffer(b"".join(parts), dtype=np.int32)
                if values is None or not symbols_in_range(values):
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
