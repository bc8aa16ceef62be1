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

BLOCK = 16


def blocks(image: np.ndarray) -> np.ndarray:
    """Non-overlapping BLOCKxBLOCK RGB blocks of ``image`` (H, W, 3) as rows of 3·BLOCK² values."""
    h, w = image.shape[0] // BLOCK * BLOCK, image.shape[1] // BLOCK * BLOCK
    a = image[:h, :w].reshape(h // BLOCK, BLOCK, w // BLOCK, BLOCK, 3)
    return a.transpose(0, 2, 1, 3, 4).reshape(-1, BLOCK * BLOCK * 3)


def learn_klt(images: list[np.ndarray], seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean block and principal directions (columns, by falling variance) of the images' blocks.

    Each image contributes its blocks at one random offset, so block edges fall
    anywhere in the image, as the MAE's stride-16 grid does.
    """
    rng = np.random.default_rng(seed)
    total, outer, count = np.zeros(BLOCK * BLOCK * 3), np.zeros((BLOCK * BLOCK * 3,) * 2), 0
    for image in images:
        oy, ox = rng.integers(0, BLOCK, 2)
        b = blocks(image[oy:, ox:].astype(np.float64))
        total += b.sum(0)
        outer += b.T @ b
        count += len(b)
    if count < 2:
        raise PacpError(f"need at least two {BLOCK}x{BLOCK} blocks to learn a transform, got {count}")
    mean = total / count
    cov = outer / count - np.outer(mean, mean)
    _, vectors = np.linalg.eigh(cov)
    return mean, vectors[:, ::-1]


def klt_psnr(image: np.ndarray, mean: np.ndarray, vectors: np.ndarray, keep: int) -> float:
    """PSNR (dB, 8-bit) of ``image`` cut to whole blocks, rebuilt from its first ``keep`` coefficients."""
    b = blocks(image.astype(np.float64))
    basis = vectors[:, :keep]
    rebuilt = np.clip(np.round((b - mean) @ basis @ basis.T + mean), 0, 255)
    mse = float(np.mean((rebuilt - b) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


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
