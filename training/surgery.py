"""Changes to a trained model that keep what it computes, so that training can go on from it.

:func:`widen` gives the hidden stages more channels; :func:`revive_latents`
gives dead latent channels information to carry again (``pacp revive``,
:mod:`pacp_training.revive`). Both return a new model and leave their input
as it was. The third such change, a new trained λ range, is the model's own
:meth:`~pacp_codec.models.ModulatedAutoencoder.set_lmbda_range`.
"""

from __future__ import annotations

from dataclasses import replace

import torch
from torch import Tensor, nn

from pacp_codec.layers import InPlaceGDN
from pacp_codec.models import ModulatedAutoencoder


@torch.no_grad()
def widen(model: ModulatedAutoencoder, N: int) -> ModulatedAutoencoder:
    """A model with ``N`` channels in the hidden stages that computes exactly what ``model`` does.

    Net2Net-style growth (Chen et al., 2016) so that a trained model can go on
    training with more capacity instead of starting again. The new channels
    start as a fresh model's would (random incoming weights, GDN with β = 1 and
    γ = 0.1·I, modulation near 1), and every weight from a new channel into an
    old one is zero: a new channel's activity reaches neither an old channel
    nor an old channel's GDN denominator, so x̂ and the rate are unchanged at
    every λ, while the gradients into the zero weights are not zero, so
    training can use the new channels. The latent (M) and the entropy model
    are unchanged.
    """
    if N < model.config.N:
        raise ValueError(f"can only widen: N {N} is smaller than the model's {model.config.N}")
    wide = ModulatedAutoencoder(replace(model.config, N=N))
    for narrow_layer, wide_layer in zip(model.modules(), wide.modules()):
        if isinstance(narrow_layer, (nn.Conv2d, nn.ConvTranspose2d, InPlaceGDN)):
            for narrow_param, wide_param in zip(narrow_layer.parameters(), wide_layer.parameters()):
                wide_param[tuple(slice(0, side) for side in narrow_param.shape)] = narrow_param
        # weights from new input channels into old output channels
        if isinstance(narrow_layer, nn.ConvTranspose2d):  # weight: (in, out, k, k)
            old_in, old_out = narrow_layer.weight.shape[:2]
            wide_layer.weight[old_in:, :old_out] = 0
        elif isinstance(narrow_layer, nn.Conv2d):  # weight: (out, in, k, k)
            old_out, old_in = narrow_layer.weight.shape[:2]
            wide_layer.weight[:old_out, old_in:] = 0
    for narrow_net, wide_net in ((model.modulation, wide.modulation), (model.demodulation, wide.demodulation)):
        wide_net.log_lmbda_range.copy_(narrow_net.log_lmbda_range)
        for layer in ("fc1", "fc2"):
            getattr(wide_net, layer).load_state_dict(getattr(narrow_net, layer).state_dict())
        # the output rows of each stage go to the start of that stage's wider block
        wide_starts = [sum(wide_net.channels[:k]) for k in range(len(wide_net.channels))]
        rows = torch.cat([torch.arange(c) + s for c, s in zip(narrow_net.channels, wide_starts)])
        wide_net.out.weight[rows] = narrow_net.out.weight
        wide_net.out.bias[rows] = narrow_net.out.bias
    wide.entropy_bottleneck.load_state_dict(model.entropy_bottleneck.state_dict())
    wide.precision = model.precision
    return wide.train(model.training)


@torch.no_grad()
def revive_latents(model: ModulatedAutoencoder, channels: Tensor, like: Tensor, gain: Tensor) -> ModulatedAutoencoder:
    """A copy of ``model`` in which the latent channels ``channels`` carry information again, with x̂ unchanged.

    A latent channel dies when its gain m3(λ) falls so low that its symbols
    round to a constant: it costs no bits and tells the decoder nothing, and
    since m3 is an exponential, the gradient into its log-gain (∝ y) vanishes
    with it. Here channel ``channels[k]`` gets the λ-dependence of the live
    channel ``like[k]`` (its row of the modulation network's output layer,
    whose E-layer gives m3), scaled by ``gain[k]``; a fresh density in the
    entropy bottleneck (to be fitted, :func:`pacp_training.revive.fit_densities`);
    zero weights into the synthesis' first deconvolution and a fresh row and
    column in the first IGDN's γ. So the decoder does not see the revived
    channels yet (x̂ is the same at every λ), while the gradients into those
    zero weights are not zero, so training can start using them; the rate
    grows by what they cost.
    """
    channels, like = torch.as_tensor(channels).long(), torch.as_tensor(like).long()
    gain = torch.as_tensor(gain, dtype=torch.float32)
    if not (channels.shape == like.shape == gain.shape) or channels.ndim != 1:
        raise ValueError("channels, like and gain must be 1-D and of one length")
    if bool((gain <= 0).any()) or len(set(channels.tolist()) & set(like.tolist())):
        raise ValueError("gains must be positive and no channel can be revived like a revived one")
    revived = ModulatedAutoencoder(model.config)
    revived.load_state_dict(model.state_dict())
    fresh = ModulatedAutoencoder(model.config)
    rows = sum(revived.modulation.channels[:2])  # m3's rows in the output layer
    out = revived.modulation.out
    out.weight[rows + channels] = out.weight[rows + like]
    out.bias[rows + channels] = out.bias[rows + like] + torch.log(gain)
    eb, fresh_eb = revived.entropy_bottleneck, fresh.entropy_bottleneck
    fresh_params = dict(fresh_eb.named_parameters())
    for name, param in eb.named_parameters():
        param[channels] = fresh_params[name][channels]
    revived.g_s[0].weight[channels] = 0  # ConvTranspose2d weight: (in, out, k, k)
    igdn, fresh_igdn = revived.igdn[0], fresh.igdn[0]
    igdn.beta[channels] = fresh_igdn.beta[channels]
    igdn.gamma[channels] = fresh_igdn.gamma[channels]
    igdn.gamma[:, channels] = fresh_igdn.gamma[:, channels]
    revived.precision = model.precision
    return revived.train(model.training)
