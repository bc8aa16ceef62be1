"""``pacp train``: argument parsing for :mod:`pacp_training.train`."""

from __future__ import annotations

import argparse
from pathlib import Path

from pacp_codec.precision import PRECISION_CHOICES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="training config (YAML), e.g. configs/default.yaml")
    p.add_argument("--out", help="output folder (overrides log.out)")
    p.add_argument("--phases", metavar="N|A:B",
                   help="run only these phases of a config with phases (from 1, both ends included; "
                        "A: to the last, :B from the first), e.g. 27, or 18:20")
    p.add_argument("--max-steps", type=int,
                   help="steps of each phase run (overrides optim.max_steps, or each selected phase's steps)")
    p.add_argument("--train-data", help="folder of training images (overrides data.train)")
    p.add_argument("--val-data", help="folder of validation images (overrides data.val)")
    p.add_argument("--resume", metavar="CKPT",
                   help="continue from a training checkpoint (OUT/checkpoint.pt), in the phase and at the step it saved")
    p.add_argument("--init", metavar="MODEL",
                   help="start the first phase run from these weights (fine-tuning, or continuing a recipe); step 0")
    p.add_argument("--threads", type=int, help="CPU threads for PyTorch (default: PyTorch's choice)")
    p.add_argument("--precision", choices=PRECISION_CHOICES,
                   help="arithmetic of the transforms (overrides optim.precision; auto: bf16 where the "
                        "CPU has AMX or AVX512-BF16 or on a GPU, else fp32)")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved config (after 'extends' and these overrides) as YAML and exit")


def run(args: argparse.Namespace) -> int:
    import torch

    from pacp_training.config import load_config
    from pacp_training.train import BEST_MODEL_NAME, Trainer

    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = load_config(
        args.config,
        {
            "log.out": args.out, "optim.max_steps": args.max_steps,
            "data.train": args.train_data, "data.val": args.val_data,
            "optim.precision": args.precision,
        },
        phases=args.phases,
    )
    if args.print_config:
        print(cfg.to_yaml(), end="")
        return 0
    trainer = Trainer(cfg, resume=args.resume, init=args.init)
    path = trainer.run()
    if trainer.rank == 0:
        print(f"model written to {path} (last step)")
        if trainer.best is not None:
            print(f"lowest validation R-D cost {trainer.best['rd_cost']:.4f} at step {trainer.best['step']}: "
                  f"{Path(trainer.cfg.log.out) / BEST_MODEL_NAME}")
    return 0
