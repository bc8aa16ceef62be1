"""Training configuration: a YAML file checked completely before any work starts.

Relative paths in a config are resolved against the folder of the config file,
so a config works from any working directory. A config may start with
``extends: OTHER.yaml`` and give only what differs from that one.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from pacp_codec.errors import ConfigError
from pacp_codec.metrics import MS_SSIM_MIN_SIDE
from pacp_codec.models import STRIDE, MAEConfig
from pacp_codec.precision import PRECISION_CHOICES


@dataclass
class DataConfig:
    train: str = ""  # folder of training images
    val: str = ""  # folder of validation images ("" = no validation)
    crop: int = 128  # side of the random square training crops
    val_max_images: int = 0  # 0 = every validation image
    val_crop: int = 0  # 0 = whole images; else centre crops of this side


@dataclass
class OptimConfig:
    seed: int = 0
    batch_size: int = 8
    max_steps: int = 10000
    lr: float = 1e-4
    aux_lr: float = 1e-3
    lr_milestones: list = field(default_factory=lambda: [0.8, 0.95])  # fractions of max_steps
    lr_gamma: float = 0.3
    warmup_steps: int = 0  # linear learning-rate ramp over a run's first steps (Trainer._lr)
    # [start, end] steps: the rate's gradient into revived latent channels (--init from
    # `pacp revive`) is off before start and ramps to full at end (Trainer._rate_grad)
    revived_rate_ramp: list = field(default_factory=list)
    clip_grad: float = 1.0
    distortion: str = "mse"  # "mse": R + λ·255²·MSE; "ms-ssim": R + λ·(1 - MS-SSIM)
    lmbdas: list = field(default_factory=lambda: [0.0018, 0.0035, 0.0067, 0.013, 0.025, 0.0483])
    lmbda_sampling: str = "log_uniform"  # or "discrete": one of `lmbdas` per sample
    quantization: str = "noise"  # decoder input in training: "noise" (paper) or "mixed" (rounded, STE)
    precision: str = "fp32"  # transforms' arithmetic: "fp32", "bf16" (autocast; ModulatedAutoencoder.set_precision) or "auto" (bf16 where native)
    max_bad_steps: int = 20  # consecutive non-finite/exploding steps before a rollback
    max_rollbacks: int = 3


@dataclass
class LogConfig:
    out: str = "runs/train"
    log_every: int = 100
    val_every: int = 2000
    ckpt_every: int = 1000
    val_lmbdas: int = 6  # λ values, log-spaced over the trained range, for validation


@dataclass
class TrainConfig:
    model: MAEConfig = field(default_factory=MAEConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    log: LogConfig = field(default_factory=LogConfig)
    source: str = ""  # the config file it came from

    def to_dict(self) -> dict:
        return {
            "model": self.model.to_dict(),
            "data": dataclasses.asdict(self.data),
            "optim": dataclasses.asdict(self.optim),
            "log": dataclasses.asdict(self.log),
        }

    def to_yaml(self) -> str:
        """The resolved config as YAML: a complete config of its own (``pacp train --print-config``)."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, allow_unicode=True)


