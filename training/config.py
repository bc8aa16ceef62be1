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

The schema is pydantic's (:mod:`pacp_codec.schema`): each section is a model
(:class:`DataConfig`, :class:`OptimConfig`, :class:`LogConfig`,
:class:`ReviveConfig`) with its keys' types and ranges; one file gives any of a
section's keys (:class:`ConfigFile`, the sections partial), a phase entry any of
its flat keys (:class:`PhaseEntry`), and every phase's merged sections are
checked whole (:class:`Sections`; across sections: :func:`_validate`).
"""

from __future__ import annotations

import typing
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, Field, create_model, model_validator

from pacp_codec.entropy import DEAD_CHANNEL_SHARE
from pacp_codec.errors import ConfigError
from pacp_codec.metrics import MS_SSIM_MIN_SIDE
from pacp_codec.models import STRIDE, MAEConfig
from pacp_codec.precision import PRECISION_CHOICES
from pacp_codec.schema import STRICT, Real, Whole, excerpt, validate
from pacp_codec.untrusted import key_names
from pacp_codec.yamlio import load_yaml

Positive = Annotated[Real, Field(gt=0)]
Count = Annotated[Whole, Field(gt=0)]


class DataConfig(BaseModel):
    model_config = STRICT
    # training images: a folder (recursively), an image, a video or a list of images (pacp_training.data),
    # or a list of such sources
    train: str | list[str] = ""
    val: str | list[str] = ""  # validation images, the same kinds of source ("" = no validation)
    crop: Whole = Field(128, gt=0, multiple_of=STRIDE)  # side of the random square training crops
    val_max_images: Whole = 0  # 0 = every validation image
    val_crop: Whole = Field(0, ge=0, multiple_of=STRIDE)  # 0 = whole images; else centre crops of this side
    # scale augmentation: each crop is cut from its image down-scaled by a factor log-uniform in
    # [scale_min, 1] (and at least what keeps the crop inside it); 1 = none (pacp_training.data.CropPlanner)
    scale_min: Real = Field(1.0, gt=0, le=1)


class OptimConfig(BaseModel):
    model_config = STRICT
    seed: Whole = 0
    batch_size: Count = 8
    max_steps: Count = 10000
    lr: Positive = 1e-4
    aux_lr: Positive = 1e-3
    lr_milestones: list[Annotated[Real, Field(gt=0, le=1)]] = [0.8, 0.95]  # fractions of max_steps
    lr_gamma: Real = 0.3
    warmup_steps: Whole = 0  # linear learning-rate ramp over a run's first steps (Trainer._lr)
    # [start, end] steps: the rate's gradient into revived latent channels (a phase's `revive`, or
    # --init from `pacp revive`) is off before start and ramps to full at end (Trainer._rate_grad)
    revived_rate_ramp: list[Real] = []
    # [start, end] steps: the same ramp for every latent channel, so that the distortion alone shapes them
    # all before the rate can take their bits away (a from-scratch run: configs/gpu_scratch.yaml)
    rate_ramp: list[Real] = []
    clip_grad: Positive = 1.0
    distortion: Literal["mse", "ms-ssim"] = "mse"  # "mse": R + λ·255²·MSE; "ms-ssim": R + λ·(1 - MS-SSIM)
    lmbdas: list[Positive] = Field([0.0018, 0.0035, 0.0067, 0.013, 0.025, 0.0483], min_length=1)
    lmbda_sampling: Literal["log_uniform", "discrete"] = "log_uniform"  # "discrete": one of `lmbdas` per sample
    quantization: Literal["noise", "mixed"] = "noise"  # decoder input in training: "noise" (paper) or "mixed" (rounded, STE)
    # transforms' arithmetic: "fp32", "bf16" (autocast; ModulatedAutoencoder.set_precision) or "auto" (bf16 where native)
    precision: Literal[PRECISION_CHOICES] = "fp32"
    max_bad_steps: Count = 20  # consecutive non-finite/exploding steps before a rollback
    max_rollbacks: Whole = 3

    @model_validator(mode="after")
    def _steps(self) -> OptimConfig:
        if not 0 <= self.warmup_steps < self.max_steps:
            raise ValueError(f"warmup_steps must be >= 0 and less than max_steps ({self.max_steps}), got {self.warmup_steps}")
        ramp = self.revived_rate_ramp
        if ramp and not (len(ramp) == 2 and all(v == int(v) for v in ramp) and 0 <= ramp[0] < ramp[1] <= self.max_steps):
            raise ValueError(f"revived_rate_ramp must be [] or two whole steps [start, end] with "
                             f"0 <= start < end <= max_steps ({self.max_steps}), got {excerpt(ramp)}")
        ramp = self.rate_ramp  # may end after the run (a run of a recipe's first steps)
        if ramp and not (len(ramp) == 2 and all(v == int(v) for v in ramp) and 0 <= ramp[0] < ramp[1]):
            raise ValueError(f"rate_ramp must be [] or two whole steps [start, end] with 0 <= start < end, "
                             f"got {excerpt(ramp)}")
        return self


class LogConfig(BaseModel):
    model_config = STRICT
    out: str = "runs/train"
    log_every: Count = 100
    val_every: Count = 2000
    ckpt_every: Count = 1000
    val_lmbdas: Count = 6  # λ values, log-spaced over the trained range, for validation


class ReviveConfig(BaseModel):
    """A phase's revival of the model's dead latent channels: the arguments of
    :func:`pacp_training.revive.revive` (and of ``pacp revive``), on ``data.train``."""

    model_config = STRICT
    # a channel with a smaller share of the bits at the largest λ is dead
    dead_share: Real = Field(DEAD_CHANNEL_SHARE, gt=0, lt=1)
    target_std: Positive = 0.5  # revived symbols' standard deviation at the largest λ, in quantisation steps
    centre: bool = False  # first give the dead channels mean zero before their GDN (centre_channels)
    fit_steps: Whole = Field(400, ge=0)  # Adam steps fitting the revived channels' densities
    crops: Count = 256  # random training crops for the analysis and the fit
    crop: Count = 128  # their side in pixels
    seed: Whole = 0  # seed of the crops and of the live channels the dead ones are revived like


class Sections(BaseModel):
    """The data, optim and log sections of one phase, complete and checked together."""

    model_config = STRICT
    data: DataConfig
    optim: OptimConfig
    log: LogConfig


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
            "data": self.data.model_dump(),
            "optim": self.optim.model_dump(),
            "log": self.log.model_dump(),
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


def _optional(annotation, metadata) -> tuple:
    """A field of a partial section: the type and range of the full one's, absent by default."""
    return (Annotated[(annotation, *metadata)] | None if metadata else annotation | None, None)


