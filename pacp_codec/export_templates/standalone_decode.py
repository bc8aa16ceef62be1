#!/usr/bin/env python3
"""Decode a ``.pacp`` file with a pacp export, without pacp: ``python standalone_decode.py IN.pacp OUT.png``.

Part of a folder written by ``pacp export``; imports only torch, numpy,
Pillow, numba, CompressAI's rANS coder (``compressai.ans``, loaded without
CompressAI's Python) and ``pacp_modules/`` beside it: the modules of
``pacp_codec`` that ``pacp export`` copied there (the bitstream, the range
coder's tables, the isolated range decoder, image reading and writing), so
this script runs pacp's own code for everything but the transforms. It
decodes a file written by ``pacp encode`` (or ``standalone_encode.py``) to
exactly the pixels ``pacp decode --precision fp32`` gives: it runs the
exported synthesis transform and latent gain (``--modules torchscript``, the
default, or ``pt2``: the ``torch.export`` programs) and builds the tables from
``entropy_model.npz``.

Nothing in the file is trusted: it is checked as ``pacp decode`` checks it
(``pacp_modules/bitstream.py``), and each range-coder stream is decoded in a
child process of its own, limited in CPU time, whose symbols are range-checked
and re-encoded (``pacp_modules/isolated_coder.py``). What it does not check is
listed in MANIFEST.json ("standalone_decoder"). Errors are one line on stderr
and exit status 2.

This file also holds what ``standalone_encode.py`` shares with it (the
export's loading, the entropy model, the command line).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import sys
import tokenize
import warnings
import zipfile
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # pacp_modules/, also under python -I

import numpy as np  # noqa: E402
import torch  # noqa: E402

from pacp_modules import compressai_import  # noqa: E402,F401,I001  (first: compressai.ans without compressai/__init__.py)
from pacp_modules import bitstream, entropy_tables  # noqa: E402
from pacp_modules.context import ContextCoder, ContextTables  # noqa: E402
from pacp_modules.errors import PacpError  # noqa: E402
from pacp_modules.image import save_image, to_uint8  # noqa: E402
from pacp_modules.isolated_coder import IsolatedEntropyCoder, RansCoder  # noqa: E402
from pacp_modules.untrusted import excerpt, is_number, read_json  # noqa: E402

#: The export format these scripts read (MANIFEST.json "format").
EXPORT_FORMAT = "pacp-export/2"


#: Most bytes entropy_model.npz or context_tables.npz may unpack to (the shipped model's are 0.1 MB and 0.8 MB).
MAX_ENTROPY_MODEL_BYTES = 64 << 20
#: Bytes of a model id (a .pacp header's, MANIFEST.json's, context_tables.npz's).
MODEL_ID_BYTES = 8


class Refused(PacpError):
    """A bad input, named in one line: the script prints it (as any error of pacp_modules) and exits with status 2."""


def range_coder() -> IsolatedEntropyCoder:
    """CompressAI's rANS coder, its decoder isolated in child processes (pacp's own ``IsolatedEntropyCoder``)."""
    return IsolatedEntropyCoder(RansCoder(importlib.import_module("compressai.ans")))


class EntropyModel:
    """The latent's factorized entropy model of ``entropy_model.npz`` and the range coder's tables at a gain,
    built by ``pacp_modules/entropy_tables.py`` as the codec builds them."""

    def __init__(self, path: Path) -> None:
        data = read_npz(path, "a pacp entropy model")
        try:
            self.channels, self.precision, self.scale_grid, self.streams, filters = (
                int(data[key].item()) for key in ("channels", "precision", "scale_grid", "streams", "filters"))
            self.quantiles = torch.from_numpy(data["quantiles"])  # (C, 1, 3): lower tail, median, upper tail
            self.density = ([torch.from_numpy(data[f"matrix{i}"]) for i in range(filters + 1)],
                            [torch.from_numpy(data[f"bias{i}"]) for i in range(filters + 1)],
                            [torch.from_numpy(data[f"factor{i}"]) for i in range(filters)])
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise Refused(f"{path}: not a pacp entropy model ({excerpt(str(exc))})") from None
        self._check(path)
        self._tables: tuple | None = None  # the last coding scale's tables, as the codec keeps them

    def _check(self, path: Path) -> None:
        """The arrays' kinds and shapes are those pacp export writes (a factorized density of ``channels``
        channels, CDFs of at most 16-bit precision), so that building the tables cannot fail on them."""
        matrices, biases, factors = self.density
        widths = [1] + [m.shape[1] if m.dim() == 3 else -1 for m in matrices]
        expected = ([(self.channels, widths[i + 1], widths[i]) for i in range(len(matrices))]
                    + [(self.channels, widths[i + 1], 1) for i in range(len(biases))]
                    + [(self.channels, widths[i + 1], 1) for i in range(len(factors))])
        arrays = [self.quantiles, *matrices, *biases, *factors]
        if (not (1 <= self.channels <= 4096 and 1 <= self.precision <= 16 and 1 <= self.scale_grid <= 1 << 16
                 and 1 <= self.streams <= bitstream.MAX_STREAMS and 1 <= len(matrices) <= 16 and widths[-1] == 1)
                or [tuple(a.shape) for a in arrays] != [(self.channels, 1, 3), *expected]
                or not all(a.dtype == torch.float32 and bool(torch.isfinite(a).all()) for a in arrays)):
            raise Refused(f"{path}: not the arrays of a pacp entropy model (sizes, shapes or values)")

    def coding_scale(self, gain: torch.Tensor) -> torch.Tensor:
        return entropy_tables.coding_scale(gain, self.scale_grid)

    def symbol_offsets(self, s: torch.Tensor) -> torch.Tensor:
        return entropy_tables.symbol_offsets(self.quantiles, s)

    def tables(self, s: torch.Tensor) -> tuple:
        """(CDFs, CDF lengths, offsets) at coding scale ``s``; the last scale's are kept for the next call."""
        key = s.numpy().tobytes()
        if self._tables is None or self._tables[0] != key:
            logits = lambda x: entropy_tables.logits_cumulative(x, *self.density)  # noqa: E731
            tables = entropy_tables.build_tables(self.quantiles, s, logits, entropy_tables.quantized_cdfs(self.precision))
            self._tables = (key, tables)
        return self._tables[1]

    def stream_channels(self, size: tuple) -> list:
        return entropy_tables.stream_channels(self.channels, self.streams, size)

    def indexes(self, size: tuple) -> list:
        return entropy_tables.stream_indexes(self.channels, self.streams, size)


