"""Image input/output and the tensor conversions the codec needs.

Every image enters the codec as 8-bit RGB. Other modes are converted where the
conversion is lossless in meaning, with a warning where information is dropped:
greyscale is replicated to three channels, an alpha channel is dropped, and
16-bit samples are reduced to 8 bits (the codec, JPEG and every metric of this
project work on 8-bit RGB).

An image's size is checked from its file header before any pixel is decoded
(:func:`check_size`: the bounds of :mod:`pacp_codec.bitstream`), so a small file
that declares a huge image costs no memory; every failure of the image library
(unreadable, truncated or corrupt files, decompression bombs) becomes an
:class:`ImageError` naming the file.
"""

from __future__ import annotations

import os
import struct
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image, UnidentifiedImageError

from .bitstream import MAX_PIXELS, MAX_SIDE
from .errors import ConfigError, ImageError
from .fileio import atomic_write

#: File extensions that :func:`list_images` takes for images.
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}

#: What Pillow raises for a file it cannot identify or decode (a truncated, corrupt or foreign file).
_DECODE_ERRORS = (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, struct.error)


def list_images(folder: str | os.PathLike) -> list[Path]:
    """Image files (by :data:`IMAGE_SUFFIXES`) directly inside ``folder``, sorted by name; other files are ignored.

    Raises :class:`ConfigError` for a missing folder or one without image files.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError(f"{folder}: not a folder")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ConfigError(f"{folder}: contains no image files ({', '.join(sorted(IMAGE_SUFFIXES))})")
    return files


def check_size(width: int, height: int, name: str) -> None:
    """Raises :class:`ImageError` unless a ``width`` x ``height`` image fits the bitstream's bounds."""
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE) or width * height > MAX_PIXELS:
        raise ImageError(f"{name}: {width}x{height} is out of bounds (1 to {MAX_SIDE} px a side)")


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


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of an image file from its header, checked (:func:`check_size`); no pixel is
    decoded. Raises :class:`ImageError` as :func:`load_image` does for a file it cannot open."""
    path = Path(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as img:
                size = img.size
    except FileNotFoundError:
        raise ImageError(f"{path}: no such image file") from None
    except Image.DecompressionBombError as exc:
        raise ImageError(f"{path}: out of bounds (1 to {MAX_SIDE} px a side), refused before decoding ({exc})") from None
    except _DECODE_ERRORS as exc:
        raise ImageError(f"{path}: not a readable image ({exc})") from None
    check_size(*size, str(path))
    return size


def load_image(path: str | os.PathLike) -> np.ndarray:
    """Reads an image file as an (H, W, 3) uint8 RGB array, or raises :class:`ImageError`.

    The size is checked (:func:`check_size`) from the header, before the pixels are decoded.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: no such image file")
    try:
        with warnings.catch_warnings():
            # an image large enough for Pillow's warning fails check_size below (MAX_PIXELS is smaller)
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(path)  # reads the header only
        with img:
            check_size(*img.size, str(path))
            if getattr(img, "n_frames", 1) > 1:
                warnings.warn(f"{path}: only the first frame is used", stacklevel=2)
            img.load()
            return _to_rgb8(img, str(path))
    except Image.DecompressionBombError as exc:  # raised by Image.open, from the header
        raise ImageError(f"{path}: out of bounds (1 to {MAX_SIDE} px a side), refused before decoding ({exc})") from None
    except _DECODE_ERRORS as exc:
        raise ImageError(f"{path}: not a readable image ({exc})") from None


#: zlib level of the PNGs pacp writes: level 1 wrote the 24 decoded Kodak images in 1.2 s against
#: Pillow's default 6's 5.1 s, for files 7.5 % larger (the same pixels; scripts/bench_cli.py times decoding).
PNG_COMPRESS_LEVEL = 1


def save_image(array: np.ndarray, path: str | os.PathLike) -> None:
    """Writes an (H, W, 3) uint8 array atomically; the format follows the extension (PNG at :data:`PNG_COMPRESS_LEVEL`)."""
    path = Path(path)
    fmt = Image.registered_extensions().get(path.suffix.lower())
    if fmt is None:
        raise ImageError(f"{path}: unknown image extension {path.suffix!r} (use .png)")
    if not path.parent.is_dir():
        raise ImageError(f"{path}: folder {path.parent} does not exist")
    options = {"compress_level": PNG_COMPRESS_LEVEL} if fmt == "PNG" else {}
    atomic_write(path, lambda tmp: Image.fromarray(array).save(tmp, format=fmt, **options))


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
