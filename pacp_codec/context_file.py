"""The file of a model's causal-context tables: ``NAME_context.safetensors`` beside ``NAME.safetensors``.

safetensors (no code in it), the tensors of :meth:`~pacp_codec.context.ContextTables.stored_arrays`, and in
its metadata the format, the id of the weights the tables were fitted to and ``info`` (how they were fitted,
JSON). Kept apart from :mod:`pacp_codec.context`, which an export copies and which must not need safetensors.
"""

from __future__ import annotations

import os

from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file

from .context import ContextTables
from .errors import CheckpointError
from .fileio import atomic_write
from .untrusted import parse_json

#: Format of a context-table file.
CONTEXT_FORMAT = "pacp-context/1"


def save_tables(tables: ContextTables, path: str | os.PathLike) -> None:
    """Writes ``tables`` to ``path`` atomically."""
    import json

    metadata = {"format": CONTEXT_FORMAT, "model_id": tables.model_id.hex(), "info": json.dumps(tables.info)}
    atomic_write(path, lambda tmp: save_file(tables.stored_arrays(), tmp, metadata=metadata))


def load_tables(path: str | os.PathLike) -> ContextTables:
    """Reads and validates a table file (:func:`save_tables`); :class:`CheckpointError` names what is wrong."""
    try:
        with safe_open(str(path), framework="numpy") as f:
            metadata = f.metadata() or {}
            if metadata.get("format") != CONTEXT_FORMAT:
                raise CheckpointError(f"{path}: not a pacp context-table file ({CONTEXT_FORMAT})")
            arrays = {name: f.get_tensor(name) for name in f.keys()}
        model_id = bytes.fromhex(metadata.get("model_id", ""))
    except (SafetensorError, OSError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: unreadable context tables ({exc})") from None
    info = parse_json(metadata.get("info", "{}"), f"{path}: the tables' info", CheckpointError)
    if not isinstance(info, dict):
        raise CheckpointError(f"{path}: the tables' info is not a JSON object")
    return ContextTables.from_stored(arrays, model_id, info, path)