def manifest_entry(manifest: dict, folder: Path, keys: tuple):
    """``manifest[k1][k2]...`` for ``keys`` (the last one the type it must have); :class:`Refused` naming the entry
    where it is missing or of another type."""
    *path, kind = keys
    value = manifest
    for key in path:
        value = value.get(key) if isinstance(value, dict) else None
    if isinstance(value, bool) or not isinstance(value, kind):
        raise Refused(f"{folder}: MANIFEST.json's {'.'.join(path)} is {excerpt(value)}, expected a {kind.__name__}")
    return value


def read_npz(path: Path, what: str, limit: int = MAX_ENTROPY_MODEL_BYTES) -> dict:
    """The arrays of an export's npz file, at most ``limit`` bytes of them as its zip directory declares
    (checked before any is read); :class:`Refused` naming ``what`` otherwise."""
    try:
        with zipfile.ZipFile(path) as archive:  # the sizes it declares bound what reading it can allocate
            size = sum(member.file_size for member in archive.infolist())
        if size > limit:
            raise Refused(f"{path}: {size:,} bytes of arrays, more than the {limit:,} accepted")
        with np.load(path, allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError, KeyError, ValueError,
            TypeError, SyntaxError, tokenize.TokenError) as exc:
        # NotImplementedError: a compression method zipfile does not read; SyntaxError, TokenError: a damaged
        # .npy header (numpy parses it as a Python literal, and its fallback tokenizes it)
        raise Refused(f"{path}: not {what} ({excerpt(str(exc))})") from None


