"""``pacp encode IN... OUT (--lmbda L | --ratio R | --bpp B [--exact])``: compress images into ``.pacp`` files.

One image: OUT is the ``.pacp`` file (or, if OUT is an existing folder, the
file ``NAME.pacp`` in it). Several images, or a folder (its image files, by
extension, in name order): OUT is a folder, created if missing, that gets
``NAME.pacp`` for each image ``NAME.*``. The model is loaded once for the
whole call, and each file is written (atomically) and reported on its own line
as soon as it is coded. At the first image that cannot be read or coded the
command stops with an error naming it (exit status 2): the files reported
before it are complete, and nothing is written for it or for those after it.

``--lmbda`` codes at a given trade-off. ``--ratio``/``--bpp`` code at a target
rate (compression ratio r = bpp / 24): by default λ comes from the model's λ
table G(r) (paper, eq. "optimized multi R-D"; the table beside the checkpoint,
or ``--lut``) and the image is encoded once; ``--exact`` searches λ for each
image until the file is within 2 % of the byte budget, or reports the closest
achievable size. See :mod:`pacp_codec.rate_control`.
"""

from __future__ import annotations

import argparse
import contextlib
import warnings
from pathlib import Path
from typing import Iterator

from ..arguments import add_files_arguments, add_model_arguments, file_pairs


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = ("Several inputs run in one process, the model loaded once, and each output is written as soon as "
                "it is ready. At the first image that fails the command stops with exit status 2: the outputs "
                "printed before it are complete; nothing is written for it or for those after it.")
    add_files_arguments(
        p, "image file (PNG, JPEG, ...; RGB, RGBA, greyscale or 16-bit), or several, or folders of them",
        "the .pacp file to write, or the folder to write NAME.pacp into (always, with several images or a folder)",
    )
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--lmbda", type=float, help="rate-distortion trade-off λ (larger: more bits, better quality)")
    target.add_argument("--ratio", type=float, help="target compression ratio r = compressed bits / (24 · pixels) = bpp / 24")
    target.add_argument("--bpp", type=float, help="target rate in bits per pixel (of the whole file)")
    p.add_argument("--exact", action="store_true",
                   help="with --ratio/--bpp: search λ for each image to within 2%% of the byte budget (a few encodes)")
    p.add_argument("--lut", help="λ table (JSON from `pacp lut`; default: the one beside the checkpoint)")
    add_model_arguments(p)


def run(args: argparse.Namespace) -> int:
    from pacp_codec.codec import Codec, bits_per_pixel
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import atomic_write_bytes
    from pacp_codec.image import list_images, load_image
    from pacp_codec.lambda_table import ratio_from_bpp
    from pacp_codec.rate_control import compress_to_rate, load_table_for

    if args.lmbda is not None and (args.exact or args.lut):
        raise ConfigError("--exact and --lut go with --ratio or --bpp, not with --lmbda")
    pairs, folder = file_pairs(args.inputs, args.output, list_images, ".pacp")
    codec = Codec.from_checkpoint(args.checkpoint, args.precision)
    if args.lmbda is not None:  # a bad λ, bpp or ratio is a ValueOutOfRange: one line, status 2
        lmbda = codec.check_lmbda(args.lmbda)
    else:
        table = load_table_for(codec, args.lut, required=not args.exact)
    for source, output in pairs:
        with _warnings_naming(source):
            image = load_image(source)
            note = ""
            if args.lmbda is not None:
                data = codec.compress(image, lmbda)
            else:
                result = compress_to_rate(codec, image, bpp=args.bpp, ratio=args.ratio, exact=args.exact, lut=table)
                data, lmbda, note = result.data, result.lmbda, f"; {result.describe()}"
        try:
            if folder is not None:
                folder.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(output, data)
        except OSError as exc:
            raise ConfigError(f"cannot write {output}: {exc}") from None
        h, w = image.shape[:2]
        bpp = bits_per_pixel(data, h, w)
        print(f"{output}: {len(data)} bytes, {bpp:.4f} bpp (r={ratio_from_bpp(bpp):.5f}), λ={lmbda:.6g}, {w}x{h}{note}",
              flush=True)
    return 0


@contextlib.contextmanager
def _warnings_naming(source: Path) -> Iterator[None]:
    """Shows every warning raised in the block (a batch repeats lines), prefixed with ``source`` unless it names it."""
    try:
        with warnings.catch_warnings(record=True) as records:
            warnings.simplefilter("always")
            yield
    finally:
        for record in records:
            text = str(record.message)
            if not text.startswith(str(source)):
                text = f"{source}: {text}"
            warnings.warn_explicit(text, record.category, record.filename, record.lineno)
