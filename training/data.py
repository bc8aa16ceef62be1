"""Training images read from disk as training needs them, and the random crops that each step draws.

**Sources** (``data.train``, ``data.val``, ``--train-data``; one or several): a folder, read
recursively (every file with an image suffix, :data:`pacp_codec.image.IMAGE_SUFFIXES`, folder by
folder: a folder's files in name order, then its sub-folders in name order); an image file; a video (:data:`~pacp_training.frames.VIDEO_SUFFIXES`: every frame, read as
``pacp finetune`` reads frames); any other file is a list of image paths, one a line, relative to
the list's folder (blank lines and lines starting with ``#`` are left out).

**The index** (:func:`index_images`) holds, per usable image, its path (the bytes of all of them in
one buffer), its source, its frame (videos) and its size, in numpy arrays: about 40 bytes an image
plus its path, and no Python object per image, so DataLoader workers forked from the process share
it without copying it (`scripts/bench_data.py` measures a 1,000,000-line list). Building it reads
each file's header only; files that cannot be read, images smaller than the crop and, in folders,
files that are not images are left out with a warning that names them and counts them; a source
left with no usable image is a :class:`~pacp_codec.errors.ConfigError`.

**The crops** of every step are drawn in the training process from one generator
(:class:`CropPlanner`: image, position, flip, optionally a down-scaling, then the λ), so they
depend on the seed and the step only; the images are decoded where the crops are cut
(:class:`CropReader`), in DataLoader worker processes ahead of the step (:class:`Batches`), and
the checkpoint records the generator as it was after the last batch trained on, not after the
batches drawn ahead. A file that passed its header check but fails to decode is replaced, for
that crop, by the next image of the index that decodes, the same whatever the workers.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import warnings
from array import array
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import torch
from PIL import Image

from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.image import IMAGE_SUFFIXES, image_size, load_image

from .frames import VIDEO_SUFFIXES, read_frame, video_frames

#: Skipped files named one by one in the warnings; the rest are counted.
MAX_NAMED = 20
#: Decoded images each process that cuts crops keeps by default, in MB (:class:`CropReader`): CID22's
#: 209 training images of 512x512 take 164 MB.
DEFAULT_CACHE_MB = 192
#: Files whose headers one task of the probing processes reads (:func:`index_images`).
PROBE_CHUNK = 1024


def default_workers(processes: int = 1) -> int:
    """DataLoader workers per training process by default: the CPUs this process may use, shared by the
    ``processes`` of the machine, less one for the training step, at most 8 (and 0 on one CPU)."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(0, min(8, cpus // max(processes, 1) - 1))


