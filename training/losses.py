"""Rate-distortion losses of the multi-R-D training problem (paper, eq. (trained R-D))."""

from __future__ import annotations

import torch
from pytorch_msssim import ms_ssim
from torch import Tensor


def bits_per_pixel(likelihoods: dict, num_pixels: int) -> Tensor:
    """Per-image rate R = Σ -log2 p(ŷ) / pixels, shape (B,)."""
    return sum(-torch.log2(lk).flatten(1).sum(1) for lk in likelihoods.values()) / num_pixels


def rate_distortion_loss(out: dict, x: Tensor, lmbda: Tensor, distortion: str = "mse") -> dict:
    """``R + λ·255²·MSE`` (``distortion="mse"``) or ``R + λ·(1 - MS-SSIM)``, per image, averaged.

    ``lmbda`` holds one λ per image (shape (B,)), drawn by the trainer: this is
    the multi-R-D objective, one λ-weighted R-D loss per sample.
    """
    num_pixels = x.shape[-2] * x.shape[-1]
    bpp = bits_per_pixel(out["likelihoods"], num_pixels)
    mse = torch.mean((out["x_hat"] - x) ** 2, dim=(1, 2, 3))
    if distortion == "mse":
        dist = 255.0**2 * mse
    else:
        dist = 1.0 - ms_ssim(out["x_hat"].clamp(0, 1), x, data_range=1.0, size_average=False)
    loss = torch.mean(bpp + lmbda * dist)
    return {"loss": loss, "bpp": bpp.mean(), "mse": mse.mean()}
