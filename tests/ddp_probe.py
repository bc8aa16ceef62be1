"""A torchrun worker for tests/test_training.py: ``pacp train`` (the CLI's own entry point) with a
recorder around the trainer, for the tests of DistributedDataParallel training.

    python -m torch.distributed.run --standalone --nproc_per_node 2 tests/ddp_probe.py RECORD_DIR train ...

Each process writes ``RECORD_DIR/rank{R}.pt``: per step, the crops and λ it trained on and the step's
loss (the global batch's mean); after the run, its model's parameters and buffers and its step. Process 0
also keeps a copy of each training checkpoint it writes, ``RECORD_DIR/checkpoint-{STEP}.pt``. Nothing of
this is in the trainer itself.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import torch

import pacp_training.train as train_module
from pacp_cli.main import main

record_dir = Path(sys.argv[1])
record: dict = {"x": [], "lmbda": [], "loss": []}
Trainer = train_module.Trainer
train_step, run, save = Trainer._train_step, Trainer.run, Trainer.save


def recorded_step(self, x, lmbda):
    metrics = train_step(self, x, lmbda)
    if metrics is not None:
        record["x"].append(x.cpu().clone())
        record["lmbda"].append(lmbda.cpu().clone())
        record["loss"].append(metrics["loss"])
    return metrics


def recorded_run(self):
    path = run(self)
    record.update(rank=self.rank, world=self.world, step=self.step,
                  state={k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()})
    torch.save(record, record_dir / f"rank{self.rank}.pt")
    return path


def recorded_save(self):
    save(self)
    if self.rank == 0:
        shutil.copy(self.out / train_module.CHECKPOINT_NAME, record_dir / f"checkpoint-{self.step}.pt")


Trainer._train_step, Trainer.run, Trainer.save = recorded_step, recorded_run, recorded_save
sys.exit(main(sys.argv[2:]))
