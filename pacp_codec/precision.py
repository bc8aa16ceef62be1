"""The transforms' arithmetic: float32, or bfloat16 autocast where the CPU computes it natively.

Imports no torch at module level, so the command line can offer the choices
without loading PyTorch.
"""

from __future__ import annotations

#: What :meth:`pacp_codec.models.ModulatedAutoencoder.set_precision` runs.
PRECISIONS = ("fp32", "bf16")
#: What the codec and the command line accept: ``"auto"`` picks one of :data:`PRECISIONS`.
PRECISION_CHOICES = ("auto", *PRECISIONS)


def native_bf16(device_type: str = "cpu") -> bool:
    """Whether bf16 convolutions run natively: on CUDA GPUs, and on CPUs with AMX or
    AVX512-BF16 (oneDNN). Elsewhere (an AVX2-only CPU, say) PyTorch emulates them:
    ``scripts/bench_codec.py`` measured 6x slower encoding, 22x slower decoding and
    14x slower training than fp32 on a 2-core AMD EPYC with AVX2."""
    import torch

    if device_type != "cpu":
        return True
    return torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()


def resolve_precision(precision: str, device_type: str = "cpu") -> str:
    """``"auto"`` -> ``"bf16"`` where :func:`native_bf16` (several times faster
    than fp32 there), else ``"fp32"``; the other choices pass through."""
    if precision not in PRECISION_CHOICES:
        raise ValueError(f"precision must be one of {', '.join(PRECISION_CHOICES)}, got {precision!r}")
    if precision != "auto":
        return precision
    return "bf16" if native_bf16(device_type) else "fp32"
