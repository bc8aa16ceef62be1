"""Command-line arguments that several sub-commands share."""

from __future__ import annotations

import argparse
from pathlib import Path

from pacp_codec.precision import PRECISION_CHOICES


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--checkpoint`` and ``--precision``, the two arguments of :meth:`pacp_codec.codec.Codec.from_checkpoint`."""
    p.add_argument("--checkpoint", help="model file or training checkpoint (default: the shipped model)")
    p.add_argument("--precision", choices=PRECISION_CHOICES, default="auto",
                   help="arithmetic of the transforms (default auto: bf16 on CPUs with AMX or AVX512-BF16, else fp32)")


def add_threads_argument(p: argparse.ArgumentParser) -> None:
    """``--threads N`` for :func:`pacp_codec.runtime.torch_threads`."""
    p.add_argument("--threads", type=int, metavar="N", default=1,
                   help="CPU threads for PyTorch (default 1: on a shared CPU more threads contend and run several times slower)")


def output_folder(path: str) -> Path:
    """Checks an --out argument; the folder itself is created only once results are ready."""
    from pacp_codec.errors import ConfigError

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    return out
