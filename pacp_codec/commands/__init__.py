"""Sub-commands of ``pacp`` that drive the codec itself (encode, decode, info)."""

from __future__ import annotations

import argparse

from ..precision import PRECISION_CHOICES


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--checkpoint`` and ``--precision``, the two arguments of :meth:`pacp_codec.codec.Codec.from_checkpoint`."""
    p.add_argument("--checkpoint", help="model file or training checkpoint (default: the shipped model)")
    p.add_argument("--precision", choices=PRECISION_CHOICES, default="auto",
                   help="arithmetic of the transforms (default auto: bf16 on CPUs with AMX or AVX512-BF16, else fp32)")
