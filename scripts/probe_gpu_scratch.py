"""The first steps of configs/gpu_scratch.yaml on this CPU, and from them an ESTIMATE of its steps and hours on
one H100 (no GPU has run it).

    nice -n 10 .venv/bin/python scripts/probe_gpu_scratch.py [--steps 40] [--threads 1] [--json OUT.json]

Measures, in this run: the recipe's first ``--steps`` steps from scratch (its batch of 16 crops of
256x256, the CPU's fp32; validation on 4 CID22 val images at 3 λ before and after), their loss, rate and
PSNR and the seconds per step; the floating-point operations of one training step
(``torch.utils.flop_counter``: convolutions and matrix products, forward and backward); the PyTorch
operators one step dispatches (``torch.profiler``, outermost ones: each is at least one GPU kernel); the
seconds one DataLoader worker takes to cut a batch. Then prints the ESTIMATE, the slowest of three
bounds, each a measured figure and an assumption: compute (the FLOPs at 10 % to 30 % of an H100's dense
bf16 peak, 989 TFLOP/s SXM), dispatch (the operators at 5 to 10 µs each, eager PyTorch's launch cost),
data (15 workers of a 16-CPU machine at this CPU's measured speed per batch).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
H100_BF16_DENSE_TFLOPS = 989.4
ASSUMED_UTILISATION = (0.10, 0.30)
ASSUMED_US_PER_OPERATOR = (10.0, 5.0)
ASSUMED_WORKERS = 15


def step_flops(trainer) -> float:
    """FLOPs of one training step's forward and backward (the R-D loss) on the trainer's next batch."""
    from torch.utils.flop_counter import FlopCounterMode

    from pacp_training.losses import rate_distortion_loss

    x, lmbda = trainer._next_batch()
    with FlopCounterMode(display=False) as counter:
        out = trainer._forward(x, lmbda, None)
        rate_distortion_loss(out, x, lmbda, trainer.cfg.optim.distortion)["loss"].backward()
    trainer.model.zero_grad(set_to_none=True)
    return float(counter.get_total_flops())


def operators_per_step(trainer) -> int:
    """PyTorch operators one training step dispatches, the outermost ones (on a small batch: the count does not
    depend on its size)."""
    from torch.profiler import ProfilerActivity, profile

    x, lmbda = trainer._next_batch()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        trainer._train_step(x[:2, :, :64, :64].contiguous(), lmbda[:2])
    return sum(1 for e in prof.events() if e.name.startswith("aten::")
               and (e.cpu_parent is None or not e.cpu_parent.name.startswith("aten::")))


def batch_seconds(trainer, batches: int = 5) -> float:
    """Seconds to cut one batch of crops in one process (what each DataLoader worker does)."""
    from pacp_training.data import CropReader

    reader = CropReader(trainer.train_images, trainer.cfg.data.crop)
    plans = [trainer.batches.planner.plan(trainer.cfg.optim.batch_size) for _ in range(batches)]
    t0 = time.perf_counter()
    for plan in plans:
        reader[plan]
    return (time.perf_counter() - t0) / batches


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default="/tmp/pacp_probe_gpu_scratch")
    p.add_argument("--json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    from pacp_training.config import load_config
    from pacp_training.train import Trainer, rd_cost, validate

    cfg = load_config(REPO / "configs" / "gpu_scratch.yaml",
                      {"log.out": args.out, "optim.max_steps": args.steps, "data.val_max_images": 4,
                       "log.val_lmbdas": 3, "log.val_every": 10**6, "log.log_every": 10})
    trainer = Trainer(cfg)
    lmbdas = trainer.val_lmbdas
    before = validate(trainer.model, trainer.val_images, lmbdas)
    record, step = [], trainer._train_step

    def recorded(x, lmbda):
        t0 = time.perf_counter()
        metrics = step(x, lmbda)
        record.append({"s": time.perf_counter() - t0, **(metrics or {})})
        return metrics

    trainer._train_step = recorded
    trainer.run()
    trainer._train_step = step  # the operator count's step below is not one of the run's
    after = validate(trainer.model, trainer.val_images, lmbdas)
    seconds = statistics.median(r["s"] for r in record[1:])
    flops = step_flops(trainer)
    data_s = batch_seconds(trainer)
    operators = operators_per_step(trainer)
    o = cfg.optim
    tenth = max(1, len(record) // 10)
    first, last = record[:tenth], record[-tenth:]

    def mean(rows, key):
        return sum(r[key] for r in rows) / len(rows)

    print(f"configs/gpu_scratch.yaml, first {len(record)} steps on this CPU ({args.threads} thread(s), fp32, "
          f"{trainer.workers} worker(s)), batch {o.batch_size} of {cfg.data.crop}x{cfg.data.crop}:")
    print(f"  training loss {mean(first, 'loss'):.2f} over steps 1-{tenth} -> {mean(last, 'loss'):.2f} over the last "
          f"{tenth}; bpp {mean(first, 'bpp'):.3f} -> {mean(last, 'bpp'):.3f}; "
          f"MSE {mean(first, 'mse'):.5f} -> {mean(last, 'mse'):.5f}")
    for lmbda in lmbdas:
        b, a = before[lmbda], after[lmbda]
        print(f"  val λ {lmbda:.4g}: {b['bpp']:.3f} bpp / {b['psnr']:.2f} dB at step 0 -> "
              f"{a['bpp']:.3f} bpp / {a['psnr']:.2f} dB at step {trainer.step}")
    print(f"  validation R-D cost {rd_cost(before):.4f} -> {rd_cost(after):.4f}")
    print(f"  {seconds:.2f} s a step (median), {flops / 1e9:.1f} GFLOP a step (forward + backward), "
          f"{flops / seconds / 1e9:.1f} GFLOP/s achieved; one worker cuts a batch in {data_s:.3f} s")
    print(f"  {operators:,d} PyTorch operators a step")
    full = load_config(REPO / "configs" / "gpu_scratch.yaml").optim.max_steps
    bounds = {
        "compute": [u * H100_BF16_DENSE_TFLOPS * 1e12 / flops for u in ASSUMED_UTILISATION],
        "dispatch": [1e6 / (operators * us) for us in ASSUMED_US_PER_OPERATOR],
        "data": [ASSUMED_WORKERS / data_s] * 2,
    }
    print("ESTIMATE for one H100, not measured: steps/s under each bound (low-high assumption)")
    for name, (lo, hi) in bounds.items():
        print(f"  {name:8s}: {lo:8.1f}-{hi:8.1f} steps/s")
    rates = [min(b[k] for b in bounds.values()) for k in (0, 1)]
    print(f"  the slowest: {rates[0]:.1f}-{rates[1]:.1f} steps/s, {full:,d} steps in {full / rates[1] / 3600:.1f}-"
          f"{full / rates[0] / 3600:.1f} h (validation and checkpoints apart)")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "steps": len(record), "threads": args.threads, "s_per_step": seconds, "flops_per_step": flops,
            "worker_batch_s": data_s, "operators_per_step": operators, "loss_first": mean(first, "loss"), "loss_last": mean(last, "loss"),
            "val_before": {str(k): v for k, v in before.items()}, "val_after": {str(k): v for k, v in after.items()},
            "h100_bounds_steps_per_s": bounds, "h100_steps_per_s_estimate": rates, "max_steps": full}, indent=1) + "\n")


if __name__ == "__main__":
    main()
