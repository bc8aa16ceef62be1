#!/usr/bin/env python
"""What a linear transform of the MAE's latent size reconstructs; prints its figures.

    .venv/bin/python scripts/klt_ceiling.py --train ../shared/data/cid22/train --data ../shared/data/kodak

The MAE's latent has ``model.M`` values per 16x16 pixels (its stride is 16).
This script learns a Karhunen-Loève transform (principal components) of 16x16
RGB blocks from the ``--train`` images, keeps the first K of its 768
coefficients for each block of the ``--data`` images, and prints the mean PSNR
of the reconstructions (8-bit, RGB), unquantised. Set beside
``scripts/transform_ceiling.py``'s unquantised PSNR, it tells whether the
latent's width or the learned transforms limit the MAE at high rates: a block
transform is the simplest use of the same number of latent values.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pacp_codec.errors import PacpError
from pacp_eval.ceilings import BLOCK, klt_psnr, learn_klt


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", required=True, help="folder of images to learn the transform from")
    p.add_argument("--data", required=True, help="folder of images to measure")
    p.add_argument("--keep", type=int, nargs="+", default=[96, 128, 160, 192],
                   help="coefficients kept of 768 (the MAE's latent width M is the comparable figure)")
    args = p.parse_args()

    from pacp_eval.data import load_eval_images

    if not all(0 < k <= BLOCK * BLOCK * 3 for k in args.keep):
        raise PacpError(f"--keep values must be between 1 and {BLOCK * BLOCK * 3}, got {args.keep}")
    train, _ = load_eval_images(args.train, None)
    data, _ = load_eval_images(args.data, None)
    if not train or not data:
        raise PacpError(f"no images in {args.train if not train else args.data}")
    mean, vectors = learn_klt([image.array for image in train])
    print(f"{BLOCK}x{BLOCK} block KLT learned on {len(train)} images of {args.train}; "
          f"mean PSNR over {len(data)} images of {args.data}, unquantised:")
    for keep in args.keep:
        psnrs = [klt_psnr(image.array, mean, vectors, keep) for image in data]
        print(f"  {keep:4d} of {BLOCK * BLOCK * 3} coefficients ({keep / (BLOCK * BLOCK * 3):.3f} per value): "
              f"{np.mean(psnrs):.2f} dB")


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
