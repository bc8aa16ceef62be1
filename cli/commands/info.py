"""``pacp info FILE.pacp``: show a file's header and rate without decoding it."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="the .pacp file")


def run(args: argparse.Namespace) -> int:
    from pacp_codec.bitstream import STRIDE, bits_per_pixel, unpack
    from pacp_codec.errors import BitstreamError
    from pacp_codec.lambda_table import ratio_from_bpp

    path = Path(args.input)
    if not path.is_file():
        raise BitstreamError(f"{path}: no such file")
    data = path.read_bytes()
    try:
        header, streams = unpack(data, STRIDE)
    except BitstreamError as exc:
        raise BitstreamError(f"{path}: {exc}") from None
    print(
        f"{path}: {header.width}x{header.height}, λ={header.lmbda:.6g}, model {header.model_id.hex()}, "
        f"{len(data)} bytes ({sum(map(len, streams))} payload in {len(streams)} streams), {bits_per_pixel(data, header.height, header.width):.4f} bpp, "
        f"compression ratio r={ratio_from_bpp(bits_per_pixel(data, header.height, header.width)):.5f}"
    )
    return 0
