"""Training data streamed from disk (pacp_training.data): memory, start-up and speed.

    nice -n 10 .venv/bin/python scripts/bench_data.py [--cid22 DIR] [--tmp DIR] [--json OUT.json]

Prints, each figure measured in this run:

1. Peak RSS and the time to the first step of ``pacp train --config configs/smoke.yaml --max-steps 20``
   (the time of the whole run too) on folders of 150 and 3,000 JPEGs of 512x384 that it cuts from
   CID22 train under ``--tmp`` (and deletes at the end), and on a list of 50,000 lines naming those
   3,000 over and over, in a fresh process each (VmHWM of the training process; the DataLoader
   workers' own peaks apart); and a straight-line extrapolation of the folders' figures to 50,000.
2. The index of a 1,000,000-line list of images (the 3,000 JPEGs named over and over): its bytes,
   the RSS it adds and the time to build it (every line's header read).
3. Steps per second on CID22 train at the default recipe's last phase (N = 128, M = 160, batch 8 of
   128x128 crops, fp32, one PyTorch thread) with 0, 1 and 2 workers, against the in-memory path
   (every image decoded before the first step, crops cut in the training process), two rounds
   interleaved (--rounds, default 3; the median of each), each over steps 41 to 80 of its run (--warm,
   --steps: by step 40 the workers' cache holds most of CID22); 1 worker without its cache too; and the
   milliseconds each step waits for its batch (in memory and with 0 workers: the crops cut in the training
   process), which the machine's other load changes less than the steps per second.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def vm_hwm_mb(pid: str = "self") -> float:
    """Peak resident set of a process (VmHWM, MB): unlike ru_maxrss, not carried over exec from its parent."""
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024
    return float("nan")


def make_jpegs(cid22: Path, out: Path, count: int) -> list[Path]:
    """``count`` JPEGs of 512x384 (quality 90), random crops (and flips) of CID22's images."""
    import numpy as np
    from PIL import Image

    rng = np.random.default_rng(0)
    sources = sorted(cid22.glob("*.png"))
    out.mkdir(parents=True, exist_ok=True)
    cache: dict = {}
    paths = []
    for k in range(count):
        src = sources[k % len(sources)]
        if src not in cache:
            cache.clear()
            cache[src] = np.asarray(Image.open(src).convert("RGB"))
        img = cache[src]
        top, left = rng.integers(0, img.shape[0] - 384 + 1), rng.integers(0, img.shape[1] - 512 + 1)
        crop = img[top : top + 384, left : left + 512]
        path = out / f"{k:05d}.jpg"
        Image.fromarray(crop[:, ::-1] if rng.integers(2) else crop).save(path, quality=90)
        paths.append(path)
    return paths


# ------------------------------------------------------------ one measurement per process
def driver_first_steps(folder: str, out: str) -> dict:
    """``pacp train --config configs/smoke.yaml --train-data FOLDER --max-steps 20`` (default workers)."""
    t0 = time.perf_counter()
    from pacp_training.config import load_config
    from pacp_training.train import Trainer

    cfg = load_config(REPO / "configs" / "smoke.yaml", {"data.train": folder, "log.out": out, "optim.max_steps": 20})
    trainer = Trainer(cfg)
    times, step = [], trainer._train_step
    workers_peak = {}

    def timed(x, lmbda):
        metrics = step(x, lmbda)
        times.append(time.perf_counter() - t0)
        it = trainer.batches._iter
        for w in getattr(it, "_workers", []):  # the workers' peaks, while they live
            workers_peak[w.pid] = vm_hwm_mb(str(w.pid))
        return metrics

    trainer._train_step = timed
    trainer.run()
    return {"first_step_s": times[0], "total_s": time.perf_counter() - t0, "peak_rss_mb": vm_hwm_mb(),
            "workers": trainer.workers, "worker_peak_mb": max(workers_peak.values(), default=0.0)}


