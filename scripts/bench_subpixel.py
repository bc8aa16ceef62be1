#!/usr/bin/env python
"""Times PyTorch's transposed convolutions of the MAE's decoder against their sub-pixel form.

    .venv/bin/python scripts/bench_subpixel.py [--threads 2] [--repeats 5]

For each decoder layer at a 768x512 output (inference, no gradients) and for
the last layer in a training step (batch 8, 128x128, forward + backward), prints
the median time of ``nn.ConvTranspose2d`` and of
:class:`pacp_codec.layers.SubpixelConvTranspose2d` (same weights). This is the
measurement behind using the sub-pixel form for the 9x9/s4 layer only, and
only at inference.
"""

from __future__ import annotations

import argparse
import statistics
import time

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


if __name__ == "__main__":
    main()