def _keys_of(model: type[BaseModel]) -> type[BaseModel]:
    """What one file (or phase entry) may give of the section ``model``: any of its keys, each typed and ranged as
    in ``model``, none required, no check across keys (the merged section gets those)."""
    return create_model(f"{model.__name__}Keys", __config__=STRICT,
                        **{name: _optional(f.annotation, f.metadata) for name, f in model.model_fields.items()})


#: The scalar types of the model section's keys (MAEConfig, a dataclass of the codec, checks its own ranges).
_MODEL_TYPES = {int: Whole, float: Real}
ModelKeys = create_model("ModelKeys", __config__=STRICT, **{
    name: (_MODEL_TYPES[kind] | None, None) for name, kind in typing.get_type_hints(MAEConfig).items()})
DataKeys, OptimKeys, LogKeys = (_keys_of(m) for m in (DataConfig, OptimConfig, LogConfig))


class ConfigFile(BaseModel):
    """What one config file holds (each section partial: ``extends`` merges them), its phases unchecked here."""

    model_config = STRICT
    extends: str | None = None
    model: ModelKeys = ModelKeys()
    data: DataKeys = DataKeys()
    optim: OptimKeys = OptimKeys()
    log: LogKeys = LogKeys()
    phases: Any = None


class Reanchor(BaseModel):
    model_config = STRICT
    lmbda_min: Real | None = None
    lmbda_max: Real | None = None


class Widen(BaseModel):
    model_config = STRICT
    N: Whole


#: The section of each data, optim and log key that a phase entry may give (all but optim.max_steps,
#: which is the entry's `steps`, and log.out, of which each phase's folder is a sub-folder).
PHASE_KEYS = {name: section for section, model in (("data", DataConfig), ("optim", OptimConfig), ("log", LogConfig))
              for name in model.model_fields if (section, name) not in (("optim", "max_steps"), ("log", "out"))}
#: The model changes a phase entry may give, applied at its start in this order.
CHANGES = ("revive", "reanchor", "widen")


