"""Entropy coding: CompressAI's range coder, with decoding of untrusted input isolated.

CompressAI's rANS decoder (C++) reads its input without bounds checks: a
crafted payload can make it read past the end of the buffer and crash the
interpreter. :class:`IsolatedEntropyCoder` keeps CompressAI's coder for
encoding and runs each decode in a forked child process: a crash or a hang
there becomes a :class:`~pacp_codec.errors.BitstreamError` in the caller, and
the caller never shares memory with a decoder that ran on hostile bytes.
Together with the re-encoding check in :mod:`pacp_codec.codec` this makes every
accepted payload one that the encoder could have produced.
"""

from __future__ import annotations

import os
import resource
import select
import signal
import struct
import time

import numpy as np

from .errors import BitstreamError

#: A decode may take this long plus DECODE_S_PER_SYMBOL per symbol before it is a hang
#: (a real payload decodes at well under a microsecond per symbol).
DECODE_BASE_S = 2.0
DECODE_S_PER_SYMBOL = 2e-6
#: Largest symbol magnitude coded. Real latents stay within a few hundred; the
#: bound keeps CompressAI's bypass coding away from its integer-overflow cases.
MAX_SYMBOL = 2**20


def _read_exactly(fd: int, n: int, deadline: float) -> bytes:
    chunks, got = [], 0
    while got < n:
        remaining = deadline - time.monotonic()
        if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
            raise TimeoutError
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


class IsolatedEntropyCoder:
    """Drop-in for CompressAI's ``_EntropyCoder`` whose decoder runs in a child process."""

    def __init__(self, coder) -> None:
        self._coder = coder
        self.name = coder.name

    def encode_with_indexes(self, symbols, indexes, cdfs, cdf_lengths, offsets) -> bytes:
        if np.abs(np.asarray(symbols, dtype=np.int64)).max(initial=0) > MAX_SYMBOL:
            raise ValueError(f"latent symbol beyond ±{MAX_SYMBOL}: the input is not an image this model can code")
        return self._coder.encode_with_indexes(symbols, indexes, cdfs, cdf_lengths, offsets)

    def decode_with_indexes(self, string, indexes, cdfs, cdf_lengths, offsets) -> list[int]:
        count = len(indexes)
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:  # child: decode, send the symbols, exit without cleanup
            status = 1
            try:
                os.close(read_fd)
                cpu_limit = int(DECODE_BASE_S + DECODE_S_PER_SYMBOL * count) + 1
                resource.setrlimit(resource.RLIMIT_CPU, (cpu_limit, cpu_limit))
                values = self._coder.decode_with_indexes(string, indexes, cdfs, cdf_lengths, offsets)
                data = np.asarray(values, dtype=np.int64).tobytes()
                view = memoryview(struct.pack("<Q", len(data)) + data)
                while view:
                    view = view[os.write(write_fd, view) :]
                status = 0
            finally:
                os._exit(status)
        os.close(write_fd)
        try:
            deadline = time.monotonic() + DECODE_BASE_S + DECODE_S_PER_SYMBOL * count
            (size,) = struct.unpack("<Q", _read_exactly(read_fd, 8, deadline))
            if size != 8 * count:
                raise EOFError
            values = np.frombuffer(_read_exactly(read_fd, size, deadline), dtype=np.int64)
        except TimeoutError:
            os.kill(pid, signal.SIGKILL)
            raise BitstreamError("corrupt payload: the range decoder did not finish") from None
        except EOFError:
            raise BitstreamError("corrupt payload: the range decoder failed on it") from None
        finally:
            os.close(read_fd)
            os.waitpid(pid, 0)
        if np.abs(values).max(initial=0) > MAX_SYMBOL:
            raise BitstreamError("corrupt payload: decoded symbols out of range")
        return values.tolist()
