"""Checkpoints load without running pickled code and are written atomically."""

from __future__ import annotations

import os
import pickle

import pytest
import torch

from pacp_codec.checkpoint import load_model, load_training_state, save_training_state
from pacp_codec.codec import DEFAULT_CHECKPOINT
from pacp_codec.errors import CheckpointError


class _Exploit:
    def __reduce__(self):
        return (os.system, ("touch pwned_marker",))


# torch's unpickler also notes that protocol 4 is not its default; the refusal is what counts
@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_pickled_code_is_not_executed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "evil.pt"
    with open(path, "wb") as fh:
        pickle.dump({"model": _Exploit()}, fh)
    with pytest.raises(CheckpointError, match="not a loadable training checkpoint"):
        load_training_state(path)
    with pytest.raises(CheckpointError):
        load_model(path)
    assert not (tmp_path / "pwned_marker").exists()


def test_unreadable_and_foreign_model_files(tmp_path):
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_model(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(CheckpointError, match="unreadable model file"):
        load_model(junk)
    from safetensors.torch import save_file

    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign), metadata={"format": "something-else"})
    with pytest.raises(CheckpointError, match="not a pacp model file"):
        load_model(foreign)


def test_model_of_an_older_format_is_refused(tmp_path):
    from safetensors.torch import save_file

    old = tmp_path / "old.safetensors"
    save_file({"w": torch.zeros(2)}, str(old), metadata={"format": "pacp-mae", "config": "{}"})
    with pytest.raises(CheckpointError, match="older pacp format"):
        load_model(old)
    state = tmp_path / "old.pt"
    save_training_state({"model_config": {}, "model": {}, "step": 3}, state)
    with pytest.raises(CheckpointError, match="older pacp format"):
        load_model(state)


def test_shipped_model_loads_and_fits_the_repository(codec):
    model, provenance = load_model(DEFAULT_CHECKPOINT)
    assert model.config == codec.model.config
    assert "step" in provenance
    assert DEFAULT_CHECKPOINT.stat().st_size < 10_000_000  # the repository ships it: under 10 MB


def test_failed_write_keeps_previous_file(tmp_path):
    path = tmp_path / "state.pt"
    save_training_state({"step": 1}, path)
    with pytest.raises(Exception):
        save_training_state({"step": 2, "bad": lambda: 0}, path)  # a lambda cannot be pickled
    assert load_training_state(path)["step"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["state.pt"]


@pytest.mark.parametrize("config, provenance, message", [
    ("[" * 100_000, "{}", "its metadata's config: JSON nested 100000 deep"),
    ('{"N": 1e999}', "{}", "model.N must be a positive integer up to 512, got inf"),
    ('{"N": 100000, "M": 100000}', "{}", "model.N must be a positive integer up to 512, got 100000"),
    ('{"lmbda_min": "a"}', "{}", "model λ range must satisfy"),
    ("[1, 2]", "{}", "a model architecture is a mapping"),
    ('{"N": 16}', "[" * 40, "its metadata's provenance: JSON nested 40 deep"),
    ('{"N": 16}', "3", "provenance is not a JSON object"),
    ('{"N": 16}', '"' + "x" * (2 << 20) + '"', "provenance: 2,097,154 bytes of JSON, more than"),
])
def test_crafted_model_metadata_is_refused_before_any_model_is_built(tmp_path, config, provenance, message):
    from safetensors.torch import save_file

    from pacp_codec.checkpoint import MODEL_FORMAT

    path = tmp_path / "crafted.safetensors"
    save_file({"w": torch.zeros(2)}, str(path), metadata={"format": MODEL_FORMAT, "config": config,
                                                          "provenance": provenance})
    with pytest.raises(CheckpointError, match=message) as info:
        load_model(path)
    assert "\n" not in str(info.value) and len(str(info.value)) < 400
