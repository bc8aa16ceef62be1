"""Image quality metrics of this project, on 8-bit RGB arrays: the one place they are defined.

* :func:`psnr`: PSNR on RGB, ``10 · log10(255² / MSE)`` with the MSE taken over
  every pixel and all three channels of the 8-bit images (the distortion ``D``
  of the paper's eq. "basic R-D equation" is this MSE); :func:`psnr_from_mse`
  the same from an MSE already computed.
* :func:`ms_ssim`: multi-scale SSIM (Wang et al. 2003) computed by
  ``pytorch-msssim`` with its default 5 scales, 11-px Gaussian window
  (σ = 1.5) and ``data_range=255``, on the RGB channels (averaged).
* :func:`ms_ssim_db`: MS-SSIM on a decibel scale, ``-10 · log10(1 - v)``.

Both metrics make temporaries the size of the image (float64 for the MSE,
float32 for MS-SSIM, :data:`MS_SSIM_WORKING_BYTES_PER_PIXEL` at its peak); they
ask :func:`pacp_codec.runtime.keep_in_heap` to keep that much in the heap, so
that a large image measured call after call does not fault its temporaries in
afresh (in a process that applied :func:`~pacp_codec.runtime.tune_malloc`,
as ``pacp`` does). The values do not depend on it.

MS-SSIM down-samples four times, so ``pytorch-msssim`` needs both sides larger
than :data:`MS_SSIM_MIN_SIDE` - 1 = 160 px. For a smaller image this module
does not pad (padding would invent image content that changes the score):
:func:`ms_ssim` returns NaN and warns, and the evaluation reports the image's
MS-SSIM as missing and leaves it out of MS-SSIM means.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .runtime import keep_in_heap

#: Smallest image side for which MS-SSIM (5 scales, 11-px window) is defined.
MS_SSIM_MIN_SIDE = 161
#: MS-SSIM's largest block, bytes per pixel: oneDNN's depthwise convolutions pad the 3 channels of a float32
#: image to 16 (the nChw16c layout), 196 MB at 2048x1507 (strace of its mmaps). The MSE's float64 copies take 24.
MS_SSIM_BLOCK_BYTES_PER_PIXEL = 64
#: MS-SSIM's peak, bytes per pixel: glibc's heap growth over one call, 230 at 768x512 and 222 at 2048x1507
#: (with every block in the heap), rounded up.
MS_SSIM_WORKING_BYTES_PER_PIXEL = 240


def _reuse_heap(height: int, width: int) -> None:
    """Keeps the metrics' temporaries for a ``height`` x ``width`` image in the heap (:func:`~pacp_codec.runtime.keep_in_heap`)."""
    pixels = height * width
    keep_in_heap(MS_SSIM_BLOCK_BYTES_PER_PIXEL * pixels, MS_SSIM_WORKING_BYTES_PER_PIXEL * pixels)


def _check_pair(ref: np.ndarray, test: np.ndarray) -> None:
    for name, a in (("reference", ref), ("test", test)):
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"{name} image must be an (H, W, 3) uint8 array, got shape {a.shape} dtype {a.dtype}")
    if ref.shape != test.shape:
        raise ValueError(f"images differ in size: {ref.shape} vs {test.shape}")


def mse(ref: np.ndarray, test: np.ndarray) -> float:
    """Mean squared error over all pixels and channels of two 8-bit RGB images."""
    _check_pair(ref, test)
    _reuse_heap(*ref.shape[:2])
    diff = ref.astype(np.float64) - test.astype(np.float64)
    return float(np.mean(diff * diff))


def psnr(ref: np.ndarray, test: np.ndarray) -> float:
    """PSNR in dB on 8-bit RGB (peak 255); ``inf`` for identical images."""
    return psnr_from_mse(mse(ref, test))


def psnr_from_mse(error: float) -> float:
    """PSNR in dB of an 8-bit MSE (:func:`mse`): ``10 · log10(255² / MSE)``, ``inf`` at 0."""
    return math.inf if error == 0 else 10.0 * math.log10(255.0**2 / error)


def ms_ssim(ref: np.ndarray, test: np.ndarray) -> float:
    """MS-SSIM in [0, 1] of two 8-bit RGB images; NaN with a warning below :data:`MS_SSIM_MIN_SIDE` px."""
    import torch
    from pytorch_msssim import ms_ssim as _ms_ssim

    _check_pair(ref, test)
    h, w = ref.shape[:2]
    if min(h, w) < MS_SSIM_MIN_SIDE:
        warnings.warn(
            f"MS-SSIM is undefined for a {w}x{h} image (both sides must be at least "
            f"{MS_SSIM_MIN_SIDE} px); reported as NaN",
            stacklevel=2,
        )
        return math.nan
    _reuse_heap(*ref.shape[:2])

    def tensor(a: np.ndarray) -> torch.Tensor:
        # float32 in contiguous NCHW: the fast path of pytorch-msssim's depthwise convolutions
        # (float64 or channels-last strides are several times slower on CPU)
        return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))[None].float()

    with torch.no_grad():
        return float(_ms_ssim(tensor(ref), tensor(test), data_range=255.0))


def ms_ssim_db(value: float) -> float:
    """MS-SSIM on a dB scale: ``-10 · log10(1 - value)`` (``inf`` at 1, NaN stays NaN)."""
    if math.isnan(value):
        return math.nan
    if value >= 1.0:
        return math.inf
    return -10.0 * math.log10(1.0 - value)
