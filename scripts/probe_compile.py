"""``pacp train --compile`` against the eager training pass, on configs/smoke.yaml (30 steps, one thread).

    nice -n 10 .venv/bin/python scripts/probe_compile.py [--steps 30]

Prints, for each, the seconds of the first step (torch.compile compiles there) and the median of the steps
from the sixth on, and the run's wall time. Inductor's CPU backend needs a C++ compiler (g++).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--out", default="/tmp/pacp_probe_compile")
    args = p.parse_args()
    torch.set_num_threads(1)
    from pacp_training.config import load_config
    from pacp_training.train import Trainer

    cfg = load_config(REPO / "configs" / "smoke.yaml", {"log.out": args.out, "optim.max_steps": args.steps})
    for compiled in (False, True):
        trainer = Trainer(cfg, workers=0, compile=compiled)
        times, step = [], trainer._train_step

        def timed(x, lmbda, step=step, times=times):
            t0 = time.perf_counter()
            metrics = step(x, lmbda)
            times.append(time.perf_counter() - t0)
            return metrics

        trainer._train_step = timed
        t0 = time.perf_counter()
        trainer.run()
        print(f"{'compiled' if compiled else 'eager':8s}: first step {times[0]:.2f} s, median of steps 6-{args.steps} "
              f"{statistics.median(times[5:]):.4f} s, run {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
