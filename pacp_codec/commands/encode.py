"""``pacp encode IN OUT --lmbda L``: compress one image into a ``.pacp`` file."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="image file (PNG, JPEG, ...; RGB, RGBA, greyscale or 16-bit)")
    p.add_argument("output", help="the .pacp file to write")
    p.add_argument("--lmbda", type=float, required=True, help="rate-distortion trade-off λ (larger: more bits, better quality)")
    p.add_argument("--checkpoint", help="model file or training checkpoint (default: the shipped model)")


def run(args: argparse.Namespace) -> int:
    from ..codec import Codec, bits_per_pixel
    from ..errors import ConfigError
    from ..fileio import atomic_write_bytes
    from ..image import load_image

    image = load_image(args.input)
    codec = Codec.from_checkpoint(args.checkpoint)
    try:
        lmbda = codec.check_lmbda(args.lmbda)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    data = codec.compress(image, lmbda)
    try:
        atomic_write_bytes(args.output, data)
    except OSError as exc:
        raise ConfigError(f"cannot write {args.output}: {exc}") from None
    h, w = image.shape[:2]
    print(f"{args.output}: {len(data)} bytes, {bits_per_pixel(data, h, w):.4f} bpp, λ={lmbda:.6g}, {w}x{h}")
    return 0
