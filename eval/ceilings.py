"""Ceilings of the codec's quality: what its transforms reach without quantisation, and what a linear block
transform of the latent's size reconstructs (``scripts/transform_ceiling.py`` and ``scripts/klt_ceiling.py``
print them; docs/results.md has the shipped model's figures).

* :func:`ceiling`: per λ, the mean PSNR of the decoder's output from the rounded latent (a real file's),
  from the encoder's latent itself (unquantised: the transforms' ceiling at that λ), and optionally from a
  latent fitted to the image (:func:`fitted_latent`: the synthesis' own ceiling), and the live channels;
* :func:`learn_klt` and :func:`klt_psnr`: a Karhunen-Loève transform of 16x16 RGB blocks and the PSNR of a
  block image rebuilt from its first K coefficients (the MAE's latent has M values per 16x16 pixels).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from pacp_codec.entropy import DEAD_CHANNEL_SHARE
from pacp_codec.errors import PacpError
from pacp_codec.image import pad_to_multiple, to_tensor, to_uint8
from pacp_codec.metrics import psnr
from pacp_codec.models import STRIDE

#: Adam's step size for ``--fit-latent``, in latent units (a quantisation step is 1/m3(λ) of them).
FIT_LR = 0.05


def fitted_latent(model, x, y, lmbda: float, size: tuple[int, int], steps: int):
    """y refined by Adam for ``steps`` steps on the MSE between the synthesis' output (cropped to ``size``) and x."""
    h, w = size
    z = y.detach().clone().requires_grad_(True)
    optimiser = torch.optim.Adam([z], lr=FIT_LR)
    with torch.enable_grad():
        for _ in range(steps):
            loss = F.mse_loss(model.synthesis(z, lmbda)[..., :h, :w], x[..., :h, :w])
            (z.grad,) = torch.autograd.grad(loss, z)  # the model's own gradients are not needed
            optimiser.step()
    return z.detach()


def ceiling(codec, arrays: list[np.ndarray], lmbdas: list[float], fit_steps: int = 0) -> list[dict]:
    """Per λ: mean ``rounded_psnr``, ``unquantised_psnr`` (and ``fitted_psnr`` with ``fit_steps``) over ``arrays``,
    and the mean number of ``live_channels`` (at least DEAD_CHANNEL_SHARE of an image's bits)."""
    model, eb = codec.model, codec.model.entropy_bottleneck
    rows = []
    with torch.no_grad():
        for lmbda in lmbdas:
            rounded, unquantised, fitted, live = [], [], [], []
            for array in arrays:
                h, w = array.shape[:2]
                x, _ = pad_to_multiple(to_tensor(array), STRIDE)
                y, gain = model.analysis(x.contiguous(memory_format=torch.channels_last), lmbda)
                offsets = eb._symbol_offsets(gain[0])  # as the range coder rounds
                bits = eb.channel_bits(y, gain)
                live.append(int((bits >= DEAD_CHANNEL_SHARE * bits.sum()).sum()))
                latents = [(torch.round(y - offsets) + offsets, rounded), (y, unquantised)]
                if fit_steps:
                    latents.append((fitted_latent(model, x, y, lmbda, (h, w), fit_steps), fitted))
                for latent, scores in latents:
                    x_hat = model.synthesis(latent, lmbda).clamp(0, 1)[..., :h, :w]
                    scores.append(psnr(array, to_uint8(x_hat)))
            rows.append({"lmbda": lmbda, "rounded_psnr": float(np.mean(rounded)),
                         "unquantised_psnr": float(np.mean(unquantised)), "live_channels": float(np.mean(live)),
                         **({"fitted_psnr": float(np.mean(fitted))} if fit_steps else {})})
    return rows


def centre_crop(array: np.ndarray, size: int | None) -> np.ndarray:
    """The central ``size`` x ``size`` pixels (fewer along a side that is shorter); the whole image for None."""
    if size is None:
        return array
    h, w = array.shape[:2]
    top, left = max(0, (h - size) // 2), max(0, (w - size) // 2)
    return array[top : top + size, left : left + size]


BLOCK = 16


def blocks(image: np.ndarray) -> np.ndarray:
    """Non-overlapping BLOCKxBLOCK RGB blocks of ``image`` (H, W, 3) as rows of 3·BLOCK² values."""
    h, w = image.shape[0] // BLOCK * BLOCK, image.shape[1] // BLOCK * BLOCK
    a = image[:h, :w].reshape(h // BLOCK, BLOCK, w // BLOCK, BLOCK, 3)
    return a.transpose(0, 2, 1, 3, 4).reshape(-1, BLOCK * BLOCK * 3)


def learn_klt(images: list[np.ndarray], seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean block and principal directions (columns, by falling variance) of the images' blocks.

    Each image contributes its blocks at one random offset, so block edges fall
    anywhere in the image, as the MAE's stride-16 grid does.
    """
    rng = np.random.default_rng(seed)
    total, outer, count = np.zeros(BLOCK * BLOCK * 3), np.zeros((BLOCK * BLOCK * 3,) * 2), 0
    for image in images:
        oy, ox = rng.integers(0, BLOCK, 2)
        b = blocks(image[oy:, ox:].astype(np.float64))
        total += b.sum(0)
        outer += b.T @ b
        count += len(b)
    if count < 2:
        raise PacpError(f"need at least two {BLOCK}x{BLOCK} blocks to learn a transform, got {count}")
    mean = total / count
    cov = outer / count - np.outer(mean, mean)
    _, vectors = np.linalg.eigh(cov)
    return mean, vectors[:, ::-1]


def klt_psnr(image: np.ndarray, mean: np.ndarray, vectors: np.ndarray, keep: int) -> float:
    """PSNR (dB, 8-bit) of ``image`` cut to whole blocks, rebuilt from its first ``keep`` coefficients."""
    b = blocks(image.astype(np.float64))
    basis = vectors[:, :keep]
    rebuilt = np.clip(np.round((b - mean) @ basis @ basis.T + mean), 0, 255)
    mse = float(np.mean((rebuilt - b) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)
