"""``pacp decode IN.pacp OUT.png``: reconstruct an image from a ``.pacp`` file."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..arguments import add_model_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="the .pacp file")
    p.add_argument("output", help="image file to write (.png recommended)")
    add_model_arguments(p)


def run(args: argparse.Namespace) -> int:
    from pacp_codec.codec import Codec
    from pacp_codec.errors import BitstreamError
    from pacp_codec.image import save_image

    path = Path(args.input)
    if not path.is_file():
        raise BitstreamError(f"{path}: no such file")
    codec = Codec.from_checkpoint(args.checkpoint, args.precision)
    try:
        image = codec.decompress(path.read_bytes())
    except BitstreamError as exc:
        raise BitstreamError(f"{path}: {exc}") from None
    save_image(image, args.output)
    h, w = image.shape[:2]
    print(f"{args.output}: {w}x{h} decoded from {path}")
    return 0
