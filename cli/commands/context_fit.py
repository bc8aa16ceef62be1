"""``pacp context-fit --data DIR``: fit a model's causal-context tables (:mod:`pacp_training.context_fit`).

Writes ``NAME_context.safetensors`` beside the model file ``NAME.safetensors``
(or ``--out``), stamped with the model's id; the codec loads it from there
and writes version-3 files with it (:mod:`pacp_codec.context`). The images
are cropped to one size, the largest that fits all of them in multiples of
the network's stride. Deterministic: the same model and images give the
same tables, at any thread count (on another CPU the float analysis may round
a few symbols otherwise, and so move a few table entries; what a decoder reads
from given tables never depends on the machine).
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="folder of training images (the shipped tables: CID22 train)")
    p.add_argument("--checkpoint", help="model file (default: the shipped model)")
    p.add_argument("--out", help="tables to write (default: NAME_context.safetensors beside the model file)")
    p.add_argument("--limit", type=int, default=0, help="use only the first N images (in name order)")
    p.add_argument("--bands", type=int, default=16, help="λ bands, log-uniform over the model's range (default %(default)d)")
    p.add_argument("--bins", type=int, default=16, help="context bins per channel and anchor kind (default %(default)d)")
    p.add_argument("--prior", type=float, default=8.0,
                   help="pseudo-counts pulling each bin's pmf towards the channel's (default %(default)g)")
    p.add_argument("--threads", type=int, default=2, metavar="N",
                   help="CPU threads for PyTorch (default %(default)d; the tables do not depend on it)")


def run(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from tqdm import tqdm

    from pacp_codec.bitstream import STRIDE
    from pacp_codec.checkpoint import load_model, model_id
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.context import context_path
    from pacp_codec.context_file import save_tables
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import recorded_path
    from pacp_codec.runtime import torch_threads
    from pacp_training.context_fit import fit_context_tables
    from pacp_training.data import load_image_tensors

    checkpoint = Path(args.checkpoint or DEFAULT_CHECKPOINT)
    out = Path(args.out) if args.out else context_path(checkpoint)
    if not out.parent.is_dir():
        raise ConfigError(f"{out}: folder {out.parent} does not exist")
    model, _ = load_model(checkpoint)
    model.eval()
    images = load_image_tensors(args.data, min_side=STRIDE, limit=args.limit, why="the network's stride")
    h = min(im.shape[1] for im in images) // STRIDE * STRIDE
    w = min(im.shape[2] for im in images) // STRIDE * STRIDE
    crops = [im[None, :, :h, :w].float() / 255 for im in images]
    start = time.perf_counter()
    try:
        with torch_threads(args.threads), tqdm(total=args.bands, desc="context-fit", unit="band") as bar:
            tables = fit_context_tables(
                model, model_id(model), crops, bands=args.bands, bins=args.bins,
                prior=args.prior, progress=bar.update,
                info={"data": recorded_path(args.data), "images": len(crops), "crop": [h, w],
                      "checkpoint": recorded_path(checkpoint), "limit": args.limit or None})
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    save_tables(tables, out)
    print(f"{out}: {tables.bands} λ bands, {tables.channels} channels, "
          f"{tables.cdf.size:,} CDF entries, model {tables.model_id.hex()}, coding id {tables.coding_id.hex()}, "
          f"{len(crops)} images {w}x{h}, {time.perf_counter() - start:.0f} s")
    return 0
