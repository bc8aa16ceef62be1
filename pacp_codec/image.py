"""Image input/output and the tensor conversions the codec needs.

Every image enters the codec as 8-bit RGB. Other modes are converted where the
conversion is lossless in meaning, with a warning where information is dropped:
greyscale is replicated to three channels, an alpha channel is dropped, and
16-bit samples are reduced to 8 bits (the codec, JPEG and every metric of this
project work on 8-bit RGB).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image, UnidentifiedImageError

from .errors import ImageError
from .fileio import atomic_write

#: Largest image side the codec accepts; bounds memory before any allocation.
MAX_SIDE = 16384


def _to_rgb8(img: Image.Image, name: str) -> np.ndarray:
    mode = img.mode
    if mode in ("I;16", "I;16B", "I;16L", "I"):
        arr = np.asarray(img, dtype=np.uint32 if mode == "I" else np.uint16).astype(np.float64)
        warnings.warn(f"{name}: 16-bit greyscale reduced to 8-bit RGB", stacklevel=3)
        arr = np.clip(np.round(arr / 257.0), 0, 255).astype(np.uint8)
        return np.repeat(arr[:, :, None], 3, axis=2)
    if mode in ("RGBA", "LA", "PA") or (mode == "P" and "transparency" in img.info):
        warnings.warn(f"{name}: alpha channel dropped (the codec codes RGB only)", stacklevel=3)
        return np.asarray(img.convert("RGBA"))[:, :, :3].copy()
    if mode in ("RGB", "L", "P", "1", "CMYK", "YCbCr"):
        return np.asarray(img.convert("RGB")).copy()
    raise ImageError(f"{name}: image mode {mode!r} is not supported (use RGB, RGBA, greyscale or 16-bit)")


def load_image(path: str | os.PathLike) -> np.ndarray:
    """Reads an image file as an (H, W, 3) uint8 RGB array, or raises :class:`ImageError`."""
    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: no such image file")
    try:
        with Image.open(path) as img:
            w, h = img.size
            if max(w, h) > MAX_SIDE:
                raise ImageError(f"{path}: {w}x{h} is larger than the {MAX_SIDE} px limit")
            if getattr(img, "n_frames", 1) > 1:
                warnings.warn(f"{path}: only the first frame is used", stacklevel=2)
            img.load()
            return _to_rgb8(img, str(path))
    except ImageError:
        raise
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise ImageError(f"{path}: not a readable image ({exc})") from None


def save_image(array: np.ndarray, path: str | os.PathLike) -> None:
    """Writes an (H, W, 3) uint8 array atomically; the format follows the extension."""
    path = Path(path)
    fmt = Image.registered_extensions().get(path.suffix.lower())
    if fmt is None:
        raise ImageError(f"{path}: unknown image extension {path.suffix!r} (use .png)")
    if not path.parent.is_dir():
        raise ImageError(f"{path}: folder {path.parent} does not exist")
    atomic_write(path, lambda tmp: Image.fromarray(array).save(tmp, format=fmt))


def to_tensor(array: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (1, 3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(array)).permute(2, 0, 1)[None].float().div_(255.0)


def to_uint8(x: torch.Tensor) -> np.ndarray:
    """(1, 3, H, W) float in [0, 1] -> (H, W, 3) uint8, rounding to nearest."""
    return x[0].clamp(0, 1).mul(255.0).round_().byte().permute(1, 2, 0).contiguous().numpy()


def pad_to_multiple(x: torch.Tensor, multiple: int) -> tuple[torch.Tensor, tuple[int, int]]:
    """Pads (right, bottom) by edge replication to a multiple of ``multiple``.

    Returns the padded tensor and the padding (bottom, right) so it can be cropped back.
    Replication rather than zeros avoids a hard edge that would cost bits.
    """
    h, w = x.shape[-2:]
    pad_h, pad_w = (-h) % multiple, (-w) % multiple
    if pad_h or pad_w:
        x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
    return x, (pad_h, pad_w)
