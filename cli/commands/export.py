"""``pacp export [--checkpoint CKPT] --out DIR``: the codec as files that run without pacp.

DIR gets the analysis and synthesis transforms and the latent gain as
TorchScript modules (``*.pt``) and ``torch.export`` programs (``*.pt2``), λ an
input of each; the entropy model as data (``entropy_model.npz``);
``MANIFEST.json`` (model id, λ range, stride, bitstream format, conventions,
what the standalone decoder checks); and ``standalone_decode.py`` /
``standalone_encode.py``, which import only torch, numpy, Pillow and
CompressAI's range coder and decode and write exactly what ``pacp decode`` and
``pacp encode --precision fp32`` do. The folder is written beside DIR under a
temporary name, checked (the scripts must reproduce the codec's bytes and
pixels on test images) and only then renamed to DIR: an error leaves nothing
behind. See :mod:`pacp_codec.export`.
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", help="model file or training checkpoint (default: the shipped model)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the folder to write (must not exist, or be empty; see --force)")
    p.add_argument("--force", action="store_true", help="replace DIR if it holds an export already")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pacp_codec.export import export_checkpoint

    info = export_checkpoint(args.checkpoint, args.out, force=args.force)
    size = sum(f["bytes"] for f in info["files"].values())
    lo, hi = info["lmbda_range"]
    print(f"{Path(args.out)}: export of model {info['model_id']} (λ {lo:g} to {hi:g}), {len(info['files']) + 1} files, "
          f"{size / 1e6:.1f} MB; run {Path(args.out) / 'standalone_decode.py'} IN.pacp OUT.png", flush=True)
    return 0