def driver_index(listing: str) -> dict:
    import warnings

    from pacp_training.data import index_images

    before = vm_hwm_mb()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every line must be indexed
        index = index_images(listing, min_side=64)
    seconds = time.perf_counter() - t0
    return {"entries": len(index), "nbytes": index.nbytes, "build_s": seconds, "rss_before_mb": before,
            "peak_rss_mb": vm_hwm_mb()}


def driver_steps(cid22: str, out: str, arm: str, steps: str, warm: str) -> dict:
    """Steps per second over steps ``warm`` + 1 to ``steps``; ``arm``: "memory" (the in-memory path), else the
    workers, with the default cache of decoded images, or without one ("1-nocache")."""
    steps, warm = int(steps), int(warm)
    import torch

    torch.set_num_threads(1)
    from pacp_training.config import load_config
    from pacp_training.data import MemoryImages
    from pacp_training.train import Trainer

    class InMemory(Trainer):
        """Every image decoded before the first step; crops cut in the training process."""

        def _load_images(self) -> None:
            super()._load_images()
            index = self.train_images
            if not isinstance(index, MemoryImages):
                self.train_images = MemoryImages([torch.from_numpy(index.read(i)).permute(2, 0, 1).contiguous()
                                                  for i in range(len(index))])

    overrides = {"data.train": cid22, "data.val": "", "log.out": out, "optim.max_steps": steps,
                 "optim.warmup_steps": 0}
    cfg = load_config(REPO / "configs" / "default.yaml", overrides, phases="27")
    if arm == "memory":
        trainer = InMemory(cfg, workers=0)
    else:
        workers, _, nocache = arm.partition("-")
        trainer = Trainer(cfg, workers=int(workers), **({"cache_mb": 0} if nocache else {}))
    ends, waits, step, next_batch = [], [], trainer._train_step, trainer._next_batch

    def timed(x, lmbda):
        metrics = step(x, lmbda)
        ends.append(time.perf_counter())
        return metrics

    def waited():
        t0 = time.perf_counter()
        batch = next_batch()
        waits.append(time.perf_counter() - t0)
        return batch

    trainer._train_step, trainer._next_batch = timed, waited
    trainer.run()
    return {"steps_per_s": (len(ends) - warm) / (ends[-1] - ends[warm - 1]),
            "wait_ms": 1e3 * statistics.mean(waits[warm:len(ends)])}


