"""The λ-scaled entropy bottleneck: CompressAI's at unit gain, exact round trips, real bytes = estimate."""

from __future__ import annotations

import math

import pytest
import torch
from compressai.entropy_models import EntropyBottleneck

from pacp_codec.entropy import ScaledEntropyBottleneck
from pacp_codec.image import pad_to_multiple, to_tensor
from pacp_codec.models import STRIDE


@pytest.fixture()
def bottlenecks():
    torch.manual_seed(0)
    plain, scaled = EntropyBottleneck(8), ScaledEntropyBottleneck(8)
    with torch.no_grad():  # a density less trivial than the initial one
        for p in plain.parameters():
            p.add_(0.3 * torch.randn_like(p))
    scaled.load_state_dict(plain.state_dict())
    plain.update(force=True)
    return plain.eval(), scaled.eval()


def test_unit_gain_is_compressai_entropy_bottleneck(bottlenecks):
    plain, scaled = bottlenecks
    y = 4 * torch.randn(2, 8, 5, 7)
    ones = torch.ones(2, 8, 1, 1)
    y_plain, lk_plain = plain(y)
    y_scaled, lk_scaled = scaled(y, ones)
    torch.testing.assert_close(y_scaled, y_plain)
    torch.testing.assert_close(lk_scaled, lk_plain)
    assert scaled.compress(y, ones) == plain.compress(y)


def test_round_trip_at_any_gain_returns_the_rounded_latent(bottlenecks):
    _, scaled = bottlenecks
    y = 4 * torch.randn(3, 8, 4, 6)
    gains = torch.exp(torch.randn(3, 8, 1, 1))
    strings = scaled.compress(y, gains)
    y_hat = scaled.decompress(strings, (4, 6), gains)
    for i in range(3):
        offsets = scaled.quantiles[:, 0, 1].detach() * scaled.coding_scale(gains[i])
        expected = torch.round(y[i] - offsets.view(-1, 1, 1)) + offsets.view(-1, 1, 1)
        torch.testing.assert_close(y_hat[i], expected)
        assert (y_hat[i] - y[i]).abs().max() <= 0.5 + 1e-5


def test_larger_gain_costs_more_bits_for_the_same_signal(bottlenecks):
    _, scaled = bottlenecks
    z = 4 * torch.randn(1, 8, 16, 16)
    sizes = [len(scaled.compress(z * g, torch.full((1, 8, 1, 1), g))[0]) for g in (0.25, 1.0, 4.0)]
    assert sizes[0] < sizes[1] < sizes[2]


def test_real_bytes_match_the_models_estimate(codec, sample_image):
    """bpp from the range-coded payload is within 3 % (+ a few bytes) of -log2 P(ŷ) of the model."""
    x, _ = pad_to_multiple(to_tensor(sample_image), STRIDE)
    lo, hi = codec.lmbda_range
    for lmbda in (lo, math.sqrt(lo * hi), hi):
        with torch.no_grad():
            estimate = float(-torch.log2(codec.model(x, lmbda)["likelihoods"]["y"]).sum()) / 8
        real = len(codec.model.compress(x, lmbda)["strings"][0][0])
        assert abs(real - estimate) <= 0.03 * estimate + 8, (lmbda, real, estimate)
