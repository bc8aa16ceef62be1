"""Reading a folder of evaluation or calibration images.

The image files of the folder are those :func:`pacp_codec.image.list_images`
finds (by extension, in name order; none at all is an error). Each is read with
:func:`pacp_codec.image.load_image`: greyscale, RGBA and 16-bit images become
8-bit RGB (the loader's warnings are shown and recorded per image), and images
may differ in size. Files that are not images, by extension or because they do
not decode, are skipped with a warning and listed; a folder left without a
single readable image is an :class:`~pacp_codec.errors.ImageError`.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pacp_codec.errors import ImageError
from pacp_codec.image import IMAGE_SUFFIXES, list_images, load_image


@dataclass
class EvalImage:
    name: str
    array: np.ndarray
    notes: list[str] = field(default_factory=list)

    @property
    def height(self) -> int:
        return self.array.shape[0]

    @property
    def width(self) -> int:
        return self.array.shape[1]


def load_eval_images(folder: str | os.PathLike, limit: int | None = None,
                     report_non_images: bool = True) -> tuple[list[EvalImage], list[dict]]:
    """Returns the readable images of ``folder`` (the first ``limit``) and the skipped files with reasons.

    ``report_non_images=False`` passes over files without an image extension
    silently (the bundled samples sit beside their licence files). Reasons and
    notes name no folder (they are recorded in rd.json; the file is in ``name``/``file``).
    """
    if limit is not None and limit < 1:
        raise ImageError(f"--limit must be at least 1, got {limit}")
    folder = Path(folder)
    files = list_images(folder)
    skipped = [{"file": p.name, "reason": "not an image file extension"}
               for p in sorted(folder.iterdir())
               if report_non_images and p.is_file() and not p.name.startswith(".")
               and p.suffix.lower() not in IMAGE_SUFFIXES]
    images = []
    for path in files:
        if limit is not None and len(images) >= limit:
            break
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                array = load_image(path)
            except ImageError as exc:
                skipped.append({"file": path.name, "reason": str(exc).removeprefix(f"{path}: ")})
                continue
        for w in caught:
            warnings.warn(str(w.message), stacklevel=2)
        notes = [str(w.message).removeprefix(f"{path}: ") for w in caught]
        if np.array_equal(array[..., 0], array[..., 1]) and np.array_equal(array[..., 1], array[..., 2]):
            notes.append("greyscale: evaluated as RGB with three equal channels")
        images.append(EvalImage(path.name, array, notes))
    for item in skipped:
        warnings.warn(f"{folder / item['file']}: skipped ({item['reason']})", stacklevel=2)
    if not images:
        raise ImageError(f"{folder}: none of its image files is readable")
    return images, skipped
