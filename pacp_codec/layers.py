"""Layers of the modulated autoencoder that CompressAI does not provide.

GDN/IGDN come from :mod:`compressai.layers`; this module adds the
modulation/demodulation network of the paper's appendix "Network Structure
Details" (R-D mapping -> fully connected layers with ReLU -> exponential layer).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn


class ModulationNetwork(nn.Module):
    """Maps the trade-off λ to positive per-channel scaling vectors, one per stage.

    The R-D mapping normalises λ to ``t = (log λ - log λ_min) / (log λ_max - log λ_min)``,
    so ``t`` is 0 at the smallest and 1 at the largest trained λ. Two fully
    connected layers with ReLU follow, then the exponential layer (E-layer of the
    paper), which keeps every output positive. The output is split into one
    vector per stage: ``m_k(λ)`` for the encoder, ``d_k(λ)`` for the decoder.

    ``gain_init`` gives a chosen stage an initial log-gain that is linear in
    ``t``: ``log m = gain_init * (t - 1/2)``. Scaling the latent before rounding
    by ``sqrt(λ)`` is, to first order, what a rate-distortion optimal quantiser
    does for an MSE loss (step size proportional to ``1/sqrt(λ)``), so the
    network starts with rates already separated by λ instead of having to
    discover it; training refines both the shape and the per-channel values.
    """

    def __init__(
        self,
        channels: Sequence[int],
        lmbda_range: tuple[float, float],
        hidden: int = 64,
        gain_init: Sequence[float] | None = None,
    ) -> None:
        super().__init__()
        lo, hi = lmbda_range
        if not 0 < lo < hi:
            raise ValueError(f"λ range must satisfy 0 < min < max, got {lmbda_range}")
        self.channels = list(channels)
        self.register_buffer("log_lmbda_range", torch.tensor([math.log(lo), math.log(hi)]))
        self.fc1 = nn.Linear(1, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, sum(self.channels))
        self._init_weights(gain_init or [0.0] * len(self.channels))

    @torch.no_grad()
    def _init_weights(self, gain_init: Sequence[float]) -> None:
        # Hidden unit 0 carries t through both ReLUs unchanged (t is in [0, 1]),
        # so the output layer can start as an exact linear function of t.
        self.fc1.weight[0].fill_(1.0)
        self.fc1.bias[0] = 0.0
        self.fc2.weight[0].zero_()
        self.fc2.weight[0, 0] = 1.0
        self.fc2.bias[0] = 0.0
        nn.init.normal_(self.out.weight, std=1e-3)
        self.out.bias.zero_()
        start = 0
        for c, g in zip(self.channels, gain_init):
            self.out.weight[start : start + c, 0] = g
            self.out.bias[start : start + c] = -g / 2
            start += c

    def normalise(self, lmbda: torch.Tensor) -> torch.Tensor:
        """The R-D mapping: λ -> t in [0, 1] over the trained range (log scale)."""
        lo, hi = self.log_lmbda_range
        return (torch.log(lmbda) - lo) / (hi - lo)

    def forward(self, lmbda: torch.Tensor) -> list[torch.Tensor]:
        """``lmbda``: shape (B,). Returns one (B, C_k, 1, 1) tensor per stage."""
        t = self.normalise(lmbda.reshape(-1, 1).to(self.fc1.weight.dtype))
        h = torch.relu(self.fc2(torch.relu(self.fc1(t))))
        scales = torch.exp(self.out(h))
        return [s[:, :, None, None] for s in torch.split(scales, self.channels, dim=1)]