def measure(kind: str, *args) -> dict:
    """One driver in a fresh process (OMP_NUM_THREADS=1), its JSON result."""
    proc = subprocess.run([sys.executable, __file__, "--driver", kind, *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"{kind} {args}: failed\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def part_first_steps(tmp: Path) -> dict:
    print("\n1. pacp train --config configs/smoke.yaml --max-steps 20 --train-data FOLDER (default workers)")
    listing = tmp / "3000" / "list50000.txt"
    listing.write_text("".join(f"{k % 3000:05d}.jpg\n" for k in range(50_000)))
    sources = {150: tmp / "150", 3000: tmp / "3000", 50000: listing}
    first = {n: measure("first", source, tmp / f"run{n}") for n, source in sources.items()}
    for n, r in first.items():
        what = "images" if n < 50000 else "lines of a list (the 3,000 JPEGs over and over)"
        print(f"  {n:6,d} {what}: peak RSS {r['peak_rss_mb']:7.1f} MB (each of {r['workers']} worker(s) "
              f"{r['worker_peak_mb']:.1f} MB), first step at {r['first_step_s']:5.2f} s, 20 steps {r['total_s']:5.2f} s")
    slope_rss = (first[3000]["peak_rss_mb"] - first[150]["peak_rss_mb"]) / 2850
    slope_first = (first[3000]["first_step_s"] - first[150]["first_step_s"]) / 2850
    first["50000_extrapolated"] = e = {"peak_rss_mb": first[3000]["peak_rss_mb"] + slope_rss * 47000,
                                       "first_step_s": first[3000]["first_step_s"] + slope_first * 47000}
    print(f"  50,000 images (straight line through the two): peak RSS {e['peak_rss_mb']:.1f} MB, "
          f"first step at {e['first_step_s']:.2f} s")
    print(f"  3,000 - 150: {first[3000]['peak_rss_mb'] - first[150]['peak_rss_mb']:+.1f} MB, "
          f"{first[3000]['total_s'] - first[150]['total_s']:+.2f} s for the 20 steps")
    return first


def part_index(tmp: Path) -> dict:
    print("\n2. The index of a 1,000,000-line list (the 3,000 JPEGs named over and over)")
    listing = tmp / "3000" / "million.txt"
    with open(listing, "w") as f:
        for k in range(1_000_000):
            f.write(f"{k % 3000:05d}.jpg\n")
    r = measure("index", listing)
    print(f"  {r['entries']:,d} entries: {r['nbytes'] / 1e6:.1f} MB of arrays, RSS {r['rss_before_mb']:.1f} -> "
          f"{r['peak_rss_mb']:.1f} MB at its peak, built in {r['build_s']:.1f} s "
          f"({r['build_s'] / r['entries'] * 1e6:.0f} µs a line: the header read)")
    return r


def part_steps(cid22: str, tmp: Path, rounds_: int, steps: int, warm: int) -> dict:
    print(f"\n3. Steps per second on CID22 train, default recipe's phase 27 (N = 128, batch 8 of 128x128, fp32, "
          f"1 thread), steps {warm + 1} to {steps}, {rounds_} interleaved rounds")
    arms = ["memory", "0", "1", "2", "1-nocache"]
    rounds = {arm: [] for arm in arms}
    for _ in range(rounds_):
        for arm in arms:
            rounds[arm].append(measure("steps", cid22, tmp / f"steps-{arm}", arm, steps, warm))
    base = statistics.median(r["steps_per_s"] for r in rounds["memory"])
    for arm in arms:
        rates = [r["steps_per_s"] for r in rounds[arm]]
        median = statistics.median(rates)
        name = {"memory": "in memory", "1-nocache": "1 worker, no cache"}.get(arm, f"{arm} worker(s)")
        print(f"  {name:18s}: {median:.3f} steps/s (median of {', '.join(f'{v:.3f}' for v in rates)}), "
              f"{median / base:.3f}x the in-memory path; the step waits "
              f"{statistics.median(r['wait_ms'] for r in rounds[arm]):.1f} ms for its batch (median)")
    return rounds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cid22", default=str(REPO.parent / "shared" / "data" / "cid22" / "train"))
    p.add_argument("--tmp", default="/tmp/pacp_bench_data")
    p.add_argument("--json", help="write the figures here too")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the steps-per-second arms")
    p.add_argument("--parts", default="123", help="which of the three measurements to run, e.g. 3")
    p.add_argument("--steps", type=int, default=80, help="steps of each steps-per-second run")
    p.add_argument("--warm", type=int, default=40, help="its first steps, left out of the figure (the cache fills)")
    p.add_argument("--driver", nargs="+", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.driver:
        kind, *rest = args.driver
        drivers = {"first": driver_first_steps, "index": driver_index, "steps": driver_steps}
        print(json.dumps(drivers[kind](*rest)))
        return
    tmp = Path(args.tmp)
    if tmp.exists():
        raise SystemExit(f"{tmp} exists: give another --tmp (this script deletes it at the end)")
    results: dict = {"cpus": os.cpu_count(), "load_average_at_start": os.getloadavg()}
    try:
        tmp.mkdir(parents=True)
        if "1" in args.parts or "2" in args.parts:
            t0 = time.perf_counter()
            paths = make_jpegs(Path(args.cid22), tmp / "3000", 3000)
            (tmp / "150").mkdir()
            for path in paths[:150]:
                os.link(path, tmp / "150" / path.name)
            print(f"3,000 JPEGs of 512x384 from {args.cid22} in {time.perf_counter() - t0:.1f} s")
        if "1" in args.parts:
            results["first_steps"] = part_first_steps(tmp)
        if "2" in args.parts:
            results["index_1m"] = part_index(tmp)
        if "3" in args.parts:
            results["steps_per_s"] = part_steps(args.cid22, tmp, args.rounds, args.steps, args.warm)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    results["load_average_at_end"] = os.getloadavg()
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
