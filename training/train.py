"""Multi-λ training of the modulated autoencoder (``pacp train``).

One model is trained for every λ in the configured range at once: each sample
of a batch gets its own λ (log-uniform over the range, or one of a discrete
set), and the loss is the λ-weighted R-D loss of each sample. Runs on one
process, or on several through ``torchrun`` (``pacp train --nproc N`` launches
it): the model is wrapped in ``DistributedDataParallel`` (NCCL on GPUs, gloo on
CPU), each process trains on its own part of every global batch, and only
process 0 validates and writes logs, checkpoints and models (docs/training.md,
"Distributed training").

A config's phases (:mod:`pacp_training.config`) run one after the other,
each from the model the one before ended with, its model changes made at its
start (revive, re-anchor, widen), with fresh optimisers and random state from
its seed. The run's folder (``log.out``) holds the training checkpoint,
which records the phase and its step; each phase's folder (``log.out`` for a
config without phases, else ``log.out/phase-NN``) holds its last and best
models and its TensorBoard log.
"""

from __future__ import annotations

import copy
import inspect
import math
import os
import random
import time
import zlib
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from pacp_codec.checkpoint import MODEL_FORMAT, check_format, load_model, load_training_state, save_model, save_training_state
from pacp_codec.errors import CheckpointError, ConfigError, PacpError
from pacp_codec.image import pad_to_multiple, to_uint8
from pacp_codec.metrics import MS_SSIM_MIN_SIDE, ms_ssim, mse, psnr_from_mse
from pacp_codec.models import STRIDE, MAEConfig, ModulatedAutoencoder
from pacp_codec.precision import resolve_precision

from .config import Phase, TrainConfig
from .data import DEFAULT_CACHE_MB, Batches, CropPlanner, default_workers, index_images, load_image_tensors
from .losses import bits_per_pixel, rate_distortion_loss
from .revive import revive
from .surgery import widen

CHECKPOINT_NAME = "checkpoint.pt"
#: What ``--device`` takes: "auto" is a GPU where PyTorch sees one, else the CPU.
DEVICES = ("auto", "cpu", "cuda")
_DDP_ARGUMENTS = inspect.signature(DistributedDataParallel.__init__).parameters
MODEL_NAME = "model.safetensors"
BEST_MODEL_NAME = "best.safetensors"


class TrainingDiverged(PacpError):
    """The loss stayed non-finite or exploding through every allowed rollback."""


def log_spaced(lo: float, hi: float, n: int) -> list[float]:
    """``n`` values from ``lo`` to ``hi``, evenly spaced in log scale."""
    if n == 1:
        return [math.sqrt(lo * hi)]
    return [math.exp(math.log(lo) + i * (math.log(hi) - math.log(lo)) / (n - 1)) for i in range(n)]


@torch.no_grad()
def validate(model: ModulatedAutoencoder, images: list[torch.Tensor], lmbdas: list[float],
             distortion: str = "mse") -> dict:
    """Per λ: mean estimated bpp (rounded latent, model likelihoods), mean PSNR and the
    mean R-D cost ``bpp + λ·D`` with the training loss's distortion ``D``
    (:func:`~pacp_training.losses.rate_distortion_loss`: 255²·MSE or 1 - MS-SSIM).

    The latent is rounded as in real coding (eval mode), so the rate is the
    entropy model's estimate of the real file size, close to it within the
    range coder's overhead; ``pacp eval`` measures real bytes.
    """
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    results = {}
    for lmbda in lmbdas:
        bpps, psnrs, costs = [], [], []
        for img in images:
            x = img[None].to(device).float().div(255.0)
            h, w = x.shape[-2:]
            padded, _ = pad_to_multiple(x, STRIDE)
            out = model(padded, lmbda)
            ref, rec = img.permute(1, 2, 0).numpy(), to_uint8(out["x_hat"][..., :h, :w].cpu())
            bpp = float(bits_per_pixel(out["likelihoods"], h * w))
            error = mse(ref, rec)
            dist = error if distortion == "mse" else 1.0 - ms_ssim(ref, rec)
            bpps.append(bpp)
            psnrs.append(psnr_from_mse(error))
            costs.append(bpp + lmbda * dist)
        results[lmbda] = {"bpp": sum(bpps) / len(bpps), "psnr": sum(psnrs) / len(psnrs),
                          "cost": sum(costs) / len(costs)}
    model.train(was_training)
    return results


def rd_cost(results: dict) -> float:
    """One figure for a validation (:func:`validate`): the geometric mean over λ of the
    R-D cost, so each λ's relative gain counts the same (the cost at the top λ is ~40x
    the lowest's). The trainer keeps the model where it is lowest."""
    return math.exp(sum(math.log(r["cost"]) for r in results.values()) / len(results))