def load_context(path: Path) -> ContextTables:
    """The causal-context tables of an export (``context_tables.npz``), validated as pacp validates its own."""
    arrays = read_npz(path, "pacp context tables")
    model_id = arrays.pop("model_id", None)
    if not isinstance(model_id, np.ndarray) or model_id.dtype != np.uint8 or model_id.shape != (MODEL_ID_BYTES,):
        raise Refused(f"{path}: not pacp context tables (no model_id of {MODEL_ID_BYTES} bytes)")
    return ContextTables.from_stored(arrays, model_id.tobytes(), {}, path)


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class Export:
    """A ``pacp export`` folder: its manifest, entropy model and the modules ``names`` (checked against their SHA-256)."""

    @staticmethod
    def _hex(text: str, key: str) -> bytes:
        """A model id of MANIFEST.json (``key``) as bytes; :class:`Refused` unless it is 8 bytes in hexadecimal."""
        try:
            value = bytes.fromhex(text)
        except ValueError:
            value = b""
        if len(value) != MODEL_ID_BYTES:
            raise Refused(f"MANIFEST.json's {key} is not {MODEL_ID_BYTES} bytes in hexadecimal")
        return value

    def __init__(self, folder: Path, names: tuple, modules: str = "torchscript") -> None:
        self.folder = folder = Path(folder)
        if modules not in ("torchscript", "pt2"):
            raise Refused(f"--modules must be torchscript or pt2, got {modules!r}")
        self.manifest = manifest = read_json(folder / "MANIFEST.json", "pacp export's MANIFEST.json", Refused)
        if not isinstance(manifest, dict) or manifest.get("format") != EXPORT_FORMAT:
            got = manifest.get("format") if isinstance(manifest, dict) else manifest
            raise Refused(f"{folder}: not a {EXPORT_FORMAT} export (format {excerpt(got)})")
        entry = lambda *keys: manifest_entry(manifest, folder, keys)  # noqa: E731
        self.model_id = self._hex(entry("model_id", str), "model_id")  # what version-3 files carry (context tables)
        self.weights_id = (self._hex(entry("weights_id", str), "weights_id") if "weights_id" in manifest
                           else self.model_id)  # what version-2 files carry (an export without context tables: model_id)
        self.stride = entry("stride", int)
        lmbda_range = entry("lmbda_range", list)
        if self.stride != bitstream.STRIDE or len(lmbda_range) != 2 or not all(is_number(v) and v > 0 for v in lmbda_range):
            raise Refused(f"{folder}: MANIFEST.json's stride or lmbda_range is not one pacp writes")
        self.lmbda_range = tuple(bitstream.float32(v) for v in lmbda_range)
        files = [entry("entropy_model", "file", str)] + [entry("modules", name, modules, str) for name in names]
        tables = manifest.get("context_tables")
        if tables is not None:
            entry("context_tables", str)
        for name in files + ([tables] if tables is not None else []):
            path = folder / name
            if Path(name).is_absolute() or ".." in Path(name).parts:
                raise Refused(f"{folder}: MANIFEST.json names {excerpt(name)}, a file outside the export")
            try:  # a name the file system refuses (too long, say) is a bad manifest, not a crash
                if not path.is_file():
                    raise Refused(f"{folder}: MANIFEST.json names {excerpt(name)}, missing from the export")
                digest = sha256(path)
            except OSError as exc:
                raise Refused(f"{folder}: MANIFEST.json names {excerpt(name)}, which cannot be read "
                              f"({exc.strerror or type(exc).__name__})") from None
            if digest != entry("files", name, "sha256", str):
                raise Refused(f"{path}: damaged (its SHA-256 differs from MANIFEST.json's)")
        self.entropy = EntropyModel(folder / files[0])
        self.context = ContextCoder(load_context(folder / tables)) if tables else None
        self.coder = range_coder()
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


def decode(export: Export, data: bytes) -> np.ndarray:
    """A ``.pacp`` file's image, (H, W, 3) uint8; a :class:`PacpError` for a damaged file or another model's."""
    header, streams = bitstream.unpack(data, export.stride)
    context = header.version == bitstream.VERSION
    if context and export.context is None:
        raise Refused(f"format version {header.version} needs the model's context tables, which this export has not")
    bitstream.check_model(header, export.model_id if context else export.weights_id, export.lmbda_range,
                          "the export of the model")
    size = header.latent_size(export.stride)
    entropy = export.entropy
    indexes = entropy.indexes(size)
    if not context and len(streams) != len(indexes):
        raise Refused(f"corrupt payload: a latent of this size is coded in {len(indexes)} streams")
    lmbda = export.lmbda_tensor(header.lmbda)
    with torch.no_grad():
        s = entropy.coding_scale(export.modules["latent_gain"](lmbda)[-1])
        offsets = entropy.symbol_offsets(s)

        def synthesise(symbols: np.ndarray) -> torch.Tensor:
            y_hat = torch.from_numpy(symbols.astype(np.float32)).reshape(entropy.channels, *size) + offsets
            return export.modules["synthesis"](y_hat[None], lmbda).clamp_(0, 1)

        if context:
            x_hat = export.context.decompress_then(streams, size, header.lmbda, synthesise)
        else:
            x_hat = export.coder.decode_then(streams, indexes, entropy.tables(s), synthesise)
    return to_uint8(x_hat[..., : header.height, : header.width])


def add_export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--export", default=str(HERE), metavar="DIR",
                   help="the export folder (default: the folder of this script)")
    p.add_argument("--modules", choices=("torchscript", "pt2"), default="torchscript",
                   help="run the TorchScript modules (default) or the torch.export programs")


def run_main(name: str, main, argv) -> int:
    """``main(argv)``'s status; a :class:`PacpError` is printed as ``name: error: message`` with status 2."""
    try:
        return main(argv) or 0
    except PacpError as exc:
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
    except PacpError as exc:
        raise Refused(f"{source}: {exc}") from None
    save_image(image, output)
    h, w = image.shape[:2]
    print(f"{output}: {w}x{h} decoded from {source}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(run_main("standalone_decode.py", main, sys.argv[1:]))
