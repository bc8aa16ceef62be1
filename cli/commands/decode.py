"""``pacp decode IN.pacp... OUT``: reconstruct images from ``.pacp`` files.

One file: OUT is the image to write (its extension picks the format; .png
recommended), or, if OUT is an existing folder, ``NAME.png`` in it. Several
files, or a folder (its ``.pacp`` files, in name order): OUT is a folder,
created if missing, that gets ``NAME.png`` for each ``NAME.pacp``. The model is loaded once for the whole call, and each image is
written (atomically) and reported on its own line as soon as it is decoded.
At the first file that cannot be read or decoded the command stops with an
error naming it (exit status 2): the images reported before it are complete,
and nothing is written for it or for those after it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..arguments import add_files_arguments, add_model_arguments, file_pairs


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = ("Several inputs run in one process, the model loaded once, and each output is written as soon as "
                "it is ready. At the first file that fails the command stops with exit status 2: the outputs "
                "printed before it are complete; nothing is written for it or for those after it.")
    add_files_arguments(
        p, "the .pacp file, or several, or folders of them",
        "image file to write (.png recommended), or the folder to write NAME.png into (always, with several files or a folder)",
    )
    add_model_arguments(p)


def pacp_files(folder: Path) -> list[Path]:
    """The ``.pacp`` files directly inside ``folder``, in name order; :class:`ConfigError` if there are none."""
    from pacp_codec.errors import ConfigError

    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix == ".pacp")
    if not files:
        raise ConfigError(f"{folder}: contains no .pacp files")
    return files


def run(args: argparse.Namespace) -> int:
    from pacp_codec.codec import Codec
    from pacp_codec.errors import BitstreamError, ConfigError
    from pacp_codec.image import save_image

    pairs, folder = file_pairs(args.inputs, args.output, pacp_files, ".png")
    codec = Codec.from_checkpoint(args.checkpoint, args.precision)
    for source, output in pairs:
        if not source.is_file():
            raise BitstreamError(f"{source}: no such file")
        try:
            data = source.read_bytes()
        except OSError as exc:
            raise BitstreamError(f"{source}: cannot read it ({exc.strerror or exc})") from None
        try:
            image = codec.decompress(data)
        except BitstreamError as exc:
            raise BitstreamError(f"{source}: {exc}") from None
        try:
            if folder is not None:
                folder.mkdir(parents=True, exist_ok=True)
            save_image(image, output)
        except OSError as exc:
            raise ConfigError(f"cannot write {output}: {exc}") from None
        h, w = image.shape[:2]
        print(f"{output}: {w}x{h} decoded from {source}", flush=True)
    return 0
