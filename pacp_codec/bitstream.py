"""The ``.pacp`` file format: a fixed header, the range-coded latent, a checksum.

Layout (big-endian)::

    offset size  field
    0      4     magic b"PACP"
    4      1     format version (3, or 2)
    5      1     flags (0; other values are refused)
    6      8     model identity: version 3, the model's and its context tables' id
                 (ContextTables.coding_id); version 2, first 8 bytes of SHA-256
                 over the model's weights
    14     4     λ, IEEE float32 (the encoder rounds λ to float32 before coding)
    18     2     image height in pixels
    20     2     image width in pixels
    22     1     bottom padding in pixels (to the network stride)
    23     1     right padding in pixels
    24     4     payload length n in bytes
    28     1     number k of range-coder streams (1 to MAX_STREAMS)
    29     4·k   length of each stream in bytes
    29+4k  n     payload: the k CompressAI range-coder streams of the latent, one
                 per group of channels, in order (decoded in parallel); version 3,
                 coded with the causal-context tables (pacp_codec.context),
                 version 2 with the factorized bottleneck (pacp_codec.entropy)
    29+4k+n 4    CRC-32 of everything before it

Versions 2 and 3 share the layout; version 1 (one stream, no count or
lengths) is no longer read.

The whole file is what bpp counts: ``bpp = 8 · len(file) / (height · width)``.
Parsing trusts nothing: every size is bounded and checked against the file
length before anything is allocated, and the checksum is verified before the
payload reaches the range decoder.
"""

from __future__ import annotations

import itertools
import math
import struct
import warnings
import zlib
from dataclasses import dataclass

from .errors import BitstreamError, ValueOutOfRange

MAGIC = b"PACP"
#: the version written by the context coder; FACTORIZED_VERSION, that of the factorized bottleneck, is still read
VERSION = 3
FACTORIZED_VERSION = 2
VERSIONS = (FACTORIZED_VERSION, VERSION)
_HEADER = struct.Struct(">4sBB8sfHHBBIB")
HEADER_SIZE = _HEADER.size  # without the stream lengths, 4 bytes each
CRC_SIZE = 4
MAX_STREAMS = 16
#: Largest side and pixel count a file may declare (bounds decoder memory).
MAX_SIDE = 8192
MAX_PIXELS = 8192 * 8192
#: The network's total down-sampling factor (4 · 2 · 2): images are padded to a multiple of it.
STRIDE = 16


