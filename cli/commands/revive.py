"""``pacp revive --init MODEL --data DIR --out REVIVED``: revive a model's dead latent channels (:mod:`pacp_training.revive`).

Train the result with ``pacp train --init REVIVED`` and a config with
``optim.revived_rate_ramp``. A phase of a training config does the same with
its ``revive`` key, whose settings (:class:`pacp_training.config.ReviveConfig`)
are these options.
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--init", required=True, help="model file to revive")
    p.add_argument("--data", required=True, help="folder of training images")
    p.add_argument("--out", required=True, help="model file to write")
    p.add_argument("--dead-share", type=float,
                   help="a channel with a smaller share of the bits is dead (default: pacp_codec.entropy.DEAD_CHANNEL_SHARE, 1e-3)")
    p.add_argument("--target-std", type=float, default=0.5,
                   help="revived symbols' standard deviation at the largest λ, in quantisation steps (default %(default)g)")
    p.add_argument("--centre", action="store_true",
                   help="first give the dead channels mean zero before their GDN (centre_channels); changes x̂ a little")
    p.add_argument("--fit-steps", type=int, default=400,
                   help="Adam steps fitting the revived channels' densities (default %(default)d)")
    p.add_argument("--crops", type=int, default=256, help="random training crops for the analysis and the fit (default %(default)d)")
    p.add_argument("--crop", type=int, default=128, help="crop size in pixels (default %(default)d)")
    p.add_argument("--seed", type=int, default=0, help="seed of the crops and partners (default %(default)d)")
    p.add_argument("--threads", type=int, default=2, help="CPU threads (default %(default)d)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import torch

    from pacp_codec.checkpoint import load_model, save_model
    from pacp_codec.entropy import DEAD_CHANNEL_SHARE
    from pacp_codec.errors import PacpError
    from pacp_codec.schema import validate
    from pacp_training.config import ReviveConfig
    from pacp_training.data import index_images
    from pacp_training.revive import revive

    torch.set_num_threads(args.threads)
    dead_share = DEAD_CHANNEL_SHARE if args.dead_share is None else args.dead_share
    model, _ = load_model(args.init)
    images = index_images(args.data, min_side=args.crop)
    settings = validate(ReviveConfig, {"dead_share": dead_share, "target_std": args.target_std, "centre": args.centre,
                                       "fit_steps": args.fit_steps, "crops": args.crops, "crop": args.crop, "seed": args.seed})
    try:
        result = revive(model, images, settings)
    except PacpError as exc:
        raise PacpError(f"{args.init}: {exc}") from None
    hi = model.lmbda_range[1]
    print(f"{len(result.dead)} of {model.config.M} latent channels dead (under {dead_share:g} of the bits at λ {hi:g})")
    for lmbda, before, after, revived_bits, psnr_before, psnr_after in result.probes:
        print(f"λ {lmbda:.5g}: {before:.4f} bpp before, {after:.4f} after ({revived_bits:.4f} in the revived channels)")
        if psnr_before is not None:
            print(f"λ {lmbda:.5g}: PSNR {psnr_before:.3f} dB before, {psnr_after:.3f} after")
    save_model(result.model, args.out, revived_from=Path(args.init).name, revived_channels=result.dead.tolist())
    print(f"wrote {args.out}")
    return 0
