#!/usr/bin/env python
"""Times the two inference choices of the codec: the sub-pixel last layer and the channels-last layout.

    .venv/bin/python scripts/bench_inference.py [--threads 2] [--repeats 5] [--checkpoint CKPT]

1. For each decoder layer at a 768x512 output (inference, no gradients) and
   for the last layer in a training step (batch 8, 128x128, forward +
   backward), the median time of ``nn.ConvTranspose2d`` and of
   :class:`pacp_codec.layers.SubpixelConvTranspose2d` (same weights): the
   measurement behind using the sub-pixel form for the 9x9/s4 layer only, and
   only at inference.
2. The model's analysis and synthesis transforms of one 768x512 image in the
   default (NCHW) and the channels-last memory layout, and the largest
   difference between their outputs: the measurement behind
   :class:`pacp_codec.codec.Codec` running inference channels-last.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
from torch import nn

from pacp_codec.layers import SubpixelConvTranspose2d


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--checkpoint", help="model (default: shipped)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"{args.threads} thread(s), median of {args.repeats}")
    for c_in, c_out, k, s, h, w in [(160, 96, 5, 2, 32, 48), (96, 96, 5, 2, 64, 96), (96, 3, 9, 4, 128, 192)]:
        fast = SubpixelConvTranspose2d(c_in, c_out, k, s)
        plain = nn.ConvTranspose2d(c_in, c_out, k, s, padding=k // 2, output_padding=s - 1)
        plain.load_state_dict(fast.state_dict())
        x = torch.rand(1, c_in, h, w)
        with torch.no_grad():
            t_plain, t_fast = median_ms(lambda: plain(x), args.repeats), median_ms(lambda: fast(x), args.repeats)
        print(f"inference {c_in}->{c_out} {k}x{k}/s{s} to {s * h}x{s * w}: "
              f"ConvTranspose2d {t_plain:7.1f} ms   sub-pixel {t_fast:7.1f} ms")
    layer = SubpixelConvTranspose2d(96, 3, 9, 4)
    y = torch.rand(8, 96, 32, 32, requires_grad=True)

    def step(subpixel: bool) -> None:
        out = layer._subpixel_forward(y) if subpixel else nn.ConvTranspose2d.forward(layer, y)
        out.square().mean().backward()

    print(f"training 96->3 9x9/s4, batch 8 to 128x128, forward+backward: "
          f"ConvTranspose2d {median_ms(lambda: step(False), args.repeats):7.1f} ms   "
          f"sub-pixel {median_ms(lambda: step(True), args.repeats):7.1f} ms")
    bench_layout(args.checkpoint, args.repeats)


def bench_layout(checkpoint: str | None, repeats: int) -> None:
    """Analysis and synthesis of a 768x512 image, NCHW against channels-last (weights and activations)."""
    # imported here, not at the top: CompressAI's import warns before run_guarded can hide it
    from pacp_codec.checkpoint import load_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT

    model = load_model(checkpoint or DEFAULT_CHECKPOINT)[0].eval()
    lmbda = (model.lmbda_range[0] * model.lmbda_range[1]) ** 0.5
    x = torch.rand(1, 3, 512, 768)
    results = {}
    with torch.no_grad():
        for layout in (torch.contiguous_format, torch.channels_last):
            model.to(memory_format=layout)
            xl = x.contiguous(memory_format=layout)
            y = model.analysis(xl, lmbda)[0]
            y_hat = torch.round(y).contiguous(memory_format=layout)
            results[layout] = (
                median_ms(lambda: model.analysis(xl, lmbda), repeats),
                median_ms(lambda: model.synthesis(y_hat, lmbda), repeats),
                model.synthesis(y_hat, lmbda),
            )
    (a0, s0, out0), (a1, s1, out1) = results[torch.contiguous_format], results[torch.channels_last]
    print(f"model transforms at 768x512: analysis NCHW {a0:7.1f} ms, channels-last {a1:7.1f} ms; "
          f"synthesis NCHW {s0:7.1f} ms, channels-last {s1:7.1f} ms; "
          f"largest output difference {float((out0 - out1).abs().max()):.1e}")


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
