"""The ``.pacp`` file format: a fixed header, the range-coded latent, a checksum.

Layout (big-endian)::

    offset size  field
    0      4     magic b"PACP"
    4      1     format version (1)
    5      1     flags (0; other values are refused)
    6      8     model identity: first 8 bytes of SHA-256 over the model's weights
    14     4     λ, IEEE float32 (the encoder rounds λ to float32 before coding)
    18     2     image height in pixels
    20     2     image width in pixels
    22     1     bottom padding in pixels (to the network stride)
    23     1     right padding in pixels
    24     4     payload length in bytes
    28     n     payload: CompressAI range-coder string of the latent
    28+n   4     CRC-32 of everything before it

The whole file is what bpp counts: ``bpp = 8 · len(file) / (height · width)``.
Parsing trusts nothing: every size is bounded and checked against the file
length before anything is allocated, and the checksum is verified before the
payload reaches the range decoder.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

from .errors import BitstreamError

MAGIC = b"PACP"
VERSION = 1
_HEADER = struct.Struct(">4sBB8sfHHBBI")
HEADER_SIZE = _HEADER.size
CRC_SIZE = 4
#: Largest side and pixel count a file may declare (bounds decoder memory).
MAX_SIDE = 8192
MAX_PIXELS = 8192 * 8192


@dataclass(frozen=True)
class Header:
    model_id: bytes
    lmbda: float
    height: int
    width: int
    pad_bottom: int
    pad_right: int

    def latent_size(self, stride: int) -> tuple[int, int]:
        """Spatial size of the coded latent: the padded image over the network's stride."""
        return ((self.height + self.pad_bottom) // stride, (self.width + self.pad_right) // stride)


def bits_per_pixel(data: bytes, height: int, width: int) -> float:
    """bpp as this project defines it: the whole file, in bits, over the pixel count."""
    return 8.0 * len(data) / (height * width)


def float32(value: float) -> float:
    """``value`` rounded to the nearest float32, as stored in a header."""
    return struct.unpack(">f", struct.pack(">f", value))[0]


def pack(header: Header, payload: bytes) -> bytes:
    """Serialises a header and payload into a complete ``.pacp`` file."""
    head = _HEADER.pack(
        MAGIC, VERSION, 0, header.model_id, header.lmbda, header.height, header.width,
        header.pad_bottom, header.pad_right, len(payload),
    )
    body = head + payload
    return body + struct.pack(">I", zlib.crc32(body))


def unpack(data: bytes, stride: int) -> tuple[Header, bytes]:
    """Parses and validates a ``.pacp`` file; raises :class:`BitstreamError` on any defect."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise BitstreamError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) == 0:
        raise BitstreamError("empty file")
    if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        raise BitstreamError("not a pacp file (bad magic number)")
    if len(data) < HEADER_SIZE + CRC_SIZE:
        raise BitstreamError(f"truncated file: {len(data)} bytes, the header alone needs {HEADER_SIZE + CRC_SIZE}")
    _, version, flags, model_id, lmbda, height, width, pad_b, pad_r, length = _HEADER.unpack_from(data)
    if version != VERSION:
        raise BitstreamError(f"unsupported format version {version} (this build reads version {VERSION})")
    expected = HEADER_SIZE + length + CRC_SIZE
    if len(data) != expected:
        kind = "truncated" if len(data) < expected else "trailing data in"
        raise BitstreamError(f"{kind} file: header announces {expected} bytes, file has {len(data)}")
    (crc,) = struct.unpack_from(">I", data, HEADER_SIZE + length)
    if zlib.crc32(data[: HEADER_SIZE + length]) != crc:
        raise BitstreamError("corrupt file: checksum mismatch")
    if flags != 0:
        raise BitstreamError(f"unsupported flags {flags:#x}")
    if not (0 < height <= MAX_SIDE and 0 < width <= MAX_SIDE) or height * width > MAX_PIXELS:
        raise BitstreamError(f"image size {width}x{height} out of bounds (max side {MAX_SIDE})")
    if pad_b != (-height) % stride or pad_r != (-width) % stride:
        raise BitstreamError(f"padding {pad_b},{pad_r} inconsistent with size {width}x{height}")
    if not math.isfinite(lmbda) or lmbda <= 0:
        raise BitstreamError(f"invalid λ {lmbda}")
    if length == 0:
        raise BitstreamError("empty payload")
    return Header(model_id, lmbda, height, width, pad_b, pad_r), data[HEADER_SIZE : HEADER_SIZE + length]
