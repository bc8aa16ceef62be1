"""Process-wide settings that make the codec faster on the CPU; the ``pacp`` command applies them.

PyTorch's CPU allocator passes every tensor to ``malloc`` and frees it straight
back. glibc's ``malloc`` serves blocks above its mmap threshold with fresh
``mmap``s and returns free memory at the top of its heap to the system once it
exceeds the trim threshold, so each layer's output (12.6 MB for the first
layer of a 768x512 image) arrives as new pages that the kernel must fault in
and zero: ``scripts/bench_codec.py`` counted 6,717 minor page faults and 22 ms of
system time per encode of kodim01 on the project's 2-core AMD EPYC, 4,756 and
11 ms per decode, and 7 and 332 with these settings. Fixing both
thresholds keeps freed blocks in the heap for the next layer and the next
image (``scripts/bench_codec.py`` times the codec with glibc's defaults and
with these settings).

The settings cost memory that is freed but not returned to the system (at
most :data:`TRIM_THRESHOLD` of it at the top of the heap); they are
process-wide, so a library user opts in with :func:`tune_malloc`, as the
``pacp`` command does at its start.

Fixed thresholds do not fit every image: MS-SSIM of a 2048x1507 image makes
float tensors of 37 MB and blocks of 196 MB inside oneDNN's convolutions,
above a 32 MiB mmap threshold, and 685 MB of them at its peak, above a 256 MiB
trim threshold, so each call faulted its temporaries in afresh (1.3 million
minor faults, 2.2 s of system time per call; ``scripts/bench_metrics.py``). :func:`keep_in_heap` lets a computation that
knows its sizes raise both thresholds to them (never lower them), once
:func:`tune_malloc` has been applied; a larger image then costs the process
at most its own working set of freed memory kept for reuse.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import platform

from .errors import ConfigError

#: glibc's ``mallopt`` parameter numbers (malloc.h).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: Blocks under this come from the heap (glibc's ceiling for its own dynamic threshold on 64 bits, 32 MiB).
MMAP_THRESHOLD = 32 << 20
#: Free memory at the top of the heap kept for reuse before any is returned to the system.
TRIM_THRESHOLD = 256 << 20
#: The largest value ``mallopt`` takes (an ``int``).
MALLOPT_MAX = 2**31 - 1
#: Added to a block size for glibc's chunk header and the alignment PyTorch asks of ``posix_memalign``.
BLOCK_MARGIN = 1 << 20

#: The thresholds set in this process, by :func:`tune_malloc` and raised by :func:`keep_in_heap`; empty until tuned.
_thresholds: dict[int, int] = {}


def _mallopt(param: int, value: int) -> bool:
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    if not libc.mallopt(param, value):
        return False
    _thresholds[param] = value
    return True


def tune_malloc() -> bool:
    """Sets glibc's mmap and trim thresholds for this process; False (and nothing done) on other C libraries."""
    if platform.libc_ver()[0] != "glibc":
        return False
    results = [_mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD), _mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)]
    return all(results)  # both are set even if the first is refused


def keep_in_heap(block_bytes: int, working_bytes: int) -> bool:
    """Raises the thresholds :func:`tune_malloc` set so that blocks of up to ``block_bytes``, ``working_bytes``
    of them in all, come from the heap and stay there once freed: a computation that repeats (a metric on
    every frame) then reuses its memory instead of faulting in fresh zeroed pages each call.

    Never lowers a threshold; values are capped at :data:`MALLOPT_MAX`. Does nothing and returns False in a
    process where :func:`tune_malloc` has not been applied (the library leaves glibc's defaults alone unless
    asked) or where glibc refuses a value (older versions take no mmap threshold above 32 MiB: blocks above
    it stay mmapped); True when both thresholds are at least the sizes asked for.
    """
    if not _thresholds:
        return False
    ok = True
    for param, wanted in ((M_MMAP_THRESHOLD, int(block_bytes) + BLOCK_MARGIN), (M_TRIM_THRESHOLD, int(working_bytes))):
        ok = ok and wanted <= MALLOPT_MAX
        wanted = min(wanted, MALLOPT_MAX)
        if wanted > _thresholds.get(param, 0):
            ok = _mallopt(param, wanted) and ok
    return ok


@contextlib.contextmanager
def torch_threads(threads: int):
    """Runs the block with PyTorch's intra-op thread count (the model and MS-SSIM) at ``threads``, then restores it."""
    import torch

    if threads < 1:
        raise ConfigError(f"--threads must be at least 1, got {threads}")
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
