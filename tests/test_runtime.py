"""pacp_codec.runtime.tune_malloc: the codec stops faulting in fresh pages for each layer; pacp applies it."""

from __future__ import annotations

import platform
import subprocess
import sys
from pathlib import Path

import pytest

import pacp_cli.main as cli
from pacp_codec import runtime

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "dashcam_000.png"

# Minor page faults per encode + decode of SAMPLE after a first round trip, in a fresh process.
FAULTS = """
import resource, sys, warnings
warnings.filterwarnings("ignore")
import torch
torch.set_num_threads(1)
from pacp_codec.runtime import tune_malloc
if sys.argv[1] == "tuned":
    assert tune_malloc()
from pacp_codec.codec import Codec
from pacp_codec.image import load_image
codec, image = Codec.from_checkpoint(), load_image(sys.argv[2])
codec.decompress(codec.compress(image, lmbda=0.01))
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(3):
    codec.decompress(codec.compress(image, lmbda=0.01))
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 3)
"""


@pytest.mark.slow
@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_tuned_malloc_keeps_the_codec_from_faulting_in_fresh_pages():
    def faults(mode: str) -> float:
        proc = subprocess.run([sys.executable, "-c", FAULTS, mode, str(SAMPLE)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        return float(proc.stdout.split()[-1])

    default, tuned = faults("default"), faults("tuned")
    assert tuned < default / 3, (default, tuned)


def test_tune_malloc_does_nothing_without_glibc(monkeypatch):
    monkeypatch.setattr(runtime.platform, "libc_ver", lambda: ("", ""))
    monkeypatch.setattr(runtime.ctypes, "CDLL", lambda *a: pytest.fail("loaded a C library"))
    assert runtime.tune_malloc() is False


def test_the_pacp_command_and_the_scripts_apply_it(monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(cli, "tune_malloc", lambda: calls.append(1) or True)
    assert cli.main(["info", str(SAMPLE)]) == 2  # a PNG is not a .pacp file: a user error, after the settings
    assert calls == [1]
    assert cli.run_guarded("script", lambda: 0) == 0 and calls == [1, 1]
    assert cli.run_guarded("script", lambda: 0, malloc=False) == 0 and calls == [1, 1]
    assert "error" in capsys.readouterr().err
