"""The latent's range-coder tables, built from its factorized density: one implementation for the codec
(:class:`~pacp_codec.entropy.ScaledEntropyBottleneck`) and for an export's standalone scripts, into which
``pacp export`` copies this module (it imports only torch, numpy and :mod:`pacp_codec.errors`).

The density of latent channel c is CompressAI's factorized one (``EntropyBottleneck``: matrices, biases,
factors, :func:`logits_cumulative`), with quantiles (lower tail, median μ_c, upper tail). At the coding
scale s (:func:`coding_scale`: the gain m3(λ) rounded to a grid of 2^(1/64)) symbol k of channel c has the
mass of the density over the bin of width 1/s_c around μ_c + k/s_c; a channel's CDF covers the symbols from
-ceil((μ - q_lo)·s) to ceil((q_hi - μ)·s), then one tail bin (both tails' mass, the upper evaluated at the
table's last column) (:func:`build_tables`). The same torch operations on tensors of the same shapes give the
same tables bit for bit; the quantisation of each CDF is CompressAI's ``pmf_to_quantized_cdf`` (C++, the
codec's) or :func:`quantized_cdfs`, its numpy form (the standalone scripts', which load no CompressAI Python).
"""

from __future__ import annotations

import heapq
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from .errors import PacpError

#: Coding scales are rounded to multiples of 1/SCALE_GRID in log2, so encoder and decoder build identical tables.
SCALE_GRID = 64


def coding_scale(gain: Tensor, grid: int = SCALE_GRID) -> Tensor:
    """The gain m3(λ) (any shape of C values) rounded to the coding grid 2^(1/grid): (C,) float32 on the CPU."""
    log_s = torch.log2(gain.detach().reshape(-1).float().cpu())
    return torch.exp2(torch.round(log_s * grid) / grid)


def symbol_offsets(quantiles: Tensor, s: Tensor) -> Tensor:
    """The medians s·μ (C, 1, 1) at coding scale ``s`` (C,): latent = symbol + offset."""
    return (quantiles[:, 0, 1].detach().view(1, -1, 1, 1) * s.view(1, -1, 1, 1))[0]


def logits_cumulative(x: Tensor, matrices: list[Tensor], biases: list[Tensor], factors: list[Tensor]) -> Tensor:
    """The factorized density's CDF logits at ``x`` (C, 1, N): CompressAI's ``EntropyBottleneck._logits_cumulative``."""
    for i in range(len(matrices)):
        x = torch.matmul(F.softplus(matrices[i]), x) + biases[i]
        if i < len(factors):
            x = x + torch.tanh(factors[i]) * torch.tanh(x)
    return x


