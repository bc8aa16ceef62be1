"""Entropy coding: a λ-scaled entropy bottleneck and CompressAI's range coder, isolated.

:class:`ScaledEntropyBottleneck` is CompressAI's factorized entropy bottleneck
whose density follows the latent's λ-dependent scale (see its docstring).

CompressAI's rANS decoder (C++) reads its input without bounds checks: a
crafted payload can make it read past the end of the buffer and crash the
interpreter. :class:`IsolatedEntropyCoder` keeps CompressAI's coder for
encoding and runs each decode in a forked child process: a crash or a hang
there becomes a :class:`~pacp_codec.errors.BitstreamError` in the caller, and
the caller never shares memory with a decoder that ran on hostile bytes.
Its re-encoding check makes every accepted payload one that the encoder could
have produced.
"""

from __future__ import annotations

import os
import resource
import select
import signal
import struct
import time

import numpy as np
import torch
from compressai.entropy_models import EntropyBottleneck
from torch import Tensor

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
    """Drop-in for CompressAI's ``_EntropyCoder`` whose decoder runs in a child process.

    A decode succeeds only if the decoded symbols re-encode to exactly the
    payload, so trailing bytes or a stream the encoder could not have written
    are refused.
    """

    def __init__(self, coder) -> None:
        self._coder = coder
        self.name = coder.name

    def encode_with_indexes(self, symbols, indexes, cdfs, cdf_lengths, offsets) -> bytes:
        if np.abs(np.asarray(symbols, dtype=np.int64)).max(initial=0) > MAX_SYMBOL:
            raise ValueError(f"latent symbol beyond ±{MAX_SYMBOL}: the input is not an image this model can code")
        return self._coder.encode_with_indexes(symbols, indexes, cdfs, cdf_lengths, offsets)

    def decode_with_indexes(self, string, indexes, cdfs, cdf_lengths, offsets) -> np.ndarray:
        """CompressAI's ``decode_with_indexes`` in a child process; the symbols as an int64 array."""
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
        # Accept only payloads the encoder could have produced: re-encoding the
        # decoded symbols must give the same bytes back.
        if self._coder.encode_with_indexes(values.tolist(), indexes, cdfs, cdf_lengths, offsets) != string:
            raise BitstreamError("corrupt payload: it does not decode to a valid latent")
        return values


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
    """

    #: coding scales are rounded to multiples of 1/SCALE_GRID in log2
    SCALE_GRID = 64

    def __init__(self, channels: int, **kwargs) -> None:
        super().__init__(channels, **kwargs)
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

    def forward(self, y: Tensor, scale: Tensor, training: bool | None = None) -> tuple[Tensor, Tensor]:
        """``y``: (B, C, H, W) latent; ``scale``: (B, C, 1, 1) its gain ``s``.

        Returns ``ỹ`` (``y`` plus uniform noise in training, rounded around
        the medians otherwise) and its likelihoods ``P(ỹ)``.
        """
        if training is None:
            training = self.training
        if training:
            y_tilde = y + torch.empty_like(y).uniform_(-0.5, 0.5)
        else:
            medians = self.medians(scale)
            y_tilde = torch.round(y - medians) + medians
        scale = scale.expand_as(y)
        shape = y.transpose(0, 1).shape

        def per_channel(t: Tensor) -> Tensor:
            return t.transpose(0, 1).reshape(self.channels, 1, -1)

        likelihood, _, _ = self._bin_mass(per_channel(y_tilde / scale), per_channel(0.5 / scale))
        if self.use_likelihood_bound:
            likelihood = self.likelihood_lower_bound(likelihood)
        return y_tilde, likelihood.reshape(shape).transpose(0, 1)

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

    def _indexes(self, size: tuple[int, int]) -> list[int]:
        """The CDF index (the channel) of every symbol of one latent of spatial ``size`` (last size kept)."""
        size = tuple(size)
        if self._indexes_cache is None or self._indexes_cache[0] != size:
            indexes = torch.arange(self.channels, dtype=torch.int32).view(-1, 1, 1).expand(-1, *size)
            self._indexes_cache = (size, indexes.reshape(-1).tolist())
        return self._indexes_cache[1]

    @torch.no_grad()
    def compress(self, y: Tensor, scale: Tensor) -> list[bytes]:
        """Rounds and range-codes each latent of the batch ``y`` (B, C, H, W) at gains ``scale`` (B, C, 1, 1)."""
        strings = []
        for y_i, s_i in zip(y, scale):
            symbols = torch.round(y_i - self._symbol_offsets(s_i)).int()
            strings.append(
                self.entropy_coder.encode_with_indexes(
                    symbols.reshape(-1).tolist(), self._indexes(tuple(y_i.shape[-2:])), *self.tables(s_i)
                )
            )
        return strings

    @torch.no_grad()
    def decompress(self, strings: list[bytes], size: tuple[int, int], scale: Tensor) -> Tensor:
        """Inverse of :meth:`compress`: the rounded latents ŷ, shape (B, C, *size)."""
        out = []
        for string, s_i in zip(strings, scale):
            values = self.entropy_coder.decode_with_indexes(string, self._indexes(size), *self.tables(s_i))
            symbols = torch.from_numpy(np.asarray(values, dtype=np.float32)).reshape(self.channels, *size)
            out.append(symbols + self._symbol_offsets(s_i))
        return torch.stack(out)
