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

File (``update.pacpu``, format version 3; big-endian sizes)::

    magic "PACPUPD" 0x03 | BASE's model id (8 bytes) | the adapted model's id (8 bytes)
    | n, the size of the decompressed content (u32) | LZMA2 stream | CRC-32 of everything before it (u32)

The LZMA2 stream (raw, preset 9 extreme; Python's ``lzma``) decompresses to
exactly ``n`` bytes: one line of JSON (the architecture, the parameter sets,
and per tensor its name, integer type and step, for the tensors not all zero;
optionally the adapted model's λ table, its (λ, bpp) points) and then each of
those tensors' ``q_t`` as little-endian int8/int16/int32, in that order; the
sets name the adapted tensors.

**Context tables** (version 3). When the base has causal-context tables
(:mod:`pacp_codec.context`), the header's ``context`` names the coding id of
the base's tables and of the adapted model's (:attr:`~pacp_codec.context.ContextTables.coding_id`),
and lists the stored table arrays (:meth:`~pacp_codec.context.ContextTables.stored_arrays`)
that differ from the base's, each with its integer type; their differences
follow the tensors' arrays, little-endian: ``adapted - base`` element by
element, for ``cdf`` the difference of successive differences (the change of
each pmf value, mostly 0; summed back on reading). Every array keeps the
base's shape, so the structure of the tables (bands, orders, references,
weights, thresholds, CDF layout) is the base's unless the update changes it
value by value. The tables read back are validated field by field
(:meth:`~pacp_codec.context.ContextTables.from_stored`: shapes, types, ranges,
monotone CDFs), stamped with the adapted model's id, and their coding id must
be the one the header names: so a file coded with other tables is refused by
the codec, never decoded with wrong ones. Version 2 (no tables) is still
read; :func:`adapted_tables` gives the model it makes BASE's tables,
restamped with its id.
Version 1 (no size, no checksum) is no longer read.

Reading trusts nothing (:func:`decode_update`): BASE's id is checked first,
then the checksum over the whole file (ids, header, table and body alike),
then ``n`` against the most a model of BASE's size can need, before anything
is decompressed; the stream is decompressed in bounded memory and must end
exactly at ``n`` bytes and at the checksum (no trailing data); every field of
the JSON header is checked by type and range in one place
(:func:`check_header`) before any is used; and the applied model's id must be
the adapted one the file names. So a foreign base, a corrupt or crafted file
is refused with one line and never gives a wrong model (or wrong tables).
"""

from __future__ import annotations

import json
import lzma
import math
import os
import struct
import zlib
from dataclasses import dataclass, replace

import numpy as np
import torch

from .checkpoint import model_id
from .context import ContextTables
from .errors import CheckpointError, ConfigError, PacpError
from .fileio import atomic_write_bytes
from .lambda_table import LambdaTable, LutError
from .models import ModulatedAutoencoder
from .parameter_sets import PARAMETER_SETS, matches, parse_sets  # noqa: F401  (PARAMETER_SETS re-exported)
from .untrusted import excerpt, is_number, parse_json, read_bounded

UPDATE_FORMAT = "pacp-update"
UPDATE_VERSION = 3
#: The versions read: 2 (no context tables) and 3.
READ_VERSIONS = (2, 3)
MAGIC = b"PACPUPD" + bytes([UPDATE_VERSION])
#: magic, BASE's id, the adapted model's id, the decompressed size
_FIXED = struct.Struct(">8s8s8sI")
CRC_SIZE = 4
#: Largest update file read (bytes): 64 M weights at int32.
MAX_UPDATE_BYTES = 256 << 20
#: Largest JSON header line of an update (bytes).
MAX_HEADER_BYTES = 1 << 20
#: Most points a λ table carried by an update may have.
MAX_TABLE_POINTS = 1024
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
#: the integer types of the context tables' differences (their int64 tensors may differ by more than int32)
_TABLE_INT_TYPES = _INT_TYPES + (("int64", np.int64),)
#: stored table arrays whose differences of successive differences are coded (the CDFs: the change of each pmf value)
_DIFFERENCED = ("cdf",)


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
    #: the adapted model's context tables (stamped with its id), or None: it has none
    context: ContextTables | None = None
    #: the base's context tables, which ``context`` is coded against (needed to encode when ``context`` is set)
    base_context: ContextTables | None = None
    #: the format version it was read from (what :func:`adapted_tables` goes by)
    version: int = UPDATE_VERSION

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
                steps: dict[str, torch.Tensor], steps_rule: dict, table: dict | None = None,
                context: ContextTables | None = None, base_context: ContextTables | None = None) -> Update:
    """The update from ``base`` to ``adapted``, whose adapted tensors must lie on the grid of ``steps`` and
    whose other weights and buffers must equal the base's; :class:`UpdateError` otherwise. ``context``: the
    adapted model's context tables (stamped with its id), coded against ``base_context``, the base's (whose
    arrays must have the same shapes)."""
    if context is not None and (base_context is None or context.model_id != model_id(adapted)):
        raise UpdateError("the adapted context tables must be stamped with the adapted model's id, and the base's "
                          "tables given to code them against")
    if context is not None and any(a.shape != b.shape for a, b in zip(context.stored_arrays().values(),
                                                                        base_context.stored_arrays().values())):
        raise UpdateError("the adapted context tables' arrays differ in shape from the base's")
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
                  tensors, table, context, base_context if context is not None else None)


def encode_update(update: Update) -> bytes:
    """The update's file bytes (module docstring)."""
    entries, arrays = [], []
    for name, (q, step) in update.tensors.items():
        if not torch.any(q):
            continue
        kind, dtype = _small_int(q.numpy(), _INT_TYPES)
        entries.append({"name": name, "int": kind, "step": float(step)})
        arrays.append(q.numpy().astype(dtype).astype(np.dtype(dtype).newbyteorder("<")).tobytes())
    header = {"format": UPDATE_FORMAT, "version": UPDATE_VERSION, "config": update.config, "sets": update.sets,
              "steps": update.steps_rule, "tensors": entries}
    if update.table is not None:
        header["table"] = {key: list(update.table[key]) for key in ("lmbdas", "bpps", "psnrs") if key in update.table}
    if update.context is not None:
        header["context"], table_arrays = _encode_tables(update.context, update.base_context)
        arrays += table_arrays
    payload = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode("utf-8") + b"\n" + b"".join(arrays)
    body = (_FIXED.pack(MAGIC, update.base_id, update.adapted_id, len(payload))
            + lzma.compress(payload, format=lzma.FORMAT_RAW, filters=_FILTERS))
    return body + struct.pack(">I", zlib.crc32(body))


def _small_int(values: np.ndarray, types) -> tuple[str, type]:
    """The smallest of ``types`` that holds every value of the non-empty int64 array ``values``."""
    lo, hi = int(values.min()), int(values.max())
    return next((k, t) for k, t in types if np.iinfo(t).min <= lo and hi <= np.iinfo(t).max)


def _encode_tables(tables: ContextTables, base: ContextTables) -> tuple[dict, list[bytes]]:
    """The header's ``context`` and the arrays of the differences of ``tables`` from ``base`` (module docstring)."""
    entries, arrays = [], []
    have = base.stored_arrays()
    for name, value in tables.stored_arrays().items():
        delta = value.astype(np.int64).ravel() - have[name].astype(np.int64).ravel()
        if name in _DIFFERENCED:
            delta = np.diff(delta, prepend=0)
        if not delta.any():
            continue
        kind, dtype = _small_int(delta, _TABLE_INT_TYPES)
        entries.append({"name": name, "int": kind})
        arrays.append(delta.astype(np.dtype(dtype).newbyteorder("<")).tobytes())
    return {"base": base.coding_id.hex(), "adapted": tables.coding_id.hex(), "arrays": entries}, arrays


def peek_ids(data: bytes) -> tuple[bytes, bytes]:
    """(BASE's id, the adapted model's id) from an update's first bytes; :class:`UpdateError` if it is none."""
    if len(data) < len(MAGIC) or data[: len(MAGIC) - 1] != MAGIC[:-1]:
        raise UpdateError("not a pacp update file (bad magic)")
    if data[len(MAGIC) - 1] not in READ_VERSIONS:
        raise UpdateError(f"update format version {data[len(MAGIC) - 1]}: this build reads versions "
                          f"{' and '.join(map(str, READ_VERSIONS))}")
    if len(data) < _FIXED.size + CRC_SIZE:
        raise UpdateError(f"truncated update: {len(data)} bytes, its fixed fields alone need {_FIXED.size + CRC_SIZE}")
    _, base_id, adapted_id, _ = _FIXED.unpack_from(data)
    return base_id, adapted_id


def decode_update(data: bytes, base: ModulatedAutoencoder, base_context: ContextTables | None = None) -> Update:
    """Parses an update for ``base`` (which gives the tensors' shapes) and ``base_context``, the base's context
    tables (None: it has none; an update that carries tables is then refused); refuses one made for another
    base, and any defect of the file, with an :class:`UpdateError` (module docstring: what is checked, in order)."""
    base_id, adapted_id = peek_ids(data)
    have = model_id(base)
    if base_id != have:
        raise UpdateError(f"the update was made for base model {base_id.hex()}, this base is {have.hex()}: "
                          "apply it to the model it was fine-tuned from")
    table_size = 0 if base_context is None else sum(a.size for a in base_context.stored_arrays().values())
    limit = MAX_HEADER_BYTES + 1 + 4 * sum(p.numel() for p in base.parameters()) + 8 * table_size
    payload = _decompress(memoryview(data), limit)
    line, newline, blob = payload.partition(b"\n")
    if not newline:
        raise UpdateError("corrupt update: its content has no header line")
    parsed = parse_json(line, "corrupt update: its header", UpdateError, MAX_HEADER_BYTES)
    header = check_header(parsed, base, adapted_id, data[len(MAGIC) - 1], base_context)
    tensors, offset = _read_tensors(header["tensors"], blob, base, header["sets"])
    context = None
    if "context" in header:
        context, offset = _read_tables(header["context"], blob, offset, base_context, adapted_id)
    if offset != len(blob):
        raise UpdateError(f"corrupt update: {len(blob) - offset:,} bytes after its last coded array")
    return Update(base_id, adapted_id, header["config"], header["sets"], header["steps"], tensors, header.get("table"),
                  context, base_context if context is not None else None, data[len(MAGIC) - 1])


def adapted_tables(update: Update, base_context: ContextTables | None) -> ContextTables | None:
    """The context tables of the model ``update`` gives: those it carries; for a version-2 update (made before
    updates carried tables) ``base_context``, BASE's, restamped with the adapted model's id (the best tables there
    are for it; the same on every machine that applies it, and their coding id is no other tables'); else None."""
    if update.context is not None:
        return update.context
    if update.version != 2 or base_context is None:
        return None
    info = {"restamped_from": base_context.coding_id.hex(), "fitted_to_model": base_context.model_id.hex(),
            "made_by": "a version-2 update, which carries no tables"}
    return replace(base_context, model_id=update.adapted_id, info=info)


def _decompress(data: memoryview, limit: int) -> bytes:
    """The content of an update file whose fixed fields are read: checksum first, then the announced size
    against ``limit``, then the LZMA2 stream into at most that size (so a bomb costs no more memory than an
    honest file); the stream must end exactly at the checksum."""
    (size,) = struct.unpack_from(">I", data, _FIXED.size - 4)
    (crc,) = struct.unpack_from(">I", data, len(data) - CRC_SIZE)
    if zlib.crc32(data[:-CRC_SIZE]) != crc:
        raise UpdateError("corrupt update: checksum mismatch")
    if size > limit:
        raise UpdateError(f"the update announces {size:,} bytes of content, more than the {limit:,} "
                          "an update of this base can hold")
    decompressor = lzma.LZMADecompressor(format=lzma.FORMAT_RAW,
                                         filters=[{"id": lzma.FILTER_LZMA2, "dict_size": max(size, 4096)}])
    try:
        payload = decompressor.decompress(data[_FIXED.size : -CRC_SIZE], max_length=size + 1)
    except lzma.LZMAError as exc:
        raise UpdateError(f"corrupt update: its compressed stream is damaged ({exc})") from None
    if len(payload) > size:
        raise UpdateError(f"corrupt update: its content is longer than the {size:,} bytes it announces")
    if not decompressor.eof:
        raise UpdateError("truncated update: its compressed stream ends early")
    if decompressor.unused_data:
        raise UpdateError(f"corrupt update: {len(decompressor.unused_data):,} bytes of trailing data "
                          "after its compressed stream")
    if len(payload) != size:
        raise UpdateError(f"corrupt update: its content is {len(payload):,} bytes, it announces {size:,}")
    return payload


def _refuse(what: str, value: object, expected: str) -> UpdateError:
    return UpdateError(f"corrupt update: its header's {what} is {excerpt(value)}, expected {expected}")


def check_header(header: object, base: ModulatedAutoencoder, adapted_id: bytes, version: int = UPDATE_VERSION,
                 base_context: ContextTables | None = None) -> dict:
    """The parsed JSON header of an update of format ``version`` for ``base`` and its context tables
    ``base_context``, every field checked by type and range: the one place that does. Returns it with ``sets``
    normalised; :class:`UpdateError` naming the first bad field."""
    if not isinstance(header, dict):
        raise _refuse("top level", header, "a JSON object")
    required = {"format", "version", "config", "sets", "steps", "tensors"}
    optional = {"table"} if version == 2 else {"table", "context"}
    if not required <= set(header) <= required | optional:
        raise _refuse("keys", sorted(header), f"{', '.join(sorted(required))} and optionally {' and '.join(sorted(optional))}")
    if header["format"] != UPDATE_FORMAT or header["version"] != version:
        raise UpdateError(f"not a pacp update (format {excerpt(header['format'])}, "
                          f"version {excerpt(header['version'])})")
    if header["config"] != base.config.to_dict():
        raise UpdateError(f"the update is for architecture {excerpt(header['config'], 200)}, "
                          f"the base is {base.config.to_dict()}")
    sets = header["sets"]
    if not isinstance(sets, list) or not sets or not all(isinstance(s, str) for s in sets):
        raise _refuse("sets", sets, f"a list of parameter set names ({', '.join(PARAMETER_SETS)})")
    try:
        sets = parse_sets(sets)
    except ConfigError as exc:
        raise UpdateError(f"corrupt update: {exc}") from None
    steps = header["steps"]
    if (not isinstance(steps, dict) or set(steps) != {"relative", "small"}
            or not all(is_number(v) and v > 0 for v in steps.values())):
        raise _refuse("steps", steps, "{relative: a positive number, small: a positive number}")
    _check_entries(header["tensors"], adapted_names(base, sets))
    if "table" in header:
        _check_table(header["table"], adapted_id)
    if "context" in header:
        _check_context(header["context"], base_context)
    return header | {"sets": sets}


def _check_context(context: object, base_context: ContextTables | None) -> None:
    """The header's ``context``: {base, adapted: coding ids (16 hex digits), arrays: [{name, int}, ...]}, the base
    id that of ``base_context``, each name a stored table array's, once."""
    if not isinstance(context, dict) or set(context) != {"base", "adapted", "arrays"}:
        raise _refuse("context", context, "{base, adapted, arrays}")
    for key in ("base", "adapted"):
        value = context[key]
        if not (isinstance(value, str) and len(value) == 16 and all(c in "0123456789abcdef" for c in value)):
            raise _refuse(f"context.{key}", value, "a coding id (16 lower-case hexadecimal digits)")
    if base_context is None:
        raise UpdateError(f"the update carries context tables coded against tables {context['base']}; the base has "
                          "no context tables (NAME_context.safetensors beside it)")
    if context["base"] != base_context.coding_id.hex():
        raise UpdateError(f"the update's context tables were coded against tables {context['base']}, the base's are "
                          f"{base_context.coding_id.hex()}: apply it to the model (and tables) it was fine-tuned from")
    names, entries = list(base_context.stored_arrays()), context["arrays"]
    if not isinstance(entries, list) or len(entries) > len(names):
        raise _refuse("context.arrays", entries, f"a list of at most {len(names)} table arrays")
    seen = set()
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or set(entry) != {"name", "int"}:
            raise _refuse(f"context.arrays[{i}]", entry, "{name, int}")
        if not isinstance(entry["name"], str) or entry["name"] not in names or entry["name"] in seen:
            raise _refuse(f"context.arrays[{i}].name", entry["name"], f"one of {', '.join(names)}, each once")
        if entry["int"] not in [k for k, _ in _TABLE_INT_TYPES]:
            raise _refuse(f"context.arrays[{i}].int", entry["int"], " or ".join(k for k, _ in _TABLE_INT_TYPES))
        seen.add(entry["name"])


def _check_entries(entries: object, adapted: list[str]) -> None:
    """The header's ``tensors``: a list of {name, int, step}, each name an adapted tensor's, once."""
    if not isinstance(entries, list) or len(entries) > len(adapted):
        raise _refuse("tensors", entries, f"a list of at most {len(adapted)} coded tensors")
    seen = set()
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or set(entry) != {"name", "int", "step"}:
            raise _refuse(f"tensors[{i}]", entry, "{name, int, step}")
        name, kind, step = entry["name"], entry["int"], entry["step"]
        if not isinstance(name, str) or name not in adapted or name in seen:
            raise _refuse(f"tensors[{i}].name", name, "an adapted tensor's name, each once")
        if kind not in [k for k, _ in _INT_TYPES]:
            raise _refuse(f"tensors[{i}].int", kind, " or ".join(k for k, _ in _INT_TYPES))
        if not (is_number(step) and step > 0 and float(np.float32(step)) == step):
            raise _refuse(f"tensors[{i}].step", step, "a positive float32 number")
        seen.add(name)


def _check_table(table: object, adapted_id: bytes) -> None:
    """The header's ``table``: {lmbdas, bpps[, psnrs]}, lists of numbers that make a valid λ table."""
    if not isinstance(table, dict) or not {"lmbdas", "bpps"} <= set(table) <= {"lmbdas", "bpps", "psnrs"}:
        raise _refuse("table", table, "{lmbdas, bpps[, psnrs]}")
    for key, values in table.items():
        if not (isinstance(values, list) and len(values) <= MAX_TABLE_POINTS and all(map(is_number, values))):
            raise _refuse(f"table.{key}", values, f"a list of at most {MAX_TABLE_POINTS} numbers")
    try:
        LambdaTable(adapted_id.hex(), tuple(table["lmbdas"]), tuple(table["bpps"]),
                    tuple(table["psnrs"]) if "psnrs" in table else None)
    except LutError as exc:
        raise UpdateError(f"corrupt update: its {exc}") from None


def _read_tensors(entries: list[dict], blob: bytes, base: ModulatedAutoencoder,
                  sets: list[str]) -> tuple[dict[str, tuple[torch.Tensor, torch.Tensor]], int]:
    """Each adapted tensor's (q, step) from the checked header entries and the arrays that follow the header
    (zero and a step of 0 for the tensors not coded), and where in ``blob`` its arrays end."""
    params = dict(base.named_parameters())
    tensors = {name: (torch.zeros(params[name].shape, dtype=torch.int64), torch.tensor(0.0))
               for name in adapted_names(base, sets)}
    offset = 0
    for entry in entries:  # the coded ones, in the order of their arrays
        name, shape = entry["name"], params[entry["name"]].shape
        dtype = np.dtype(dict(_INT_TYPES)[entry["int"]]).newbyteorder("<")
        count = params[name].numel()
        if offset + count * dtype.itemsize > len(blob):
            raise UpdateError("truncated update: its arrays end before the last coded tensor")
        q = torch.from_numpy(np.frombuffer(blob, dtype, count, offset).astype(np.int64)).reshape(shape)
        tensors[name] = (q, torch.tensor(entry["step"], dtype=torch.float32))
        offset += count * dtype.itemsize
    return tensors, offset


def _read_tables(context: dict, blob: bytes, offset: int, base: ContextTables,
                 adapted_id: bytes) -> tuple[ContextTables, int]:
    """The adapted context tables from the checked header ``context`` and the differences at ``offset`` of
    ``blob``, validated, with the coding id the header names; and where their arrays end."""
    arrays = base.stored_arrays()
    for entry in context["arrays"]:
        name = entry["name"]
        dtype = np.dtype(dict(_TABLE_INT_TYPES)[entry["int"]]).newbyteorder("<")
        count = arrays[name].size
        if offset + count * dtype.itemsize > len(blob):
            raise UpdateError("truncated update: its arrays end before the last context-table array")
        delta = np.frombuffer(blob, dtype, count, offset).astype(np.int64)
        offset += count * dtype.itemsize
        if delta.min() < -(1 << 62) or delta.max() > 1 << 62:  # so that adding it to a stored value cannot wrap
            raise UpdateError(f"corrupt update: its context table {name} changes by more than 2^62 a value")
        if name in _DIFFERENCED:
            if np.abs(delta).max() > 1 << 17:  # a pmf value changes by less than 2^17; bounds the sum below
                raise UpdateError(f"corrupt update: its context table {name} changes by more than 2^17 a value")
            delta = np.cumsum(delta)
        value = arrays[name].astype(np.int64).ravel() + delta  # stored values of valid tables are below 2^62
        info = np.iinfo(arrays[name].dtype)
        if value.min() < info.min or value.max() > info.max:
            raise UpdateError(f"corrupt update: its context table {name} leaves the range of {arrays[name].dtype}")
        arrays[name] = value.astype(arrays[name].dtype).reshape(arrays[name].shape)
    info = {"adapted_from": base.coding_id.hex(), "made_by": "an update"}
    try:
        tables = ContextTables.from_stored(arrays, adapted_id, info, "the update's context tables")
    except CheckpointError as exc:
        raise UpdateError(f"corrupt update: {exc}") from None
    if tables.coding_id.hex() != context["adapted"]:
        raise UpdateError(f"corrupt update: its context tables have coding id {tables.coding_id.hex()}, it names "
                          f"{context['adapted']}")
    return tables, offset


def apply_update(base: ModulatedAutoencoder, update: Update | bytes,
                 base_context: ContextTables | None = None) -> ModulatedAutoencoder:
    """A new model: ``base`` with ``update`` applied (an :class:`Update` or an update file's bytes, read with
    :func:`decode_update` for ``base`` and its context tables ``base_context``; the adapted tables are the
    :class:`Update`'s ``context``).

    Refuses an update made for another base, and checks that the result is the
    adapted model the update names (its model id), so it decodes every file
    exactly as the adapted model does.
    """
    if isinstance(update, (bytes, bytearray)):
        update = decode_update(bytes(update), base, base_context)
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
    """An update file's bytes; :class:`UpdateError` if missing, larger than :data:`MAX_UPDATE_BYTES` (checked
    before reading) or not an update."""
    data = read_bounded(path, "update file", UpdateError, MAX_UPDATE_BYTES)
    try:
        peek_ids(data)
    except UpdateError as exc:
        raise UpdateError(f"{path}: {exc}") from None
    return data
