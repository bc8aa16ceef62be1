"""pacp_codec.runtime: tune_malloc and keep_in_heap set glibc's thresholds and change no output; pacp applies them."""

from __future__ import annotations

import platform
import subprocess
import sys
from pathlib import Path

import pytest

import pacp_cli.main as cli
from pacp_codec import runtime

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "dashcam_000.png"

# The bytes and pixels of an encode + decode of SAMPLE, and the thresholds in force, in a fresh process.
ROUND_TRIP = """
import hashlib, json, sys, warnings
warnings.filterwarnings("ignore")
import torch
torch.set_num_threads(1)
from pacp_codec import runtime
if sys.argv[1] == "tuned":
    assert runtime.tune_malloc()
from pacp_codec.codec import Codec
from pacp_codec.image import load_image
codec, image = Codec.from_checkpoint(), load_image(sys.argv[2])
data = codec.compress(image, lmbda=0.01)
pixels = codec.decompress(data)
print(json.dumps({"bytes": hashlib.sha256(data).hexdigest(), "pixels": hashlib.sha256(pixels.tobytes()).hexdigest(),
                  "thresholds": runtime._thresholds}))
"""


@pytest.mark.slow
@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_tuned_malloc_sets_its_thresholds_and_changes_no_byte_or_pixel():
    """What the allocator settings may change is time, never output. (The page faults they save are figures of
    scripts/bench_metrics.py, not asserted here: on the codec's small blocks glibc's own dynamic threshold leaves
    a difference of the size of the kernel's noise, 300-2,300 faults a round trip on a 2-core AMD EPYC.)"""
    import json

    def run(mode: str) -> dict:
        proc = subprocess.run([sys.executable, "-c", ROUND_TRIP, mode, str(SAMPLE)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.splitlines()[-1])

    default, tuned = run("default"), run("tuned")
    assert (default["bytes"], default["pixels"]) == (tuned["bytes"], tuned["pixels"])
    assert default["thresholds"] == {}
    assert tuned["thresholds"] == {str(runtime.M_MMAP_THRESHOLD): runtime.MMAP_THRESHOLD,
                                   str(runtime.M_TRIM_THRESHOLD): runtime.TRIM_THRESHOLD}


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


# MS-SSIM of a 2048x1536 pair: its value, and minor page faults per call after a first one, in a fresh process. At this
# size its float tensors (37.7 MB) are above glibc's default 32 MiB mmap threshold, the case the heap setting is for; at
# 1024x1024 every block is already in the heap and the fault counts are the kernel's noise (5,000-18,000 in both
# settings on a 2-core AMD EPYC).
METRIC = """
import json, resource, sys
import numpy as np, torch
torch.set_num_threads(1)
from pytorch_msssim import ms_ssim as library
from pacp_codec import runtime
import pacp_codec.metrics as metrics
assert runtime.tune_malloc()
if sys.argv[1] == "fixed":
    metrics.keep_in_heap = lambda *a: False
rng = np.random.default_rng(0)
ref = rng.integers(0, 256, (1536, 2048, 3), dtype=np.uint8)
test = np.clip(ref.astype(int) + rng.integers(-20, 21, ref.shape), 0, 255).astype(np.uint8)
value = metrics.ms_ssim(ref, test)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
metrics.ms_ssim(ref, test)
faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
tensor = lambda a: torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))[None].float()
direct = float(library(tensor(ref), tensor(test), data_range=255.0))
print(json.dumps({"value": value, "direct": direct, "faults": faults, "thresholds": runtime._thresholds}))
"""


@pytest.mark.slow
@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_metrics_keep_their_temporaries_in_the_heap_with_the_same_values():
    import json

    def run(mode: str) -> dict:
        proc = subprocess.run([sys.executable, "-c", METRIC, mode], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.splitlines()[-1])

    fixed, scaled = run("fixed"), run("scaled")
    assert fixed["value"] == scaled["value"] == scaled["direct"]  # the allocator never changes a value
    assert scaled["faults"] < fixed["faults"] / 3, (fixed["faults"], scaled["faults"])
    pixels = 2048 * 1536
    assert scaled["thresholds"][str(runtime.M_MMAP_THRESHOLD)] > 64 * pixels
    assert scaled["thresholds"][str(runtime.M_TRIM_THRESHOLD)] >= 240 * pixels


def test_keep_in_heap_only_raises_and_only_after_tune_malloc(monkeypatch):
    calls = []

    def mallopt(param, value):
        calls.append((param, value))
        runtime._thresholds[param] = value
        return True

    monkeypatch.setattr(runtime, "_thresholds", {})
    monkeypatch.setattr(runtime, "_mallopt", mallopt)
    assert runtime.keep_in_heap(100 << 20, 1 << 30) is False and calls == []  # not tuned: glibc's defaults stay
    runtime._thresholds.update({runtime.M_MMAP_THRESHOLD: runtime.MMAP_THRESHOLD, runtime.M_TRIM_THRESHOLD: runtime.TRIM_THRESHOLD})
    assert runtime.keep_in_heap(100 << 20, 1 << 30)
    assert calls == [(runtime.M_MMAP_THRESHOLD, (100 << 20) + runtime.BLOCK_MARGIN), (runtime.M_TRIM_THRESHOLD, 1 << 30)]
    assert runtime.keep_in_heap(1 << 20, 1 << 20) and len(calls) == 2  # smaller: nothing lowered
    assert runtime.keep_in_heap(1 << 20, 1 << 40) is False  # beyond what mallopt takes: capped, and said
    assert calls[-1] == (runtime.M_TRIM_THRESHOLD, runtime.MALLOPT_MAX)
