#!/usr/bin/env python
"""The causal-context coder's speed against the factorized coder's, interleaved; prints the ratios.

    .venv/bin/python scripts/bench_context.py [--image IMG] [--threads 1 2] [--rounds 4] [--repeats 5]

For each thread count, ``--rounds`` rounds in one process: per round, the
median of ``--repeats`` encodes and of as many decodes of one 768x512 image
(:func:`bench_codec.load_768x512`) at the middle λ, fp32, with the shipped
weights and their context tables (version-3 files), then with the same
weights without them (the factorized bottleneck, version 2), one after the
other, so that a host whose speed swings (the project's VM: up to 2x) moves
both alike. Prints each round's times and ratios, with pacp's malloc settings
(as the ``pacp`` command runs). Issue #39's limits: encode ≤ 1.3x, decode ≤
1.5x the factorized coder's time, at one thread and at two.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from bench_codec import load_768x512, median_time

warnings.filterwarnings("ignore")


def rounds(image, threads: int, count: int, repeats: int) -> list[dict]:
    """``count`` rounds of both coders' median encode and decode times (s) at ``threads`` PyTorch threads."""
    import torch

    from pacp_codec.codec import Codec

    torch.set_num_threads(threads)
    context = Codec.from_checkpoint(precision="fp32")
    shipped = Codec.from_checkpoint(precision="fp32")  # a model of its own: Codec sets its model's context coder
    factorized = Codec(shipped.model, shipped.provenance, "fp32")  # the same weights, no tables: version 2
    lmbda = (context.lmbda_range[0] * context.lmbda_range[1]) ** 0.5
    files = {codec: codec.compress(image, lmbda) for codec in (context, factorized)}
    out = []
    for _ in range(count):
        row = {}
        for name, codec in (("context", context), ("factorized", factorized)):
            row[f"{name}_encode_s"] = median_time(lambda: codec.compress(image, lmbda), repeats)
            row[f"{name}_decode_s"] = median_time(lambda: codec.decompress(files[codec]), repeats)
        for step in ("encode", "decode"):
            row[f"{step}_ratio"] = row[f"context_{step}_s"] / row[f"factorized_{step}_s"]
        out.append(row)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image", help="768x512 test image (default: kodim01 or a sample)")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    image = load_768x512(args.image)
    result = {}
    for threads in args.threads:
        result[threads] = rows = rounds(image, threads, args.rounds, args.repeats)
        for i, r in enumerate(rows):
            print(f"{threads} thread(s), round {i + 1}: encode {1000 * r['context_encode_s']:.1f} / "
                  f"{1000 * r['factorized_encode_s']:.1f} ms = {r['encode_ratio']:.2f}x, decode "
                  f"{1000 * r['context_decode_s']:.1f} / {1000 * r['factorized_decode_s']:.1f} ms = "
                  f"{r['decode_ratio']:.2f}x (context / factorized)")
        for step, limit in (("encode", 1.3), ("decode", 1.5)):
            ratios = sorted(r[f"{step}_ratio"] for r in rows)
            print(f"{threads} thread(s): {step} ratio {ratios[0]:.2f}–{ratios[-1]:.2f} over {len(rows)} rounds "
                  f"(limit {limit}x)")
    print(json.dumps(result))


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