def bin_mass(logits: Callable[[Tensor], Tensor], z: Tensor, half: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """F(z + half) - F(z - half) per channel (inputs (C, 1, N)), and the two CDF logits."""
    lower, upper = logits(z - half), logits(z + half)
    return torch.sigmoid(upper) - torch.sigmoid(lower), lower, upper


#: ``to_cdf(pmf (C, L), tail mass (C, 1), pmf lengths (C,), L)`` -> the quantised CDFs (C, L + 2) as integers.
ToCdf = Callable[[Tensor, Tensor, Tensor, int], object]


@torch.no_grad()
def build_tables(quantiles: Tensor, s: Tensor, logits: Callable[[Tensor], Tensor], to_cdf: ToCdf) -> tuple[list, list, list]:
    """(CDFs, CDF lengths, offsets) of every channel at coding scale ``s`` (C,), as lists for the range coder."""
    q = quantiles[:, 0, :].detach()
    medians = q[:, 1]
    minima = torch.clamp(torch.ceil((medians - q[:, 0]) * s), min=0).long()
    maxima = torch.clamp(torch.ceil((q[:, 2] - medians) * s), min=0).long()
    pmf_length = minima + maxima + 1
    max_length = int(pmf_length.max())
    k = torch.arange(max_length, dtype=torch.float32)[None, :] - minima[:, None].float()
    z = (medians[:, None] + k / s[:, None])[:, None, :]
    pmf, lower, upper = bin_mass(logits, z, (0.5 / s)[:, None, None])
    tail_mass = torch.sigmoid(lower[:, 0, :1]) + torch.sigmoid(-upper[:, 0, -1:])
    cdf = to_cdf(pmf[:, 0, :], tail_mass, pmf_length, max_length)
    return cdf.tolist(), (pmf_length + 2).tolist(), (-minima).tolist()


def quantized_cdf(prob: np.ndarray, precision: int) -> np.ndarray:
    """CompressAI's ``pmf_to_quantized_cdf`` (compressai/cpp_exts/ops/ops.cpp, 1.2.8), bit for bit.

    ``prob``: float32 probabilities (the bins, then the tail mass). Each is scaled to ``2^precision`` and
    rounded half away from zero, the counts are renormalised by integer division and accumulated, the last
    entry is set to ``2^precision``, and each bin left empty takes one count, in bin order, from the bin with
    the smallest count above 1 (the first such bin on a tie).
    """
    prob = np.asarray(prob, dtype=np.float32)
    if not np.all(np.isfinite(prob)) or np.any(prob < 0):
        raise PacpError("the entropy model gives an invalid probability (non-finite or negative)")
    one = 1 << precision
    counts = np.floor(prob.astype(np.float64) * one + 0.5).astype(np.int64)  # std::round(p · 2^precision), exact
    total = int(counts.sum())
    if total == 0:
        raise PacpError("the entropy model gives a table with no probability mass")
    cdf = np.zeros(len(prob) + 1, dtype=np.int64)
    cdf[1:] = np.cumsum((counts * one) // total)
    cdf[-1] = one
    freq = np.diff(cdf)
    empty = np.flatnonzero(freq == 0)
    if empty.size:
        donors = [(int(f), j) for j, f in enumerate(freq.tolist()) if f > 1]
        heapq.heapify(donors)
        for i in empty.tolist():
            if not donors:
                raise PacpError("the entropy model gives a table that cannot be quantised")
            f, j = heapq.heappop(donors)
            freq[j] -= 1
            freq[i] += 1
            if f - 1 > 1:
                heapq.heappush(donors, (f - 1, j))
        cdf[1:] = np.cumsum(freq)
    return cdf


def quantized_cdfs(precision: int) -> ToCdf:
    """A ``to_cdf`` for :func:`build_tables` that quantises each channel's CDF with :func:`quantized_cdf`."""

    def to_cdf(pmf: Tensor, tail_mass: Tensor, pmf_length: Tensor, max_length: int) -> np.ndarray:
        pmf, tail = pmf.numpy(), tail_mass.numpy()
        cdfs = np.zeros((pmf.shape[0], max_length + 2), dtype=np.int64)
        for c, n in enumerate(pmf_length.tolist()):
            cdfs[c, : n + 2] = quantized_cdf(np.concatenate([pmf[c, :n], tail[c]]), precision)
        return cdfs

    return to_cdf


def stream_channels(channels: int, streams: int, size: tuple[int, int]) -> list[range]:
    """The channels of each range-coder stream of a latent of spatial ``size``.

    As many streams as ``streams`` allows while each keeps at least 2 symbols (CompressAI's encoder fails on a
    stream of one), the channels split as evenly as possible, in order.
    """
    h, w = size
    count = max(1, min(streams, channels, (channels * h * w) // 2))
    bounds = np.linspace(0, channels, count + 1).round().astype(int).tolist()
    return [range(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]


def stream_indexes(channels: int, streams: int, size: tuple[int, int]) -> list[list[int]]:
    """The CDF index (the channel) of each symbol of each stream, channel-major."""
    h, w = size
    return [np.repeat(np.arange(g.start, g.stop, dtype=np.int64), h * w).tolist()
            for g in stream_channels(channels, streams, size)]
