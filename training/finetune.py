"""RSU fine-tuning (``pacp finetune``): adapt a model to one camera from a few of its frames, and code the adaptation.

The paper's appendix "Fine-tuning Phase": a vehicle sends a few uncompressed
frames to a roadside unit, which fine-tunes the modulated autoencoder on them;
later frames of that camera are coded with the adapted model. Here:

* the training is the multi-λ training of :class:`~pacp_training.train.Trainer`
  (λ log-uniform over the base's whole range, so the adapted model stays
  variable-rate), started from BASE, for a number of steps or a wall-clock
  budget, on random crops of the frames;
* only the parameters of the chosen sets adapt
  (:data:`pacp_codec.update.PARAMETER_SETS`: all, encoder, decoder,
  modulation, entropy, or a union); every other weight stays bit-identical;
* the adapted parameters train on the update's quantisation grid
  (:mod:`pacp_codec.update`): each step's forward uses ``BASE + step · round((θ - BASE) / step)``
  with a straight-through gradient into the continuous θ, and the model
  written is that grid point, so the model evaluated is the one the update
  reproduces;
* when BASE has causal-context tables (``BASE_context.safetensors``), their
  CDFs are refitted on the adapted model's symbols of the frames, the base's
  pmfs weighing as ``context_prior`` symbols, each kept where it saves at
  least ``context_min_saving`` bits per entry (:mod:`pacp_training.context_adapt`;
  the rest of the tables' structure is the base's), and written as
  ``OUT/model_context.safetensors`` with the adapted model's id; the update
  carries them;
* ``OUT/model.safetensors`` is the adapted model, ``OUT/model_lut.json`` its
  λ table measured on the adaptation frames (so ``--ratio``/``--bpp`` work with
  ``--checkpoint OUT/model.safetensors``), ``OUT/update.pacpu`` the coded
  update (with that table in it), ``OUT/finetune.json`` what was done and
  what it cost, ``OUT/tb`` the TensorBoard log.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch.func import functional_call
from tqdm import tqdm

from pacp_codec.checkpoint import load_model, model_id
from pacp_codec.context import ContextTables, context_path
from pacp_codec.context_file import load_tables, save_tables
from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.fileio import atomic_write_text, recorded_path
from pacp_codec.image import check_size, list_images, load_image
from pacp_codec.lambda_table import MIN_GAIN_DB_PER_BPP, default_table_path
from pacp_codec.models import STRIDE, ModulatedAutoencoder
from pacp_codec.schema import validate
from pacp_codec.update import (
    DEFAULT_RELATIVE_STEP,
    DEFAULT_SMALL_STEP,
    UPDATE_NAME,
    adapted_names,
    UpdateError,
    apply_update,
    decode_update,
    dequantize,
    encode_update,
    fresh_copy,
    make_update,
    parse_sets,
    quantization_steps,
    quantize,
    read_update,
    write_update,
)

from .config import Phase, Sections, TrainConfig, _validate
from .context_adapt import DEFAULT_MIN_SAVING, DEFAULT_PRIOR, adapt_tables
from .data import MemoryImages
from .frames import VIDEO_SUFFIXES, read_frames
from .train import MODEL_NAME, Trainer

#: What ``pacp finetune`` writes in its folder beside the model, its table and the update.
SUMMARY_NAME = "finetune.json"
#: The step limit of a run given only a time budget.
UNLIMITED_STEPS = 10**9


@dataclass
class FineTuneSettings:
    """How ``pacp finetune`` trains; the defaults are the command's."""

    adapt: list[str] = field(default_factory=lambda: ["all"])  # parameter sets (pacp_codec.update.PARAMETER_SETS)
    steps: int | None = None  # optimiser steps (None: until the budget; neither: DEFAULT_STEPS)
    budget_s: float | None = None  # wall-clock seconds of training (the loop; the λ table and coding come after)
    crop: int = 256
    batch_size: int = 4
    lr: float = 5e-5
    #: the entropy model's densities learn at this rate (on the same schedule): a camera's latents fit
    #: them far from the base's, and Adam moves each weight by about its learning rate a step
    entropy_lr: float = 5e-3
    aux_lr: float = 1e-2  # its quantiles (the auxiliary loss), which follow the densities
    warmup_steps: int = 20  # a fresh Adam's first steps move every weight by about lr: ramp them in
    lr_milestones: list = field(default_factory=lambda: [0.8])  # fractions of the steps or of the budget
    relative_step: float = DEFAULT_RELATIVE_STEP  # the update's step for large tensors, relative to their RMS
    small_step: float = DEFAULT_SMALL_STEP  # the update's (absolute) step for every other tensor
    quantization: str = "mixed"  # the decoder sees the rounded latent (straight-through), as when coding
    precision: str = "fp32"
    seed: int = 0
    lut_points: int = 16  # λ grid of the rebuilt λ table
    #: the rebuilt table's cut, dB per bpp (pacp_codec.lambda_table.efficient_points; None: judge the rate alone)
    lut_min_gain: float | None = MIN_GAIN_DB_PER_BPP
    log_every: int = 10
    context_prior: float = DEFAULT_PRIOR  # pseudo-counts of the base's pmf in each refitted context CDF
    context_min_saving: float = DEFAULT_MIN_SAVING  # bits per CDF entry a refitted CDF must save on the frames