@dataclass(frozen=True)
class Header:
    model_id: bytes
    lmbda: float
    height: int
    width: int
    pad_bottom: int
    pad_right: int
    version: int = VERSION

    def latent_size(self, stride: int) -> tuple[int, int]:
        """Spatial size of the coded latent: the padded image over the network's stride."""
        return ((self.height + self.pad_bottom) // stride, (self.width + self.pad_right) // stride)


def bits_per_pixel(data: bytes, height: int, width: int) -> float:
    """bpp as this project defines it: the whole file, in bits, over the pixel count."""
    return 8.0 * len(data) / (height * width)


def float32(value: float) -> float:
    """``value`` rounded to the nearest float32, as stored in a header."""
    return struct.unpack(">f", struct.pack(">f", value))[0]


def coded_lmbda(lmbda: float, lmbda_range: tuple[float, float], stacklevel: int = 2) -> float:
    """``lmbda`` as a header stores it (float32); outside the model's ``lmbda_range`` it is clamped to the nearer
    end with a warning. :class:`ValueOutOfRange` unless it is a positive number."""
    if isinstance(lmbda, bool) or not isinstance(lmbda, (int, float)) or not math.isfinite(lmbda) or lmbda <= 0:
        raise ValueOutOfRange(f"λ must be a positive number, got {lmbda!r}")
    lo, hi = lmbda_range
    coded, lo32, hi32 = float32(lmbda), float32(lo), float32(hi)
    if not lo32 <= coded <= hi32:
        coded = min(max(coded, lo32), hi32)
        warnings.warn(f"λ={lmbda:g} is outside the model's trained range [{lo:g}, {hi:g}]; using λ={coded:g}",
                      stacklevel=stacklevel + 1)
    return coded


def check_model(header: Header, model_id: bytes, lmbda_range: tuple[float, float], decoder: str) -> None:
    """Refuses (:class:`BitstreamError`) a file of another model than ``model_id``, or with a λ outside the
    model's range; ``decoder`` names what would decode it ("the checkpoint", "the export")."""
    if header.model_id != model_id:
        raise BitstreamError(f"file was made by model {header.model_id.hex()}, this model is {model_id.hex()}: "
                             f"decode it with {decoder} that encoded it")
    lo, hi = (float32(v) for v in lmbda_range)
    if not lo <= header.lmbda <= hi:
        raise BitstreamError(f"λ={header.lmbda:g} in the file is outside the model's range [{lo:g}, {hi:g}]")


def pack(header: Header, streams: list[bytes]) -> bytes:
    """Serialises a header and the latent's range-coder streams into a complete ``.pacp`` file."""
    if header.version not in VERSIONS:
        raise ValueError(f"format version must be one of {VERSIONS}, got {header.version}")
    if not 1 <= len(streams) <= MAX_STREAMS:
        raise ValueError(f"a file holds 1 to {MAX_STREAMS} streams, got {len(streams)}")
    head = _HEADER.pack(
        MAGIC, header.version, 0, header.model_id, header.lmbda, header.height, header.width,
        header.pad_bottom, header.pad_right, sum(map(len, streams)), len(streams),
    )
    body = b"".join([head, struct.pack(f">{len(streams)}I", *map(len, streams)), *streams])
    return body + struct.pack(">I", zlib.crc32(body))


def unpack(data: bytes, stride: int) -> tuple[Header, list[bytes]]:
    """Parses and validates a ``.pacp`` file into its header and streams; raises :class:`BitstreamError` on any defect."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise BitstreamError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) == 0:
        raise BitstreamError("empty file")
    if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        raise BitstreamError("not a pacp file (bad magic number)")
    if len(data) < HEADER_SIZE + CRC_SIZE:
        raise BitstreamError(f"truncated file: {len(data)} bytes, the header alone needs {HEADER_SIZE + CRC_SIZE}")
    _, version, flags, model_id, lmbda, height, width, pad_b, pad_r, length, count = _HEADER.unpack_from(data)
    if version not in VERSIONS:
        raise BitstreamError(f"unsupported format version {version} (this build reads versions {FACTORIZED_VERSION} and {VERSION})")
    if not 1 <= count <= MAX_STREAMS:
        raise BitstreamError(f"invalid stream count {count} (1 to {MAX_STREAMS})")
    start = HEADER_SIZE + 4 * count
    expected = start + length + CRC_SIZE
    if len(data) != expected:
        kind = "truncated" if len(data) < expected else "trailing data in"
        raise BitstreamError(f"{kind} file: header announces {expected} bytes, file has {len(data)}")
    (crc,) = struct.unpack_from(">I", data, start + length)
    if zlib.crc32(data[: start + length]) != crc:
        raise BitstreamError("corrupt file: checksum mismatch")
    if flags != 0:
        raise BitstreamError(f"unsupported flags {flags:#x}")
    if not (0 < height <= MAX_SIDE and 0 < width <= MAX_SIDE) or height * width > MAX_PIXELS:
        raise BitstreamError(f"image size {width}x{height} out of bounds (max side {MAX_SIDE})")
    if pad_b != (-height) % stride or pad_r != (-width) % stride:
        raise BitstreamError(f"padding {pad_b},{pad_r} inconsistent with size {width}x{height}")
    if not math.isfinite(lmbda) or lmbda <= 0:
        raise BitstreamError(f"invalid λ {lmbda}")
    lengths = struct.unpack_from(f">{count}I", data, HEADER_SIZE)
    if sum(lengths) != length:
        raise BitstreamError(f"stream lengths add up to {sum(lengths)} bytes, the payload has {length}")
    if 0 in lengths:
        raise BitstreamError("empty stream in the payload")
    ends = list(itertools.accumulate(lengths, initial=start))
    streams = [data[lo:hi] for lo, hi in zip(ends[:-1], ends[1:])]
    return Header(model_id, lmbda, height, width, pad_b, pad_r, version), streams
