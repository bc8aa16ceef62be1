#!/usr/bin/env python
"""Is a model limited by its transforms or by the quantiser? Prints PSNR with and without rounding.

    .venv/bin/python scripts/transform_ceiling.py --data ../shared/data/kodak [--checkpoint CKPT] [--lmbdas 5]
        [--fit-latent STEPS --crop 256 --limit 6]

For λ values log-spaced over the model's trained range, the mean PSNR over
the images of the folder (RGB, 8-bit) of three reconstructions:

* ``rounded``: the decoder's input is the rounded latent ŷ, as in a real
  file (the codec's own output, before conversion to 8 bits);
* ``unquantised``: the decoder's input is the encoder's latent y itself;
  its PSNR is what the analysis and synthesis transforms can reach at that
  λ with no quantisation at all, the ceiling that more bits cannot pass;
* the gap between the two, what rounding costs;
* with ``--fit-latent STEPS``, ``fitted``: the decoder's input is a latent
  fitted to the image itself, the encoder's y refined by Adam for STEPS steps
  on the MSE of the synthesis' output (unquantised). It is what the
  synthesis can reach with the best latent it can be given, so ``fitted``
  minus ``unquantised`` is what the encoder's one-pass (amortised) inference
  loses, and the fitted figure the synthesis' own ceiling. It costs a
  forward and backward pass of the synthesis per step: ``--crop`` (a centre
  crop of each image) and ``--limit`` keep it short;

and how many of the latent's channels are live, carrying at least
:data:`~pacp_codec.entropy.DEAD_CHANNEL_SHARE` of an image's bits (mean over
the images): a dead channel is rounded to a constant at every position and
tells the decoder nothing.

A decoder trained on rounded latents (``quantization: mixed``) never saw an
unrounded one, so how well it decodes y can change from one training stage
to the next. Where rounding is fine (the upper λ) it can decode ŷ better
than y, a negative cost (the README's Results give the shipped model's
figures, docs/training_log.md earlier stages'). There the unquantised figure is no ceiling,
and the rounded one is what the transforms give.

A ceiling that barely moves with λ and sits close to the rounded PSNR at the
top λ means the high-rate end is limited by the transforms (training length,
capacity), not by the rate the entropy model allows.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from pacp_eval.ceilings import centre_crop, ceiling


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="folder of images")
    p.add_argument("--checkpoint", help="model file or checkpoint (default: the shipped model)")
    p.add_argument("--lmbdas", type=int, default=5, help="how many λ, log-spaced over the trained range")
    p.add_argument("--limit", type=int, help="use only the first N images")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--fit-latent", type=int, default=0, metavar="STEPS",
                   help="also decode a latent fitted to each image by STEPS Adam steps (default 0: not)")
    p.add_argument("--crop", type=int, help="use each image's central SIZE x SIZE pixels")
    args = p.parse_args()
    if args.fit_latent < 0 or (args.crop is not None and args.crop < 1):
        p.error("--fit-latent must be >= 0 and --crop positive")
    warnings.filterwarnings("ignore")

    import torch

    from pacp_codec.codec import Codec
    from pacp_codec.errors import PacpError
    from pacp_training.train import log_spaced
    from pacp_eval.data import load_eval_images

    torch.set_num_threads(args.threads)
    codec = Codec.from_checkpoint(args.checkpoint)
    images, _ = load_eval_images(args.data, args.limit)
    if not images:
        raise PacpError(f"no images in {args.data}")
    lo, hi = codec.lmbda_range
    arrays = [centre_crop(image.array, args.crop) for image in images]
    rows = ceiling(codec, arrays, log_spaced(lo, hi, args.lmbdas), args.fit_latent)
    crop = f", central {args.crop}x{args.crop} px" if args.crop else ""
    print(f"{len(images)} images of {args.data}{crop}, mean PSNR (dB):")
    fit_header = f" {'fitted (' + str(args.fit_latent) + ' steps)':>20} {'the encoder loses':>18}" if args.fit_latent else ""
    print(f"{'λ':>10} {'rounded':>9} {'unquantised':>12} {'rounding costs':>15} "
          f"{'live channels (of ' + str(codec.model.config.M) + ')':>24}{fit_header}")
    for row in rows:
        fit = (f" {row['fitted_psnr']:20.2f} {row['fitted_psnr'] - row['unquantised_psnr']:18.2f}"
               if args.fit_latent else "")
        print(f"{row['lmbda']:10.5g} {row['rounded_psnr']:9.2f} {row['unquantised_psnr']:12.2f} "
              f"{row['unquantised_psnr'] - row['rounded_psnr']:15.2f} {row['live_channels']:24.1f}{fit}")
    return 0


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
