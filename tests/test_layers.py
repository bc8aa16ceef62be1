"""The decoder's sub-pixel transposed convolution equals PyTorch's; the in-place GDN equals CompressAI's; re-anchoring the modulation's λ range changes nothing it computes."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from compressai.layers import GDN

from pacp_codec.layers import InPlaceGDN, ModulationNetwork, SubpixelConvTranspose2d


@pytest.mark.parametrize(("k", "s", "shape"), [(9, 4, (2, 6, 5, 7)), (5, 2, (1, 4, 8, 3)), (3, 1, (1, 2, 4, 4))])
def test_subpixel_path_equals_transposed_convolution(k, s, shape):
    torch.manual_seed(0)
    layer = SubpixelConvTranspose2d(shape[1], 3, k, s)
    x = torch.randn(shape)
    expected = F.conv_transpose2d(x, layer.weight, layer.bias, stride=s, padding=k // 2, output_padding=s - 1)
    with torch.no_grad():
        fast = layer(x)
    assert fast.shape == (shape[0], 3, s * shape[2], s * shape[3])
    torch.testing.assert_close(fast, expected, atol=1e-5, rtol=1e-5)
    trained = layer(x.requires_grad_())  # gradient mode: PyTorch's own operator
    trained.sum().backward()
    torch.testing.assert_close(trained.detach(), expected, atol=1e-5, rtol=1e-5)
    assert x.grad is not None


@pytest.mark.parametrize("inverse", [False, True])
def test_in_place_gdn_equals_compressai_gdn(inverse):
    torch.manual_seed(0)
    reference = GDN(6, inverse=inverse)
    for p in reference.parameters():
        p.data.add_(0.05 * torch.rand_like(p))  # off the identity initialisation, still non-negative
    layer = InPlaceGDN(6, inverse=inverse)
    layer.load_state_dict(reference.state_dict())
    x = torch.randn(2, 6, 5, 7).contiguous(memory_format=torch.channels_last)
    kept = x.clone()
    with torch.no_grad():
        expected = reference(x)
        fast = layer(x)
    assert torch.equal(fast, expected)
    assert torch.equal(x, kept)  # the input is not overwritten
    trained = layer(x.requires_grad_())  # gradient mode: CompressAI's own pass
    trained.square().sum().backward()
    assert torch.equal(trained.detach(), expected)
    assert x.grad is not None and bool(x.grad.abs().sum() > 0)


def test_geometry_without_a_phase_split_is_refused():
    with pytest.raises(ValueError, match="not a multiple of the stride"):
        SubpixelConvTranspose2d(4, 3, 5, 4)
    with pytest.raises(ValueError, match="is even"):
        SubpixelConvTranspose2d(4, 3, 4, 2)


def test_re_anchoring_the_lmbda_range_keeps_every_scale():
    torch.manual_seed(0)
    net = ModulationNetwork([4, 6], (0.0018, 0.0932), hidden=8, gain_init=[0.0, 2.0])
    for p in net.parameters():
        p.data.add_(0.1 * torch.randn_like(p))
    lmbdas = torch.tensor([0.0018, 0.004, 0.03, 0.0932])
    before = net(lmbdas)
    net.set_lmbda_range((0.00045, 0.2))
    torch.testing.assert_close(net.normalise(torch.tensor([0.00045, 0.2])), torch.tensor([0.0, 1.0]))
    for old, new in zip(before, net(lmbdas)):
        torch.testing.assert_close(new, old, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="0 < min < max"):
        net.set_lmbda_range((0.1, 0.01))
