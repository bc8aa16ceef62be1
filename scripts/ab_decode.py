#!/usr/bin/env python
"""Decode time of two checkouts of this repository on the same file, in alternating processes.

    git worktree add /tmp/old <commit>
    .venv/bin/python scripts/ab_decode.py /tmp/old . --checkpoint M.safetensors --image kodim01.png --runs 8

Each run is a fresh process that imports ``pacp_codec`` from one checkout,
encodes the image at λ (each checkout writes its own format), and times
``repeats`` back-to-back decodes after one warm-up; the runs alternate between
the checkouts so that the machine's drifting speed affects both alike. Prints
each run's median and, per checkout, the range and the median of the
medians. Give both the same ``--checkpoint``: each checkout's shipped model
may differ. Each checkout runs at its own default precision (checkouts from
before ``--precision`` existed run fp32; later ones ``auto``, bf16 on AMX CPUs).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

RUN = """
import statistics, sys, time, warnings
tree, checkpoint, image, lmbda, repeats = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
sys.path.insert(0, tree)
warnings.filterwarnings("ignore")
import torch
torch.set_num_threads(2)
import pacp_codec.codec as codec_module
assert codec_module.__file__.startswith(tree), codec_module.__file__
from pacp_codec.image import load_image
codec = codec_module.Codec.from_checkpoint(checkpoint)
data = codec.compress(load_image(image), lmbda)
codec.decompress(data)
times = []
for _ in range(repeats):
    start = time.perf_counter()
    codec.decompress(data)
    times.append(time.perf_counter() - start)
print(1000 * statistics.median(times))
"""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("old", help="a checkout (e.g. a git worktree) to compare against")
    p.add_argument("new", help="the other checkout")
    p.add_argument("--checkpoint", required=True, help="the model file both decode with")
    p.add_argument("--image", required=True)
    p.add_argument("--lmbda", type=float, default=0.009)
    p.add_argument("--runs", type=int, default=8, help="processes per checkout")
    p.add_argument("--repeats", type=int, default=31, help="decodes timed per process")
    args = p.parse_args()
    trees = {name: str(Path(path).resolve()) for name, path in (("old", args.old), ("new", args.new))}
    for name, tree in trees.items():
        if not (Path(tree) / "pacp_codec").is_dir():
            print(f"error: {tree} ({name}) is not a checkout of this repository", file=sys.stderr)
            return 2
    for path in (args.checkpoint, args.image):
        if not Path(path).is_file():
            print(f"error: {path}: no such file", file=sys.stderr)
            return 2
    medians: dict[str, list[float]] = {name: [] for name in trees}
    for run in range(args.runs):
        for name, tree in trees.items():
            out = subprocess.run(
                [sys.executable, "-c", RUN, tree, str(Path(args.checkpoint).resolve()), args.image,
                 str(args.lmbda), str(args.repeats)],
                capture_output=True, text=True,
            )
            if out.returncode != 0:
                print(f"error: the {name} run failed:\n{out.stderr.strip()}", file=sys.stderr)
                return 1
            medians[name].append(float(out.stdout.strip().splitlines()[-1]))
            print(f"run {run + 1} {name}: decode median {medians[name][-1]:.1f} ms")
    for name, values in medians.items():
        print(f"{name}: medians {min(values):.1f}-{max(values):.1f} ms, median of medians "
              f"{statistics.median(values):.1f} ms ({args.runs} runs of {args.repeats} decodes)")
    return 0


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
