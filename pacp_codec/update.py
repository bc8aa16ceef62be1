"""Model updates: what an RSU sends after fine-tuning a model to one camera (paper, appendix "Fine-tuning Phase").

An **update** is the difference of an adapted model from its BASE, for the
parameters that were adapted (:data:`PARAMETER_SETS`), quantised to a grid and
entropy coded. Its size is what the adaptation costs to send to the encoder and
the decoder; applying it to BASE (:func:`apply_update`) gives a model whose
weights, model id and so every decoded file are bit for bit those of the
adapted model.

Quantisation. Each adapted tensor ``t`` has a float32 step ``s_t``
(:func:`quantization_steps`): ``rel · rms(BASE_t)`` for the large tensors (at
least :data:`LARGE_TENSOR` weights: the four inner convolutions, nine tenths
of the weights), ``rel`` the update's relative step
(:data:`DEFAULT_RELATIVE_STEP`); an absolute ``small`` step
(:data:`DEFAULT_SMALL_STEP`) for every other tensor, where bits are cheap and
a step relative to the values would be far coarser than what fine-tuning moves
them by (the entropy model's quantiles have an RMS of 16). The adapted weights are exactly ``BASE_t + q_t · s_t`` with integer
``q_t`` (``BASE_t`` itself where ``q_t`` is 0), computed in float32 by :func:`dequantize`, the one formula the
fine-tuning (which trains on this grid with a straight-through gradient) and
:func:`apply_update` share. So what is evaluated is what is sent.

File (``update.pacpu``)::

    magic "PACPUPD" 0x01 | BASE's model id (8 bytes) | the adapted model's id (8 bytes) | LZMA2 stream

The LZMA2 stream (raw, preset 9 extreme; Python's ``lzma``) holds one line of
JSON (the architecture, the parameter sets, and per tensor its name, integer
type and step, for the tensors not all zero; optionally the adapted model's λ
table, its (λ, bpp) points) and then each of those tensors' ``q_t`` as
little-endian int8/int16/int32, in that order; the sets name the adapted
tensors. Applying checks BASE's id before anything else and the adapted id after, so a foreign base or a corrupt file is
refused and never gives a wrong model.
"""

from __future__ import annotations

import json
import lzma
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .checkpoint import model_id
from .errors import ConfigError, PacpError
from .fileio import atomic_write_bytes
from .models import MAEConfig, ModulatedAutoencoder
from .parameter_sets import PARAMETER_SETS, matches, parse_sets  # noqa: F401  (PARAMETER_SETS re-exported)

MAGIC = b"PACPUPD\x01"
UPDATE_FORMAT = "pacp-update"
UPDATE_VERSION = 1
#: What ``pacp finetune`` names the update it writes in its folder.
UPDATE_NAME = "update.pacpu"
#: The quantisation step of each large adapted tensor, as a fraction of the RMS of its base values.
DEFAULT_RELATIVE_STEP = 0.1
#: The quantisation step of every other adapted tensor (absolute: ten Adam steps at pacp finetune's 5e-5).
DEFAULT_SMALL_STEP = 5e-4
#: Tensors with at least this many weights get the relative step.
LARGE_TENSOR = 65536
_FILTERS = [{"id": lzma.FILTER_LZMA2, "preset": 9 | lzma.PRESET_EXTREME}]
_INT_TYPES = (("int8", np.int8), ("int16", np.int16), ("int32", np.int32))


class UpdateError(PacpError):
    """An update file is unreadable, corrupt, or made for another base model."""


def adapted_names(model: ModulatedAutoencoder, sets: list[str]) -> list[str]:
    """The names of the parameters of ``model`` in the union of ``sets``, in the model's order."""
    sets = parse_sets(sets)
    return [name for name, _ in model.named_parameters() if matches(name, sets)]


def quantization_steps(base: ModulatedAutoencoder, names: list[str], relative_step: float = DEFAULT_RELATIVE_STEP,
                       small_step: float = DEFAULT_SMALL_STEP) -> dict[str, torch.Tensor]:
    """Per adapted tensor, its float32 step (a 0-d tensor): ``relative_step · rms(BASE_t)`` for a tensor of at
    least :data:`LARGE_TENSOR` weights (``small_step`` if its RMS is 0), ``small_step`` for any other."""
    for what, value in (("relative", relative_step), ("small", small_step)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f"the update's {what} step must be a positive number, got {value!r}")
    params = dict(base.named_parameters())
    steps = {}
    for name in names:
        rms = float(params[name].detach().double().pow(2).mean().sqrt())
        large = params[name].numel() >= LARGE_TENSOR and rms > 0
        steps[name] = torch.tensor(relative_step * rms if large else small_step, dtype=torch.float32)
    return steps


