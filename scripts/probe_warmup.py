#!/usr/bin/env python
"""What a fresh optimiser's first steps do to a trained model, with and without a warm-up.

    .venv/bin/python scripts/probe_warmup.py [--config configs/gpu.yaml] [--init MODEL]
        [--train-data DIR] [--val-data DIR] [--warmups 0 300] [--steps 1 10 100 300] [--lr LR]

Starts a run from trained weights (``--init``, default the shipped model) once
per ``--warmups`` value (``optim.warmup_steps``; the rest of the recipe is the
config's, ``--lr`` aside, with no learning-rate step), takes up to the largest
``--steps`` optimiser steps, and prints the validation bpp / PSNR (rounded
latent, as :func:`pacp_training.train.validate`) at two λ on the first
``--val-images`` validation images before the first step and after each of
``--steps``. Every arm draws the same crops and λ (the config's seed). Adam's
first step moves each weight by about the learning rate whatever its
gradient; the README ("Training") gives what that cost the shipped model and
how fast it recovered.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def probe(args: argparse.Namespace, warmup: int) -> None:
    from pacp_training.config import load_config
    from pacp_training.train import Trainer, validate

    overrides = {"optim.warmup_steps": warmup, "optim.lr": args.lr,
                 "optim.max_steps": 10**9,  # so that no learning-rate milestone falls within the probe
                 "optim.batch_size": args.batch, "log.out": args.out,
                 "data.train": args.train_data, "data.val": args.val_data}
    trainer = Trainer(load_config(args.config, overrides), init=args.init)
    images, lmbdas = trainer.val_images[:args.val_images], args.lmbdas

    def score(step: int) -> str:
        r = validate(trainer.model, images, lmbdas)
        return f"warm-up {warmup:5d}  step {step:5d}  " + "  ".join(
            f"λ {lm:g}: {r[lm]['bpp']:.3f} bpp {r[lm]['psnr']:.2f} dB" for lm in lmbdas)

    print(score(0), flush=True)
    trainer.model.train()
    for step in range(1, max(args.steps) + 1):
        x, lmbda = trainer.crops.batch(args.batch), trainer._sample_lmbdas(args.batch)
        trainer.step = step - 1
        trainer._train_step(x, lmbda)
        if step in args.steps:
            print(score(step), flush=True)
            trainer.model.train()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/gpu.yaml", help="training recipe (default: configs/gpu.yaml)")
    p.add_argument("--init", default="pacp_codec/pretrained/mae_default.safetensors", help="trained weights")
    p.add_argument("--train-data", default="../shared/data/cid22/train")
    p.add_argument("--val-data", default="../shared/data/cid22/val")
    p.add_argument("--val-images", type=int, default=4)
    p.add_argument("--lmbdas", type=float, nargs="+", default=[0.0058, 0.18])
    p.add_argument("--warmups", type=int, nargs="+", default=[0, 300])
    p.add_argument("--steps", type=int, nargs="+", default=[1, 10, 100, 300])
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, help="learning rate (default: the config's)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default="/tmp/pacp_probe_warmup", help="scratch folder (nothing is saved there)")
    args = p.parse_args(argv)
    if min(args.steps) < 1 or args.val_images < 1 or min(args.warmups) < 0:
        p.error("--steps and --val-images must be positive, --warmups non-negative")
    import torch

    torch.set_num_threads(args.threads)
    for warmup in args.warmups:
        probe(args, warmup)
    return 0


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
