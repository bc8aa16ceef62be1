"""Update files (``update.pacpu``) are hostile input: each crafted file of issue #43 is refused with one line.

A tiny random base and an update of it made here (no fine-tuning): each crafted file is a valid update's
content with one thing changed, framed and checksummed as an attacker would, so only the check under test
can refuse it. ``pacp apply`` must exit 2 with one line and write nothing.
"""

from __future__ import annotations

import json
import lzma
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import torch

from pacp_codec.checkpoint import model_id, save_model
from pacp_codec.models import MAEConfig, ModulatedAutoencoder
from pacp_codec.update import (MAGIC, UpdateError, adapted_names, apply_update, decode_update, encode_update,
                               fresh_copy, make_update, quantization_steps)

REPO = Path(__file__).resolve().parents[1]
TINY = MAEConfig(N=16, M=24, hidden=16, lmbda_min=0.0018, lmbda_max=0.0932)
TABLE = {"lmbdas": [0.002, 0.01, 0.09], "bpps": [0.1, 0.3, 0.9], "psnrs": [24.0, 27.0, 30.0]}


@pytest.fixture(scope="module")
def base() -> ModulatedAutoencoder:
    torch.manual_seed(0)
    return ModulatedAutoencoder(TINY).eval()


@pytest.fixture(scope="module")
def update_bytes(base) -> bytes:
    """An update of ``base`` that moves a few weights of two tensors (one large step, one small) and carries a table."""
    names = adapted_names(base, ["all"])
    steps = quantization_steps(base, names)
    adapted = fresh_copy(base)
    params = dict(adapted.named_parameters())
    with torch.no_grad():
        for name, shift in (("g_s.0.weight", 3), ("entropy_bottleneck.quantiles", -200)):
            flat = params[name].view(-1)
            flat[:5] = flat[:5] + shift * steps[name]
    return encode_update(make_update(base, adapted, ["all"], steps, {"relative": 0.1, "small": 5e-4}, TABLE))


def content(data: bytes) -> tuple[dict, bytes]:
    """The JSON header and the arrays of a valid update file."""
    payload = lzma.decompress(data[28:-4], format=lzma.FORMAT_RAW, filters=[{"id": lzma.FILTER_LZMA2}])
    line, _, blob = payload.partition(b"\n")
    return json.loads(line), blob


def frame(ids: bytes, payload: bytes, *, size: int | None = None, after: bytes = b"", crc: bool = True) -> bytes:
    """An update file around ``payload`` as an attacker writes one: any announced size, bytes after the stream,
    the checksum recomputed (``crc``) or that of the unchanged ``payload``."""
    stream = lzma.compress(payload, format=lzma.FORMAT_RAW, filters=[{"id": lzma.FILTER_LZMA2, "preset": 0}])
    body = MAGIC + ids + struct.pack(">I", len(payload) if size is None else size) + stream + after
    return body + struct.pack(">I", zlib.crc32(body) if crc else 0)


def crafted(data: bytes, edit) -> bytes:
    """``data`` with its header edited by ``edit(header) -> header or JSON bytes``, checksum recomputed."""
    header, blob = content(data)
    edited = edit(header)
    line = edited if isinstance(edited, bytes) else json.dumps(edited).encode()
    return frame(data[8:24], line + b"\n" + blob)


def _without(key):
    return lambda h: {k: v for k, v in h.items() if k != key}


def _set(path, value):
    def edit(h):
        target = h
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
        return h
    return edit


HEADER_CASES = {
    "header is a list": (lambda h: [h], "top level is \\[{"),
    "header is a number": (lambda h: b"7", "top level is 7, expected a JSON object"),
    "100,000 nested [": (lambda h: b"[" * 100_000, "nested 100000 deep, more than the 32"),
    "no steps": (_without("steps"), "keys is \\['config', 'format', 'sets', 'table', 'tensors', 'version'\\]"),
    "sets all and 1": (_set(["sets"], ["all", 1]), "sets is \\['all', 1\\]"),
    "unknown set": (_set(["sets"], ["wheels"]), "unknown parameter set"),
    "step a list": (_set(["tensors", 0, "step"], [0.1, 0.2]), "tensors\\[0\\].step is \\[0.1, 0.2\\]"),
    "step negative": (_set(["tensors", 0, "step"], -1.0), "tensors\\[0\\].step is -1.0"),
    "int type a list": (_set(["tensors", 0, "int"], ["int8"]), "tensors\\[0\\].int is"),
    "tensor not adapted": (_set(["tensors", 0, "name"], "fc.weight"), "tensors\\[0\\].name is 'fc.weight'"),
    "tensor twice": (lambda h: h | {"tensors": [h["tensors"][0]] * 2}, "tensors\\[1\\].name .* each once"),
    "table a number": (_set(["table"], 3), "table is 3, expected"),
    "table without bpps": (lambda h: h | {"table": {"lmbdas": TABLE["lmbdas"]}}, "table is {'lmbdas'"),
    "table bpps not rising": (_set(["table", "bpps"], [0.3, 0.2, 0.9]), "bpp values must be strictly increasing"),
    "table huge integer": (_set(["table", "bpps"], [0.1, 0.3, 10**400]), "table.bpps is"),
    "config of another architecture": (_set(["config", "N"], 4096), "the update is for architecture"),
    "version 1 in the header": (_set(["version"], 1), "not a pacp update \\(format 'pacp-update', version 1\\)"),
    "a very long format string": (_set(["format"], "x" * 100_000), "format 'xxxx.*\\.\\.\\., version 3\\)$"),
}


@pytest.mark.parametrize("case", HEADER_CASES)
def test_a_crafted_header_is_refused_by_name(base, update_bytes, case):
    edit, message = HEADER_CASES[case]
    with pytest.raises(UpdateError, match=message) as info:
        decode_update(crafted(update_bytes, edit), base)
    assert "\n" not in str(info.value) and len(str(info.value)) < 400


def test_the_valid_update_applies_and_carries_its_table(base, update_bytes):
    update = decode_update(update_bytes, base)
    assert update.table == TABLE and update.nonzero == 10
    assert model_id(apply_update(base, update)) == update.adapted_id


def test_data_after_the_lzma_stream_is_refused(base, update_bytes):
    header, blob = content(update_bytes)
    payload = json.dumps(header).encode() + b"\n" + blob
    assert decode_update(frame(update_bytes[8:24], payload), base).table == TABLE  # the framing alone is valid
    with pytest.raises(UpdateError, match="4 bytes of trailing data after its compressed stream"):
        decode_update(frame(update_bytes[8:24], payload, after=b"evil"), base)


def test_an_edited_table_is_refused_by_the_checksum(base, update_bytes):
    header, blob = content(update_bytes)
    header["table"]["bpps"] = [10 * b for b in header["table"]["bpps"]]
    edited = frame(update_bytes[8:24], json.dumps(header).encode() + b"\n" + blob, crc=False)
    with pytest.raises(UpdateError, match="checksum mismatch"):
        decode_update(edited, base)
    for i in (9, 30, len(update_bytes) - 2):  # an id, the stream, the checksum itself
        flipped = bytearray(update_bytes)
        flipped[i] ^= 0x01
        with pytest.raises(UpdateError, match="checksum mismatch|made for base model"):
            decode_update(bytes(flipped), base)


def test_sizes_and_framing_are_checked(base, update_bytes):
    header, blob = content(update_bytes)
    payload = json.dumps(header).encode() + b"\n" + blob
    ids = update_bytes[8:24]
    cases = [
        (update_bytes[:7] + b"\x01" + update_bytes[8:], "update format version 1: this build reads versions 2 and 3"),
        (update_bytes[:20], "truncated update: 20 bytes"),
        (frame(ids, payload, size=len(payload) + 1), "its content is .* bytes, it announces"),
        (frame(ids, payload, size=len(payload) - 1), "longer than the"),
        (frame(ids, payload, size=2**32 - 1), "announces 4,294,967,295 bytes of content, more than the"),
        (frame(ids, payload[:-1]), "arrays end before the last coded tensor"),
        (frame(ids, payload + b"\x00"), "1 bytes after its last coded array"),
        (frame(ids, json.dumps(header).encode()), "no header line"),
    ]
    body = update_bytes[:-4]
    cut = body[:-10]
    cases.append((cut + struct.pack(">I", zlib.crc32(cut)), "compressed stream (ends early|is damaged)"))
    for data, message in cases:
        with pytest.raises(UpdateError, match=message):
            decode_update(data, base)


def test_pacp_apply_refuses_crafted_updates_with_one_line_and_writes_nothing(base, update_bytes, tmp_path, capsys):
    from pacp_cli.main import main

    save_model(base, tmp_path / "base.safetensors")
    for case in ("header is a list", "sets all and 1", "table a number", "100,000 nested ["):
        path = tmp_path / "crafted.pacpu"
        path.write_bytes(crafted(update_bytes, HEADER_CASES[case][0]))
        out = tmp_path / "out.safetensors"
        assert main(["apply", str(path), "--out", str(out), "--checkpoint", str(tmp_path / "base.safetensors")]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"pacp apply: error: {path}: corrupt update") and err.count("\n") == 1, err
        assert not out.exists() and not (tmp_path / "out_lut.json").exists()


BOMB = """
import json, lzma, resource, struct, sys, zlib
import torch
from pacp_codec.errors import PacpError
from pacp_codec.models import MAEConfig, ModulatedAutoencoder
from pacp_codec.checkpoint import model_id
from pacp_codec.update import MAGIC, decode_update
torch.manual_seed(0)
base = ModulatedAutoencoder(MAEConfig(N=16, M=24, hidden=16, lmbda_min=0.0018, lmbda_max=0.0932))
line = b'{"format":"pacp-update"}' + b"\\n"
compressor = lzma.LZMACompressor(format=lzma.FORMAT_RAW, filters=[{"id": lzma.FILTER_LZMA2, "preset": 0}])
zeros = bytes(1 << 20)
stream = compressor.compress(line) + b"".join(compressor.compress(zeros) for _ in range(int(sys.argv[1])))
stream += compressor.flush()
body = MAGIC + model_id(base) * 2 + struct.pack(">I", 1000) + stream
bomb = body + struct.pack(">I", zlib.crc32(body))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    decode_update(bomb, base)
except PacpError as exc:
    message = str(exc)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"bytes": len(bomb), "message": message, "peak_growth_kib": after - before}))
"""


def test_an_lzma_bomb_is_refused_in_bounded_memory():
    """128 MB of zeros in a 20 kB file that announces 1,000 bytes: refused after decompressing 1,001 bytes,
    so the process's peak memory grows by no more than a few MB (the old reader grew by the whole content)."""
    proc = subprocess.run([sys.executable, "-c", BOMB, "128"], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["bytes"] < 32_000 and "longer than the 1,000 bytes it announces" in result["message"]
    assert result["peak_growth_kib"] < 16 * 1024, result
