#!/usr/bin/env python3
"""Decode a ``.pacp`` file with a pacp export, without pacp: ``python standalone_decode.py IN.pacp OUT.png``.

Part of a folder written by ``pacp export``; imports only torch, numpy,
Pillow and CompressAI's rANS coder (``compressai.ans``), never pacp. It
decodes a file written by ``pacp encode`` (or ``standalone_encode.py``) to
exactly the pixels ``pacp decode --precision fp32`` gives: it runs the
exported synthesis transform and latent gain (``--modules torchscript``, the
default, or ``pt2``: the ``torch.export`` programs), builds the range coder's
tables from ``entropy_model.npz`` exactly as the codec does, and decodes with
the same coder.

Nothing in the file is trusted. Before anything is allocated the header is
checked (magic, format version, flags, stream count, the file's length against
the lengths it announces, CRC-32, image size within MAX_SIDE/MAX_PIXELS,
padding, λ within the model's range, stream lengths that add up, the model id of
this export); then each range-coder stream is decoded in a process of its own
(a fresh ``python -I -S`` that loads only the rANS extension, with limits on
its CPU time and address space, and a deadline), since CompressAI's C++
decoder does no bounds checking: a crash or a hang there is an error here, the
symbols it sends back are counted and range-checked before use, and it
re-encodes them: a payload the encoder could not have written is refused
before any image is written. What it does not check is listed in MANIFEST.json
("standalone_decoder"). Errors are one line on stderr and exit status 2.

This file also holds what ``standalone_encode.py`` shares with it (the
bitstream layout, the tables, the export's loading).
"""

from __future__ import annotations

import argparse
import hashlib
import heapq
import importlib.machinery
import importlib.util
import json
import math
import os
import select
import struct
import subprocess
import sys
import tempfile
import time
import warnings
import zlib
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

HERE = Path(__file__).resolve().parent
#: The export format these scripts read (MANIFEST.json "format").
EXPORT_FORMAT = "pacp-export/1"

# The .pacp format, version 2 (big-endian):
#   magic "PACP" | version u8 | flags u8 | model id 8 bytes | λ float32 | height u16 | width u16
#   | bottom padding u8 | right padding u8 | payload length u32 | stream count u8
#   | stream lengths u32 each | the streams | CRC-32 (u32) of everything before it
MAGIC = b"PACP"
VERSION = 2
HEADER = struct.Struct(">4sBB8sfHHBBIB")
CRC_SIZE = 4
MAX_STREAMS = 16
MAX_SIDE = 8192
MAX_PIXELS = 8192 * 8192
#: Largest symbol magnitude the codec codes (it keeps CompressAI's bypass coding off its overflow cases).
MAX_SYMBOL = 2**20
#: A stream may take this long plus DECODE_S_PER_SYMBOL per symbol to decode before it counts as a hang.
DECODE_BASE_S = 2.0
DECODE_S_PER_SYMBOL = 2e-6


class Refused(Exception):
    """A bad input, named in one line: the script prints it and exits with status 2."""


# ----------------------------------------------------------------------------------------------
# CompressAI's rANS coder


def rans_module():
    """``compressai.ans`` (RansEncoder, RansDecoder).

    The extension is loaded from its file (:func:`rans_extension`) without
    running ``compressai/__init__.py``, which imports all of CompressAI
    (torchvision, torch_geometric: seconds) for a coder that needs none of it.
    """
    path = rans_extension()
    loader = importlib.machinery.ExtensionFileLoader("compressai.ans", path)
    spec = importlib.util.spec_from_file_location("compressai.ans", path, loader=loader)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def rans_extension() -> str:
    """The file of CompressAI's rANS extension (``compressai/ans*.so``), found without importing CompressAI."""
    spec = importlib.util.find_spec("compressai")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = os.path.join(folder, "ans" + suffix)
            if os.path.isfile(path):
                return path
    raise Refused("CompressAI's rANS extension (compressai/ans*.so) is not installed")


# ----------------------------------------------------------------------------------------------
# The bitstream


