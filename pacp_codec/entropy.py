"""Entropy coding: a λ-scaled entropy bottleneck on CompressAI's range coder.

:class:`ScaledEntropyBottleneck` is CompressAI's factorized entropy bottleneck
whose density follows the latent's λ-dependent scale (see its docstring). Its
range decoder runs isolated in child processes
(:class:`pacp_codec.isolated_coder.IsolatedEntropyCoder`).
"""

from __future__ import annotations

from . import compressai_import  # noqa: F401,I001  (first: the compressai imports below skip compressai/__init__.py)

from typing import Callable, TypeVar

import numpy as np
import torch
from compressai.entropy_models import EntropyBottleneck
from torch import Tensor

from . import entropy_tables
from .errors import BitstreamError
from .isolated_coder import IsolatedEntropyCoder

T = TypeVar("T")

#: A latent channel with less than this share of a latent's bits counts as dead
#: (:meth:`ScaledEntropyBottleneck.channel_bits`).
DEAD_CHANNEL_SHARE = 1e-3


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
    SCALE_GRID = entropy_tables.SCALE_GRID

    def __init__(self, channels: int, streams: int = 2, **kwargs) -> None:
        super().__init__(channels, **kwargs)
        if streams < 1:
            raise ValueError(f"streams must be at least 1, got {streams}")
        self.streams = streams
        self.entropy_coder = IsolatedEntropyCoder(self.entropy_coder)
        self._tables_cache: tuple | None = None
        self._indexes_cache: tuple | None = None

    def __setstate__(self, state: dict) -> None:
        """A copy or an unpickled bottleneck decodes through an isolated coder too (CompressAI's
        ``__setstate__`` rebuilds a plain coder from the pickled name)."""
        super().__setstate__(state)
        self.entropy_coder = IsolatedEntropyCoder(self.entropy_coder)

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

    def _logits_cumulative(self, inputs: Tensor, stop_gradient: bool) -> Tensor:
        """CompressAI's, computed by :func:`pacp_codec.entropy_tables.logits_cumulative` (what an export runs)."""
        params = [list(self.matrices), list(self.biases), list(self.factors)]
        if stop_gradient:
            params = [[p.detach() for p in group] for group in params]
        return entropy_tables.logits_cumulative(inputs, *params)

    def _bin_mass(self, z: Tensor, half: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """F(z + half) - F(z - half) per channel (inputs (C, 1, N)), and the two CDF logits."""
        return entropy_tables.bin_mass(lambda x: self._logits_cumulative(x, stop_gradient=False), z, half)

    def coding_scale(self, scale: Tensor) -> Tensor:
        """The gain ``s`` (C,) rounded to the coding grid."""
        return entropy_tables.coding_scale(scale, self.SCALE_GRID)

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

    def _build_tables(self, s: Tensor) -> tuple[list, list, list]:
        return entropy_tables.build_tables(self.quantiles, s, lambda x: self._logits_cumulative(x, stop_gradient=True),
                                           self._pmf_to_cdf)

    def _symbol_offsets(self, scale: Tensor) -> Tensor:
        """Medians ``s·μ`` (C, 1, 1) at the coding scale: ``y = symbol + offset``."""
        return entropy_tables.symbol_offsets(self.quantiles, self.coding_scale(scale))

    def symbols(self, y: Tensor, scale: Tensor) -> np.ndarray:
        """The coded symbols ``round(y - s·μ)`` (C, H, W) int32 of one latent ``y`` (C, H, W) at gain ``scale``."""
        return torch.round(y - self._symbol_offsets(scale)).int().numpy()

    def stream_channels(self, size: tuple[int, int]) -> list[range]:
        """The channels of each range-coder stream of a latent of spatial ``size``
        (:func:`pacp_codec.entropy_tables.stream_channels`)."""
        return entropy_tables.stream_channels(self.channels, self.streams, size)

    def _indexes(self, size: tuple[int, int]) -> list[list[int]]:
        """The CDF indexes (the channels) of each stream's symbols, for spatial ``size`` (last size kept)."""
        size = tuple(size)
        if self._indexes_cache is None or self._indexes_cache[0] != size:
            self._indexes_cache = (size, entropy_tables.stream_indexes(self.channels, self.streams, size))
        return self._indexes_cache[1]

    @torch.no_grad()
    def compress(self, y: Tensor, scale: Tensor) -> list[list[bytes]]:
        """Rounds and range-codes each latent of the batch ``y`` (B, C, H, W) at gains ``scale`` (B, C, 1, 1).

        Returns, per latent, its streams (:meth:`stream_channels`).
        """
        strings = []
        for y_i, s_i in zip(y, scale):
            symbols = self.symbols(y_i, s_i)  # (C, H, W), channel-major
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
            latents.append(self.latent(values, size, scale[-1]))
            y_hat = torch.stack(latents)
            return y_hat if then is None else then(y_hat)

        for streams, s_i in zip(strings[:-1], scale[:-1]):
            values = self.entropy_coder.decode_then(streams, indexes, self.tables(s_i), lambda v: v)
            latents.append(self.latent(values, size, s_i))
        return self.entropy_coder.decode_then(strings[-1], indexes, self.tables(scale[-1]), finish)

    def latent(self, values: np.ndarray, size: tuple[int, int], scale: Tensor) -> Tensor:
        """The rounded latent ŷ (C, *size) of decoded symbols ``values`` (any shape of C·H·W) at gain ``scale``."""
        symbols = torch.from_numpy(values.astype(np.float32)).reshape(self.channels, *size)
        return symbols + self._symbol_offsets(scale)