@dataclass
class ImageIndex:
    """The usable images of some sources (:func:`index_images`): entry ``i``'s file is
    ``roots[source[i]] / name(i)``, a still image where ``frames[i] < 0``, else that frame of a video."""

    roots: list[str]
    source: np.ndarray  # int32, per entry
    offsets: np.ndarray  # int64, len + 1: entry i's name is names[offsets[i]:offsets[i + 1]] (UTF-8)
    names: np.ndarray  # uint8
    frames: np.ndarray  # int32
    heights: np.ndarray  # int32
    widths: np.ndarray  # int32

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def nbytes(self) -> int:
        """Bytes held by the index's arrays."""
        return sum(a.nbytes for a in (self.source, self.offsets, self.names, self.frames, self.heights, self.widths))

    def path(self, i: int) -> Path:
        name = self.names[self.offsets[i] : self.offsets[i + 1]].tobytes().decode("utf-8", "surrogateescape")
        return Path(self.roots[self.source[i]]) / name

    def label(self, i: int) -> str:
        """Entry ``i`` for messages: its path, with ``#FRAME`` for a video frame."""
        return f"{self.path(i)}#{self.frames[i]}" if self.frames[i] >= 0 else str(self.path(i))

    def size(self, i: int) -> tuple[int, int]:
        return int(self.heights[i]), int(self.widths[i])

    def read(self, i: int) -> np.ndarray:
        """Entry ``i`` decoded, (H, W, 3) uint8 RGB; :class:`ImageError` where it cannot be, or its size
        is not the one indexed."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # greyscale/alpha conversions are expected here
            array_ = read_frame(self.path(i), int(self.frames[i])) if self.frames[i] >= 0 else load_image(self.path(i))
        if array_.shape[:2] != self.size(i):
            raise ImageError(f"{self.label(i)}: decoded as {array_.shape[1]}x{array_.shape[0]}, "
                             f"not the {self.widths[i]}x{self.heights[i]} of its header")
        return array_


class MemoryImages:
    """Images already decoded, (3, H, W) uint8 tensors, with :class:`ImageIndex`'s reading interface
    (the frames ``pacp finetune`` adapts to, a validation set)."""

    def __init__(self, images: list[torch.Tensor], labels: list[str] | None = None) -> None:
        self.images = images
        self.labels = labels or [f"image {i}" for i in range(len(images))]

    def __len__(self) -> int:
        return len(self.images)

    def label(self, i: int) -> str:
        return self.labels[i]

    def size(self, i: int) -> tuple[int, int]:
        return tuple(self.images[i].shape[1:])

    def read(self, i: int) -> np.ndarray:
        return self.images[i].permute(1, 2, 0).numpy()


class _IndexBuilder:
    """Appends entries to growing arrays, then freezes them into an :class:`ImageIndex`."""

    def __init__(self) -> None:
        self.roots: list[str] = []
        self.source, self.frames, self.heights, self.widths = array("i"), array("i"), array("i"), array("i")
        self.offsets, self.names = array("q", [0]), bytearray()

    def add(self, root: int, name: str, frame: int, height: int, width: int) -> None:
        self.names += name.encode("utf-8", "surrogateescape")
        self.offsets.append(len(self.names))
        for column, value in ((self.source, root), (self.frames, frame), (self.heights, height), (self.widths, width)):
            column.append(value)

    def index(self) -> ImageIndex:
        """The index, its arrays views of the builder's buffers (no copy: those cannot grow while viewed)."""
        arrays = [np.frombuffer(a, dtype=np.int32) for a in (self.source, self.frames, self.heights, self.widths)]
        return ImageIndex(self.roots, arrays[0], np.frombuffer(self.offsets, dtype=np.int64),
                          np.frombuffer(self.names, dtype=np.uint8), arrays[1], arrays[2], arrays[3])


def _folder_files(folder: Path, ignored: list[str]) -> Iterator[str]:
    """The image files under ``folder`` (recursively, in path order) as paths relative to it; files
    without an image suffix go to ``ignored``."""
    for top, dirs, files in os.walk(folder):
        dirs.sort()
        for name in sorted(files):
            path = os.path.relpath(os.path.join(top, name), folder)
            if Path(name).suffix.lower() in IMAGE_SUFFIXES:
                yield path
            else:
                ignored.append(path)


def _list_lines(listing: Path) -> Iterator[str]:
    try:
        with open(listing, encoding="utf-8", errors="surrogateescape") as f:
            for line in f:
                line = line.strip()
                if line and not line.startswith("#"):
                    yield line
    except OSError as exc:
        raise ConfigError(f"{listing}: cannot read the list of images ({exc.strerror})") from None


def _checked(path: Path, read: Callable, min_side: int, why: str, skipped: list[str]) -> tuple | None:
    """``read(path)``, whose last two values are the width and height, or None where it fails or a side is
    under ``min_side`` (the reason goes to ``skipped``)."""
    try:
        info = read(path)
    except ImageError as exc:
        skipped.append(str(exc))
        return None
    width, height = info[-2:]
    if min(width, height) < min_side:
        skipped.append(f"{path}: {width}x{height}, a side below the {min_side} px of {why}")
        return None
    return info


def _probe(task: tuple) -> list:
    """For each of ``names`` under ``root``: (name, (width, height)) where it is usable, else (name, why not)."""
    root, names, min_side, why = task
    out = []
    for name in names:
        skipped: list[str] = []
        info = _checked(Path(root) / name, image_size, min_side, why, skipped)
        out.append((name, info if info else skipped[0]))
    return out


def _tasks(root: str, names: Iterator[str], min_side: int, why: str) -> Iterator[tuple]:
    """``names`` in chunks of :data:`PROBE_CHUNK`, as tasks of :func:`_probe`."""
    chunk = []
    for name in names:
        chunk.append(name)
        if len(chunk) == PROBE_CHUNK:
            yield root, chunk, min_side, why
            chunk = []
    if chunk:
        yield root, chunk, min_side, why


def _add_source(builder: _IndexBuilder, source: Path, min_side: int, why: str, skipped: list[str],
                ignored: list[str], pool=None) -> None:
    """Adds the usable images of one source (``min_side`` px a side at least, for ``why``), their headers
    read by ``pool`` (a multiprocessing pool; None: here); the files left out go to ``skipped`` (why, by
    name) and ``ignored`` (a folder's files that are not images)."""
    root = len(builder.roots)
    builder.roots.append(str(source if source.is_dir() else source.parent))
    if source.is_dir():
        names: Iterator[str] = _folder_files(source, ignored)
    elif source.suffix.lower() in VIDEO_SUFFIXES:
        info = _checked(source, video_frames, min_side, why, skipped)
        for frame in range(info[0] if info else 0):
            builder.add(root, source.name, frame, info[2], info[1])
        return
    elif source.suffix.lower() in IMAGE_SUFFIXES:
        names = iter([source.name])
    else:
        names = _list_lines(source)
    tasks = _tasks(builder.roots[root], names, min_side, why)
    for results in (pool.imap(_probe, tasks) if pool is not None else map(_probe, tasks)):
        for name, info in results:
            if isinstance(info, str):
                skipped.append(info)
            else:
                builder.add(root, name, -1, info[1], info[0])


def index_images(sources: str | Path | list, min_side: int = 0, why: str = "the crop",
                 what: str = "training data", processes: int = 0) -> ImageIndex:
    """The usable images of ``sources`` (see the module's docstring): readable, ``min_side`` px a side or
    more (what needs it: ``why``), their headers read by ``processes`` forked processes (0: in this one;
    the same index either way). Left-out files are warned about (the first :data:`MAX_NAMED` by name, then
    a count); a missing source or one left with no usable image is a :class:`ConfigError`."""
    sources = [sources] if isinstance(sources, (str, Path)) else list(sources)
    for source in map(Path, sources):
        if not source.exists():
            raise ConfigError(f"{what} {source} does not exist")
    builder = _IndexBuilder()
    parallel = processes > 0 and hasattr(os, "fork")
    with (multiprocessing.get_context("fork").Pool(processes) if parallel else contextlib.nullcontext()) as pool:
        for source in map(Path, sources):
            _index_source(builder, source, min_side, why, what, pool)
    return builder.index()


def _index_source(builder: _IndexBuilder, source: Path, min_side: int, why: str, what: str, pool) -> None:
    """Adds one source's usable images to ``builder`` (:func:`_add_source`), warns about those left out,
    and refuses a source left with none."""
    skipped, ignored = [], []
    before = len(builder.frames)
    _add_source(builder, source, min_side, why, skipped, ignored, pool)
    _warn_left_out(source, skipped, ignored)
    if len(builder.frames) == before:
        size = f" of at least {min_side} px a side for {why}" if min_side else ""
        raise ConfigError(f"{what} {source}: no usable image (need readable RGB/greyscale images{size}; "
                          f"{len(skipped) + len(ignored)} file(s) left out)")


def _warn_left_out(source: Path, skipped: list[str], ignored: list[str]) -> None:
    """One warning per file left out as unreadable or too small (the first :data:`MAX_NAMED`, then their
    count), and one for the files of a folder that are not images, naming them (as many)."""
    for reason in skipped[:MAX_NAMED]:
        warnings.warn(f"skipping {reason}", stacklevel=3)
    if len(skipped) > MAX_NAMED:
        warnings.warn(f"{source}: {len(skipped)} files skipped in all, {len(skipped) - MAX_NAMED} more than named",
                      stacklevel=3)
    if ignored:
        more = f" and {len(ignored) - MAX_NAMED} more" if len(ignored) > MAX_NAMED else ""
        warnings.warn(f"{source}: {len(ignored)} file(s) without an image suffix left out: "
                      f"{', '.join(ignored[:MAX_NAMED])}{more}", stacklevel=3)


def load_image_tensors(sources: str | Path | list, min_side: int = 0, limit: int = 0,
                       why: str = "the crop") -> list[torch.Tensor]:
    """The images of ``sources`` (:func:`index_images`), the first ``limit`` of them (0: all), decoded
    into (3, H, W) uint8 tensors: for a validation set, which is held in memory. A file that fails
    to decode is skipped with a warning."""
    index = index_images(sources, min_side, why, what="images")
    images = []
    for i in range(len(index)):
        try:
            images.append(torch.from_numpy(index.read(i)).permute(2, 0, 1).contiguous())
        except ImageError as exc:
            warnings.warn(f"skipping {exc}", stacklevel=2)
            continue
        if limit and len(images) >= limit:
            break
    if not images:
        raise ConfigError(f"{sources}: no image decodes")
    return images


# ------------------------------------------------------------------ crops
@dataclass
class Plan:
    """One batch's crops: per sample (image, top, left, flip, height, width), where (height, width) is
    the size the image is scaled to before cropping (its own where not scaled); its λ; and the state of
    the generator after drawing it."""

    samples: np.ndarray  # int64, (n, 6)
    lmbda: torch.Tensor
    state: torch.Tensor


class CropPlanner:
    """Draws the crops of each batch from ``generator``: per sample an image (uniformly), with
    ``scale_min`` < 1 a down-scaling factor (log-uniform in [``scale_min``, 1], at least what keeps
    the crop inside the image), a position and a flip; then the batch's λ (``lmbdas(n)``)."""

    def __init__(self, sizes: list[tuple[int, int]] | object, crop: int, generator: torch.Generator,
                 lmbdas: Callable[[int], torch.Tensor] | None = None, scale_min: float = 1.0) -> None:
        self.images, self.crop, self.generator = sizes, crop, generator
        self.lmbdas = lmbdas or (lambda n: torch.zeros(n))
        self.scale_min = scale_min

    def _randint(self, high: int) -> int:
        return int(torch.randint(high, (1,), generator=self.generator))

    def _scaled(self, h: int, w: int) -> tuple[int, int]:
        lo = math.log(max(self.scale_min, self.crop / min(h, w)))
        s = math.exp(lo * (1.0 - float(torch.rand(1, generator=self.generator))))  # in [e^lo, 1]
        return max(self.crop, round(h * s)), max(self.crop, round(w * s))

    def plan(self, size: int, keep: slice | None = None) -> Plan:
        """``size`` samples drawn, those of ``keep`` (all: None) kept: the generator ends where it would
        without ``keep``."""
        rows = []
        for _ in range(size):
            i = self._randint(len(self.images))
            h, w = self.images.size(i)
            if self.scale_min < 1:
                h, w = self._scaled(h, w)
            top, left = self._randint(h - self.crop + 1), self._randint(w - self.crop + 1)
            rows.append((i, top, left, self._randint(2), h, w))
        lmbda = self.lmbdas(size)
        kept = slice(None) if keep is None else keep
        return Plan(np.asarray(rows[kept], dtype=np.int64).reshape(-1, 6), lmbda[kept], self.generator.get_state())


class CropReader(torch.utils.data.Dataset):
    """Cuts a :class:`Plan`'s crops from ``images`` (an :class:`ImageIndex` or :class:`MemoryImages`):
    ``reader[plan]`` is {"x": (n, 3, crop, crop) uint8, "lmbda", "state", "failed": the labels of the
    images that failed to decode}. It keeps the images it decoded last, up to ``cache_bytes`` of them
    (least recently used out first): a training set that fits is decoded once per process."""

    def __init__(self, images, crop: int, cache_bytes: int = 0) -> None:
        self.images, self.crop, self.cache_bytes = images, crop, cache_bytes
        self.cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self.cached_bytes = 0

    def _read(self, i: int) -> np.ndarray:
        """Entry ``i`` decoded, from the cache where it is there."""
        img = self.cache.get(i)
        if img is not None:
            self.cache.move_to_end(i)
            return img
        img = self.images.read(i)
        if img.nbytes <= self.cache_bytes:
            self.cache[i] = img
            self.cached_bytes += img.nbytes
            while self.cached_bytes > self.cache_bytes:
                self.cached_bytes -= self.cache.popitem(last=False)[1].nbytes
        return img

    def _decoded(self, i: int, failed: list[str]) -> tuple[int, np.ndarray]:
        """Entry ``i``, or where it fails to decode the first entry after it (cyclically) that does."""
        for k in range(len(self.images)):
            j = (i + k) % len(self.images)
            try:
                return j, self._read(j)
            except ImageError as exc:
                failed.append(str(exc))
        raise ImageError("no image of the training data decodes")

    def _cut(self, row, failed: list[str]) -> torch.Tensor:
        i, top, left, flip, h, w = (int(v) for v in row)
        j, img = self._decoded(i, failed)
        if j != i:  # a replacement, at its own size, the position kept inside it
            (h, w), scaled = img.shape[:2], False
        else:
            scaled = (h, w) != img.shape[:2]
        if scaled:
            img = np.array(Image.fromarray(img).resize((w, h), Image.Resampling.BICUBIC))  # writable, for torch
        top, left = min(top, img.shape[0] - self.crop), min(left, img.shape[1] - self.crop)
        patch = torch.from_numpy(np.ascontiguousarray(img[top : top + self.crop, left : left + self.crop]))
        patch = patch.permute(2, 0, 1)
        return patch.flip(-1) if flip else patch

    def __getitem__(self, plan: Plan) -> dict:
        failed: list[str] = []
        x = torch.empty(len(plan.samples), 3, self.crop, self.crop, dtype=torch.uint8)
        for b, row in enumerate(plan.samples):
            x[b] = self._cut(row, failed)
        return {"x": x, "lmbda": plan.lmbda, "state": plan.state, "failed": failed}


class RandomCrops:
    """Batches of random crops of ``images`` cut in this process (:class:`CropPlanner`, :class:`CropReader`),
    as floats in [0, 1]: what :func:`~pacp_training.revive.revive` and the tests draw."""

    def __init__(self, images, crop: int, generator: torch.Generator) -> None:
        self.planner = CropPlanner(images, crop, generator)
        self.reader = CropReader(images, crop)

    def batch(self, size: int, keep: slice | None = None) -> torch.Tensor:
        """``size`` crops, (size, 3, crop, crop); with ``keep``, only those of them."""
        return self.reader[self.planner.plan(size, keep)]["x"].float().div_(255.0)


class _Plans(torch.utils.data.Sampler):
    """The planner's plans, one per batch, without end: the DataLoader draws them ahead of the step."""

    def __init__(self, planner: CropPlanner, size: int, keep: slice | None) -> None:
        self.planner, self.size, self.keep = planner, size, keep

    def __iter__(self) -> Iterator[Plan]:
        while True:
            yield self.planner.plan(self.size, self.keep)


class Batches:
    """The batches of a training run: this process's part ``keep`` of each global batch of ``size``
    samples (:class:`CropPlanner`), cut by ``workers`` DataLoader processes (0: in this one) ahead of
    the step, each keeping up to ``cache_mb`` MB of decoded images (:class:`CropReader`), into pinned
    memory with ``pin_memory``.

    :meth:`state` is the generator's state after the last batch returned (what a checkpoint saves);
    after the generator is set to another state (a rollback), :meth:`restart` drops the batches drawn
    ahead. Images that failed to decode are warned about once each, with a count.
    """

    def __init__(self, planner: CropPlanner, images, size: int, keep: slice | None = None, workers: int = 0,
                 pin_memory: bool = False, cache_mb: float = 0) -> None:
        self.planner, self.workers, self.failed = planner, workers, set()
        # the DataLoader draws its workers' seed from a generator of its own, not from torch's global one
        # (the quantisation noise), so that a restart draws the same noise as an uninterrupted run
        self.loader = torch.utils.data.DataLoader(
            CropReader(images, planner.crop, int(cache_mb * 2**20)), sampler=_Plans(planner, size, keep), batch_size=None,
            num_workers=workers, pin_memory=pin_memory, generator=torch.Generator(),
            prefetch_factor=2 if workers else None, multiprocessing_context="fork" if workers and hasattr(os, "fork") else None)
        self._iter = None
        self._state = planner.generator.get_state()

    def state(self) -> torch.Tensor:
        return self._state

    def restart(self) -> None:
        """Drops the batches drawn ahead: the next is drawn from the generator's state now."""
        self.close()
        self._state = self.planner.generator.get_state()

    def close(self) -> None:
        """Stops the workers (a later batch starts them again)."""
        if self._iter is not None:
            shutdown = getattr(self._iter, "_shutdown_workers", None)
            if shutdown is not None:
                shutdown()
            self._iter = None

    def next(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The next batch: (crops (n, 3, crop, crop) uint8, λ (n,))."""
        if self._iter is None:
            self.planner.generator.set_state(self._state)
            self._iter = iter(self.loader)
        batch = next(self._iter)
        self._state = batch["state"].cpu()
        for reason in batch["failed"]:
            if reason not in self.failed:
                self.failed.add(reason)
                warnings.warn(f"skipping {reason} (failed to decode; {len(self.failed)} image(s) so far, each "
                              "replaced by the next image of the index)", stacklevel=2)
        return batch["x"], batch["lmbda"]
