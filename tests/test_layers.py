"""The decoder's sub-pixel transposed convolution equals PyTorch's, with and without gradients."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from pacp_codec.layers import SubpixelConvTranspose2d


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


def test_geometry_without_a_phase_split_is_refused():
    with pytest.raises(ValueError, match="not a multiple of the stride"):
        SubpixelConvTranspose2d(4, 3, 5, 4)
