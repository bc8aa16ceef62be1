"""The transforms' arithmetic: float32, or bfloat16 autocast where the CPU computes it natively.

Imports no torch at module level, so the command line can offer the choices
without loading PyTorch.
"""

from __future__ import annotations

#: What :meth:`pacp_codec.models.ModulatedAutoencoder.set_precision` runs.
PRECISIONS = ("fp32", "bf16")
#: What the codec and the command line accept: ``"auto"`` picks one of :data:`PRECISIONS`.
PRECISION_CHOICES = ("auto", *PRECISIONS)


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bf16"`` on CPUs with AMX or AVX512-BF16 (oneDNN runs bf16
    convolutions natively there, several times faster than fp32), else ``"fp32"``;
    the other choices pass through."""
    if precision not in PRECISION_CHOICES:
        raise ValueError(f"precision must be one of {', '.join(PRECISION_CHOICES)}, got {precision!r}")
    if precision != "auto":
        return precision
    import torch

    native = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    return "bf16" if native else "fp32"
