"""``pacp train``: argument parsing for :mod:`pacp_training.train`, and ``--nproc``, which launches it on
several processes through torchrun's elastic agent."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from pacp_codec.errors import ConfigError
from pacp_codec.precision import PRECISION_CHOICES


def add_arguments(p: argparse.ArgumentParser) -> None:
    forwarded = []  # what a worker launched by --nproc gets: every option given, but --nproc

    def option(*flags, **kwargs) -> None:
        forwarded.append(p.add_argument(*flags, **kwargs))

    option("--config", required=True, help="training config (YAML), e.g. configs/default.yaml")
    option("--out", help="output folder (overrides log.out)")
    option("--phases", metavar="N|A:B",
           help="run only these phases of a config with phases (from 1, both ends included; "
                "A: to the last, :B from the first), e.g. 27, or 18:20")
    option("--max-steps", type=int,
           help="steps of each phase run (overrides optim.max_steps, or each selected phase's steps)")
    option("--train-data", nargs="+", metavar="SOURCE",
           help="training images (overrides data.train): folders (read recursively), image files, videos or "
                "lists of images (one path a line, relative to the list), one or several")
    option("--val-data", nargs="+", metavar="SOURCE", help="validation images, the same kinds (overrides data.val)")
    option("--resume", metavar="CKPT",
           help="continue from a training checkpoint (OUT/checkpoint.pt), in the phase and at the step it saved "
                "(also with another number of processes)")
    option("--init", metavar="MODEL",
           help="start the first phase run from these weights (fine-tuning, or continuing a recipe); step 0")
    option("--threads", type=int, help="CPU threads for PyTorch, in each process (default: PyTorch's choice; "
                                       "1 in each process that --nproc or torchrun starts)")
    option("--precision", choices=PRECISION_CHOICES,
           help="arithmetic of the transforms (overrides optim.precision; auto: bf16 where the "
                "CPU has AMX or AVX512-BF16 or on a GPU, else fp32)")
    option("--workers", type=int, metavar="N",
           help="DataLoader processes decoding the crops ahead of each step, per training process (0: in the "
                "training process; default: the CPUs per training process less one, at most 8)")
    option("--cache-mb", type=float, metavar="MB",
           help="decoded images each process that cuts crops keeps, least recently used out first "
                "(default 192: CID22's 209 training images take 164)")
    option("--device", choices=("auto", "cpu", "cuda"), default=None,
           help="where to train (default auto: this process's GPU where PyTorch sees one, else the CPU)")
    option("--compile", action="store_true", help="compile the training pass with torch.compile")
    option("--print-config", action="store_true",
           help="print the resolved config (after 'extends' and these overrides) as YAML and exit")
    p.add_argument("--nproc", type=int, metavar="N",
                   help="train on N processes of this machine (one GPU each where there are GPUs, NCCL; else CPU "
                        "processes, gloo): launches torchrun's elastic agent with a standalone rendezvous on "
                        "localhost; optim.batch_size is per process. Under torchrun, leave it out")
    p.set_defaults(forwarded=forwarded)


def worker_arguments(args: argparse.Namespace) -> list[str]:
    """The command line of ``pacp train`` that gave ``args``, without ``--nproc``."""
    argv = []
    for action in args.forwarded:
        value = getattr(args, action.dest)
        if value is None or value is False:
            continue
        argv += [action.option_strings[-1]] + ([] if value is True else list(map(str, value))
                                              if isinstance(value, list) else [str(value)])
    return argv


def launch(args: argparse.Namespace) -> int:
    """``pacp train`` on ``args.nproc`` processes: torchrun's elastic agent in this process, its workers
    ``python -m pacp_cli train`` with the same arguments but ``--nproc``; the exit status of the first that
    failed (its own message is above), else 0."""
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.run import get_args_parser
    from torch.distributed.run import run as torchrun

    if args.threads:
        os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))  # else torchrun sets 1, and says so
    launcher = get_args_parser().parse_args(
        ["--standalone", "--nnodes", "1", "--nproc_per_node", str(args.nproc), "-m", "pacp_cli", "train",
         *worker_arguments(args)])
    try:
        torchrun(launcher)
    except ChildFailedError as exc:
        rank, failure = exc.get_first_failure()
        code = failure.exitcode
        print(f"pacp train: process {rank} of {args.nproc} ended with exit status {code}"
              f"{'' if code > 0 else ' (a signal)'}; the others were stopped", file=sys.stderr)
        return code if code > 0 else 1
    return 0


def _sources(given: list[str] | None) -> str | list[str] | None:
    """``--train-data``/``--val-data``: one source as the config gives one, several as a list."""
    return given[0] if given and len(given) == 1 else given


def run(args: argparse.Namespace) -> int:
    import torch

    from pacp_training.config import load_config
    from pacp_training.train import BEST_MODEL_NAME, Trainer

    if args.nproc is not None:
        if args.nproc < 1:
            raise ConfigError(f"--nproc must be a positive number of processes, got {args.nproc}")
        if "WORLD_SIZE" in os.environ:
            raise ConfigError("--nproc launches torchrun: under torchrun (WORLD_SIZE is set), leave it out")
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = load_config(
        args.config,
        {
            "log.out": args.out, "optim.max_steps": args.max_steps,
            "data.train": _sources(args.train_data), "data.val": _sources(args.val_data),
            "optim.precision": args.precision,
        },
        phases=args.phases,
    )
    if args.print_config:
        print(cfg.to_yaml(), end="")
        return 0
    if args.nproc is not None and args.nproc > 1:  # the config's errors are found above, before any process starts
        for flag, path in (("--resume", args.resume), ("--init", args.init)):
            if path and not Path(path).is_file():
                raise ConfigError(f"{flag} {path}: no such file")
        return launch(args)
    trainer = Trainer(cfg, resume=args.resume, init=args.init, workers=args.workers, device=args.device or "auto",
                      compile=args.compile, **({} if args.cache_mb is None else {"cache_mb": args.cache_mb}))
    try:
        path = trainer.run()
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    if trainer.rank == 0:
        print(f"model written to {path} (last step)")
        if trainer.best is not None:
            print(f"lowest validation R-D cost {trainer.best['rd_cost']:.4f} at step {trainer.best['step']}: "
                  f"{Path(trainer.cfg.log.out) / BEST_MODEL_NAME}")
    return 0