def quantize(theta: torch.Tensor, base: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
    """The integers ``q`` of the grid point nearest ``theta``: round((theta - base) / step), int64."""
    return torch.round((theta.detach().float() - base.float()) / step).to(torch.int64)


def dequantize(base: torch.Tensor, q: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
    """``base + q · step`` in float32, two separate operations, and ``base`` itself where ``q`` is 0 (so a
    weight of -0.0 stays -0.0): the adapted weights, the same bits everywhere."""
    base = base.detach().float()
    return torch.where(q == 0, base, torch.add(base, torch.mul(q.to(torch.float32), step.to(torch.float32))))


@dataclass
class Update:
    """A decoded update: the ids of its base and of the adapted model, and each adapted tensor's ``q`` and step."""

    base_id: bytes
    adapted_id: bytes
    config: dict
    sets: list[str]
    #: how the steps were chosen (:func:`quantization_steps`): {"relative": ..., "small": ...}; informative
    steps_rule: dict
    #: name -> (q as an int64 tensor of the parameter's shape, its float32 step as a 0-d tensor)
    tensors: dict[str, tuple[torch.Tensor, torch.Tensor]]
    #: the adapted model's λ table as ``{"lmbdas": [...], "bpps": [...], "psnrs": [...]}`` (``psnrs``
    #: optional; :class:`pacp_codec.lambda_table.LambdaTable`'s points), or None
    table: dict | None = None
    info: dict = field(default_factory=dict)

    @property
    def nonzero(self) -> int:
        """Number of adapted weights that differ from the base."""
        return sum(int(torch.count_nonzero(q)) for q, _ in self.tensors.values())

    @property
    def adapted(self) -> int:
        """Number of weights in the adapted tensors (changed or not)."""
        return sum(q.numel() for q, _ in self.tensors.values())

    def symbol_entropy_bits(self) -> float:
        """The zeroth-order empirical entropy of all ``q`` symbols, per tensor, summed (bits): what an ideal
        coder with one adaptive histogram per tensor would spend on them, side information not counted."""
        total = 0.0
        for q, _ in self.tensors.values():
            _, counts = torch.unique(q, return_counts=True)
            p = counts.double() / q.numel()
            total += float(-(counts.double() * torch.log2(p)).sum())
        return total


def make_update(base: ModulatedAutoencoder, adapted: ModulatedAutoencoder, sets: list[str],
                steps: dict[str, torch.Tensor], steps_rule: dict, table: dict | None = None) -> Update:
    """The update from ``base`` to ``adapted``, whose adapted tensors must lie on the grid of ``steps`` and
    whose other weights and buffers must equal the base's; :class:`UpdateError` otherwise."""
    if base.config != adapted.config:
        raise UpdateError(f"the adapted model's architecture {adapted.config.to_dict()} differs from the base's "
                          f"{base.config.to_dict()}")
    base_state, state = base.state_dict(), adapted.state_dict()
    names = set(steps)
    tensors = {}
    for name, value in state.items():
        if name not in names:
            if not torch.equal(value, base_state[name]):
                raise UpdateError(f"{name} differs from the base but is not among the adapted parameters")
            continue
        q = quantize(value, base_state[name], steps[name])
        if not torch.equal(dequantize(base_state[name], q, steps[name]), value):
            raise UpdateError(f"{name} is not on the update's quantisation grid")
        tensors[name] = (q, steps[name])
    return Update(model_id(base), model_id(adapted), adapted.config.to_dict(), parse_sets(sets), dict(steps_rule),
                  tensors, table)


def encode_update(update: Update) -> bytes:
    """The update's file bytes (module docstring)."""
    entries, arrays = [], []
    for name, (q, step) in update.tensors.items():
        if not torch.any(q):
            continue
        lo, hi = int(q.min()), int(q.max())
        kind, dtype = next((k, t) for k, t in _INT_TYPES if np.iinfo(t).min <= lo and hi <= np.iinfo(t).max)
        entries.append({"name": name, "int": kind, "step": float(step)})
        arrays.append(q.numpy().astype(dtype).astype(np.dtype(dtype).newbyteorder("<")).tobytes())
    header = {"format": UPDATE_FORMAT, "version": UPDATE_VERSION, "config": update.config, "sets": update.sets,
              "steps": update.steps_rule, "tensors": entries}
    if update.table is not None:
        header["table"] = {key: list(update.table[key]) for key in ("lmbdas", "bpps", "psnrs") if key in update.table}
    if update.info:
        header["info"] = update.info
    payload = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode("utf-8") + b"\n" + b"".join(arrays)
    return MAGIC + update.base_id + update.adapted_id + lzma.compress(payload, format=lzma.FORMAT_RAW, filters=_FILTERS)


def peek_ids(data: bytes) -> tuple[bytes, bytes]:
    """(BASE's id, the adapted model's id) from an update's first bytes; :class:`UpdateError` if it is none."""
    if len(data) < len(MAGIC) + 16 or data[: len(MAGIC)] != MAGIC:
        raise UpdateError("not a pacp update file (bad magic)")
    i = len(MAGIC)
    return data[i : i + 8], data[i + 8 : i + 16]


def decode_update(data: bytes, base: ModulatedAutoencoder) -> Update:
    """Parses an update for ``base`` (which gives the tensors' shapes); refuses one made for another base."""
    base_id, adapted_id = peek_ids(data)
    have = model_id(base)
    if base_id != have:
        raise UpdateError(f"the update was made for base model {base_id.hex()}, this base is {have.hex()}: "
                          "apply it to the model it was fine-tuned from")
    try:
        payload = lzma.decompress(data[len(MAGIC) + 16 :], format=lzma.FORMAT_RAW, filters=_FILTERS)
        line, _, blob = payload.partition(b"\n")
        header = json.loads(line)
        if header.get("format") != UPDATE_FORMAT or header.get("version") != UPDATE_VERSION:
            raise UpdateError(f"not a pacp update (format {header.get('format')!r}, version {header.get('version')!r})")
        if MAEConfig.from_dict(header["config"]) != base.config:
            raise UpdateError(f"the update is for architecture {header['config']}, the base is {base.config.to_dict()}")
        params = dict(base.named_parameters())
        tensors = {name: (torch.zeros(params[name].shape, dtype=torch.int64), torch.tensor(0.0))
                   for name in adapted_names(base, header["sets"])}
        offset = 0
        for entry in header["tensors"]:  # the coded ones, in the order of their arrays
            name, shape = entry["name"], params[entry["name"]].shape
            if name not in tensors:
                raise UpdateError(f"coded tensor {name} is not among the adapted ones")
            dtype = np.dtype(dict(_INT_TYPES)[entry["int"]]).newbyteorder("<")
            count = int(np.prod(shape))
            if offset + count * dtype.itemsize > len(blob):
                raise UpdateError("truncated update")
            q = torch.from_numpy(np.frombuffer(blob, dtype, count, offset).astype(np.int64)).reshape(shape)
            tensors[name] = (q, torch.tensor(entry["step"], dtype=torch.float32))
            offset += count * dtype.itemsize
        if offset != len(blob):
            raise UpdateError("update has trailing bytes")
    except UpdateError:
        raise
    except (lzma.LZMAError, json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise UpdateError(f"corrupt update ({exc})") from None
    return Update(base_id, adapted_id, header["config"], header["sets"], header["steps"], tensors,
                  header.get("table"), header.get("info", {}))


def apply_update(base: ModulatedAutoencoder, update: Update | bytes) -> ModulatedAutoencoder:
    """A new model: ``base`` with ``update`` applied (an :class:`Update` or an update file's bytes).

    Refuses an update made for another base, and checks that the result is the
    adapted model the update names (its model id), so it decodes every file
    exactly as the adapted model does.
    """
    if isinstance(update, (bytes, bytearray)):
        update = decode_update(bytes(update), base)
    have = model_id(base)
    if update.base_id != have:
        raise UpdateError(f"the update was made for base model {update.base_id.hex()}, this base is {have.hex()}: "
                          "apply it to the model it was fine-tuned from")
    model = fresh_copy(base)
    params = dict(model.named_parameters())
    with torch.no_grad():
        for name, (q, step) in update.tensors.items():
            if torch.any(q):
                params[name].copy_(dequantize(params[name], q, step))
    got = model_id(model)
    if got != update.adapted_id:
        raise UpdateError(f"applying the update gave model {got.hex()}, not the adapted model {update.adapted_id.hex()} "
                          "it names: the file is corrupt")
    return model.eval()


def fresh_copy(model: ModulatedAutoencoder) -> ModulatedAutoencoder:
    """A new model with ``model``'s weights, detached, on the CPU, whatever device and training state ``model`` is in."""
    with torch.random.fork_rng(devices=[]):  # the throw-away initial weights draw nothing from the caller's generator
        copied = ModulatedAutoencoder(model.config)
    copied.load_state_dict({k: v.detach().cpu() for k, v in model.state_dict().items()})
    return copied


def write_update(path: str | os.PathLike, update: Update) -> int:
    """Writes the update file atomically; returns its size in bytes."""
    data = encode_update(update)
    atomic_write_bytes(path, data)
    return len(data)


def read_update(path: str | os.PathLike) -> bytes:
    """An update file's bytes; :class:`UpdateError` if missing or not an update."""
    path = Path(path)
    if not path.is_file():
        raise UpdateError(f"{path}: no such update file")
    data = path.read_bytes()
    try:
        peek_ids(data)
    except UpdateError as exc:
        raise UpdateError(f"{path}: {exc}") from None
    return data