def float32(value: float) -> float:
    """``value`` rounded to the nearest float32, as a header stores λ."""
    return struct.unpack(">f", struct.pack(">f", value))[0]


def pack(model_id: bytes, lmbda: float, height: int, width: int, pad_bottom: int, pad_right: int,
         streams: list) -> bytes:
    """A complete ``.pacp`` file: header, stream lengths, streams, CRC-32."""
    if not 1 <= len(streams) <= MAX_STREAMS:
        raise Refused(f"a file holds 1 to {MAX_STREAMS} streams, got {len(streams)}")
    head = HEADER.pack(MAGIC, VERSION, 0, model_id, lmbda, height, width, pad_bottom, pad_right,
                       sum(map(len, streams)), len(streams))
    body = b"".join([head, struct.pack(f">{len(streams)}I", *map(len, streams)), *streams])
    return body + struct.pack(">I", zlib.crc32(body))


def unpack(data: bytes, stride: int) -> tuple:
    """``(model_id, lmbda, height, width, pad_bottom, pad_right), streams`` of a file; :class:`Refused` on any defect.

    Every size is checked against the file's length before anything is
    allocated, and the CRC before any byte reaches the range decoder.
    """
    if len(data) == 0:
        raise Refused("empty file")
    if data[: len(MAGIC)] != MAGIC:
        raise Refused("not a pacp file (bad magic number)")
    if len(data) < HEADER.size + CRC_SIZE:
        raise Refused(f"truncated file: {len(data)} bytes, the header alone needs {HEADER.size + CRC_SIZE}")
    _, version, flags, model_id, lmbda, height, width, pad_b, pad_r, length, count = HEADER.unpack_from(data)
    if version != VERSION:
        raise Refused(f"unsupported format version {version} (this script reads version {VERSION})")
    if not 1 <= count <= MAX_STREAMS:
        raise Refused(f"invalid stream count {count} (1 to {MAX_STREAMS})")
    start = HEADER.size + 4 * count
    expected = start + length + CRC_SIZE
    if len(data) != expected:
        kind = "truncated" if len(data) < expected else "trailing data in"
        raise Refused(f"{kind} file: header announces {expected} bytes, file has {len(data)}")
    (crc,) = struct.unpack_from(">I", data, start + length)
    if zlib.crc32(data[: start + length]) != crc:
        raise Refused("corrupt file: checksum mismatch")
    if flags != 0:
        raise Refused(f"unsupported flags {flags:#x}")
    if not (0 < height <= MAX_SIDE and 0 < width <= MAX_SIDE) or height * width > MAX_PIXELS:
        raise Refused(f"image size {width}x{height} out of bounds (max side {MAX_SIDE})")
    if pad_b != (-height) % stride or pad_r != (-width) % stride:
        raise Refused(f"padding {pad_b},{pad_r} inconsistent with size {width}x{height}")
    if not math.isfinite(lmbda) or lmbda <= 0:
        raise Refused(f"invalid λ {lmbda}")
    lengths = struct.unpack_from(f">{count}I", data, HEADER.size)
    if sum(lengths) != length:
        raise Refused(f"stream lengths add up to {sum(lengths)} bytes, the payload has {length}")
    if 0 in lengths:
        raise Refused("empty stream in the payload")
    streams, offset = [], start
    for n in lengths:
        streams.append(data[offset : offset + n])
        offset += n
    return (model_id, lmbda, height, width, pad_b, pad_r), streams


# ----------------------------------------------------------------------------------------------
# The range coder's tables


