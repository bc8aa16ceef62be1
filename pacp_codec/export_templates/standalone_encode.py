#!/usr/bin/env python3
"""Encode an image with a pacp export, without pacp: ``python standalone_encode.py IN.png OUT.pacp --lmbda L``.

Part of a folder written by ``pacp export``; imports only torch, numpy,
Pillow, CompressAI's rANS coder and ``standalone_decode.py`` beside it (the
bitstream, the tables, the export's loading), never pacp. It writes exactly
the bytes ``pacp encode IN OUT --lmbda L --precision fp32`` writes: the image
is read as pacp reads it (8-bit RGB; greyscale replicated, alpha dropped,
16-bit reduced, with a warning), padded to the stride by edge replication,
run through the exported analysis transform (``--modules torchscript``, the
default, or ``pt2``), rounded around the medians and range-coded in the
codec's streams. λ is rounded to float32, and clamped to the model's range
with a warning, as pacp does. Errors are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import struct
import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # standalone_decode.py, also under python -I

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from PIL import Image, UnidentifiedImageError  # noqa: E402

from standalone_decode import (  # noqa: E402
    MAX_PIXELS, MAX_SIDE, MAX_SYMBOL, Export, Refused, add_export_arguments, float32, pack, rans_module, run_main,
)

#: What Pillow raises for a file it cannot identify or decode.
_DECODE_ERRORS = (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, struct.error)


def check_size(width: int, height: int, name: str) -> None:
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE) or width * height > MAX_PIXELS:
        raise Refused(f"{name}: {width}x{height} is out of bounds (1 to {MAX_SIDE} px a side)")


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
    raise Refused(f"{name}: image mode {mode!r} is not supported (use RGB, RGBA, greyscale or 16-bit)")


def load_image(path: Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB, its size checked from the header before the pixels are decoded."""
    if not path.is_file():
        raise Refused(f"{path}: no such image file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(path)
        with img:
            check_size(*img.size, str(path))
            if getattr(img, "n_frames", 1) > 1:
                warnings.warn(f"{path}: only the first frame is used", stacklevel=2)
            img.load()
            return _to_rgb8(img, str(path))
    except Image.DecompressionBombError as exc:
        raise Refused(f"{path}: out of bounds (1 to {MAX_SIDE} px a side), refused before decoding ({exc})") from None
    except _DECODE_ERRORS as exc:
        raise Refused(f"{path}: not a readable image ({exc})") from None


def check_lmbda(export: Export, lmbda: float) -> float:
    """λ as coded (float32); outside the model's range it is clamped with a warning."""
    if not math.isfinite(lmbda) or lmbda <= 0:
        raise Refused(f"λ must be a positive number, got {lmbda!r}")
    lo, hi = export.lmbda_range
    coded = float32(lmbda)
    if not lo <= coded <= hi:
        coded = min(max(coded, lo), hi)
        warnings.warn(f"λ={lmbda:g} is outside the model's trained range [{lo:g}, {hi:g}]; using λ={coded:g}",
                      stacklevel=2)
    return coded


def encode(export: Export, image: np.ndarray, lmbda: float) -> bytes:
    """An (H, W, 3) uint8 image as a complete ``.pacp`` file at λ (already float32, in range)."""
    h, w = image.shape[:2]
    stride = export.stride
    x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float().div_(255.0)
    pad_b, pad_r = (-h) % stride, (-w) % stride
    if pad_b or pad_r:
        x = F.pad(x, (0, pad_r, 0, pad_b), mode="replicate")
    entropy = export.entropy
    with torch.no_grad():
        y, gain = export.modules["analysis"](x.contiguous(memory_format=torch.channels_last), export.lmbda_tensor(lmbda))
        s = entropy.coding_scale(gain[0])
        symbols = torch.round(y[0] - entropy.symbol_offsets(s)).int().numpy()  # (C, h, w), channel-major
    if symbols.size and (int(symbols.min()) < -MAX_SYMBOL or int(symbols.max()) > MAX_SYMBOL):
        raise Refused(f"latent symbol beyond ±{MAX_SYMBOL}: the input is not an image this model can code")
    size = tuple(symbols.shape[-2:])
    tables = entropy.tables(s)
    encoder = rans_module().RansEncoder()
    streams = []
    for group, indexes in zip(entropy.stream_channels(size), entropy.indexes(size)):
        part = symbols[group.start : group.stop].reshape(-1)
        if part.size < 2:
            raise Refused("a range-coder stream needs at least 2 symbols (the latent is too small to code)")
        streams.append(encoder.encode_with_indexes(part.tolist(), indexes, *tables))
    return pack(export.model_id, lmbda, h, w, pad_b, pad_r, streams)


def write_bytes(path: Path, data: bytes) -> None:
    """Writes ``data`` atomically (a temporary file beside ``path``, then a rename)."""
    if not path.parent.is_dir():
        raise Refused(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        raise Refused(f"cannot write {path}: {exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="standalone_encode.py", description=__doc__.splitlines()[0])
    p.add_argument("input", metavar="IN.png", help="the image (PNG, JPEG, ...; RGB, RGBA, greyscale or 16-bit)")
    p.add_argument("output", metavar="OUT.pacp", help="the .pacp file to write")
    p.add_argument("--lmbda", type=float, required=True, help="rate-distortion trade-off λ (larger: more bits, better quality)")
    add_export_arguments(p)
    args = p.parse_args(argv)
    export = Export(Path(args.export), ("analysis",), args.modules)
    lmbda = check_lmbda(export, args.lmbda)
    source, output = Path(args.input), Path(args.output)
    image = load_image(source)
    data = encode(export, image, lmbda)
    write_bytes(output, data)
    h, w = image.shape[:2]
    print(f"{output}: {len(data)} bytes, {8 * len(data) / (h * w):.4f} bpp, λ={lmbda:.6g}, {w}x{h}", flush=True)
    return 0


if __name__ == "__main__":
    warnings.formatwarning = lambda msg, cat, *a, **k: f"warning: {msg}\n"
    sys.exit(run_main("standalone_encode.py", main, sys.argv[1:]))
