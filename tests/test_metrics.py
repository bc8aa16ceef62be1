"""pacp_codec.metrics: PSNR, MS-SSIM and MS-SSIM in dB on 8-bit RGB."""

import math
import warnings

import numpy as np
import pytest
from pytorch_msssim import ms_ssim as reference_ms_ssim

from pacp_codec.metrics import MS_SSIM_MIN_SIDE, ms_ssim, ms_ssim_db, psnr


def _pair(h=192, w=200, seed=0):
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    test = np.clip(ref.astype(int) + rng.integers(-8, 9, ref.shape), 0, 255).astype(np.uint8)
    return ref, test


def test_psnr_hand_computed():
    ref = np.full((4, 5, 3), 100, np.uint8)
    test = ref.copy()
    test[0, 0, 0] = 110  # MSE = 100 / 60
    assert psnr(ref, test) == pytest.approx(10 * math.log10(255**2 * 60 / 100))
    assert psnr(ref, ref) == math.inf


def test_psnr_rejects_mismatched_or_wrong_type():
    ref = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(ValueError, match="differ in size"):
        psnr(ref, np.zeros((4, 5, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        psnr(ref, ref.astype(np.float32))


def test_ms_ssim_matches_pytorch_msssim_and_identity():
    import torch

    ref, test = _pair()
    t = lambda a: torch.from_numpy(a).permute(2, 0, 1)[None].double()  # noqa: E731
    expected = float(reference_ms_ssim(t(ref), t(test), data_range=255))
    assert ms_ssim(ref, test) == pytest.approx(expected, abs=1e-5)
    assert ms_ssim(ref, ref) == pytest.approx(1.0, abs=1e-6)
    assert ms_ssim(ref, test) < 1.0


def test_ms_ssim_small_image_is_nan_with_warning():
    ref, test = _pair(h=MS_SSIM_MIN_SIDE - 1, w=300)
    with pytest.warns(UserWarning, match="MS-SSIM is undefined"):
        assert math.isnan(ms_ssim(ref, test))
    ref, test = _pair(h=MS_SSIM_MIN_SIDE, w=MS_SSIM_MIN_SIDE)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert 0 < ms_ssim(ref, test) < 1


def test_ms_ssim_db():
    assert ms_ssim_db(0.99) == pytest.approx(20.0)
    assert ms_ssim_db(0.9) == pytest.approx(10.0)
    assert ms_ssim_db(1.0) == math.inf
    assert math.isnan(ms_ssim_db(math.nan))
