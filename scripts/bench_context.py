#!/usr/bin/env python
"""The causal-context coder's speed against the factorized coder's, call by call; prints the ratios.

    .venv/bin/python scripts/bench_context.py [--image IMG] [--threads 1 2] [--pairs 40]

For each thread count, in one process: ``--pairs`` times, one encode of one
768x512 image (:func:`bench_codec.load_768x512`) at the middle λ, fp32, with
the shipped weights and their context tables (version-3 files), then one
with the same weights without them (the factorized bottleneck, version 2),
then a decode of each. Each pair's ratio (context / factorized) is taken
from two calls a few tenths of a second apart, so that a host whose speed
swings (the project's VM: up to 2x within minutes) moves both alike; the
script prints the median ratio and its quartiles, and the median times. Runs
with pacp's malloc settings (as the ``pacp`` command). Issue #39's limits:
encode ≤ 1.3x, decode ≤ 1.5x the factorized coder's time, at one thread and at
two.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from bench_codec import load_768x512

warnings.filterwarnings("ignore")


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def pairs(image, threads: int, count: int) -> dict:
    """Per step (encode, decode): ``count`` pairs of (context, factorized) times (s) at ``threads`` threads."""
    import torch

    from pacp_codec.codec import Codec

    torch.set_num_threads(threads)
    context = Codec.from_checkpoint(precision="fp32")
    shipped = Codec.from_checkpoint(precision="fp32")  # a model of its own: Codec sets its model's context coder
    factorized = Codec(shipped.model, shipped.provenance, "fp32")  # the same weights, no tables: version 2
    lmbda = (context.lmbda_range[0] * context.lmbda_range[1]) ** 0.5
    coders = (context, factorized)
    files = [codec.compress(image, lmbda) for codec in coders]
    for codec, data in zip(coders, files):  # warm-up: the decoder children fork on the first decode
        codec.decompress(data)
    times = {"encode": [], "decode": []}
    for _ in range(count):
        times["encode"].append([timed(lambda: codec.compress(image, lmbda)) for codec in coders])
        times["decode"].append([timed(lambda: codec.decompress(data)) for codec, data in zip(coders, files)])
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image", help="768x512 test image (default: kodim01 or a sample)")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--pairs", type=int, default=40)
    args = p.parse_args()
    image = load_768x512(args.image)
    result = {}
    for threads in args.threads:
        result[threads] = measured = pairs(image, threads, args.pairs)
        for step, limit in (("encode", 1.3), ("decode", 1.5)):
            t = np.array(measured[step])
            q1, median, q3 = np.quantile(t[:, 0] / t[:, 1], [0.25, 0.5, 0.75])
            print(f"{threads} thread(s), {step}: context {1000 * np.median(t[:, 0]):.1f} ms, factorized "
                  f"{1000 * np.median(t[:, 1]):.1f} ms (medians of {len(t)}); ratio per pair: median {median:.2f}x, "
                  f"quartiles {q1:.2f}–{q3:.2f}x (limit {limit}x)")
    print(json.dumps(result))


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
