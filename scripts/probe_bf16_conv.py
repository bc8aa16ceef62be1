#!/usr/bin/env python
"""Which output shapes of the MAE's strided convolutions oneDNN computes wrongly in bf16.

    .venv/bin/python scripts/probe_bf16_conv.py [--max-rows 69] [--max-cols 8]

For each strided convolution of the MAE's analysis (9x9/4 3->96, 5x5/2 96->96,
5x5/2 96->160), random inputs and weights, every output size up to
``--max-rows`` x ``--max-cols``: a bf16 result is wrong when it is not finite
or differs from float32 by more than 0.2. Prints the failing output sizes.
With PyTorch 2.14.1 on an AMX CPU the failures are the one-column outputs of
five or more rows, which is why ``pacp_codec.models.MIN_BF16_LATENT_SIDE``
keeps such latents in float32; rerun this after a PyTorch upgrade.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

#: (in channels, out channels, kernel, stride) of the analysis' convolutions (padding kernel // 2).
LAYERS = ((3, 96, 9, 4), (96, 96, 5, 2), (96, 160, 5, 2))


def wrong_in_bf16(c_in: int, c_out: int, k: int, s: int, rows: int, cols: int, gen: torch.Generator) -> bool:
    x = torch.rand(1, c_in, rows * s, cols * s, generator=gen).contiguous(memory_format=torch.channels_last)
    w = torch.randn(c_out, c_in, k, k, generator=gen) * 0.05
    ref = F.conv2d(x, w, stride=s, padding=k // 2)
    out = F.conv2d(x.bfloat16(), w.bfloat16(), stride=s, padding=k // 2).float()
    return not bool(torch.isfinite(out).all()) or float((out - ref).abs().max()) > 0.2


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--max-rows", type=int, default=69)
    p.add_argument("--max-cols", type=int, default=8)
    args = p.parse_args()
    gen = torch.Generator().manual_seed(0)
    print(f"PyTorch {torch.__version__}; output sizes 1..{args.max_rows} x 1..{args.max_cols}")
    for c_in, c_out, k, s in LAYERS:
        wrong = [(r, c) for r in range(1, args.max_rows + 1) for c in range(1, args.max_cols + 1)
                 if wrong_in_bf16(c_in, c_out, k, s, r, c, gen)]
        cols = sorted({c for _, c in wrong})
        print(f"conv {k}x{k}/{s} {c_in}->{c_out}: {len(wrong)} wrong output sizes; columns {cols}, "
              f"fewest rows {min((r for r, _ in wrong), default='-')}")


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