DEFAULT_STEPS = 500


def load_frames(source: str | os.PathLike, count: int, start: int = 0, every: int = 1) -> tuple[list[np.ndarray], list[str]]:
    """Frames ``start``, ``start + every``, ... (``count`` of them) of a video file or of a folder of frames
    (its images in name order), as (H, W, 3) uint8 arrays, with a name for each.

    Raises :class:`~pacp_codec.errors.ImageError` for a video that cannot be opened, a source with fewer
    frames than asked, and frames of different sizes; :class:`ConfigError` for a bad selection.
    """
    source = Path(source)
    if count < 1 or start < 0 or every < 1:
        raise ConfigError(f"need --num-frames >= 1, --start >= 0 and --every >= 1, got {count}, {start}, {every}")
    if source.is_dir():
        files = list_images(source)[start::every]
        if len(files) < count:
            raise ImageError(f"{source}: has {len(files)} frame(s) from --start {start} every {every}, "
                             f"fewer than the {count} asked for")
        frames = [load_image(f) for f in files[:count]]
        names = [f.name for f in files[:count]]
    elif source.exists() or source.suffix.lower() in VIDEO_SUFFIXES:
        by_index = read_frames(source, start, every, count)
        names = [f"{source.name}#{i}" for i in sorted(by_index)]
        frames = [by_index[i] for i in sorted(by_index)]
    else:
        raise ImageError(f"{source}: no such video file or folder of frames")
    sizes = {f.shape[:2] for f in frames}
    if len(sizes) > 1:
        listed = ", ".join(f"{n} is {f.shape[1]}x{f.shape[0]}" for n, f in zip(names, frames))
        raise ImageError(f"{source}: frames of different sizes ({listed}); one camera's frames have one size")
    h, w = frames[0].shape[:2]
    check_size(w, h, str(source))
    return frames, names


