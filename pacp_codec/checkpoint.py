"""Saving and loading models and training state, atomically and without pickle.

Two kinds of file:

* a **model file** (``.safetensors``): the weights, with the architecture and
  provenance in the safetensors metadata. This is what ships and what the
  codec loads. safetensors holds raw tensors only, so loading one cannot run code.
* a **training checkpoint** (``.pt``): model, optimisers, scheduler, step and
  random state, for ``--resume``. Read with ``torch.load(weights_only=True)``,
  which refuses pickled code.

Both are written to a temporary file in the target folder, flushed, and renamed
over the target, so a crash leaves the previous file intact.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, safe_open, save_file

from .errors import CheckpointError
from .fileio import atomic_write, recorded_paths
from .models import MAEConfig, ModulatedAutoencoder
from .untrusted import parse_json

#: Version 2: the entropy bottleneck's density scales with the latent gain (ScaledEntropyBottleneck).
MODEL_FORMAT = "pacp-mae/2"


def model_id(model: ModulatedAutoencoder) -> bytes:
    """8-byte identity of a model's weights and entropy tables (goes into every bitstream)."""
    digest = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.digest()[:8]


def check_format(fmt: object, path: Path) -> None:
    """Refuses files of another or an older model format, naming which."""
    if fmt == MODEL_FORMAT:
        return
    if fmt in ("pacp-mae", None):
        raise CheckpointError(
            f"{path}: model of an older pacp format ({fmt or 'unversioned'}, before the λ-scaled entropy "
            f"bottleneck); this version reads {MODEL_FORMAT}: retrain or use the shipped model"
        )
    raise CheckpointError(f"{path}: not a pacp model file (format {fmt!r})")


def save_model(model: ModulatedAutoencoder, path: str | os.PathLike, **provenance: Any) -> None:
    """Writes the weights of ``model`` to a safetensors model file, with ``provenance`` in its metadata.

    Absolute paths in ``provenance`` are recorded relative to the repository (:func:`~pacp_codec.fileio.recorded_paths`).
    """
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    metadata = {
        "format": MODEL_FORMAT,
        "config": json.dumps(model.config.to_dict()),
        "provenance": json.dumps(recorded_paths(provenance), default=str),
    }
    atomic_write(path, lambda tmp: save_file(tensors, tmp, metadata=metadata))


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line: a heading that ends in ":" gives its first item and the count of the others."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()] or [type(exc).__name__]
    text = lines[0]
    if text.endswith(":") and len(lines) > 1:
        text = lines[1] + (f" (and {len(lines) - 2} more)" if len(lines) > 2 else "")
    return text if len(text) <= 300 else text[:299] + "…"


def _model_from_state(config: dict, state: dict, source: Path) -> ModulatedAutoencoder:
    try:
        model = ModulatedAutoencoder(MAEConfig.from_dict(config))
        model.load_state_dict(state)
    except (ValueError, RuntimeError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{source}: weights do not fit the model it describes ({_one_line(exc)})") from None
    return model.eval()


def load_model(path: str | os.PathLike) -> tuple[ModulatedAutoencoder, dict]:
    """Loads a model file (``.safetensors``) or a training checkpoint (``.pt``).

    Returns the model in eval mode and the provenance metadata.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    if path.suffix == ".pt":
        state = load_training_state(path)
        try:
            config, weights, fmt = state["model_config"], state["model"], state.get("model_format")
        except (KeyError, TypeError, AttributeError):
            raise CheckpointError(f"{path}: not a pacp training checkpoint") from None
        check_format(fmt, path)
        return _model_from_state(config, weights, path), {"step": state.get("step")}
    try:
        with safe_open(str(path), framework="pt") as fh:
            metadata = fh.metadata() or {}
        if "format" not in metadata and "config" not in metadata:
            raise CheckpointError(f"{path}: not a pacp model file (its metadata names no pacp format or architecture)")
        check_format(metadata.get("format"), path)
        config = parse_json(metadata["config"], f"{path}: its metadata's config", CheckpointError)
        provenance = parse_json(metadata.get("provenance", "{}"), f"{path}: its metadata's provenance", CheckpointError)
        if not isinstance(provenance, dict):
            raise CheckpointError(f"{path}: its metadata's provenance is not a JSON object")
        weights = load_file(str(path))
    except CheckpointError:
        raise
    except (SafetensorError, OSError, ValueError, KeyError) as exc:
        raise CheckpointError(f"{path}: unreadable model file ({_one_line(exc)})") from None
    return _model_from_state(config, weights, path), provenance


def save_training_state(state: dict, path: str | os.PathLike) -> None:
    """Atomically writes a training checkpoint (plain tensors and containers only)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: torch.save(state, tmp))


def load_training_state(path: str | os.PathLike) -> dict:
    """Reads a training checkpoint with ``weights_only=True``: no pickled code runs."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise CheckpointError(f"{path}: not a loadable training checkpoint (torch.load with weights_only=True "
                              "refused it: damaged, or not a file of plain tensors)") from None
    except (RuntimeError, EOFError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a loadable training checkpoint ({_one_line(exc)})") from None
