"""Shared fixtures: the shipped default codec, sample images, a second model."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "samples"

# torch_geometric, which CompressAI imports, calls torch.jit.script at import (deprecated in PyTorch 2.14)
warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*deprecated", category=FutureWarning)


@pytest.fixture(scope="session", autouse=True)
def one_torch_thread():
    """One PyTorch thread for the whole session, as the CLI's eval/lut/demo default:
    on a 2-core machine shared with other work, two threads run several times slower."""
    from pacp_codec.runtime import torch_threads

    with torch_threads(1):
        yield


@pytest.fixture(scope="session")
def codec():
    from pacp_codec.codec import Codec

    return Codec.from_checkpoint()


@pytest.fixture(scope="session")
def sample_image() -> np.ndarray:
    from pacp_codec.image import load_image

    return load_image(SAMPLES / "dashcam_000.png")


@pytest.fixture(scope="session")
def other_model_file(tmp_path_factory) -> Path:
    """A model file with the default architecture but different (random) weights."""
    import torch

    from pacp_codec.checkpoint import save_model
    from pacp_codec.codec import Codec

    torch.manual_seed(123)
    from pacp_codec.models import ModulatedAutoencoder

    model = ModulatedAutoencoder(Codec.from_checkpoint().model.config)
    path = tmp_path_factory.mktemp("other") / "other.safetensors"
    save_model(model, path)
    return path


@pytest.fixture(scope="session")
def small_table():
    """``small_table(codec, paths, points)``: a λ table measured on 96x96 crops (a fraction of a second)."""
    from pacp_codec.image import load_image
    from pacp_codec.rate_control import build_table

    def build(codec, paths, points: int):
        images = [load_image(p)[:96, :96].copy() for p in paths]
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "points left out of the λ table")  # an under-trained model may be non-monotone
            return build_table(codec, images, list(np.geomspace(*codec.lmbda_range, points)))

    return build


@pytest.fixture(scope="module")
def lut_file(table, tmp_path_factory):
    """The module's ``table`` fixture saved as a JSON λ table."""
    path = tmp_path_factory.mktemp("lut") / "lut.json"
    table.save(path)
    return path