def quantized_ste(theta: torch.Tensor, base: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
    """``base + step · round((theta - base) / step)`` with a straight-through gradient (d/dθ = 1)."""
    scaled = (theta - base) / step
    return base + step * (scaled + (torch.round(scaled) - scaled).detach())


class FineTuner(Trainer):
    """The trainer of ``pacp finetune``: the base's λ range, the chosen parameters only, on the update's grid.

    It changes four of :class:`Trainer`'s extension points: the parameters optimised
    (:meth:`_parameter_groups`), the training pass (:meth:`_forward`, on the grid),
    the model validated and written (:meth:`_eval_model`, the grid point) and the
    data (:meth:`_load_images`, frames in memory); and writes no training
    checkpoint (:meth:`save`).
    """

    def __init__(self, base_path: str | os.PathLike, frames: list[np.ndarray], out: str | os.PathLike,
                 settings: FineTuneSettings, source: str = "frames") -> None:
        self.settings = s = settings
        self.base_path = Path(base_path)
        base, _ = load_model(self.base_path)
        self.base = base
        self.sets = parse_sets(s.adapt)
        self.names = adapted_names(base, self.sets)
        self.steps = quantization_steps(base, self.names, s.relative_step, s.small_step)
        self.frames = frames
        h, w = frames[0].shape[:2]
        if min(h, w) < s.crop:
            raise ConfigError(f"--crop {s.crop} is larger than the frames ({w}x{h})")
        if s.crop % STRIDE:
            raise ConfigError(f"--crop must be a multiple of {STRIDE}, got {s.crop}")
        steps = s.steps if s.steps is not None else (UNLIMITED_STEPS if s.budget_s is not None else DEFAULT_STEPS)
        lo, hi = base.lmbda_range
        settings = validate(Sections, {
            "data": {"train": source, "val": "", "crop": s.crop},
            "optim": {"seed": s.seed, "batch_size": s.batch_size, "max_steps": steps, "lr": s.lr, "aux_lr": s.aux_lr,
                      "lr_milestones": list(s.lr_milestones), "warmup_steps": min(s.warmup_steps, steps - 1),
                      "lmbdas": [lo, hi], "quantization": s.quantization, "precision": s.precision},
            "log": {"out": str(out), "log_every": s.log_every, "val_every": UNLIMITED_STEPS, "ckpt_every": UNLIMITED_STEPS},
        })
        phase = Phase(model=base.config, start_model=base.config, data=settings.data, optim=settings.optim,
                      log=settings.log, number=1, source="pacp finetune")
        _validate(phase)
        cfg = TrainConfig(model=phase.model, data=phase.data, optim=phase.optim, log=phase.log, source=phase.source,
                          phases=[phase])
        super().__init__(cfg, init=str(self.base_path), budget_s=s.budget_s, workers=0)
        self.provenance = {"base": recorded_path(self.base_path), "base_model_id": model_id(base).hex(),
                           "adapted_sets": self.sets, "update_steps": {"relative": s.relative_step, "small": s.small_step},
                           "frames": source}

    # ------------------------------------------------------ extension points
    def _parameter_groups(self) -> tuple[list, list]:
        adapted = set(self.names)
        main, entropy, aux = [], [], []
        for name, p in self.model.named_parameters():
            p.requires_grad_(name in adapted)
            if name in adapted:
                group = aux if name.endswith(".quantiles") else entropy if name.startswith("entropy_bottleneck.") else main
                group.append(p)
        if not (main or entropy):
            raise ConfigError(f"the parameter set(s) {', '.join(self.sets)} hold no weight the R-D loss trains")
        groups = ([{"params": main, "lr_scale": 1.0}] if main else []) + (
            [{"params": entropy, "lr_scale": self.settings.entropy_lr / self.settings.lr}] if entropy else [])
        device = next(self.model.parameters()).device
        self._base_values = {n: t.detach().to(device) for n, t in self.base.named_parameters() if n in adapted}
        self._steps = {n: t.to(device) for n, t in self.steps.items()}
        return groups, aux

    def _forward(self, x: torch.Tensor, lmbda: torch.Tensor, rate_grad: torch.Tensor | None) -> dict:
        params = dict(self.model.named_parameters())
        grid = {n: quantized_ste(params[n], self._base_values[n], self._steps[n]) for n in self.names}
        return functional_call(self.model, grid, (x, lmbda, self.cfg.optim.quantization), {"rate_grad": rate_grad})

    def _eval_model(self) -> ModulatedAutoencoder:
        model = fresh_copy(self.model).to(next(self.model.parameters()).device)
        params = dict(model.named_parameters())
        with torch.no_grad():
            for n in self.names:
                q = quantize(params[n], self._base_values[n], self._steps[n])
                params[n].copy_(dequantize(self._base_values[n], q, self._steps[n]))
        model.set_precision(self.model.precision)
        return model.requires_grad_(False)

    def _load_images(self) -> None:
        self.train_images = MemoryImages([torch.from_numpy(np.ascontiguousarray(f)).permute(2, 0, 1).contiguous()
                                          for f in self.frames])
        self.val_images = []

    def save(self) -> None:
        """Keeps the state for a rollback, writes no training checkpoint (a fine-tuning is not resumed)."""
        self.snapshot = self._state()

    # ---------------------------------------------------------------- after
    def _adapt_context(self, model_path: Path) -> tuple[ContextTables | None, ContextTables | None]:
        """(BASE's context tables, the adapted ones written beside ``model_path``), or (None, None) if BASE has
        none (and then no stale tables stay beside ``model_path``)."""
        where = context_path(model_path)
        if not context_path(self.base_path).is_file():
            where.unlink(missing_ok=True)
            return None, None
        base_tables = load_tables(context_path(self.base_path))
        adapted, _ = load_model(model_path)
        s = self.settings
        tables = adapt_tables(base_tables, adapted, self.frames, model_id(adapted), s.context_prior, s.context_min_saving,
                              info={"base": recorded_path(context_path(self.base_path)), "frames": self.cfg.data.train})
        save_tables(tables, where)
        return base_tables, tables

    def _write_update(self, model_path: Path, table, base_tables, tables) -> tuple[dict, object]:
        """Writes the update; applies it to the base (refused unless it gives the adapted model and tables); returns
        its figures for the summary and the update."""
        adapted, _ = load_model(model_path)
        update = make_update(self.base, adapted, self.sets, self.steps,
                             {"relative": self.settings.relative_step, "small": self.settings.small_step},
                             table={"lmbdas": list(table.lmbdas), "bpps": list(table.bpps), "psnrs": list(table.psnrs)},
                             context=tables, base_context=base_tables)
        size = write_update(model_path.parent / UPDATE_NAME, update)
        read = decode_update(read_update(model_path.parent / UPDATE_NAME), self.base, base_tables)
        applied = apply_update(self.base, read)  # refuses unless it gives the adapted model
        if tables is not None and (read.context is None or read.context.coding_id != tables.coding_id):
            raise UpdateError("the update read back gives other context tables than the adapted ones")
        figures = {"update_bytes": size, "applied_model_id": model_id(applied).hex()}
        if tables is not None:
            figures |= {"update_bytes_without_tables": len(encode_update(replace(update, context=None))),
                        "context_tables": context_path(model_path).name, "context_coding_id": tables.coding_id.hex(),
                        "context": tables.info["adaptation"]}
        return figures, update

    def finish(self, model_path: Path, frame_names: list[str], threads: int | None = None) -> dict:
        """After :meth:`run`: the adapted context tables (if BASE has some), the λ table of the adapted model on the
        frames, the update (checked by applying it to the base), and ``finetune.json``; returns that summary."""
        from pacp_codec.codec import Codec
        from pacp_codec.rate_control import build_table

        out = model_path.parent
        t0 = time.perf_counter()
        base_tables, tables = self._adapt_context(model_path)
        context_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        codec = Codec.from_checkpoint(model_path, self.settings.precision)
        lmbdas = [codec.check_lmbda(float(v)) for v in np.geomspace(*codec.lmbda_range, self.settings.lut_points)]
        with tqdm(total=len(self.frames) * len(lmbdas), desc="λ table", unit="encode") as bar, warnings.catch_warnings():
            warnings.filterwarnings("ignore", "points left out of the λ table")  # dropped points are listed in the table
            table = build_table(codec, self.frames, lmbdas, progress=bar.update, min_gain=self.settings.lut_min_gain,
                                calibration={"data": "the adaptation frames", "images": frame_names},
                                checkpoint=recorded_path(model_path))
        table.save(default_table_path(model_path))
        table_s = time.perf_counter() - t0

        t0 = time.perf_counter()
        figures, update = self._write_update(model_path, table, base_tables, tables)
        code_s = time.perf_counter() - t0
        summary = {
            "base": recorded_path(self.base_path), "base_model_id": update.base_id.hex(),
            "adapted_model_id": update.adapted_id.hex(), "model": MODEL_NAME,
            "table": default_table_path(model_path).name, "update": UPDATE_NAME,
            "frames": {"source": self.cfg.data.train, "names": frame_names,
                       "size": [int(self.frames[0].shape[1]), int(self.frames[0].shape[0])]},
            "settings": asdict(self.settings) | {"threads": threads},
            "adapted_sets": self.sets, "adapted_tensors": len(self.names), "adapted_weights": update.adapted,
            "changed_weights": update.nonzero, **figures,
            "update_symbol_entropy_bytes": update.symbol_entropy_bits() / 8,
            "steps": self.step, "train_s": self.timing["wall_s"], "model_s": self.timing["model_s"],
            "s_per_step": self.timing["wall_s"] / max(self.step, 1),
            "context_s": context_s, "table_s": table_s, "update_s": code_s, "table_bpp": list(table.bpp_range),
        }
        atomic_write_text(out / SUMMARY_NAME, json.dumps(summary, indent=1) + "\n")
        return summary


def finetune(base_path: str | os.PathLike, source: str | os.PathLike, out: str | os.PathLike, count: int,
             settings: FineTuneSettings | None = None, start: int = 0, every: int = 1,
             threads: int | None = None) -> dict:
    """The whole of ``pacp finetune``: frames, training, table, update; returns the summary (``finetune.json``)."""
    settings = settings or FineTuneSettings()
    frames, names = load_frames(source, count, start, every)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    previous = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    created = not out.exists()
    try:
        described = f"{recorded_path(source)}: {', '.join(names) if len(names) <= 4 else names[0] + ' ... ' + names[-1]}"
        tuner = FineTuner(base_path, frames, out, settings, source=described)
        out.mkdir(parents=True, exist_ok=True)
        model_path = tuner.run()
        return tuner.finish(model_path, names, threads)
    except BaseException:
        if created and out.is_dir():  # a folder this call made (its TensorBoard log at most): leave nothing behind
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        torch.set_num_threads(previous)