class Trainer:
    """Owns the model, optimisers, random state and the loop; trains a config's phases in order (:meth:`run`)."""

    def __init__(self, cfg: TrainConfig, resume: str | None = None, init: str | None = None,
                 budget_s: float | None = None, workers: int | None = None, device: str = "auto",
                 compile: bool = False, cache_mb: float = DEFAULT_CACHE_MB) -> None:
        """Trains the phases ``cfg.first_phase`` to ``cfg.last_phase`` of ``cfg``.

        ``resume``: continue a run from its training checkpoint (the phase, its step and
        everything else restored). ``init``: start the first phase from the weights of a
        model file (fine-tuning, e.g. on one roadside camera's frames, or part of a recipe
        continued from a model); its architecture must be the one that phase starts from.
        ``budget_s``: a wall-clock budget for each phase's loop, in seconds (:meth:`_phase_done`).
        ``workers``: DataLoader processes that decode the crops ahead of the step, per process
        (None: :func:`~pacp_training.data.default_workers`; 0: in this process), each keeping up to
        ``cache_mb`` MB of decoded images (:class:`~pacp_training.data.CropReader`). ``device``: "cuda"
        (this process's GPU, LOCAL_RANK), "cpu", or "auto" (a GPU where there is one). ``compile``:
        the training pass through :func:`torch.compile`.
        """
        if budget_s is not None and not (math.isfinite(budget_s) and budget_s > 0):
            raise ConfigError(f"the time budget must be a positive number of seconds, got {budget_s!r}")
        #: Each phase's wall-clock budget (None: none): the phase ends at ``optim.max_steps`` or before the
        #: step that would end past the budget, whichever comes first; milestones are then fractions of either.
        self.budget_s = budget_s
        #: Extra provenance recorded in the model files written (e.g. the base of a fine-tuning).
        self.provenance: dict = {}
        self._phase_t0 = time.perf_counter()
        self.recipe = cfg
        #: Processes (torchrun's WORLD_SIZE) and this one's rank among them; 1 and 0 without torchrun.
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if budget_s is not None and self.world > 1:
            raise ConfigError("a time budget needs one process: with several, each would stop at its own step")
        if self.world > 1 and type(self)._forward is not Trainer._forward:
            # its training pass would not go through DistributedDataParallel: gradients never averaged
            raise ConfigError(f"{type(self).__name__} trains in one process only (its training pass bypasses "
                              "DistributedDataParallel)")
        if device not in DEVICES:
            raise ConfigError(f"--device must be one of {', '.join(DEVICES)}, got {device!r}")
        if device == "cuda" and not torch.cuda.is_available():
            raise ConfigError("--device cuda: PyTorch sees no CUDA GPU here")
        if workers is not None and workers < 0:
            raise ConfigError(f"--workers must be 0 or more, got {workers}")
        self.workers = default_workers(self.world) if workers is None else workers
        if not (math.isfinite(cache_mb) and cache_mb >= 0):
            raise ConfigError(f"--cache-mb must be 0 or more, got {cache_mb}")
        self.cache_mb = cache_mb
        self.compile = compile
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if device != "cpu" and torch.cuda.is_available():
            if local_rank >= torch.cuda.device_count():
                raise ConfigError(f"process {self.rank} has local rank {local_rank}, but this machine has "
                                  f"{torch.cuda.device_count()} GPU(s): at most one process per GPU")
            self.device = torch.device(f"cuda:{local_rank}")
            torch.cuda.set_device(self.device)
        else:
            self.device = torch.device("cpu")
        #: Crops and weights in channels-last layout (the layout of the GPU's convolution kernels).
        self.channels_last = self.device.type == "cuda"
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")
        #: The model wrapped in DistributedDataParallel (several processes; None in one), made per phase by _wrap.
        self.ddp: DistributedDataParallel | None = None
        #: The run's folder, which holds its training checkpoint; each phase's files are in ``cfg.log.out``.
        self.out = Path(cfg.log.out)
        self.phases = cfg.run_phases
        self.writer = None
        self.train_images, self.val_images = None, []
        self.batches: Batches | None = None
        self._loaded: dict = {}  # what the images held now were loaded for
        #: Seconds spent in run(): in all, and in the model's forward/backward/optimiser steps.
        self.timing = {"wall_s": 0.0, "model_s": 0.0, "steps": 0}
        if resume and init:
            raise CheckpointError("use either --resume (continue a run) or --init (start from weights), not both")
        if resume:
            state = load_training_state(resume)
            self._begin(self._phase_of(state, resume), state=(resume, state))
        elif init:
            self._begin(self.phases[0], *self._init_model(init, self.phases[0]))
        else:
            self._begin(self.phases[0])

    def _begin(self, phase: Phase, carried: ModulatedAutoencoder | None = None, revived=(),
               state: tuple[str, dict] | None = None) -> None:
        """Sets up ``phase``: the ``carried`` model with the phase's model changes made
        (:meth:`_change_model`; None: a fresh model), fresh optimisers, random state
        seeded from ``optim.seed``, step 0; or, with ``state``, (path, checkpoint) in this
        phase, everything as the checkpoint saved it."""
        self.cfg = phase
        o = phase.optim
        torch.manual_seed(o.seed)  # identical initial weights and model changes on every process
        if carried is None:
            model = ModulatedAutoencoder(phase.model)
        else:
            model, revived = self._change_model(carried.cpu(), phase, revived)
        self.model = model.to(self.device, memory_format=torch.channels_last if self.channels_last else None)
        self.model.set_precision(resolve_precision(o.precision, self.device.type))
        main_params, aux_params = self._parameter_groups()
        self.opt = torch.optim.Adam(main_params, lr=o.lr)
        # None where the quantiles do not train (a fine-tuning that leaves the entropy model as it is)
        self.aux_opt = torch.optim.Adam(aux_params, lr=o.aux_lr) if aux_params else None
        # The crops and λ of every global batch (world x batch_size samples) come from one generator, the
        # same on every process (each keeps its part, _draw_batch), so the samples do not depend on the
        # number of processes; the quantisation noise (torch's global generator) differs per process.
        self.generator = torch.Generator().manual_seed(o.seed * 1000)
        torch.manual_seed(self._noise_seed(o.seed))
        self.step = 0
        self.lr_scale = 1.0  # halved by each rollback
        self.rollbacks = 0
        self.loss_ema: float | None = None
        #: The lowest validation R-D cost (:func:`rd_cost`) in this phase so far and its step; that model is BEST_MODEL_NAME.
        self.best: dict | None = None
        #: Latent channels revived at the start of this phase (or in the --init model, by `pacp revive`).
        self.revived_channels: list[int] = list(revived)
        if state is not None:
            self._load(*state)
        if o.revived_rate_ramp and not self.revived_channels:
            raise ConfigError(f"{self._where()}optim.revived_rate_ramp needs --init with a model written by "
                              "`pacp revive` (or --resume of such a run): this run has no revived channels")
        self._wrap()
        #: What the training pass calls: the model, in DistributedDataParallel with several processes,
        #: compiled (torch.compile) with ``compile``.
        self.training_pass = self.ddp if self.ddp is not None else self.model
        if self.compile:
            self.training_pass = torch.compile(self.training_pass)
        self._load_images()
        self._start_batches()
        self.snapshot = self._state()
        self.val_lmbdas = log_spaced(phase.model.lmbda_min, phase.model.lmbda_max, phase.log.val_lmbdas)
        if self.writer is not None:
            self.writer.close()
        self.writer = SummaryWriter(str(Path(phase.log.out) / "tb")) if self.rank == 0 else None

    # ----------------------------------------------------- extension points
    # Overridden by a trainer that adapts only some parameters, or trains them on a grid
    # (pacp_training.finetune.FineTuner); the defaults are plain training.
    def _parameter_groups(self) -> tuple[list, list]:
        """(parameters of the R-D loss's optimiser, of the auxiliary loss's): all but the entropy
        bottleneck's quantiles, and those. Either may be a list of Adam parameter groups, each dict
        with an ``lr_scale`` (the group's learning rate over the schedule's, :meth:`_lr`)."""
        named = list(self.model.named_parameters())
        return ([p for n, p in named if not n.endswith(".quantiles")], [p for n, p in named if n.endswith(".quantiles")])

    def _forward(self, x: torch.Tensor, lmbda: torch.Tensor, rate_grad: torch.Tensor | None) -> dict:
        """The training pass of a step: the model's forward in ``optim.quantization`` (through
        DistributedDataParallel with several processes, which averages the gradients in backward)."""
        return self.training_pass(x, lmbda, self.cfg.optim.quantization, rate_grad=rate_grad)

    def _eval_model(self) -> ModulatedAutoencoder:
        """The model that validation measures and the model files hold: the trained one."""
        return self.model

    def _where(self) -> str:
        """``phase N: `` in a config with phases, for messages; else nothing."""
        return f"phase {self.cfg.number}: " if self.recipe.has_phases else ""

    def _load_images(self) -> None:
        """The phase's training images (an index, :func:`~pacp_training.data.index_images`) and validation
        images (in memory), made again only where its data settings changed."""
        d, distortion = self.cfg.data, self.cfg.optim.distortion
        if self._loaded.get("train") != (d.train, d.crop):
            self.train_images = index_images(d.train, min_side=d.crop, processes=self.workers)
            self._loaded["train"] = (d.train, d.crop)
        if self._loaded.get("val") != (d.val, d.val_max_images, d.val_crop, distortion):
            self.val_images = []
            if d.val:
                # MS-SSIM is undefined under MS_SSIM_MIN_SIDE px: such an image would make every
                # validation cost NaN, so no model would ever become BEST_MODEL_NAME.
                size = ({"min_side": MS_SSIM_MIN_SIDE, "why": "the 5 scales of the MS-SSIM distortion"}
                        if distortion == "ms-ssim" else {})
                self.val_images = load_image_tensors(d.val, limit=d.val_max_images, **size)
                if d.val_crop:
                    self.val_images = [self._centre_crop(i, d.val_crop) for i in self.val_images]
            self._loaded["val"] = (d.val, d.val_max_images, d.val_crop, distortion)

    def _change_model(self, model: ModulatedAutoencoder, phase: Phase, revived) -> tuple[ModulatedAutoencoder, list]:
        """``model`` with ``phase``'s changes made, in this order: its dead latent channels revived
        (:func:`~pacp_training.revive.revive` on ``data.train``), its λ range re-anchored, its
        hidden stages widened; and the revived channels (else ``revived``)."""
        say = tqdm.write if self.rank == 0 else (lambda _: None)
        if phase.revive is not None:
            images = index_images(phase.data.train, min_side=phase.revive.crop)
            try:
                result = revive(model, images, phase.revive)
            except PacpError as exc:
                raise PacpError(f"{self._where()}revive: {exc}") from None
            lo, _, hi = result.probes
            say(f"{self._where()}revived {len(result.dead)} of {model.config.M} dead latent channels; bpp at "
                f"λ {lo[0]:.5g} {lo[1]:.4f} -> {lo[2]:.4f}, at λ {hi[0]:.5g} {hi[1]:.4f} -> {hi[2]:.4f}")
            model, revived = result.model, result.dead.tolist()
        if phase.reanchor is not None:
            say(f"{self._where()}λ range [{model.config.lmbda_min}, {model.config.lmbda_max}] re-anchored to "
                f"[{phase.reanchor[0]}, {phase.reanchor[1]}]")
            model.set_lmbda_range(*phase.reanchor)
        if phase.widen is not None:
            say(f"{self._where()}N widened from {model.config.N} to {phase.widen} (same x̂ and rate)")
            model = widen(model, phase.widen)
        return model, list(revived)

    @staticmethod
    def _centre_crop(img: torch.Tensor, side: int) -> torch.Tensor:
        _, h, w = img.shape
        top, left = max(0, (h - side) // 2), max(0, (w - side) // 2)
        return img[:, top : top + side, left : left + side].contiguous()

    # ----------------------------------------------------------- processes
    def _noise_seed(self, seed: int, step: int = 0) -> int:
        """The seed of this process's quantisation noise (torch's global generator): ``seed``, its rank and,
        for a resume by another number of processes, the step resumed at. Step 0 gives the seed of earlier
        versions (``seed * 1000 + rank + 1``), so a run in one process draws what it drew then."""
        base = seed * 1000 + self.rank + 1
        return base if step == 0 else zlib.crc32(f"{base}:{step}".encode())

    def _wrap(self) -> None:
        """With several processes, wraps the phase's model in DistributedDataParallel for the parameters of
        the R-D loss's optimiser.

        * Every one of those gets a gradient from every step (the forward uses all of them at every λ, in
          either quantisation, through the revived channels' rate ramp too, which scales a gradient and
          never cuts it), so no ``find_unused_parameters`` (a graph walk per step); a parameter left out
          would stop the run at the next step with DDP's "expected to have finished reduction" error.
        * The auxiliary optimiser's parameters (the bottleneck's quantiles) are left out of
          DDP: the R-D loss does not reach them (the medians it uses are detached), and the auxiliary
          loss is a backward of its own, outside DDP's forward. Their gradients are averaged by
          :meth:`_average_grads` (one all-reduce), and they start equal (:meth:`_broadcast`).
        * No buffer broadcast before each forward (``forward_sync_buffers=False``): no buffer changes in a
          training step, and every buffer starts equal (DDP broadcasts process 0's parameters and buffers
          when it wraps the model).
        """
        self.ddp = None  # a wrapper of the phase before: its hooks stay idle once its forward is not called
        if self.world == 1:
            return
        in_ddp = {id(p) for g in self.opt.param_groups for p in g["params"]}
        aux_params = [p for g in self.aux_opt.param_groups for p in g["params"]] if self.aux_opt is not None else []
        DistributedDataParallel._set_params_and_buffers_to_ignore_for_model(
            self.model, [n for n, p in self.model.named_parameters() if id(p) not in in_ddp])
        devices = [self.device.index] if self.device.type == "cuda" else None
        # PyTorch 2.14 renamed broadcast_buffers (the old name warns); both still sync once when wrapping
        no_sync = ({"forward_sync_buffers": False} if "forward_sync_buffers" in _DDP_ARGUMENTS
                   else {"broadcast_buffers": False})
        self.ddp = DistributedDataParallel(self.model, device_ids=devices, **no_sync)
        self._broadcast(aux_params)

    def _broadcast(self, params: list) -> None:
        """Process 0's values of ``params`` on every process."""
        if self.world > 1 and params:
            flat = torch.cat([p.detach().reshape(-1) for p in params])
            dist.broadcast(flat, 0)
            with torch.no_grad():
                for p, v in zip(params, flat.split([p.numel() for p in params])):
                    p.copy_(v.view_as(p))

    def _average_grads(self, params: list) -> None:
        """The mean over the processes of the gradients of ``params``, in one all-reduce."""
        params = [p for p in params if p.grad is not None]
        if self.world == 1 or not params:
            return
        flat = torch.cat([p.grad.reshape(-1) for p in params])
        dist.all_reduce(flat)
        flat /= self.world
        for p, g in zip(params, flat.split([p.numel() for p in params])):
            p.grad.copy_(g.view_as(p.grad))

    def _barrier(self) -> None:
        """With several processes, waits for all (after process 0's validation and writes)."""
        if self.world > 1 and self.device.type == "cuda":
            dist.barrier(device_ids=[self.device.index])
        elif self.world > 1:
            dist.barrier()

    def _start_batches(self) -> None:
        """This process's batches of the phase (:class:`~pacp_training.data.Batches`), from the generator.

        The global batch is ``world x batch_size`` samples drawn from the generator shared by all processes
        (the same on each); process ``rank`` keeps samples ``rank * b`` to ``(rank + 1) * b - 1`` and decodes
        only those images. So the processes train on distinct crops, and ``world`` processes of batch ``b``
        see the crops and λ of one process of batch ``world x b``, whatever ``world`` (a resume may change it)."""
        if self.batches is not None:
            self.batches.close()
        b, d = self.cfg.optim.batch_size, self.cfg.data
        planner = CropPlanner(self.train_images, d.crop, self.generator, self._sample_lmbdas, d.scale_min)
        keep = slice(self.rank * b, (self.rank + 1) * b) if self.world > 1 else None
        self.batches = Batches(planner, self.train_images, self.world * b, keep, self.workers,
                               pin_memory=self.device.type == "cuda", cache_mb=self.cache_mb)

    def _next_batch(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The step's crops in [0, 1] and λ, on the device (copied from pinned memory without waiting)."""
        x, lmbda = self.batches.next()
        x = x.to(self.device, non_blocking=True).float().div_(255.0)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x, lmbda.to(self.device, non_blocking=True)

    # ----------------------------------------------------------------- state
    def _gather(self, obj):
        if self.world == 1:
            return [obj]
        out = [None] * self.world
        dist.all_gather_object(out, obj)
        return out

    def _state(self) -> dict:
        return {
            "phase": self.cfg.number,
            "step": self.step,
            "model_format": MODEL_FORMAT,
            "model_config": self.cfg.model.to_dict(),
            "train_config": self.cfg.to_dict(),
            "model": copy.deepcopy(self.model.state_dict()),
            "opt": copy.deepcopy(self.opt.state_dict()),
            "aux_opt": copy.deepcopy(self.aux_opt.state_dict()) if self.aux_opt is not None else None,
            "lr_scale": self.lr_scale,
            "rollbacks": self.rollbacks,
            "loss_ema": self.loss_ema,
            "best": self.best,
            # the crops and λ, after the last batch trained on: the same on every process
            "generator": self.batches.state() if self.batches is not None else self.generator.get_state(),
            "torch_rng": self._gather(torch.get_rng_state()),  # the quantisation noise, per process
            "python_rng": random.getstate(),
            "world_size": self.world,
            "revived_channels": self.revived_channels,
        }

    def _restore(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
        if self.aux_opt is not None:
            self.aux_opt.load_state_dict(state["aux_opt"])
        self.step = int(state["step"])
        self.lr_scale = float(state["lr_scale"])
        self.rollbacks = int(state["rollbacks"])
        self.loss_ema = state["loss_ema"]
        self.best = state.get("best")  # absent in checkpoints written before best.safetensors
        self.revived_channels = list(state.get("revived_channels", []))
        generator = state["generator"]
        # a list, one per process, in checkpoints written before the processes shared one (the first is kept)
        self.generator.set_state(generator[0] if isinstance(generator, list) else generator)
        if len(state["torch_rng"]) == self.world:
            torch.set_rng_state(state["torch_rng"][self.rank])
        else:  # saved by another number of processes: each draws its noise from a stream of its rank and the step
            torch.manual_seed(self._noise_seed(self.cfg.optim.seed, self.step))
        random.setstate(state["python_rng"])

    def _init_model(self, path: str, phase: Phase) -> tuple[ModulatedAutoencoder, list]:
        """A model file's model, which must have the architecture ``phase`` starts from, and its
        revived channels (the provenance that `pacp revive` writes)."""
        model, provenance = load_model(path)
        revived = provenance.get("revived_channels", [])
        if not (isinstance(revived, list) and all(isinstance(c, int) and 0 <= c < model.config.M for c in revived)):
            raise CheckpointError(f"{path}: provenance 'revived_channels' is not a list of latent channels")
        if model.config != phase.start_model:
            where = f" at the start of phase {phase.number}" if self.recipe.has_phases else ""
            raise CheckpointError(
                f"{path}: model {model.config.to_dict()} differs from the config's {phase.start_model.to_dict()}{where}"
            )
        return model, revived

    def _phase_of(self, state: dict, path: str) -> Phase:
        """The phase to run in which a training checkpoint was saved."""
        number = state.get("phase", 1)  # a checkpoint of a config without phases may not record it
        for phase in self.phases:
            if phase.number == number:
                return phase
        raise CheckpointError(f"{path}: saved in phase {number}, not among the phases run "
                              f"({self.phases[0].number} to {self.phases[-1].number})")

    def _load(self, path: str, state: dict) -> None:
        try:
            check_format(state.get("model_format"), Path(path))
            if MAEConfig.from_dict(state["model_config"]) != self.cfg.model:
                raise CheckpointError(
                    f"{path}: checkpoint model {state['model_config']} differs from the config's "
                    f"{self.cfg.model.to_dict()}"
                )
            saved_world = int(state["world_size"])
            self._restore(state)
            if saved_world != self.world and self.rank == 0:
                b = self.cfg.optim.batch_size
                tqdm.write(f"{path}: saved by {saved_world} process(es), resumed with {self.world} at step "
                           f"{self.step}: the global batch is now {self.world} x {b} = {self.world * b} samples, "
                           "and the quantisation noise is drawn from new streams")
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{path}: not a pacp training checkpoint ({exc})") from None

    def save(self) -> None:
        """Writes the training checkpoint (process 0; the others wait for it) and keeps it for a rollback."""
        state = self._state()
        self.snapshot = state
        if self.rank == 0:
            save_training_state(state, self.out / CHECKPOINT_NAME)
        self._barrier()

    # ------------------------------------------------------------------ step
    def _lr(self) -> float:
        """``optim.lr``, ramped up linearly over the first ``warmup_steps`` and cut by
        ``lr_gamma`` at each milestone passed (with a time budget, also once that share of it has
        passed). The ramp is for phases started from
        trained weights: a fresh Adam's first step moves every
        weight by about the learning rate whatever its gradient; one such step
        at 1e-4 costs the shipped model 3 dB of validation PSNR at the top λ,
        most of it back within 10 steps (``scripts/probe_warmup.py``; the
        README's Training section has the figures with and without a ramp)."""
        o = self.cfg.optim
        passed = sum(self.step >= int(m * o.max_steps) or (self.budget_s is not None and self._elapsed() >= m * self.budget_s)
                     for m in o.lr_milestones)
        ramp = min(1.0, (self.step + 1) / o.warmup_steps) if o.warmup_steps else 1.0
        return o.lr * ramp * (o.lr_gamma**passed) * self.lr_scale

    def _rate_grad(self) -> torch.Tensor | None:
        """Per latent channel, the share of the rate's gradient that reaches the transforms: with
        ``optim.revived_rate_ramp`` = [start, end], 0 for the revived channels before ``start``, rising
        linearly to 1 at ``end``; with ``optim.rate_ramp``, the same for every channel; the product of
        the two, 1 without either. None once it is 1 everywhere. A revived channel starts with zero
        weights into the decoder (:func:`~pacp_training.surgery.revive_latents`), so at first it only
        costs bits; with the full rate gradient, training can take those bits away before the decoder
        has learned to use it. A ramp lets the distortion alone shape it first, and ``rate_ramp`` does
        that for every channel of a fresh model. The loss's value is the true rate throughout."""
        o = self.cfg.optim
        if not any(ramp and self.step < ramp[1] for ramp in (o.revived_rate_ramp, o.rate_ramp)):
            return None
        weights = torch.full((self.cfg.model.M,), self._ramp_share(o.rate_ramp), device=self.device)
        weights[self.revived_channels] *= self._ramp_share(o.revived_rate_ramp)
        return weights

    def _ramp_share(self, ramp: list) -> float:
        """0 before ``ramp``'s start, 1 from its end (and without one), linear between."""
        return min(1.0, max(0.0, (self.step - ramp[0]) / (ramp[1] - ramp[0]))) if ramp else 1.0

    def _sample_lmbdas(self, n: int) -> torch.Tensor:
        o = self.cfg.optim
        if o.lmbda_sampling == "discrete":
            idx = torch.randint(len(o.lmbdas), (n,), generator=self.generator)
            return torch.tensor(o.lmbdas)[idx]
        lo, hi = math.log(min(o.lmbdas)), math.log(max(o.lmbdas))
        return torch.exp(lo + (hi - lo) * torch.rand(n, generator=self.generator))

    def _train_step(self, x: torch.Tensor, lmbda: torch.Tensor) -> dict | None:
        """One optimiser step; returns its metrics, or None if the step was rejected."""
        o = self.cfg.optim
        for group in self.opt.param_groups:
            group["lr"] = self._lr() * group.get("lr_scale", 1.0)
        out = self._forward(x, lmbda, self._rate_grad())
        losses = rate_distortion_loss(out, x, lmbda, o.distortion)
        self.opt.zero_grad(set_to_none=True)
        losses["loss"].backward()  # with several processes, DDP leaves the mean gradient on each
        stats = torch.stack([losses["loss"].detach(), losses["bpp"].detach(), losses["mse"].detach()])
        if self.world > 1:  # the global batch's means: every process takes the same decisions below
            dist.all_reduce(stats)
            stats /= self.world
        loss = float(stats[0])
        grad_norm = float(torch.nn.utils.clip_grad_norm_(self.model.parameters(), o.clip_grad))
        exploding = self.loss_ema is not None and self.step > 200 and loss > 10 * self.loss_ema
        if not (math.isfinite(loss) and math.isfinite(grad_norm)) or exploding:
            self.opt.zero_grad(set_to_none=True)
            return None
        self.opt.step()

        if self.aux_opt is None:
            with torch.no_grad():
                aux = self.model.aux_loss()
        else:
            aux = self.model.aux_loss()
            self.aux_opt.zero_grad(set_to_none=True)
            aux.backward()
            # The auxiliary loss depends on the quantiles and the (averaged, so equal) density model only,
            # not on the data: equal on every process up to kernels' non-determinism, which the mean removes.
            self._average_grads([p for g in self.aux_opt.param_groups for p in g["params"]])
            self.aux_opt.step()
        self.loss_ema = loss if self.loss_ema is None else 0.99 * self.loss_ema + 0.01 * loss
        return {"loss": loss, "bpp": float(stats[1]), "mse": float(stats[2]), "aux": float(aux.detach())}

    def _rollback(self) -> None:
        self.rollbacks += 1
        if self.rollbacks > self.cfg.optim.max_rollbacks:
            raise TrainingDiverged(
                f"training diverged at step {self.step}: non-finite or exploding loss for "
                f"{self.cfg.optim.max_bad_steps} steps after {self.cfg.optim.max_rollbacks} rollbacks; "
                f"the last good checkpoint is {self.out / CHECKPOINT_NAME}"
            )
        rollbacks, lr_scale, bad_step = self.rollbacks, self.lr_scale, self.step
        self._restore(self.snapshot)
        self.batches.restart()  # the batches drawn ahead came from the generator's state before
        self.rollbacks = rollbacks
        self.lr_scale = lr_scale * 0.5
        if self.rank == 0:
            tqdm.write(
                f"step {bad_step}: loss non-finite or exploding; rolled back to step {self.step}, "
                f"learning rate scale now {self.lr_scale}"
            )

    # ------------------------------------------------------------------ loop
    def _log_validation(self) -> None:
        if self.rank != 0 or not self.val_images:
            return
        model = self._eval_model()
        results = validate(model, self.val_images, self.val_lmbdas, self.cfg.optim.distortion)
        for lmbda, r in results.items():
            self.writer.add_scalar(f"val_bpp/lmbda_{lmbda:.4g}", r["bpp"], self.step)
            self.writer.add_scalar(f"val_psnr/lmbda_{lmbda:.4g}", r["psnr"], self.step)
        lo, hi = results[self.val_lmbdas[0]], results[self.val_lmbdas[-1]]
        self.writer.add_scalar("val/bpp_spread", hi["bpp"] / max(lo["bpp"], 1e-9), self.step)
        cost = rd_cost(results)
        self.writer.add_scalar("val/rd_cost", cost, self.step)
        summary = " ".join(f"{r['bpp']:.3f}/{r['psnr']:.2f}" for r in results.values())
        tqdm.write(f"step {self.step} val bpp/PSNR per λ {['%.4g' % v for v in self.val_lmbdas]}: {summary}; "
                   f"R-D cost {cost:.4f}")
        if math.isfinite(cost) and (self.best is None or cost < self.best["rd_cost"]):
            self.best = {"rd_cost": cost, "step": self.step}
            save_model(model, Path(self.cfg.log.out) / BEST_MODEL_NAME, step=self.step, val_rd_cost=cost,
                       config=self.cfg.source, train_config=self.cfg.to_dict(), **self.provenance)
        with torch.no_grad():
            model.eval()
            img = self.val_images[0][None].float().div(255.0)
            padded, _ = pad_to_multiple(img.to(self.device), STRIDE)
            h, w = img.shape[-2:]
            recs = [
                model(padded, lm)["x_hat"][..., :h, :w].clamp(0, 1).cpu()
                for lm in (self.val_lmbdas[0], self.val_lmbdas[-1])
            ]
            self.model.train()
        self.writer.add_images("val/original_lowest_highest_lambda", torch.cat([img] + recs), self.step)

    def run(self) -> Path:
        """Trains each phase to its steps, in order; returns the path of the last phase's model file."""
        while True:
            model_path = self._run_phase()
            following = [p for p in self.phases if p.number > self.cfg.number]
            if not following:
                break
            self._begin(following[0], self.model)
        self.batches.close()
        if self.rank == 0:
            self.writer.close()
        return model_path

    def _elapsed(self) -> float:
        """Seconds since the current phase's loop started in this process."""
        return time.perf_counter() - self._phase_t0

    def _phase_done(self, steps_run: int) -> bool:
        """Whether the phase ends now, after ``steps_run`` steps in this process: at ``optim.max_steps``,
        or, with a time budget, when one more step (at the mean time per step so far) would end past it.
        A budget the first step already overran is a :class:`ConfigError`."""
        if self.step >= self.cfg.optim.max_steps:
            return True
        if self.budget_s is None or steps_run == 0:
            return False
        elapsed = self._elapsed()
        if steps_run == 1 and elapsed > self.budget_s:
            raise ConfigError(f"a time budget of {self.budget_s:g} s is too short for one training step: "
                              f"the first took {elapsed:.1f} s here")
        return elapsed * (steps_run + 1) / steps_run > self.budget_s

    def _run_phase(self) -> Path:
        """Trains the current phase to ``max_steps`` (or its time budget); writes its model file and returns its path."""
        o, lg = self.cfg.optim, self.cfg.log
        self.model.train()
        bad = 0
        window = {"loss": 0.0, "bpp": 0.0, "mse": 0.0, "n": 0, "model_s": 0.0, "t0": time.perf_counter()}
        t_run = self._phase_t0 = time.perf_counter()
        start_step = self.step
        desc = f"phase {self.cfg.number}" if self.recipe.has_phases else None
        if self.budget_s is None:
            bar = tqdm(total=o.max_steps, initial=self.step, disable=self.rank != 0, unit="step", dynamic_ncols=True,
                       desc=desc)
        else:  # a bar of seconds, the step in its postfix
            bar = tqdm(total=round(self.budget_s, 1), disable=self.rank != 0, unit="s", dynamic_ncols=True, desc=desc,
                       bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}{postfix}]")
        done = self._phase_done(0)
        while not done:
            x, lmbda = self._next_batch()
            t_model = time.perf_counter()
            metrics = self._train_step(x, lmbda)
            model_s = time.perf_counter() - t_model
            window["model_s"] += model_s
            self.timing["model_s"] += model_s
            if metrics is None:
                bad += 1
                if bad >= o.max_bad_steps:
                    self._rollback()
                    bad = 0
                continue
            bad = 0
            self.step += 1
            done = self._phase_done(self.step - start_step)
            if self.budget_s is None:
                bar.update(1)
            else:
                bar.n = round(min(self._elapsed(), self.budget_s), 1)
                bar.set_postfix_str(f"step {self.step}", refresh=False)
                bar.refresh()
            for k in ("loss", "bpp", "mse"):
                window[k] += metrics[k]
            window["n"] += 1
            if self.step % lg.log_every == 0 and self.rank == 0:
                n = window["n"]
                wall = time.perf_counter() - window["t0"]
                psnr = psnr_from_mse(255.0**2 * window["mse"] / n)  # the window's MSE is on [0, 1] values
                bar.set_postfix(loss=f"{window['loss'] / n:.3f}", bpp=f"{window['bpp'] / n:.3f}", psnr=f"{psnr:.2f}",
                                **({"step": self.step} if self.budget_s is not None else {}))
                for k, v in {
                    "train/loss": window["loss"] / n, "train/bpp": window["bpp"] / n,
                    "train/psnr": psnr, "train/aux_loss": metrics["aux"], "train/lr": self._lr(),
                    "time/steps_per_s": n / wall, "time/overhead_share": 1 - window["model_s"] / wall,
                }.items():
                    self.writer.add_scalar(k, v, self.step)
                window = {"loss": 0.0, "bpp": 0.0, "mse": 0.0, "n": 0, "model_s": 0.0, "t0": time.perf_counter()}
            if self.step % lg.val_every == 0 or done:
                self._log_validation()  # process 0; the others wait
                self._barrier()
            if self.step % lg.ckpt_every == 0 or done:
                self.save()
        bar.close()
        self.timing["wall_s"] += time.perf_counter() - t_run
        self.timing["steps"] += self.step - start_step
        model_path = Path(lg.out) / MODEL_NAME
        if self.rank == 0:
            save_model(self._eval_model().cpu(), model_path, step=self.step, config=self.cfg.source,
                       train_config=self.cfg.to_dict(), **self.provenance)
        self._barrier()
        return model_path