def _check_type(section: str, name: str, value, expected) -> object:
    where = f"{section}.{name}"
    if expected is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if expected is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if expected is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if expected is list:
        if not isinstance(value, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(f"{where} must be a list of numbers, got {value!r}")
        return [float(v) for v in value]
    raise AssertionError(expected)  # pragma: no cover - programming error


def _section_values(cls, section: str, data) -> dict:
    """A section's keys and types checked against the dataclass ``cls``; values converted."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"section {section!r} must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)} - {"source"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) in {section!r}: {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    return {k: _check_type(section, k, v, hints[k]) for k, v in data.items()}


#: The smallest crop side, a multiple of the network's stride, on which MS-SSIM's 5 scales are defined.
MS_SSIM_MIN_CROP = -(-MS_SSIM_MIN_SIDE // STRIDE) * STRIDE


def _validate(cfg: TrainConfig) -> None:
    o, d, lg = cfg.optim, cfg.data, cfg.log
    positive = {
        "optim.batch_size": o.batch_size, "optim.max_steps": o.max_steps, "optim.lr": o.lr,
        "optim.aux_lr": o.aux_lr, "optim.clip_grad": o.clip_grad, "data.crop": d.crop,
        "log.log_every": lg.log_every, "log.val_every": lg.val_every,
        "log.ckpt_every": lg.ckpt_every, "log.val_lmbdas": lg.val_lmbdas,
        "optim.max_bad_steps": o.max_bad_steps,
    }
    for name, value in positive.items():
        if value <= 0:
            raise ConfigError(f"{name} must be positive, got {value}")
    if d.crop % 16:
        raise ConfigError(f"data.crop must be a multiple of 16 (the network's stride), got {d.crop}")
    if d.val_crop % 16:
        raise ConfigError(f"data.val_crop must be 0 or a multiple of 16, got {d.val_crop}")
    if o.distortion not in ("mse", "ms-ssim"):
        raise ConfigError(f"optim.distortion must be 'mse' or 'ms-ssim', got {o.distortion!r}")
    if o.distortion == "ms-ssim" and d.crop < MS_SSIM_MIN_CROP:
        raise ConfigError(f"optim.distortion 'ms-ssim' needs data.crop >= {MS_SSIM_MIN_CROP} (5 MS-SSIM scales)")
    if o.distortion == "ms-ssim" and 0 < d.val_crop < MS_SSIM_MIN_CROP:
        raise ConfigError(f"optim.distortion 'ms-ssim' needs data.val_crop 0 (whole images) or >= {MS_SSIM_MIN_CROP} "
                          f"(MS-SSIM is undefined under {MS_SSIM_MIN_SIDE} px), got {d.val_crop}")
    if o.quantization not in ("noise", "mixed"):
        raise ConfigError(f"optim.quantization must be 'noise' or 'mixed', got {o.quantization!r}")
    if o.precision not in PRECISION_CHOICES:
        raise ConfigError(f"optim.precision must be one of {', '.join(PRECISION_CHOICES)}, got {o.precision!r}")
    if o.lmbda_sampling not in ("log_uniform", "discrete"):
        raise ConfigError(f"optim.lmbda_sampling must be 'log_uniform' or 'discrete', got {o.lmbda_sampling!r}")
    if not o.lmbdas or any(v <= 0 for v in o.lmbdas):
        raise ConfigError(f"optim.lmbdas must be a non-empty list of positive numbers, got {o.lmbdas}")
    lo, hi = min(o.lmbdas), max(o.lmbdas)
    if lo < cfg.model.lmbda_min * (1 - 1e-9) or hi > cfg.model.lmbda_max * (1 + 1e-9):
        raise ConfigError(
            f"optim.lmbdas span [{lo}, {hi}] but the model's λ range is "
            f"[{cfg.model.lmbda_min}, {cfg.model.lmbda_max}]"
        )
    if o.warmup_steps < 0 or o.warmup_steps >= o.max_steps:
        raise ConfigError(f"optim.warmup_steps must be >= 0 and less than max_steps ({o.max_steps}), got {o.warmup_steps}")
    if not all(0 < m <= 1 for m in o.lr_milestones):
        raise ConfigError(f"optim.lr_milestones are fractions of max_steps in (0, 1], got {o.lr_milestones}")
    ramp = o.revived_rate_ramp
    if ramp and not (len(ramp) == 2 and all(v == int(v) for v in ramp) and 0 <= ramp[0] < ramp[1] <= o.max_steps):
        raise ConfigError(f"optim.revived_rate_ramp must be [] or two whole steps [start, end] with "
                          f"0 <= start < end <= max_steps ({o.max_steps}), got {ramp}")


def check_data_folder(path: str, what: str) -> None:
    p = Path(path)
    if not p.is_dir():
        raise ConfigError(f"{what} folder {p} does not exist")


SECTIONS = {"model": MAEConfig, "data": DataConfig, "optim": OptimConfig, "log": LogConfig}
DATA_PATH_KEYS = ("train", "val")


def _read_sections(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, dict]:
    """One config file's sections merged over those of the config it ``extends``.

    ``extends: OTHER.yaml`` (relative to the file's folder) names a base config; the
    file's keys replace the base's key by key within each section. Each file is checked on
    its own (unknown sections or keys, wrong types), so an error names the file it is in,
    and data folders are resolved against the folder of the file that sets them.
    """
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist"
                          + (f" (extended by {chain[-1]})" if chain else ""))
    resolved = path.resolve()
    if resolved in chain:
        raise ConfigError(f"{path}: 'extends' makes a cycle ({' -> '.join(str(c) for c in chain + (resolved,))})")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: top level must be a mapping of sections")
    parent = raw.pop("extends", None)
    if parent is not None and not isinstance(parent, str):
        raise ConfigError(f"{path}: 'extends' must be the path of another config, got {parent!r}")
    unknown = sorted(set(raw) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {', '.join(map(str, unknown))} "
                          f"(known: extends, {', '.join(SECTIONS)})")
    try:
        own = {name: _section_values(cls, name, raw.get(name)) for name, cls in SECTIONS.items()}
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    for key in DATA_PATH_KEYS:
        value = own["data"].get(key)
        if value and not Path(value).is_absolute():
            own["data"][key] = str((path.parent / value).resolve())
    if parent is None:
        return own
    merged = _read_sections(path.parent / parent, chain + (resolved,))
    for name in SECTIONS:
        merged[name].update(own[name])
    return merged


def load_config(path: str | Path, overrides: dict | None = None) -> TrainConfig:
    """Reads, resolves and validates a training config; raises :class:`ConfigError`.

    A config may start with ``extends: OTHER.yaml`` and give only what differs from it
    (see :func:`_read_sections`).
    """
    path = Path(path)
    sections = _read_sections(path)  # every key and type already checked, file by file
    try:
        parts = {name: cls(**sections[name]) for name, cls in SECTIONS.items()}
    except ValueError as exc:  # a dataclass's own range checks (MAEConfig)
        raise ConfigError(f"{path}: {exc}") from None
    cfg = TrainConfig(**parts, source=str(path))
    if not Path(cfg.log.out).is_absolute():
        cfg.log.out = str(Path.cwd() / cfg.log.out)
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        section, name = key.split(".")
        if section == "data" and name in DATA_PATH_KEYS and value:
            value = str(Path(value).resolve())  # a command-line path is relative to the working directory
        setattr(getattr(cfg, section), name, value)
    try:
        _validate(cfg)
        if not cfg.data.train:
            raise ConfigError("data.train (the folder of training images) is required")
        check_data_folder(cfg.data.train, "training data")
        if cfg.data.val:
            check_data_folder(cfg.data.val, "validation data")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg
