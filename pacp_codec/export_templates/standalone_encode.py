#!/usr/bin/env python3
"""Encode an image with a pacp export, without pacp: ``python standalone_encode.py IN.png OUT.pacp --lmbda L``.

Part of a folder written by ``pacp export``; imports only torch, numpy,
Pillow, numba, CompressAI's rANS coder, ``standalone_decode.py`` beside it (the
export's loading, the entropy model) and the pacp modules it copied
(``pacp_modules/``), never pacp itself. It writes exactly the bytes ``pacp
encode IN OUT --lmbda L --precision fp32`` writes: the image is read by pacp's
own reader (8-bit RGB; greyscale replicated, alpha dropped, 16-bit reduced,
with a warning), padded to the stride by edge replication, run through the
exported analysis transform (``--modules torchscript``, the default, or
``pt2``), rounded around the medians and range-coded in the codec's streams.
λ is rounded to float32, and clamped to the model's range with a warning, as
pacp does. Errors are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # standalone_decode.py and pacp_modules/, also under python -I

import numpy as np  # noqa: E402
import torch  # noqa: E402

from standalone_decode import Export, Refused, add_export_arguments, bitstream, run_main  # noqa: E402
from pacp_modules.fileio import atomic_write_bytes  # noqa: E402
from pacp_modules.image import load_image, pad_to_multiple, to_tensor  # noqa: E402


def encode(export: Export, image: np.ndarray, lmbda: float) -> bytes:
    """An (H, W, 3) uint8 image as a complete ``.pacp`` file at λ (already float32, in range)."""
    h, w = image.shape[:2]
    x, (pad_b, pad_r) = pad_to_multiple(to_tensor(image), export.stride)
    entropy = export.entropy
    with torch.no_grad():
        y, gain = export.modules["analysis"](x.contiguous(memory_format=torch.channels_last), export.lmbda_tensor(lmbda))
        s = entropy.coding_scale(gain[0])
        symbols = torch.round(y[0] - entropy.symbol_offsets(s)).int().numpy()  # (C, h, w), channel-major
    size = tuple(symbols.shape[-2:])
    try:
        if export.context is not None:  # causal context, as pacp codes with the model's tables
            streams, model_id, version = export.context.compress(symbols, lmbda), export.model_id, bitstream.VERSION
        else:
            tables = entropy.tables(s)
            streams = [export.coder.encode_with_indexes(symbols[group.start : group.stop].reshape(-1), indexes, *tables)
                       for group, indexes in zip(entropy.stream_channels(size), entropy.indexes(size))]
            model_id, version = export.weights_id, bitstream.FACTORIZED_VERSION
    except ValueError as exc:  # a latent the coder refuses (symbols out of range, a stream of one symbol)
        raise Refused(str(exc)) from None
    return bitstream.pack(bitstream.Header(model_id, lmbda, h, w, pad_b, pad_r, version), streams)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="standalone_encode.py", description=__doc__.splitlines()[0])
    p.add_argument("input", metavar="IN.png", help="the image (PNG, JPEG, ...; RGB, RGBA, greyscale or 16-bit)")
    p.add_argument("output", metavar="OUT.pacp", help="the .pacp file to write")
    p.add_argument("--lmbda", type=float, required=True, help="rate-distortion trade-off λ (larger: more bits, better quality)")
    add_export_arguments(p)
    args = p.parse_args(argv)
    export = Export(Path(args.export), ("analysis",), args.modules)
    try:
        lmbda = bitstream.coded_lmbda(args.lmbda, export.lmbda_range)
    except ValueError as exc:
        raise Refused(str(exc)) from None
    source, output = Path(args.input), Path(args.output)
    image = load_image(source)
    data = encode(export, image, lmbda)
    try:
        atomic_write_bytes(output, data)
    except OSError as exc:
        raise Refused(f"cannot write {output}: {exc}") from None
    h, w = image.shape[:2]
    print(f"{output}: {len(data)} bytes, {8 * len(data) / (h * w):.4f} bpp, λ={lmbda:.6g}, {w}x{h}", flush=True)
    return 0


if __name__ == "__main__":
    warnings.formatwarning = lambda msg, cat, *a, **k: f"warning: {msg}\n"
    sys.exit(run_main("standalone_encode.py", main, sys.argv[1:]))
