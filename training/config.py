"""Training configuration: a YAML file checked completely before any work starts.

Relative paths in a config are resolved against the folder of the config file,
so a config works from any working directory. A config may start with
``extends: OTHER.yaml`` and give only what differs from that one.

A config trains in one phase, of ``optim.max_steps`` steps, or in the phases
its ``phases:`` list gives, run in order (a recipe). Each phase entry gives
its ``steps`` and the data, optim and log keys in which it differs from the
phase before (the first: from the config's sections), flat (``lr: 1.0e-4``,
``crop: 256``), and may change the model at its start: ``revive`` (revive its
dead latent channels, :mod:`pacp_training.revive`), ``reanchor`` (move its
trained λ range, :meth:`~pacp_codec.models.ModulatedAutoencoder.set_lmbda_range`)
and ``widen`` (more channels in the hidden stages,
:func:`pacp_training.surgery.widen`), applied in that order.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml

from pacp_codec.entropy import DEAD_CHANNEL_SHARE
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
    # [start, end] steps: the rate's gradient into revived latent channels (a phase's `revive`, or
    # --init from `pacp revive`) is off before start and ramps to full at end (Trainer._rate_grad)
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
class ReviveConfig:
    """A phase's revival of the model's dead latent channels: the arguments of
    :func:`pacp_training.revive.revive` (and of ``pacp revive``), on ``data.train``."""

    dead_share: float = DEAD_CHANNEL_SHARE  # a channel with a smaller share of the bits at the largest λ is dead
    target_std: float = 0.5  # revived symbols' standard deviation at the largest λ, in quantisation steps
    centre: bool = False  # first give the dead channels mean zero before their GDN (centre_channels)
    fit_steps: int = 400  # Adam steps fitting the revived channels' densities
    crops: int = 256  # random training crops for the analysis and the fit
    crop: int = 128  # their side in pixels
    seed: int = 0  # seed of the crops and of the live channels the dead ones are revived like


@dataclass
class Settings:
    """The four sections of a training config."""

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


@dataclass
class Phase(Settings):
    """One phase of training: its complete settings, and the changes made to the model at its start.

    ``optim.max_steps`` is the phase's steps and ``log.out`` its folder;
    ``model`` is the architecture after the changes, ``start_model`` the one
    they apply to. A phase starts from the model the phase before ended with
    (the first phase run: a fresh one, or ``--init``'s), with a fresh
    optimiser and learning-rate schedule.
    """

    number: int = 1  # its place in the config's phases, from 1
    start_model: MAEConfig = field(default_factory=MAEConfig)
    revive: ReviveConfig | None = None
    reanchor: tuple[float, float] | None = None  # the new (lmbda_min, lmbda_max)
    widen: int | None = None  # the new N
    given: dict = field(default_factory=dict)  # the keys of its entry in `phases:`, as resolved


@dataclass
class TrainConfig(Settings):
    """A training config: its sections and the phases it trains in (one, of those sections, without
    ``phases:``); ``first_phase`` to ``last_phase`` (from 1) are the ones a run trains."""

    phases: list[Phase] = field(default_factory=list)
    has_phases: bool = False  # it gives a `phases:` list
    first_phase: int = 1
    last_phase: int = 1

    @property
    def run_phases(self) -> list[Phase]:
        return self.phases[self.first_phase - 1 : self.last_phase]

    def to_dict(self) -> dict:
        out = super().to_dict()
        if self.has_phases:
            del out["optim"]["max_steps"]
            out["phases"] = [phase.given for phase in self.phases]
        return out

    def to_yaml(self) -> str:
        """The resolved config as YAML: a complete config of its own (``pacp train --print-config``),
        each phase one flow mapping under a comment with its number."""
        data = self.to_dict()
        phases = data.pop("phases", None)
        text = yaml.dump(data, Dumper=_Dumper, sort_keys=False, allow_unicode=True)
        if phases is None:
            return text
        entries = "".join(f"  # phase {number}\n  - " + yaml.dump(_FlowMapping(entry), Dumper=_Dumper, sort_keys=False,
                                                                    allow_unicode=True, width=10**6)
                          for number, entry in enumerate(phases, 1))
        return text + "phases:\n" + entries


class _FlowMapping(dict):
    """A mapping that YAML prints on one line."""


class _Dumper(yaml.SafeDumper):
    """YAML with lists of numbers, and :class:`_FlowMapping`, on one line."""


_Dumper.add_representer(_FlowMapping, lambda d, data: d.represent_mapping("tag:yaml.org,2002:map", data.items(),
                                                                         flow_style=True))
_Dumper.add_representer(list, lambda d, data: d.represent_sequence(
    "tag:yaml.org,2002:seq", data, flow_style=all(not isinstance(v, (list, dict)) for v in data)))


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
    if expected is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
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


def _types(cls) -> dict[str, type]:
    """The settings of the dataclass ``cls`` and their types."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.name != "source"}


def _mapping_values(section: str, data, types: dict[str, type]) -> dict:
    """A mapping's keys and types checked against ``types``; values converted."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"section {section!r} must be a mapping, got {type(data).__name__}")
    unknown = sorted(map(str, set(data) - set(types)))
    if unknown:
        raise ConfigError(f"unknown key(s) in {section!r}: {', '.join(unknown)} (known: {', '.join(sorted(types))})")
    return {k: _check_type(section, k, v, types[k]) for k, v in data.items()}


def _section_values(cls, section: str, data) -> dict:
    """A section's keys and types checked against the dataclass ``cls``; values converted."""
    return _mapping_values(section, data, _types(cls))


#: The smallest crop side, a multiple of the network's stride, on which MS-SSIM's 5 scales are defined.
MS_SSIM_MIN_CROP = -(-MS_SSIM_MIN_SIDE // STRIDE) * STRIDE


def _validate(cfg: Settings) -> None:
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


def _validate_revive(r: ReviveConfig) -> None:
    if not 0 < r.dead_share < 1:
        raise ConfigError(f"revive.dead_share must lie in (0, 1), got {r.dead_share}")
    for name in ("target_std", "crops", "crop"):
        if getattr(r, name) <= 0:
            raise ConfigError(f"revive.{name} must be positive, got {getattr(r, name)}")
    if r.fit_steps < 0:
        raise ConfigError(f"revive.fit_steps must be >= 0, got {r.fit_steps}")


def check_data_folder(path: str, what: str) -> None:
    p = Path(path)
    if not p.is_dir():
        raise ConfigError(f"{what} folder {p} does not exist")


SECTIONS = {"model": MAEConfig, "data": DataConfig, "optim": OptimConfig, "log": LogConfig}
DATA_PATH_KEYS = ("train", "val")
#: The section of each data, optim and log key that a phase entry may give (all but optim.max_steps,
#: which is the entry's `steps`, and log.out, of which each phase's folder is a sub-folder).
PHASE_KEYS = {name: section for section in ("data", "optim", "log") for name in _types(SECTIONS[section])
              if (section, name) not in (("optim", "max_steps"), ("log", "out"))}
#: The keys of a phase entry's model changes, other than `revive` (ReviveConfig's).
REANCHOR_KEYS = {"lmbda_min": float, "lmbda_max": float}
WIDEN_KEYS = {"N": int}


def _phase_entry(entry) -> dict:
    """One entry of ``phases:`` with its keys and types checked and its values converted."""
    if not isinstance(entry, dict):
        raise ConfigError(f"must be a mapping of keys, got {entry!r}")
    known = {"steps", *PHASE_KEYS, "revive", "reanchor", "widen"}
    unknown = sorted(map(str, set(entry) - known))
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    if "steps" not in entry:
        raise ConfigError("gives no `steps`")
    out = {}
    for key, value in entry.items():
        if key == "steps":
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ConfigError(f"steps must be a positive integer, got {value!r}")
            out[key] = value
        elif key == "revive":
            out[key] = _section_values(ReviveConfig, key, value)
        elif key == "reanchor":
            out[key] = _mapping_values(key, value, REANCHOR_KEYS)
            if not out[key]:
                raise ConfigError("'reanchor' must give lmbda_min, lmbda_max or both")
        elif key == "widen":
            out[key] = _mapping_values(key, value, WIDEN_KEYS)
            if "N" not in out[key]:
                raise ConfigError("'widen' must give N")
        else:
            out[key] = _check_type(PHASE_KEYS[key], key, value, _types(SECTIONS[PHASE_KEYS[key]])[key])
    return out


def _read_phases(phases, folder: Path) -> list[dict]:
    """The entries of ``phases:`` checked (:func:`_phase_entry`), their data paths resolved against ``folder``."""
    if not isinstance(phases, list) or not phases:
        raise ConfigError(f"'phases' must be a non-empty list of phases, got {phases!r}")
    entries = []
    for number, entry in enumerate(phases, 1):
        try:
            entry = _phase_entry(entry)
        except ConfigError as exc:
            raise ConfigError(f"phase {number}: {exc}") from None
        for key in DATA_PATH_KEYS:
            if entry.get(key) and not Path(entry[key]).is_absolute():
                entry[key] = str((folder / entry[key]).resolve())
        entries.append(entry)
    return entries


def _read_sections(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """One config file's sections merged over those of the config it ``extends``, and its phases.

    ``extends: OTHER.yaml`` (relative to the file's folder) names a base config; the
    file's keys replace the base's key by key within each section, and its ``phases``
    replace the base's. Each file is checked on its own (unknown sections or keys,
    wrong types), so an error names the file it is in, and data folders are resolved
    against the folder of the file that sets them.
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
    unknown = sorted(map(str, set(raw) - set(SECTIONS) - {"phases"}))
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {', '.join(unknown)} "
                          f"(known: extends, {', '.join(SECTIONS)}, phases)")
    try:
        own = {name: _section_values(cls, name, raw.get(name)) for name, cls in SECTIONS.items()}
        phases = None if raw.get("phases") is None else _read_phases(raw["phases"], path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    for key in DATA_PATH_KEYS:
        value = own["data"].get(key)
        if value and not Path(value).is_absolute():
            own["data"][key] = str((path.parent / value).resolve())
    own["phases"] = phases
    if parent is None:
        return own
    merged = _read_sections(path.parent / parent, chain + (resolved,))
    for name in SECTIONS:
        merged[name].update(own[name])
    if phases is not None:
        merged["phases"] = phases
    return merged


def parse_phase_range(spec: str, count: int) -> tuple[int, int]:
    """``N``, ``A:B``, ``A:`` or ``:B`` (phases from 1, both ends included) as (first, last) of ``count`` phases."""
    first, sep, last = spec.partition(":")
    try:
        a = int(first) if first.strip() else 1
        b = (int(last) if last.strip() else count) if sep else a
    except ValueError:
        raise ConfigError(f"--phases {spec!r}: give N, A:B, A: or :B (phase numbers from 1)") from None
    if not 1 <= a <= b <= count:
        raise ConfigError(f"--phases {spec}: the config has {count} phase(s); give 1 <= A <= B <= {count}")
    return a, b


def _apply_overrides(sections: dict, overrides: dict, selected: range) -> None:
    """Command-line values: each replaces its key in the sections and in every phase, except
    ``optim.max_steps``, which in a config with phases sets the steps of the ``selected`` ones."""
    phases = sections["phases"]
    for key, value in overrides.items():
        if value is None:
            continue
        section, name = key.split(".")
        if section == "data" and name in DATA_PATH_KEYS and value:
            value = str(Path(value).resolve())  # a command-line path is relative to the working directory
        if phases is not None and key == "optim.max_steps":
            for number in selected:
                phases[number - 1]["steps"] = value
            continue
        sections[section][name] = value
        for entry in phases or ():
            entry.pop(name, None)


def _resolve_phases(sections: dict, out: str) -> list[Phase]:
    """Each phase's complete settings: the sections with the keys of every entry up to its own applied."""
    entries = sections["phases"] or [{}]
    current = {name: dict(sections[name]) for name in ("data", "optim", "log")}
    model = MAEConfig(**sections["model"])
    phases = []
    for number, entry in enumerate(entries, 1):
        where = f"phase {number}: " if sections["phases"] else ""
        start, revive, reanchor, widen = model, None, None, None
        for key, value in entry.items():
            if key == "steps":
                current["optim"]["max_steps"] = value
            elif key == "revive":
                revive = ReviveConfig(**value)
            elif key == "reanchor":
                reanchor = (value.get("lmbda_min", model.lmbda_min), value.get("lmbda_max", model.lmbda_max))
            elif key == "widen":
                widen = value["N"]
            else:
                current[PHASE_KEYS[key]][key] = value
        try:
            if revive is not None:
                _validate_revive(revive)
            if reanchor is not None:
                model = replace(model, lmbda_min=reanchor[0], lmbda_max=reanchor[1])
            if widen is not None:
                if widen <= model.N:
                    raise ConfigError(f"widen.N must be larger than the model's N ({model.N}), got {widen}")
                model = replace(model, N=widen)
        except ValueError as exc:  # MAEConfig's own range checks
            raise ConfigError(f"{where}{exc}") from None
        except ConfigError as exc:
            raise ConfigError(f"{where}{exc}") from None
        folder = Path(out) / f"phase-{number:02d}" if sections["phases"] else Path(out)
        phase = Phase(model=model, data=DataConfig(**current["data"]), optim=OptimConfig(**current["optim"]),
                      log=LogConfig(**{**current["log"], "out": str(folder)}), number=number,
                      start_model=start, revive=revive, reanchor=reanchor, widen=widen,
                      given={k: (dataclasses.asdict(revive) if k == "revive" else v) for k, v in entry.items()})
        try:
            _validate(phase)
            ramp_needs_revive = sections["phases"] and number > 1 and revive is None
            if phase.optim.revived_rate_ramp and ramp_needs_revive:
                raise ConfigError("optim.revived_rate_ramp needs a `revive` in the same phase "
                                  "(a phase's revived channels are those it revives)")
        except ConfigError as exc:
            raise ConfigError(f"{where}{exc}") from None
        phases.append(phase)
    return phases


def load_config(path: str | Path, overrides: dict | None = None, phases: str | None = None) -> TrainConfig:
    """Reads, resolves and validates a training config, every phase of it; raises :class:`ConfigError`.

    ``overrides`` maps ``section.key`` to a command-line value (None: not given);
    ``phases`` selects the phases to run (:func:`parse_phase_range`; default all).
    """
    path = Path(path)
    sections = _read_sections(path)  # every key and type already checked, file by file
    try:
        if sections["phases"] is not None and "max_steps" in sections["optim"]:
            raise ConfigError("optim.max_steps: a config with phases gives each phase its `steps`")
        count = len(sections["phases"] or [None])
        first, last = parse_phase_range(phases, count) if phases else (1, count)
        _apply_overrides(sections, overrides or {}, range(first, last + 1))
        out = sections["log"].get("out", LogConfig.out)
        if not Path(out).is_absolute():
            sections["log"]["out"] = out = str(Path.cwd() / out)
        run = _resolve_phases(sections, out)
        cfg = TrainConfig(model=MAEConfig(**sections["model"]), data=DataConfig(**sections["data"]),
                          optim=OptimConfig(**sections["optim"]), log=LogConfig(**sections["log"]),
                          source=str(path), phases=run, has_phases=sections["phases"] is not None,
                          first_phase=first, last_phase=last)
        for phase in run:
            phase.source = str(path)
            if not phase.data.train:
                raise ConfigError("data.train (the folder of training images) is required")
            check_data_folder(phase.data.train, "training data")
            if phase.data.val:
                check_data_folder(phase.data.val, "validation data")
    except ValueError as exc:  # a dataclass's own range checks (MAEConfig)
        raise ConfigError(f"{path}: {exc}") from None
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg
