"""The pacp command line: encode/decode/info round trip, clear errors, nothing half-written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pacp_codec.image import load_image

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "dashcam_000.png"


def pacp(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pacp_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_encode_info_decode_round_trip(tmp_path):
    out = tmp_path / "f.pacp"
    enc = pacp("encode", SAMPLE, out, "--lmbda", "0.01")
    assert enc.returncode == 0, enc.stderr
    size = out.stat().st_size
    assert f"{size} bytes" in enc.stdout and f"{8 * size / (480 * 270):.4f} bpp" in enc.stdout
    info = pacp("info", out)
    assert info.returncode == 0 and "480x270" in info.stdout and "λ=0.01" in info.stdout
    dec = pacp("decode", out, tmp_path / "f.png")
    assert dec.returncode == 0, dec.stderr
    decoded = load_image(tmp_path / "f.png")
    assert decoded.shape == load_image(SAMPLE).shape
    # either precision reads the file, and encodes the same format
    for precision in ("fp32", "bf16"):
        dec = pacp("decode", out, tmp_path / f"{precision}.png", "--precision", precision)
        assert dec.returncode == 0, dec.stderr
        assert np.abs(load_image(tmp_path / f"{precision}.png").astype(int) - decoded.astype(int)).max() <= 8
    enc = pacp("encode", SAMPLE, tmp_path / "g.pacp", "--lmbda", "0.01", "--precision", "fp32")
    assert enc.returncode == 0 and abs((tmp_path / "g.pacp").stat().st_size - size) < 0.02 * size, enc.stderr


@pytest.mark.parametrize(
    "make, args, message",
    [
        (None, ["encode", "{tmp}/missing.png", "{tmp}/o.pacp", "--lmbda", "0.01"], "no such image file"),
        ("text", ["encode", "{tmp}/input", "{tmp}/o.pacp", "--lmbda", "0.01"], "not a readable image"),
        (None, ["encode", str(SAMPLE), "{tmp}/nodir/o.pacp", "--lmbda", "0.01"], "cannot write"),
        (None, ["encode", str(SAMPLE), "{tmp}/o.pacp", "--lmbda", "-1"], "positive number"),
        (None, ["encode", str(SAMPLE), "{tmp}/o.pacp", "--lmbda", "0.01", "--checkpoint", "{tmp}/none.pt"],
         "no such checkpoint"),
        (None, ["decode", "{tmp}/missing.pacp", "{tmp}/o.png"], "no such file"),
        ("text", ["decode", "{tmp}/input", "{tmp}/o.png"], "not a pacp file"),
        ("empty", ["decode", "{tmp}/input", "{tmp}/o.png"], "empty file"),
        ("truncated", ["decode", "{tmp}/input", "{tmp}/o.png"], "truncated file"),
        ("truncated", ["info", "{tmp}/input"], "truncated file"),
        ("pacp", ["decode", "{tmp}/input", "{tmp}/o.jpeg2"], "unknown image extension"),
    ],
)
@pytest.mark.slow
def test_user_errors_exit_2_with_one_line(tmp_path, codec, sample_image, make, args, message):
    inp = tmp_path / "input"
    if make == "text":
        inp.write_text("hello")
    elif make == "empty":
        inp.write_bytes(b"")
    elif make in ("truncated", "pacp"):
        data = codec.compress(sample_image[:32, :32].copy(), 0.01)
        inp.write_bytes(data[:-10] if make == "truncated" else data)
    before = set(tmp_path.iterdir())
    proc = pacp(*[a.format(tmp=tmp_path) for a in args])
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = [ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert set(tmp_path.iterdir()) == before  # nothing written, not even a temporary file


@pytest.mark.slow
def test_decode_does_not_replace_existing_output_on_error(tmp_path, codec, sample_image):
    target = tmp_path / "keep.png"
    target.write_bytes(b"precious")
    bad = tmp_path / "bad.pacp"
    bad.write_bytes(codec.compress(sample_image[:32, :32].copy(), 0.01)[:-1])
    assert pacp("decode", bad, target).returncode == 2
    assert target.read_bytes() == b"precious"


def test_help_lists_commands():
    proc = pacp("--help")
    assert proc.returncode == 0
    for command in ("encode", "decode", "info", "train"):
        assert command in proc.stdout


@pytest.mark.slow
def test_closed_stdout_ends_quietly(tmp_path):
    """``pacp info F | head -0``: the reader is gone before the first line, no traceback."""
    out = tmp_path / "f.pacp"
    assert pacp("encode", SAMPLE, out, "--lmbda", "0.01").returncode == 0
    read_end, write_end = os.pipe()
    os.close(read_end)  # every write to stdout now fails with EPIPE
    with os.fdopen(write_end, "wb") as stdout:
        proc = subprocess.run([sys.executable, "-m", "pacp_cli", "info", str(out)],
                              stdout=stdout, stderr=subprocess.PIPE, text=True)
    assert proc.returncode == 141
    assert proc.stderr == ""


def test_info_and_help_import_no_torch(tmp_path, codec, sample_image):
    """``pacp info`` and ``pacp --help`` start in a fraction of a second: no torch, numpy or CompressAI."""
    data = tmp_path / "a.pacp"
    data.write_bytes(codec.compress(sample_image[:64, :64].copy(), 0.01))
    code = (
        "import contextlib, io, sys\n"
        "from pacp_cli.main import main\n"
        f"assert main(['info', {str(data)!r}]) == 0\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "print(sorted(m for m in ('torch', 'numpy', 'compressai') if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
