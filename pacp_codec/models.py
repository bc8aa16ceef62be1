"""The modulated autoencoder (MAE) of the paper's appendix "Network Structure Details".

Encoder:  x -> conv 9x9/4 -> GDN -> ×m1(λ) -> conv 5x5/2 -> GDN -> ×m2(λ)
            -> conv 5x5/2 -> GDN -> ×m3(λ) = y
Decoder:  ŷ -> IGDN -> ×d1(λ) -> deconv 5x5/2 -> IGDN -> ×d2(λ)
            -> deconv 5x5/2 -> IGDN -> ×d3(λ) -> deconv 9x9/4 = x̂

``y`` is coded with CompressAI's factorized ``EntropyBottleneck``, whose
density here scales with the latent gain m3(λ)
(:class:`~pacp_codec.entropy.ScaledEntropyBottleneck`): additive uniform noise
during training, rounding and the range coder in ``compress``/``decompress``.
One set of weights serves every λ in the trained range, which is the multi-R-D problem of the paper's eq. (optimized multi R-D):
``min R(ŷ; θ, λ) + λ · D(x, x̂; θ, ξ, λ)`` over λ.
"""

from __future__ import annotations

from . import compressai_import  # noqa: F401,I001  (first: the compressai imports below skip compressai/__init__.py)

import math
import warnings
from dataclasses import asdict, dataclass, fields, replace

import torch
from compressai.ops import quantize_ste
from torch import Tensor, nn

from .bitstream import STRIDE
from .context import ContextCoder, ContextTables
from .entropy import ScaledEntropyBottleneck
from .layers import InPlaceGDN, ModulationNetwork, SubpixelConvTranspose2d, conv, deconv
from .precision import PRECISIONS, native_bf16
from .untrusted import excerpt, is_number

#: bf16 runs only where the latent has at least this many rows and columns; smaller ones
#: run in float32. oneDNN's bf16 (AMX) strided convolutions in PyTorch 2.14.1 return wrong
#: values (NaN, or errors of 10 and more) when their output is one column wide and five or
#: more rows high, as the analysis' last layer is for an image 16 px wide
#: (scripts/probe_bf16_conv.py lists the failing shapes).
MIN_BF16_LATENT_SIDE = 2
#: Widest stage an architecture may have (N, M, hidden): it bounds what a model file's metadata can make
#: the loader allocate (about 160 MB of weights at 512).
MAX_CHANNELS = 512


