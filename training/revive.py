"""Finds the dead latent channels of a model and makes a copy in which they can learn again.

Used by ``pacp revive`` and by a training phase's ``revive`` (its settings:
:class:`~pacp_training.config.ReviveConfig`). A channel is dead when it
carries less than ``dead_share`` of the bits at the model's largest λ on the
first 64 of ``crops`` random ``crop``-sized training crops. Each dead channel
is revived like a live one (:func:`~pacp_training.surgery.revive_latents`,
partners drawn at random) with a gain that gives its symbols a standard
deviation of ``target_std`` quantisation steps at the largest λ, so it costs
bits where the rate is high and hardly any at low λ. The revived channels'
densities in the entropy bottleneck are then fitted (Adam on their
parameters only, the transforms fixed) to all the crops at λ drawn
log-uniformly, and their quantiles with CompressAI's auxiliary loss. The
decoded image does not change, except with ``centre`` (:func:`centre_channels`).
Train the result with ``optim.revived_rate_ramp``, which keeps the rate's
gradient from the revived channels until the decoder has begun to use them
(:meth:`pacp_training.train.Trainer._rate_grad`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch

from pacp_codec.errors import PacpError

from .config import ReviveConfig
from .data import RandomCrops
from .surgery import revive_latents


def bits_per_channel(model, images: torch.Tensor, lmbda: float) -> torch.Tensor:
    """Bits of each latent channel over the batch ``images`` (rounded latent), at ``lmbda``."""
    return model.entropy_bottleneck.channel_bits(*model.analysis(images, lmbda))


def fit_densities(model, crops: torch.Tensor, lmbdas: torch.Tensor, channels: torch.Tensor, steps: int) -> None:
    """Fits the entropy bottleneck's densities and quantiles of ``channels`` to the latents of ``crops``."""
    eb = model.entropy_bottleneck
    with torch.no_grad():
        y, gain = model.analysis(crops, lmbdas)  # one λ per crop
    mask = torch.zeros(model.config.M, dtype=torch.bool)
    mask[channels] = True
    params = [p for name, p in eb.named_parameters() if name != "quantiles"]
    density_opt = torch.optim.Adam(params, lr=1e-2)
    aux_opt = torch.optim.Adam([eb.quantiles], lr=1e-2)
    eb.train()
    for _ in range(steps):
        _, likelihoods = eb(y, gain)
        rate = -torch.log2(likelihoods[:, mask]).sum() / y.shape[0]
        for opt, loss in ((density_opt, rate), (aux_opt, eb.loss())):
            opt.zero_grad(set_to_none=True)
            loss.backward()
            for p in opt.param_groups[0]["params"]:
                p.grad[~mask] = 0  # every per-channel parameter has the channel first
            opt.step()
    eb.eval()


def centre_channels(model, crops: torch.Tensor, lmbdas: torch.Tensor, channels: torch.Tensor) -> None:
    """Shifts the bias of the analysis' last convolution so that ``channels`` leave it with mean zero.

    The mean is over ``crops``, each at its λ in ``lmbdas``. GDN is odd in its
    own channel, so the latent of a centred channel is nearly centred too. A
    dead channel's latent can sit far from zero: revived, the stage-21 model's
    reached medians of 77 quantisation steps at the largest λ, so the decoder
    would see a large constant, magnified by the inverse GDN, beside symbols
    of about one step. Dead channels also enter the GDN denominators of the
    live ones, so those change a little (0.9 % of their latent's norm there).
    """
    means = []
    hook = model.g_a[-1].register_forward_hook(lambda _, __, out: means.append(out[:, channels].mean((0, 2, 3))))
    with torch.no_grad():
        model.analysis(crops, lmbdas)
        hook.remove()
        model.g_a[-1].bias[channels] -= means[0]


def probe_psnr(model, images: torch.Tensor, lmbda: float) -> float:
    """PSNR in dB of ``images`` (in [0, 1]) decoded from the rounded latent at ``lmbda``."""
    with torch.no_grad():
        x_hat = model(images, lmbda)["x_hat"].clamp(0, 1)
    return float(-10 * torch.log10(((x_hat - images) ** 2).mean()))


@dataclass
class Revival:
    """The outcome of :func:`revive`: the new model, which channels were dead, and the rates before and after."""

    model: object
    dead: torch.Tensor
    #: (λ, bpp before, bpp after, bpp of the revived channels after, PSNR before, PSNR after) at three λ;
    #: the PSNRs only with ``centre`` (else None)
    probes: list[tuple]


def revive(model, images: list, settings: ReviveConfig) -> Revival:
    """Revives the dead latent channels of ``model`` (see the module's docstring) on random crops of ``images``.

    Raises :class:`~pacp_codec.errors.PacpError` when no channel is dead.
    """
    dead_share, target_std, crop = settings.dead_share, settings.target_std, settings.crop
    model.eval()
    generator = torch.Generator().manual_seed(settings.seed)
    batch = RandomCrops(images, crop, generator).batch(settings.crops)
    probe = batch[: min(64, len(batch))]
    lo, hi = model.lmbda_range
    with torch.no_grad():
        y, gain_hi = model.analysis(probe, hi)
        bits = model.entropy_bottleneck.channel_bits(y, gain_hi)  # = bits_per_channel(model, probe, hi)
    dead = torch.nonzero(bits < dead_share * bits.sum()).flatten()
    live = torch.nonzero(bits >= dead_share * bits.sum()).flatten()
    if len(dead) == 0:
        raise PacpError(f"no dead latent channel (each carries at least {dead_share:g} of the bits at λ {hi:g})")
    like = live[torch.randint(len(live), (len(dead),), generator=generator)]
    lmbdas = torch.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * torch.rand(len(batch), generator=generator))
    source = model
    if settings.centre:
        source = copy.deepcopy(model)
        centre_channels(source, batch, lmbdas, dead)
        with torch.no_grad():
            y, gain_hi = source.analysis(probe, hi)  # the dead channels' spread changes with their mean
    z_std = (y / gain_hi).transpose(0, 1).flatten(1).std(dim=1)
    gain = target_std / (z_std[dead] * gain_hi[0].flatten()[like])
    revived = revive_latents(source, dead, like, gain)
    fit_densities(revived, batch, lmbdas, dead, settings.fit_steps)

    pixels = len(probe) * crop**2
    probes = []
    with torch.no_grad():
        for lmbda in (lo, math.sqrt(lo * hi), hi):
            before = float(bits_per_channel(model, probe, lmbda).sum()) / pixels
            after = bits_per_channel(revived, probe, lmbda)
            psnrs = (probe_psnr(model, probe, lmbda), probe_psnr(revived, probe, lmbda)) if settings.centre else (None, None)
            probes.append((lmbda, before, float(after.sum()) / pixels, float(after[dead].sum()) / pixels, *psnrs))
    return Revival(revived, dead, probes)
