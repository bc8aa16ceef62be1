"""Layers of the modulated autoencoder besides CompressAI's GDN.

GDN/IGDN come from :mod:`compressai.layers`; this module adds CompressAI's
``conv``/``deconv`` helpers (``compressai.models.utils``, whose package cannot be
imported without its point-cloud models: see :mod:`pacp_codec.compressai_import`),
the modulation/demodulation network of the paper's appendix "Network Structure
Details" (R-D mapping -> fully connected layers with ReLU -> exponential layer),
and faster inference paths for CompressAI's GDN and for the decoder's last
transposed convolution.
"""

from __future__ import annotations

from . import compressai_import  # noqa: F401,I001  (first: the compressai imports below skip compressai/__init__.py)

import math
from typing import List, Optional, Sequence

import torch
import torch.nn.functional as F
from compressai.layers import GDN
from torch import Tensor, nn


def conv(in_channels: int, out_channels: int, kernel_size: int = 5, stride: int = 2) -> nn.Conv2d:
    """A strided convolution with "same" padding, as ``compressai.models.utils.conv``."""
    return nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=kernel_size // 2)


def deconv(in_channels: int, out_channels: int, kernel_size: int = 5, stride: int = 2) -> nn.ConvTranspose2d:
    """The transposed convolution that undoes :func:`conv`'s down-sampling, as ``compressai.models.utils.deconv``."""
    return nn.ConvTranspose2d(in_channels, out_channels, kernel_size, stride=stride,
                              output_padding=stride - 1, padding=kernel_size // 2)


# Inference operations as plain functions that TorchScript and torch.export compile: the model's inference
# path calls them, and so do the export's modules (pacp_codec.export), which cannot script the model's own
# forwards (they branch on autograd and run CompressAI's training passes).


def modulation_scales(t: Tensor, fc1_w: Tensor, fc1_b: Tensor, fc2_w: Tensor, fc2_b: Tensor, out_w: Tensor,
                      out_b: Tensor, channels: List[int]) -> List[Tensor]:
    """The modulation network on the normalised λ ``t`` (B, 1): one positive (B, C_k, 1, 1) scale per stage."""
    h = torch.relu(F.linear(torch.relu(F.linear(t, fc1_w, fc1_b)), fc2_w, fc2_b))
    scales = torch.exp(F.linear(h, out_w, out_b))
    return [s[:, :, None, None] for s in torch.split(scales, channels, dim=1)]


def gdn_inference(x: Tensor, gamma: Tensor, beta: Tensor, inverse: bool) -> Tensor:
    """GDN (IGDN with ``inverse``) ``x / sqrt(β + γ * x²)`` with the reparametrised ``gamma`` (C, C, 1, 1) and
    ``beta``, the square root and the product computed in the normalisation's own buffer."""
    norm = F.conv2d(x * x, gamma, beta)
    norm = norm.sqrt_() if inverse else norm.rsqrt_()
    return norm.mul_(x)


def subpixel_conv(x: Tensor, weight: Tensor, bias: Optional[Tensor], padding: int, stride: int) -> Tensor:
    """A transposed convolution in its sub-pixel form (see :class:`SubpixelConvTranspose2d`): a convolution with
    the phase-split ``weight``, then a pixel shuffle."""
    return F.pixel_shuffle(F.conv2d(x, weight, bias, padding=padding), stride)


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

    @torch.no_grad()
    def set_lmbda_range(self, lmbda_range: tuple[float, float]) -> None:
        """Re-anchors the R-D mapping to a new λ range; the map λ -> scales stays the same.

        ``t`` is affine in log λ, so the old ``t`` is an affine function
        ``a · t_new + b`` of the new one, and the first fully connected layer
        absorbs it exactly (``W <- a W``, ``bias <- bias + b W``). A model can
        then be trained on a wider range (``pacp train --init``) starting from
        exactly what it computed before.
        """
        lo, hi = lmbda_range
        if not 0 < lo < hi:
            raise ValueError(f"λ range must satisfy 0 < min < max, got {lmbda_range}")
        old_lo, old_hi = self.log_lmbda_range.tolist()
        new_lo, new_hi = math.log(lo), math.log(hi)
        a = (new_hi - new_lo) / (old_hi - old_lo)
        b = (new_lo - old_lo) / (old_hi - old_lo)
        self.fc1.bias.add_(b * self.fc1.weight[:, 0])
        self.fc1.weight.mul_(a)
        self.log_lmbda_range.copy_(torch.tensor([new_lo, new_hi]))

    def normalise(self, lmbda: torch.Tensor) -> torch.Tensor:
        """The R-D mapping: λ -> t in [0, 1] over the trained range (log scale)."""
        lo, hi = self.log_lmbda_range
        return (torch.log(lmbda) - lo) / (hi - lo)

    def forward(self, lmbda: torch.Tensor) -> list[torch.Tensor]:
        """``lmbda``: shape (B,). Returns one (B, C_k, 1, 1) tensor per stage."""
        t = self.normalise(lmbda.reshape(-1, 1).to(self.fc1.weight.dtype))
        return modulation_scales(t, self.fc1.weight, self.fc1.bias, self.fc2.weight, self.fc2.bias, self.out.weight,
                                 self.out.bias, self.channels)


class SubpixelConvTranspose2d(nn.ConvTranspose2d):
    """``nn.ConvTranspose2d`` that runs as a convolution + pixel shuffle at inference.

    A transposed convolution of stride s is s² interleaved ordinary
    convolutions, one per phase of its kernel (the sub-pixel view of Shi et
    al., 2016): the kernel is zero-padded to a multiple of s, split into
    phases, and a plain convolution with ``s²·C_out`` outputs followed by
    ``pixel_shuffle(s)`` gives the same result, to float rounding, from the
    same weights. For the MAE's last layer (9x9, stride 4, 3 outputs) this
    form is faster on the CPU at inference (``scripts/bench_inference.py``:
    41 ms against 50 ms at 768x512, 2 threads); for the 5x5/s2 layers and in a
    training step it is not, so with gradients enabled the standard operator
    runs.

    Supports the CompressAI ``deconv`` geometry with an odd kernel: square
    kernel and stride, ``padding`` a multiple of the stride, ``output_padding
    = stride - 1``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int) -> None:
        super().__init__(
            in_channels, out_channels, kernel_size, stride=stride,
            padding=kernel_size // 2, output_padding=stride - 1,
        )
        if kernel_size % 2 == 0:
            raise ValueError(f"kernel size {kernel_size} is even: the sub-pixel form needs an odd one")
        if (kernel_size // 2) % stride:
            raise ValueError(f"padding {kernel_size // 2} is not a multiple of the stride {stride}")

    def _subpixel_weight(self) -> Tensor:
        c_in, c_out, k, _ = self.weight.shape
        s = self.stride[0]
        taps = -(-k // s)
        w = F.pad(self.weight, (0, s * taps - k, 0, s * taps - k))
        w = w.reshape(c_in, c_out, taps, s, taps, s).flip(2, 4)  # tap q -> offset (taps - 1 - q)
        return w.permute(1, 3, 5, 0, 2, 4).reshape(c_out * s * s, c_in, taps, taps)

    def forward(self, x: Tensor, output_size: list[int] | None = None) -> Tensor:
        if torch.is_grad_enabled() or output_size is not None:
            return super().forward(x, output_size)
        return self._subpixel_forward(x)

    def _subpixel_forward(self, x: Tensor) -> Tensor:
        s = self.stride[0]
        # Each phase needs taps - 1 - padding/s input pixels before and padding/s after; with an
        # odd kernel k = 2·padding + 1 and padding = q·s, taps = 2q + 1, so both are q and the
        # convolution pads x itself.
        bias = None if self.bias is None else self.bias.repeat_interleave(s * s)
        return subpixel_conv(x, self._subpixel_weight(), bias, self.padding[0] // s, s)


class InPlaceGDN(GDN):
    """CompressAI's ``GDN`` (and IGDN, ``inverse=True``) with its inference pass computed in place.

    ``y = x / sqrt(β + γ * x²)`` as CompressAI computes it, with the same
    parameters and the same result bit for bit, but the square root and the
    product overwrite the normalisation's own buffer instead of allocating two
    more activations of the layer's size. With gradients enabled (training)
    CompressAI's pass runs unchanged, since autograd needs those buffers.
    """

    def forward(self, x: Tensor) -> Tensor:
        if torch.is_grad_enabled():
            return super().forward(x)
        channels = x.shape[1]
        gamma = self.gamma_reparam(self.gamma).reshape(channels, channels, 1, 1)
        return gdn_inference(x, gamma, self.beta_reparam(self.beta), self.inverse)
