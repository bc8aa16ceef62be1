"""The codec API: images in, real ``.pacp`` bytes out, and back.

>>> codec = Codec.from_checkpoint()           # the shipped default model
>>> data = codec.compress(image, lmbda=0.01)  # (H, W, 3) uint8 -> bytes
>>> image2 = codec.decompress(data)           # bytes -> (H, W, 3) uint8

Coding at a target rate instead of a λ is :mod:`pacp_codec.rate_control`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from . import bitstream
from .bitstream import bits_per_pixel  # noqa: F401  (re-exported: the one bpp definition)
from .checkpoint import load_model, model_id
from .context import ContextTables, context_path
from .context_file import load_tables
from .errors import BitstreamError, CheckpointError, ImageError
from .image import check_size, load_image, pad_to_multiple, to_tensor, to_uint8
from .models import STRIDE, ModulatedAutoencoder
from .precision import resolve_precision

PRETRAINED_DIR = Path(__file__).parent / "pretrained"
DEFAULT_CHECKPOINT = PRETRAINED_DIR / "mae_default.safetensors"


class Codec:
    """Compresses images with a :class:`ModulatedAutoencoder` at any λ of its trained range."""

    def __init__(self, model: ModulatedAutoencoder, provenance: dict | None = None, precision: str = "auto",
                 context: ContextTables | None = None) -> None:
        """``precision``: the transforms' arithmetic (:data:`~pacp_codec.precision.PRECISION_CHOICES`,
        :meth:`ModulatedAutoencoder.set_precision`). Files do not depend on it:
        a file made in one precision decodes in the other.

        ``context``: the model's causal-context tables (:mod:`pacp_codec.context`);
        with them the codec writes version-3 files, without them version-2
        (factorized) files, and it reads both.
        """
        #: the id of the model's weights, which version-2 files carry
        self.weights_id = model_id(model)
        if context is not None and context.model_id != self.weights_id:
            raise CheckpointError(
                f"context tables fitted to model {context.model_id.hex()}, this model is {self.weights_id.hex()}: "
                "refit them with pacp context-fit")
        model.set_context(context)
        self.context = context
        #: the id that the files this codec writes carry (weights and context tables)
        self.model_id = self.weights_id if context is None else context.coding_id
        # Inference runs in channels-last layout (weights and activations): the
        # same arithmetic, faster oneDNN convolutions on the CPU
        # (scripts/bench_inference.py times both layouts).
        self.model = model.eval().to(memory_format=torch.channels_last)
        self.precision = resolve_precision(precision)
        self.model.set_precision(self.precision)
        self.provenance = provenance or {}
        #: the file the model was loaded from (set by :meth:`from_checkpoint`); its λ table lies beside it
        self.checkpoint_path: Path | None = None

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike | None = None, precision: str = "auto",
                        context: bool = True) -> Codec:
        """Loads a model file or training checkpoint; ``None`` means the shipped default model.

        The model's context tables are loaded from beside it
        (:func:`~pacp_codec.context.context_path`) if they are there and ``context`` is true; without them the
        codec writes the factorized coder's format version 2.
        """
        path = Path(DEFAULT_CHECKPOINT if path is None else path)
        model, provenance = load_model(path)
        tables = context_path(path)
        codec = cls(model, provenance, precision, load_tables(tables) if context and tables.is_file() else None)
        codec.checkpoint_path = path
        return codec

    @property
    def lmbda_range(self) -> tuple[float, float]:
        return self.model.lmbda_range

    def check_lmbda(self, lmbda: float) -> float:
        """Returns ``lmbda`` as coded (float32); outside the trained range it is clamped with a warning
        (:func:`pacp_codec.bitstream.coded_lmbda`)."""
        return bitstream.coded_lmbda(lmbda, self.lmbda_range, stacklevel=3)

    @staticmethod
    def as_array(image) -> np.ndarray:
        """``image`` (an (H, W, 3) uint8 array or an image file's path) as the array the codec codes; :class:`ImageError` otherwise."""
        if isinstance(image, (str, os.PathLike)):
            return load_image(image)
        array = np.asarray(image)
        if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
            raise ImageError(
                f"expected an (H, W, 3) uint8 RGB array, got shape {array.shape} dtype {array.dtype} "
                "(use pacp_codec.image.load_image to convert files of other modes)"
            )
        h, w = array.shape[:2]
        check_size(w, h, "image")
        return array

    def compress(self, image, lmbda: float) -> bytes:
        """Encodes an (H, W, 3) uint8 array (or an image file path) into a complete ``.pacp`` file."""
        array = self.as_array(image)
        lmbda = self.check_lmbda(lmbda)
        h, w = array.shape[:2]
        x, (pad_b, pad_r) = pad_to_multiple(to_tensor(array), STRIDE)
        out = self.model.compress(x.contiguous(memory_format=torch.channels_last), lmbda)
        version = bitstream.FACTORIZED_VERSION if self.context is None else bitstream.VERSION
        header = bitstream.Header(self.model_id, lmbda, h, w, pad_b, pad_r, version)
        return bitstream.pack(header, out["strings"][0][0])

    def read_header(self, data: bytes) -> bitstream.Header:
        """Validates a file against this model and returns its header."""
        header, _ = self._parse(data)
        return header

    def _parse(self, data: bytes) -> tuple[bitstream.Header, list[bytes]]:
        header, streams = bitstream.unpack(data, STRIDE)
        factorized = header.version == bitstream.FACTORIZED_VERSION
        if not factorized and self.context is None:
            raise BitstreamError(f"file was made by model {header.model_id.hex()} with context tables (format version "
                                 f"{header.version}); this model has no context tables: decode it with the checkpoint "
                                 "that encoded it, its NAME_context.safetensors beside it")
        expected = self.weights_id if factorized else self.model_id
        bitstream.check_model(header, expected, self.lmbda_range, "the checkpoint")
        return header, streams

    def decompress(self, data: bytes) -> np.ndarray:
        """Decodes a ``.pacp`` file into an (H, W, 3) uint8 array."""
        header, streams = self._parse(data)
        context = header.version == bitstream.VERSION
        x_hat = self.model.decompress([[streams]], header.latent_size(STRIDE), header.lmbda, context)["x_hat"]  # checked, see IsolatedEntropyCoder
        return to_uint8(x_hat[..., : header.height, : header.width])