@dataclass(frozen=True)
class MAEConfig:
    """Architecture of a :class:`ModulatedAutoencoder`; stored in every checkpoint."""

    N: int = 128  # channels of the two hidden stages (F1 = F2 in the paper)
    M: int = 192  # channels of the latent (F3)
    hidden: int = 64  # width of the modulation networks' fully connected layers
    lmbda_min: float = 0.0018
    lmbda_max: float = 0.0932

    def __post_init__(self) -> None:
        for name in ("N", "M", "hidden"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= MAX_CHANNELS:
                raise ValueError(f"model.{name} must be a positive integer up to {MAX_CHANNELS}, got {excerpt(value)}")
        if not (is_number(self.lmbda_min) and is_number(self.lmbda_max) and 0 < self.lmbda_min < self.lmbda_max):
            raise ValueError(
                f"model λ range must satisfy 0 < lmbda_min < lmbda_max, "
                f"got {excerpt(self.lmbda_min)}, {excerpt(self.lmbda_max)}"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> MAEConfig:
        """The architecture of a parsed mapping; :class:`ValueError` for anything but known keys with valid values."""
        if not isinstance(data, dict):
            raise ValueError(f"a model architecture is a mapping of settings, got {excerpt(data)}")
        known = {f.name for f in fields(cls)}
        unknown = set(map(str, data)) - known
        if unknown:
            raise ValueError(f"unknown model settings: {excerpt(sorted(unknown))} (known: {sorted(known)})")
        return cls(**data)


class ModulatedAutoencoder(nn.Module):
    """Variable-rate GDN autoencoder with λ-modulated stages (Yang et al. 2020, PACP appendix).

    A plain ``nn.Module``, not CompressAI's ``CompressionModel``, which cannot be
    imported without CompressAI's point-cloud code (:mod:`pacp_codec.compressai_import`).
    Of what that class adds, only :meth:`aux_loss` applies here: its
    ``update()`` builds CDF tables, which :class:`ScaledEntropyBottleneck` builds
    per λ instead, and its ``load_state_dict`` resizes those tables' buffers,
    which stay empty here.
    """

    def __init__(self, config: MAEConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or MAEConfig()
        N, M = config.N, config.M
        lmbda_range = (config.lmbda_min, config.lmbda_max)
        # Half the log-range of λ: the latent gain that an MSE-optimal uniform
        # quantiser would apply (step ∝ 1/sqrt(λ)), see ModulationNetwork.
        gain_span = 0.5 * math.log(config.lmbda_max / config.lmbda_min)

        self.g_a = nn.ModuleList([conv(3, N, 9, 4), conv(N, N, 5, 2), conv(N, M, 5, 2)])
        self.gdn = nn.ModuleList([InPlaceGDN(N), InPlaceGDN(N), InPlaceGDN(M)])
        self.modulation = ModulationNetwork(
            [N, N, M], lmbda_range, config.hidden, gain_init=[0.0, 0.0, gain_span]
        )

        self.igdn = nn.ModuleList([InPlaceGDN(M, inverse=True), InPlaceGDN(N, inverse=True), InPlaceGDN(N, inverse=True)])
        self.g_s = nn.ModuleList([deconv(M, N, 5, 2), deconv(N, N, 5, 2), SubpixelConvTranspose2d(N, 3, 9, 4)])
        self.demodulation = ModulationNetwork(
            [M, N, N], lmbda_range, config.hidden, gain_init=[-gain_span, 0.0, 0.0]
        )

        self.entropy_bottleneck = ScaledEntropyBottleneck(M)
        #: codes the symbols instead of the bottleneck's factorized model when set (:meth:`set_context`)
        self.context_coder: ContextCoder | None = None
        self.precision = "fp32"

    def set_context(self, tables: ContextTables | None) -> None:
        """Codes the latent with causal-context ``tables`` (:mod:`pacp_codec.context`), or, with None, factorized.

        The symbols and the synthesis stay the same: only the bits change.
        """
        if tables is not None and tables.channels != self.config.M:
            raise ValueError(f"context tables for {tables.channels} channels, the model has {self.config.M}")
        self.context_coder = None if tables is None else ContextCoder(tables)

    def aux_loss(self) -> Tensor:
        """The entropy bottleneck's auxiliary loss, which fits its quantiles (the tails and median of each channel)."""
        return self.entropy_bottleneck.loss()

    @property
    def lmbda_range(self) -> tuple[float, float]:
        return (self.config.lmbda_min, self.config.lmbda_max)

    def set_lmbda_range(self, lmbda_min: float, lmbda_max: float) -> None:
        """Moves the trained λ range without changing what the model computes at any λ.

        Both modulation networks are re-anchored
        (:meth:`~pacp_codec.layers.ModulationNetwork.set_lmbda_range`) and the
        config follows, so a model can be fine-tuned on a wider range.
        """
        config = replace(self.config, lmbda_min=lmbda_min, lmbda_max=lmbda_max)
        for network in (self.modulation, self.demodulation):
            network.set_lmbda_range((lmbda_min, lmbda_max))
        self.config = config

    def set_precision(self, precision: str) -> None:
        """Runs the convolutions and GDNs of both transforms in ``"fp32"`` or ``"bf16"``.

        ``"bf16"`` is autocast: weights stay float32, and so do the modulation
        networks, the latent y handed to the entropy model and x̂. What is coded
        (the gain m3(λ), the medians, the CDF tables) is computed in float32
        either way, so files made in one precision decode in the other. On CPUs
        with AMX or AVX512-BF16 it is faster (``scripts/bench_codec.py`` times
        both); elsewhere PyTorch emulates it, many times slower, and this
        warns. It changes x̂ by a few 8-bit levels at most (``pacp eval
        --precision`` measures the R-D cost). Latents smaller than
        :data:`MIN_BF16_LATENT_SIDE` a side run in float32
        (``scripts/probe_bf16_conv.py`` shows why).
        """
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        device_type = next(self.parameters()).device.type
        if precision == "bf16" and not native_bf16(device_type):
            warnings.warn("bf16 was asked for, but this CPU has neither AMX nor AVX512-BF16: PyTorch "
                          "emulates bf16 here, many times slower than fp32; use fp32 or auto (--precision)",
                          RuntimeWarning, stacklevel=2)
        self.precision = precision

    def _transform_arithmetic(self, latent_size, device: torch.device):
        """bf16 autocast in bf16 mode, unless the latent (rows, columns) is smaller than MIN_BF16_LATENT_SIDE."""
        bf16 = self.precision == "bf16" and min(latent_size) >= MIN_BF16_LATENT_SIDE
        return torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16)

    def _lmbda_vector(self, lmbda: Tensor | float, batch: int, device: torch.device) -> Tensor:
        lmbda = torch.as_tensor(lmbda, dtype=torch.float32, device=device).reshape(-1)
        if lmbda.numel() == 1:
            lmbda = lmbda.expand(batch)
        if lmbda.numel() != batch:
            raise ValueError(f"need one λ or one per image: got {lmbda.numel()} for {batch} images")
        return lmbda

    def analysis(self, x: Tensor, lmbda: Tensor | float) -> tuple[Tensor, Tensor]:
        """Encoder transform f(x; θ, λ): image in [0, 1] -> latent y, and y's gain m3(λ)."""
        scales = self.modulation(self._lmbda_vector(lmbda, x.shape[0], x.device))
        with self._transform_arithmetic([-(-side // STRIDE) for side in x.shape[-2:]], x.device):
            for conv_layer, gdn, m in zip(self.g_a, self.gdn, scales):
                x = gdn(conv_layer(x))
                # m1, m2 in the activations' precision (no bf16 -> fp32 -> bf16 round trip);
                # y = x·m3 in float32, as the entropy model codes it.
                x = x * m.to(x.dtype) if m is not scales[-1] else x.float() * m
        return x, scales[-1]

    def latent_gain(self, lmbda: Tensor | float) -> Tensor:
        """m3(λ) of one image, shape (1, M, 1, 1): the gain that sets the latent's quantisation step."""
        return self.modulation(self._lmbda_vector(lmbda, 1, self.modulation.fc1.weight.device))[-1]

    def synthesis(self, y_hat: Tensor, lmbda: Tensor | float) -> Tensor:
        """Decoder transform H(ŷ; ξ, λ): quantised latent -> image (not clamped)."""
        scales = self.demodulation(self._lmbda_vector(lmbda, y_hat.shape[0], y_hat.device))
        with self._transform_arithmetic(y_hat.shape[-2:], y_hat.device):
            for igdn, d, deconv_layer in zip(self.igdn, scales, self.g_s):
                y_hat = igdn(y_hat)
                y_hat = deconv_layer(y_hat * d.to(y_hat.dtype))
        return y_hat.float()

    def forward(self, x: Tensor, lmbda: Tensor | float, quantization: str = "noise",
                rate_grad: Tensor | None = None) -> dict:
        """Training pass: returns x̂ and the latent likelihoods.

        The rate always comes from the entropy bottleneck's additive uniform
        noise proxy ỹ = y + U(-1/2, 1/2) (paper, appendix "Fine-tuning Phase").
        ``quantization`` picks what the decoder sees in training mode:
        ``"noise"``, the same ỹ, as in the paper; or ``"mixed"``, the rounded
        ŷ = round(y - μ) + μ with a straight-through gradient, which is what it
        sees at test time (Minnen & Singh, 2020). In eval mode the latent is
        always rounded. ``rate_grad`` (M,) scales, per latent channel, the
        gradient of the rate into the transforms
        (:meth:`~pacp_codec.entropy.ScaledEntropyBottleneck.forward`): the
        trainer's ramp for revived channels (``optim.revived_rate_ramp``).
        """
        y, gain = self.analysis(x, lmbda)
        y_tilde, y_likelihoods = self.entropy_bottleneck(y, gain, rate_grad=rate_grad)
        if quantization == "mixed" and self.training:
            medians = self.entropy_bottleneck.medians(gain)
            y_tilde = quantize_ste(y - medians) + medians
        elif quantization not in ("noise", "mixed"):
            raise ValueError(f"quantization must be 'noise' or 'mixed', got {quantization!r}")
        return {"x_hat": self.synthesis(y_tilde, lmbda), "likelihoods": {"y": y_likelihoods}}

    @torch.no_grad()
    def compress(self, x: Tensor, lmbda: float, context: bool = True) -> dict:
        """Rounds the latent and range-codes it; ``x`` must be padded to :data:`STRIDE`.

        ``strings[0][i]`` holds image i's range-coder streams: with the
        context coder (set, and ``context``) its streams at float32 ``lmbda``
        (:class:`~pacp_codec.context.ContextCoder`), else one per channel
        group of the factorized bottleneck
        (:meth:`~pacp_codec.entropy.ScaledEntropyBottleneck.stream_channels`).
        """
        y, gain = self.analysis(x, lmbda)
        if context and self.context_coder is not None:
            eb = self.entropy_bottleneck
            strings = [self.context_coder.compress(eb.symbols(y_i, s_i), lmbda) for y_i, s_i in zip(y, gain)]
        else:
            strings = self.entropy_bottleneck.compress(y, gain)
        return {"strings": [strings], "shape": tuple(y.shape[-2:])}

    @torch.no_grad()
    def decompress(self, strings: list, shape: tuple[int, int], lmbda: float, context: bool = True) -> dict:
        """Inverse of :meth:`compress` (same ``context``); returns x̂ clamped to [0, 1].

        The synthesis transform runs while the entropy coder's re-encoding
        check does, and x̂ is returned only once the payload has passed it
        (:meth:`~pacp_codec.entropy.ScaledEntropyBottleneck.decompress`,
        :meth:`~pacp_codec.context.ContextCoder.decompress_then`).
        """

        def synthesise(y_hat: Tensor) -> Tensor:
            return self.synthesis(y_hat.contiguous(memory_format=torch.channels_last), lmbda).clamp_(0, 1)

        gain = self.latent_gain(lmbda)
        if not (context and self.context_coder is not None):
            return {"x_hat": self.entropy_bottleneck.decompress(strings[0], shape, gain, then=synthesise)}
        if len(strings[0]) != 1:
            raise ValueError("the context coder decodes one image at a time")

        def from_symbols(symbols):
            return synthesise(self.entropy_bottleneck.latent(symbols, shape, gain[0])[None])

        return {"x_hat": self.context_coder.decompress_then(strings[0][0], shape, lmbda, from_symbols)}