class PhaseEntry(BaseModel):
    """One entry of ``phases:``, its flat keys sorted into their sections."""

    model_config = STRICT
    steps: Count
    data: DataKeys = DataKeys()
    optim: OptimKeys = OptimKeys()
    log: LogKeys = LogKeys()
    revive: ReviveConfig | None = None
    reanchor: Reanchor | None = None
    widen: Widen | None = None


#: The smallest crop side, a multiple of the network's stride, on which MS-SSIM's 5 scales are defined.
MS_SSIM_MIN_CROP = -(-MS_SSIM_MIN_SIDE // STRIDE) * STRIDE


def _validate(cfg: Settings) -> None:
    """The checks across sections (each section's own are its model's)."""
    o, d = cfg.optim, cfg.data
    if o.distortion == "ms-ssim" and d.crop < MS_SSIM_MIN_CROP:
        raise ConfigError(f"optim.distortion 'ms-ssim' needs data.crop >= {MS_SSIM_MIN_CROP} (5 MS-SSIM scales)")
    if o.distortion == "ms-ssim" and 0 < d.val_crop < MS_SSIM_MIN_CROP:
        raise ConfigError(f"optim.distortion 'ms-ssim' needs data.val_crop 0 (whole images) or >= {MS_SSIM_MIN_CROP} "
                          f"(MS-SSIM is undefined under {MS_SSIM_MIN_SIDE} px), got {d.val_crop}")
    lo, hi = min(o.lmbdas), max(o.lmbdas)
    if lo < cfg.model.lmbda_min * (1 - 1e-9) or hi > cfg.model.lmbda_max * (1 + 1e-9):
        raise ConfigError(
            f"optim.lmbdas span [{lo}, {hi}] but the model's λ range is "
            f"[{cfg.model.lmbda_min}, {cfg.model.lmbda_max}]"
        )


def check_data_source(path: str, what: str) -> None:
    """:class:`ConfigError` naming the source (a short excerpt of a long name) unless ``path`` exists: a folder,
    an image, a video or a list of images (:mod:`pacp_training.data`)."""
    try:
        found = Path(path).exists()
    except OSError:  # a name too long for the file system, say
        found = False
    if not found:
        shown = path if len(path) <= 200 else excerpt(path, 120)
        raise ConfigError(f"{what} {shown} does not exist")


SECTIONS = ("model", "data", "optim", "log")
#: Most configs one may extend, one after another.
MAX_EXTENDS = 16
DATA_PATH_KEYS = ("train", "val")


def _resolved(sources: str | list[str], folder: Path) -> str | list[str]:
    """A data key's source (or each of its sources) resolved against ``folder`` where relative."""
    if isinstance(sources, list):
        return [_resolved(source, folder) for source in sources]
    return sources if not sources or Path(sources).is_absolute() else str((folder / sources).resolve())


def _phase_entry(entry) -> dict:
    """One entry of ``phases:`` checked (:class:`PhaseEntry`), as a flat mapping of its keys to converted values."""
    if not isinstance(entry, dict):
        raise ConfigError(f"must be a mapping of keys, got {excerpt(entry)}")
    entry = {key: value for key, value in entry.items() if value is not None}  # a key set to null is one not given
    known = {"steps", *PHASE_KEYS, *CHANGES}
    unknown = sorted(set(entry) - known, key=str)
    if unknown:
        raise ConfigError(f"unknown key(s) {key_names(unknown)} (known: {', '.join(sorted(known))})")
    nested: dict = {}
    for key, value in entry.items():
        if key in PHASE_KEYS:
            nested.setdefault(PHASE_KEYS[key], {})[key] = value
        else:
            nested[key] = value
    checked = validate(PhaseEntry, nested)
    if checked.reanchor is not None and not checked.reanchor.model_fields_set:
        raise ConfigError("'reanchor' must give lmbda_min, lmbda_max or both")
    return {key: (checked.steps if key == "steps" else getattr(getattr(checked, PHASE_KEYS[key]), key)
                  if key in PHASE_KEYS else getattr(checked, key).model_dump(exclude_unset=True))
            for key in entry}


def _read_phases(phases, folder: Path) -> list[dict]:
    """The entries of ``phases:`` checked (:func:`_phase_entry`), their data paths resolved against ``folder``."""
    if not isinstance(phases, list) or not phases:
        raise ConfigError(f"'phases' must be a non-empty list of phases, got {excerpt(phases)}")
    entries = []
    for number, entry in enumerate(phases, 1):
        try:
            entry = _phase_entry(entry)
        except ConfigError as exc:
            raise ConfigError(f"phase {number}: {exc}") from None
        for key in DATA_PATH_KEYS:
            if key in entry:
                entry[key] = _resolved(entry[key], folder)
        entries.append(entry)
    return entries


def _read_sections(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """One config file's sections merged over those of the config it ``extends``, and its phases.

    ``extends: OTHER.yaml`` (relative to the file's folder) names a base config; the
    file's keys replace the base's key by key within each section, and its ``phases``
    replace the base's. Each file is checked on its own (:class:`ConfigFile`: unknown
    sections or keys, wrong types, values out of range), so an error names the file it
    is in, and data folders are resolved against the folder of the file that sets them.
    """
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist"
                          + (f" (extended by {chain[-1]})" if chain else ""))
    resolved = path.resolve()
    if resolved in chain:
        raise ConfigError(f"{path}: 'extends' makes a cycle ({' -> '.join(str(c) for c in chain + (resolved,))})")
    if len(chain) >= MAX_EXTENDS:
        raise ConfigError(f"{path}: 'extends' chains more than {MAX_EXTENDS} files")
    raw = load_yaml(path, "config") or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: top level must be a mapping of sections")
    parent = raw.get("extends")
    if parent is not None and not isinstance(parent, str):
        raise ConfigError(f"{path}: 'extends' must be the path of another config, got {excerpt(parent)}")
    given = validate(ConfigFile, {k: v for k, v in raw.items() if v is not None}, str(path), root="section")
    own = {name: getattr(given, name).model_dump(exclude_unset=True, exclude_none=True) for name in SECTIONS}
    try:
        own["phases"] = None if given.phases is None else _read_phases(given.phases, path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    for key in DATA_PATH_KEYS:
        if key in own["data"]:
            own["data"][key] = _resolved(own["data"][key], path.parent)
    if parent is None:
        return own
    merged = _read_sections(path.parent / parent, chain + (resolved,))
    for name in SECTIONS:
        merged[name].update(own[name])
    if own["phases"] is not None:
        merged["phases"] = own["phases"]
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
        if section == "data" and name in DATA_PATH_KEYS:
            value = _resolved(value, Path.cwd())  # a command-line path is relative to the working directory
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
            if reanchor is not None:
                model = replace(model, lmbda_min=reanchor[0], lmbda_max=reanchor[1])
            if widen is not None:
                if widen <= model.N:
                    raise ConfigError(f"widen.N must be larger than the model's N ({model.N}), got {widen}")
                model = replace(model, N=widen)
            folder = Path(out) / f"phase-{number:02d}" if sections["phases"] else Path(out)
            settings = validate(Sections, {**current, "log": {**current["log"], "out": str(folder)}})
        except ValueError as exc:  # MAEConfig's own range checks
            raise ConfigError(f"{where}{exc}") from None
        except ConfigError as exc:
            raise ConfigError(f"{where}{exc}") from None
        phase = Phase(model=model, data=settings.data, optim=settings.optim, log=settings.log, number=number,
                      start_model=start, revive=revive, reanchor=reanchor, widen=widen,
                      given={k: (revive.model_dump() if k == "revive" else v) for k, v in entry.items()})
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
        out = sections["log"].get("out", LogConfig.model_fields["out"].default)
        if not Path(out).is_absolute():
            sections["log"]["out"] = out = str(Path.cwd() / out)
        run = _resolve_phases(sections, out)
        # a config with phases: its sections are what phase 1 starts from, of phase 1's steps
        top = validate(Sections, {"data": sections["data"], "log": sections["log"],
                                  "optim": {**sections["optim"], "max_steps": run[0].optim.max_steps}})
        cfg = TrainConfig(model=MAEConfig(**sections["model"]), data=top.data, optim=top.optim, log=top.log,
                          source=str(path), phases=run, has_phases=sections["phases"] is not None,
                          first_phase=first, last_phase=last)
        for phase in run:
            phase.source = str(path)
            if not phase.data.train:
                raise ConfigError("data.train (the training images) is required")
            for key, what in (("train", "training data"), ("val", "validation data")):
                sources = getattr(phase.data, key)
                for source in sources if isinstance(sources, list) else [sources] if sources else []:
                    check_data_source(source, what)
    except ValueError as exc:  # a dataclass's own range checks (MAEConfig)
        raise ConfigError(f"{path}: {exc}") from None
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg
