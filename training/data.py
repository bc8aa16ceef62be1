"""In-memory image sets and the random crops that training draws from them.

The training sets of this project are small (CID22: 209 images of 512x512), so
every image is decoded once into a uint8 tensor and crops are cut on the fly:
the data side of a training step costs far less than the model's step, and no
worker processes are needed.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.image import list_images, load_image

def load_image_tensors(folder: str | Path, min_side: int = 0, limit: int = 0,
                       why: str = "the crop") -> list[torch.Tensor]:
    """Decodes the images of ``folder`` (:func:`pacp_codec.image.list_images`) into (3, H, W) uint8 tensors.

    Images with a side below ``min_side`` (what needs it: ``why``, for the
    messages) and unreadable files are skipped with a warning; a folder left
    with no usable image is a :class:`ConfigError`.
    """
    images = []
    for path in list_images(folder):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # greyscale/alpha conversions are expected here
                array = load_image(path)
        except ImageError as exc:
            warnings.warn(f"skipping {exc}", stacklevel=2)
            continue
        if min(array.shape[:2]) < min_side:
            warnings.warn(f"skipping {path}: a side is below the {min_side} px of {why}", stacklevel=2)
            continue
        images.append(torch.from_numpy(array).permute(2, 0, 1).contiguous())
        if limit and len(images) >= limit:
            break
    if not images:
        size = f" of at least {min_side} px a side for {why}" if min_side else ""
        raise ConfigError(f"{folder}: no usable image (need readable RGB/greyscale images{size})")
    return images


class RandomCrops:
    """Batches of random square crops with random horizontal flips, from one generator.

    All randomness comes from ``generator``, whose state is saved in training
    checkpoints, so a resumed run draws exactly the crops it would have drawn.
    With several processes, each draws the whole global batch from the same
    generator state and cuts only its own part (``keep``).
    """

    def __init__(self, images: list[torch.Tensor], crop: int, generator: torch.Generator) -> None:
        self.images = images
        self.crop = crop
        self.generator = generator

    def _randint(self, high: int) -> int:
        return int(torch.randint(high, (1,), generator=self.generator))

    def batch(self, size: int, keep: slice | None = None) -> torch.Tensor:
        """``size`` crops in [0, 1], (size, 3, crop, crop); with ``keep``, only those crops of them (all
        ``size`` are drawn, so the generator ends where it would without ``keep``)."""
        kept = {b: i for i, b in enumerate(range(size)[keep] if keep is not None else range(size))}
        out = torch.empty(len(kept), 3, self.crop, self.crop, dtype=torch.uint8)
        for b in range(size):
            img = self.images[self._randint(len(self.images))]
            _, h, w = img.shape
            top, left = self._randint(h - self.crop + 1), self._randint(w - self.crop + 1)
            flip = self._randint(2)
            if b in kept:
                patch = img[:, top : top + self.crop, left : left + self.crop]
                out[kept[b]] = patch.flip(-1) if flip else patch
        return out.float().div_(255.0)
