"""``pacp encode IN OUT (--lmbda L | --ratio R | --bpp B [--exact])``: compress one image into a ``.pacp`` file.

``--lmbda`` codes at a given trade-off. ``--ratio``/``--bpp`` code at a target
rate (compression ratio r = bpp / 24): by default λ comes from the model's λ
table G(r) (paper, eq. "optimized multi R-D"; the table beside the checkpoint,
or ``--lut``) and the image is encoded once; ``--exact`` searches λ for this
image until the file is within 2 % of the byte budget, or reports the closest
achievable size. See :mod:`pacp_codec.rate_control`.
"""

from __future__ import annotations

import argparse

from ..arguments import add_model_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="image file (PNG, JPEG, ...; RGB, RGBA, greyscale or 16-bit)")
    p.add_argument("output", help="the .pacp file to write")
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--lmbda", type=float, help="rate-distortion trade-off λ (larger: more bits, better quality)")
    target.add_argument("--ratio", type=float, help="target compression ratio r = compressed bits / (24 · pixels) = bpp / 24")
    target.add_argument("--bpp", type=float, help="target rate in bits per pixel (of the whole file)")
    p.add_argument("--exact", action="store_true",
                   help="with --ratio/--bpp: search λ for this image to within 2%% of the byte budget (a few encodes)")
    p.add_argument("--lut", help="λ table (JSON from `pacp lut`; default: the one beside the checkpoint)")
    add_model_arguments(p)


def run(args: argparse.Namespace) -> int:
    from pacp_codec.codec import Codec, bits_per_pixel
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import atomic_write_bytes
    from pacp_codec.image import load_image
    from pacp_codec.lambda_table import ratio_from_bpp
    from pacp_codec.rate_control import compress_to_rate

    if args.lmbda is not None and (args.exact or args.lut):
        raise ConfigError("--exact and --lut go with --ratio or --bpp, not with --lmbda")
    image = load_image(args.input)
    codec = Codec.from_checkpoint(args.checkpoint, args.precision)
    note = ""
    try:
        if args.lmbda is not None:
            lmbda = codec.check_lmbda(args.lmbda)
            data = codec.compress(image, lmbda)
        else:
            result = compress_to_rate(codec, image, bpp=args.bpp, ratio=args.ratio, exact=args.exact, lut=args.lut)
            data, lmbda, note = result.data, result.lmbda, f"; {result.describe()}"
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    try:
        atomic_write_bytes(args.output, data)
    except OSError as exc:
        raise ConfigError(f"cannot write {args.output}: {exc}") from None
    h, w = image.shape[:2]
    bpp = bits_per_pixel(data, h, w)
    print(f"{args.output}: {len(data)} bytes, {bpp:.4f} bpp (r={ratio_from_bpp(bpp):.5f}), λ={lmbda:.6g}, {w}x{h}{note}")
    return 0
