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
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import platform

from .errors import ConfigError

#: glibc's ``mallopt`` parameter numbers (malloc.h).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: Blocks under this come from the heap (glibc's largest accepted value on 64 bits, 32 MiB).
MMAP_THRESHOLD = 32 << 20
#: Free memory at the top of the heap kept for reuse before any is returned to the system.
TRIM_THRESHOLD = 256 << 20


def tune_malloc() -> bool:
    """Sets glibc's mmap and trim thresholds for this process; False (and nothing done) on other C libraries."""
    if platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    results = [libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD), libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)]
    return all(results)  # both are set even if the first is refused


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