def quantized_cdf(prob: np.ndarray, precision: int) -> np.ndarray:
    """CompressAI's ``pmf_to_quantized_cdf`` (compressai/cpp_exts/ops/ops.cpp, 1.2.8), bit for bit.

    ``prob``: float32 probabilities (the bins, then the tail mass). Each is
    scaled to ``2^precision`` and rounded half away from zero, the counts are
    renormalised by integer division and accumulated, the last entry is set to
    ``2^precision``, and each bin left empty takes one count, in bin order,
    from the bin with the smallest count above 1 (the first such bin on a tie).
    """
    prob = np.asarray(prob, dtype=np.float32)
    if not np.all(np.isfinite(prob)) or np.any(prob < 0):
        raise Refused("the entropy model gives an invalid probability (non-finite or negative)")
    one = 1 << precision
    counts = np.floor(prob.astype(np.float64) * one + 0.5).astype(np.int64)  # std::round(p · 2^precision), exact
    total = int(counts.sum())
    if total == 0:
        raise Refused("the entropy model gives a table with no probability mass")
    cdf = np.zeros(len(prob) + 1, dtype=np.int64)
    cdf[1:] = np.cumsum((counts * one) // total)
    cdf[-1] = one
    freq = np.diff(cdf)
    empty = np.flatnonzero(freq == 0)
    if empty.size:
        donors = [(int(f), j) for j, f in enumerate(freq.tolist()) if f > 1]
        heapq.heapify(donors)
        for i in empty.tolist():
            if not donors:
                raise Refused("the entropy model gives a table that cannot be quantised")
            f, j = heapq.heappop(donors)
            freq[j] -= 1
            freq[i] += 1
            if f - 1 > 1:
                heapq.heappush(donors, (f - 1, j))
        cdf[1:] = np.cumsum(freq)
    return cdf


class EntropyModel:
    """The latent's factorized entropy model of ``entropy_model.npz`` and the tables it gives at a gain.

    Mirrors pacp's ``ScaledEntropyBottleneck`` (coding scale, tables, symbol
    offsets) with the same torch operations on tensors of the same shapes, so
    that the tables are bit for bit the codec's.
    """

    def __init__(self, path: Path) -> None:
        with np.load(path, allow_pickle=False) as npz:
            data = {name: npz[name] for name in npz.files}
        self.channels = int(data["channels"])
        self.precision = int(data["precision"])
        self.scale_grid = int(data["scale_grid"])
        self.streams = int(data["streams"])
        self.filters = int(data["filters"])
        self.quantiles = torch.from_numpy(data["quantiles"])  # (C, 1, 3): lower tail, median, upper tail
        self.matrices = [torch.from_numpy(data[f"matrix{i}"]) for i in range(self.filters + 1)]
        self.biases = [torch.from_numpy(data[f"bias{i}"]) for i in range(self.filters + 1)]
        self.factors = [torch.from_numpy(data[f"factor{i}"]) for i in range(self.filters)]
        if self.quantiles.shape != (self.channels, 1, 3):
            raise Refused(f"{path}: quantiles of shape {tuple(self.quantiles.shape)}, expected ({self.channels}, 1, 3)")
        self._tables: tuple | None = None  # the last coding scale's tables, as the codec keeps them

    def coding_scale(self, gain: torch.Tensor) -> torch.Tensor:
        """The gain m3(λ) (C,) rounded to the coding grid 2^(1/scale_grid)."""
        log_s = torch.log2(gain.detach().reshape(-1).float().cpu())
        return torch.exp2(torch.round(log_s * self.scale_grid) / self.scale_grid)

    def symbol_offsets(self, s: torch.Tensor) -> torch.Tensor:
        """The medians s·μ (C, 1, 1) at coding scale ``s``: latent = symbol + offset."""
        return (self.quantiles[:, 0, 1].view(1, -1, 1, 1) * s.view(1, -1, 1, 1))[0]

    def _logits_cumulative(self, logits: torch.Tensor) -> torch.Tensor:
        for i in range(self.filters + 1):
            logits = torch.matmul(F.softplus(self.matrices[i]), logits)
            logits = logits + self.biases[i]
            if i < self.filters:
                logits = logits + torch.tanh(self.factors[i]) * torch.tanh(logits)
        return logits

    def tables(self, s: torch.Tensor) -> tuple:
        """(CDFs, CDF lengths, offsets) of every channel at coding scale ``s`` (C,), as lists for the coder.

        Symbol k of channel c has the mass of the density over the bin of
        width 1/s_c around μ_c + k/s_c; the CDF covers the symbols from
        -ceil((μ - q_lo)·s) to ceil((q_hi - μ)·s), then one tail bin (the two
        tails' mass, the upper evaluated at the table's last column). The
        last scale's tables are kept for the next call.
        """
        key = s.numpy().tobytes()
        if self._tables is None or self._tables[0] != key:
            self._tables = (key, self._build_tables(s))
        return self._tables[1]

    @torch.no_grad()
    def _build_tables(self, s: torch.Tensor) -> tuple:
        q = self.quantiles[:, 0, :]
        medians = q[:, 1]
        minima = torch.clamp(torch.ceil((medians - q[:, 0]) * s), min=0).long()
        maxima = torch.clamp(torch.ceil((q[:, 2] - medians) * s), min=0).long()
        pmf_length = minima + maxima + 1
        max_length = int(pmf_length.max())
        k = torch.arange(max_length, dtype=torch.float32)[None, :] - minima[:, None].float()
        z = (medians[:, None] + k / s[:, None])[:, None, :]
        half = (0.5 / s)[:, None, None]
        lower = self._logits_cumulative(z - half)
        upper = self._logits_cumulative(z + half)
        pmf = (torch.sigmoid(upper) - torch.sigmoid(lower))[:, 0, :].numpy()
        tail_mass = (torch.sigmoid(lower[:, 0, :1]) + torch.sigmoid(-upper[:, 0, -1:])).numpy()
        cdfs = np.zeros((self.channels, max_length + 2), dtype=np.int64)
        lengths = pmf_length.tolist()
        for c, n in enumerate(lengths):
            cdfs[c, : n + 2] = quantized_cdf(np.concatenate([pmf[c, :n], tail_mass[c]]), self.precision)
        return cdfs.tolist(), (pmf_length + 2).tolist(), (-minima).tolist()

    def stream_channels(self, size: tuple) -> list:
        """The channels of each range-coder stream of a latent of spatial ``size``: contiguous, even groups."""
        h, w = size
        count = max(1, min(self.streams, self.channels, (self.channels * h * w) // 2))
        bounds = np.linspace(0, self.channels, count + 1).round().astype(int).tolist()
        return [range(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]

    def indexes(self, size: tuple) -> list:
        """The CDF index (the channel) of each symbol of each stream, channel-major."""
        h, w = size
        return [np.repeat(np.arange(g.start, g.stop, dtype=np.int64), h * w).tolist() for g in self.stream_channels(size)]


# ----------------------------------------------------------------------------------------------
# The export folder


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class Export:
    """A ``pacp export`` folder: its manifest, entropy model and the modules ``names`` (checked against their SHA-256)."""

    def __init__(self, folder: Path, names: tuple, modules: str = "torchscript") -> None:
        self.folder = folder = Path(folder)
        try:
            self.manifest = manifest = json.loads((folder / "MANIFEST.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise Refused(f"{folder}: not a readable pacp export ({exc})") from None
        if not isinstance(manifest, dict) or manifest.get("format") != EXPORT_FORMAT:
            raise Refused(f"{folder}: not a {EXPORT_FORMAT} export (format {manifest.get('format') if isinstance(manifest, dict) else None!r})")
        if manifest["bitstream"]["version"] != VERSION or manifest["bitstream"]["magic"] != MAGIC.decode():
            raise Refused(f"{folder}: the export codes bitstream version {manifest['bitstream']['version']}, this script {VERSION}")
        self.model_id = bytes.fromhex(manifest["model_id"])
        self.stride = int(manifest["stride"])
        self.lmbda_range = tuple(float32(v) for v in manifest["lmbda_range"])
        if modules not in ("torchscript", "pt2"):
            raise Refused(f"--modules must be torchscript or pt2, got {modules!r}")
        files = [manifest["entropy_model"]["file"]] + [manifest["modules"][name][modules] for name in names]
        for name in files:
            path = folder / name
            if not path.is_file():
                raise Refused(f"{path}: missing from the export")
            if sha256(path) != manifest["files"][name]["sha256"]:
                raise Refused(f"{path}: damaged (its SHA-256 differs from MANIFEST.json's)")
        self.entropy = EntropyModel(folder / files[0])
        self.modules = {}
        for name, file in zip(names, files[1:]):
            with warnings.catch_warnings():  # PyTorch 2.14 marks TorchScript deprecated: still the default here
                warnings.filterwarnings("ignore", message=r".*torch\.jit\..*deprecated", category=FutureWarning)
                if modules == "torchscript":
                    self.modules[name] = torch.jit.load(str(folder / file), map_location="cpu").eval()
                else:
                    self.modules[name] = torch.export.load(str(folder / file)).module()

    def lmbda_tensor(self, lmbda: float) -> torch.Tensor:
        return torch.tensor([lmbda], dtype=torch.float32)


# ----------------------------------------------------------------------------------------------
# Isolated range decoding

#: The range decoder's process: a fresh ``python -I -S`` that loads only CompressAI's rANS extension
#: (argv[1]), limits its own CPU time (argv[2] s) and address space (argv[3] bytes), reads one request
#: on stdin (little-endian: channels, row length, first and last channel, h·w, stream length; the CDF
#: rows, lengths and offsets as int32; the stream), decodes it, writes the symbols (u64 byte count,
#: int32 each), re-encodes them and writes one byte: 1 if that gave the stream back.
_CHILD = r"""
import importlib.machinery, importlib.util, resource, struct, sys
from array import array
for limit, value in ((resource.RLIMIT_CPU, int(float(sys.argv[2])) + 1), (resource.RLIMIT_AS, int(sys.argv[3]))):
    soft, hard = resource.getrlimit(limit)
    resource.setrlimit(limit, (value if hard == resource.RLIM_INFINITY else min(value, hard), hard))
loader = importlib.machinery.ExtensionFileLoader("compressai.ans", sys.argv[1])
spec = importlib.util.spec_from_file_location("compressai.ans", sys.argv[1], loader=loader)
ans = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ans)
stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
def read(n):
    data = stdin.read(n)
    if len(data) != n:
        sys.exit(1)
    return data
def ints(n):
    values = array("i")
    values.frombytes(read(4 * n))
    if sys.byteorder != "little":
        values.byteswap()
    return values.tolist()
channels, row, first, last, plane, size = struct.unpack("<IIIIIQ", read(28))
flat = ints(channels * row)
cdfs = [flat[c * row : (c + 1) * row] for c in range(channels)]
lengths, offsets = ints(channels), ints(channels)
stream = read(size)
indexes = []
for c in range(first, last):
    indexes += [c] * plane
values = ans.RansDecoder().decode_with_indexes(stream, indexes, cdfs, lengths, offsets)
symbols = array("i", values)
if sys.byteorder != "little":
    symbols.byteswap()
stdout.write(struct.pack("<Q", 4 * len(values)) + symbols.tobytes())
stdout.flush()
stdout.write(bytes([ans.RansEncoder().encode_with_indexes(values, indexes, cdfs, lengths, offsets) == stream]))
stdout.flush()
"""
#: The decoder process's address space: this much, plus CHILD_BYTES_PER_SYMBOL for each symbol of its stream.
CHILD_BASE_BYTES = 512 << 20
CHILD_BYTES_PER_SYMBOL = 160
#: Time a decoder process may take to start (Python and the extension), on top of its decoding budget.
CHILD_START_S = 5.0


def _transfer(process, request: bytes, reply_size: int, deadline: float) -> bytes:
    """Writes ``request`` to the process's stdin (then closes it) and reads ``reply_size`` bytes of its stdout, by ``deadline``."""
    inp = process.stdout.fileno()
    out = process.stdin.fileno() if request else None
    if out is not None:
        os.set_blocking(out, False)
    view, chunks, got = memoryview(request), [], 0
    while view or got < reply_size:
        remaining = deadline - time.monotonic()
        readable, writable, _ = select.select([inp] if got < reply_size else [], [out] if view else [], [],
                                              max(remaining, 0))
        if remaining <= 0 or not (readable or writable):
            raise Refused("corrupt payload: the range decoder did not finish")
        if writable:
            try:
                view = view[os.write(out, view[: 1 << 16]) :]
            except BrokenPipeError:
                raise Refused("corrupt payload: the range decoder failed on it") from None
            if not view:
                process.stdin.close()
        if readable:
            chunk = os.read(inp, min(reply_size - got, 1 << 20))
            if not chunk:
                raise Refused("corrupt payload: the range decoder failed on it")
            chunks.append(chunk)
            got += len(chunk)
    return b"".join(chunks)


class IsolatedDecoder:
    """Decodes each range-coder stream of a latent in a process of its own; see :meth:`decode`.

    The processes are started at construction (they start up while the caller
    builds the tables) and ended by :meth:`close`, whatever happened.
    """

    def __init__(self, groups: list, plane: int) -> None:
        if os.name != "posix":
            raise Refused("the isolated range decoder needs a POSIX system (select on pipes, resource limits)")
        self.groups, self.plane = groups, plane
        self.budget = DECODE_BASE_S + DECODE_S_PER_SYMBOL * max(len(g) for g in groups) * plane
        self.deadline = time.monotonic() + CHILD_START_S + self.budget
        extension = rans_extension()
        self.processes = []
        try:
            for group in groups:
                memory = CHILD_BASE_BYTES + CHILD_BYTES_PER_SYMBOL * len(group) * plane
                self.processes.append(subprocess.Popen(
                    [sys.executable, "-I", "-S", "-c", _CHILD, extension, str(self.budget), str(memory)],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL))
        except OSError as exc:
            self.close()
            raise Refused(f"the range decoder process could not be started ({exc})") from None

    def decode(self, streams: list, tables: tuple, consume):
        """``consume(symbols)`` once every stream has re-encoded to itself; :class:`Refused` otherwise.

        ``symbols``: the int32 symbols of all streams in order, each stream's
        count and range checked here (the process's word is not trusted).
        ``consume`` runs while the processes re-encode the symbols.
        """
        cdfs, lengths, offsets = tables
        rows = np.asarray(cdfs, dtype="<i4")
        head = rows.tobytes() + np.asarray(lengths, dtype="<i4").tobytes() + np.asarray(offsets, dtype="<i4").tobytes()
        for process, group, string in zip(self.processes, self.groups, streams):  # all at work, then all read
            request = struct.pack("<IIIIIQ", rows.shape[0], rows.shape[1], group.start, group.stop, self.plane,
                                  len(string)) + head + bytes(string)
            _transfer(process, request, 0, self.deadline)
        parts = []
        for process, group in zip(self.processes, self.groups):
            expected = 4 * len(group) * self.plane
            if struct.unpack("<Q", _transfer(process, b"", 8, self.deadline))[0] != expected:
                raise Refused("corrupt payload: the range decoder returned symbols that do not fit")  # before reading them
            parts.append(_transfer(process, b"", expected, self.deadline))
        symbols = np.frombuffer(b"".join(parts), dtype="<i4").astype(np.int32)
        if symbols.size and (int(symbols.min()) < -MAX_SYMBOL or int(symbols.max()) > MAX_SYMBOL):
            raise Refused("corrupt payload: the range decoder returned symbols that do not fit")
        result = consume(symbols)
        deadline = time.monotonic() + self.budget
        if not all([_transfer(process, b"", 1, deadline) == b"\x01" for process in self.processes]):
            raise Refused("corrupt payload: it does not decode to a valid latent")
        return result

    def close(self) -> None:
        for process in self.processes:
            process.kill()
            process.wait()
            for pipe in (process.stdin, process.stdout):
                if pipe is not None and not pipe.closed:
                    pipe.close()


# ----------------------------------------------------------------------------------------------
# Decoding


def decode(export: Export, data: bytes) -> np.ndarray:
    """A ``.pacp`` file's image, (H, W, 3) uint8; :class:`Refused` for a damaged file or another model's."""
    (model_id, lmbda, height, width, pad_b, pad_r), streams = unpack(data, export.stride)
    if model_id != export.model_id:
        raise Refused(f"file was made by model {model_id.hex()}, this export is model {export.model_id.hex()}: "
                      "decode it with the export of the model that encoded it")
    lo, hi = export.lmbda_range
    if not lo <= lmbda <= hi:
        raise Refused(f"λ={lmbda:g} in the file is outside the model's range [{lo:g}, {hi:g}]")
    size = ((height + pad_b) // export.stride, (width + pad_r) // export.stride)
    entropy = export.entropy
    groups = entropy.stream_channels(size)
    if len(streams) != len(groups):
        raise Refused(f"corrupt payload: a latent of this size is coded in {len(groups)} streams")
    lmbda_t = export.lmbda_tensor(lmbda)
    decoder = IsolatedDecoder(groups, size[0] * size[1])  # starts while the tables are built
    try:
        with torch.no_grad():
            s = entropy.coding_scale(export.modules["latent_gain"](lmbda_t)[-1])
            tables = entropy.tables(s)
            offsets = entropy.symbol_offsets(s)

            def synthesise(symbols: np.ndarray) -> torch.Tensor:
                y_hat = torch.from_numpy(symbols.astype(np.float32)).reshape(entropy.channels, *size) + offsets
                return export.modules["synthesis"](y_hat[None], lmbda_t).clamp_(0, 1)

            x_hat = decoder.decode(streams, tables, synthesise)
    finally:
        decoder.close()
    x = x_hat[..., :height, :width]
    return x[0].clamp(0, 1).mul(255.0).round_().byte().permute(1, 2, 0).contiguous().numpy()


#: zlib level of the PNGs written, as pacp decode writes them (the same pixels as Pillow's default, faster).
PNG_COMPRESS_LEVEL = 1


def save_image(array: np.ndarray, path: Path) -> None:
    """Writes an image atomically (a temporary file beside it, then a rename); the format follows the extension."""
    fmt = Image.registered_extensions().get(path.suffix.lower())
    if fmt is None:
        raise Refused(f"{path}: unknown image extension {path.suffix!r} (use .png)")
    if not path.parent.is_dir():
        raise Refused(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        Image.fromarray(array).save(tmp, format=fmt, **({"compress_level": PNG_COMPRESS_LEVEL} if fmt == "PNG" else {}))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        raise Refused(f"cannot write {path}: {exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def add_export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--export", default=str(HERE), metavar="DIR",
                   help="the export folder (default: the folder of this script)")
    p.add_argument("--modules", choices=("torchscript", "pt2"), default="torchscript",
                   help="run the TorchScript modules (default) or the torch.export programs")


def run_main(name: str, main, argv) -> int:
    """``main(argv)``'s status; a :class:`Refused` is printed as ``name: error: message`` with status 2."""
    try:
        return main(argv) or 0
    except Refused as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="standalone_decode.py", description=__doc__.splitlines()[0])
    p.add_argument("input", metavar="IN.pacp", help="the .pacp file")
    p.add_argument("output", metavar="OUT.png", help="the image to write (.png recommended)")
    add_export_arguments(p)
    args = p.parse_args(argv)
    source, output = Path(args.input), Path(args.output)
    export = Export(Path(args.export), ("latent_gain", "synthesis"), args.modules)
    try:
        data = source.read_bytes()
    except OSError as exc:
        raise Refused(f"{source}: cannot read it ({exc.strerror or exc})") from None
    try:
        image = decode(export, data)
    except Refused as exc:
        raise Refused(f"{source}: {exc}") from None
    save_image(image, output)
    h, w = image.shape[:2]
    print(f"{output}: {w}x{h} decoded from {source}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(run_main("standalone_decode.py", main, sys.argv[1:]))
