"""``pacp finetune --frames SOURCE --num-frames K --out DIR``: adapt a model to one camera, and code the adaptation.

The RSU fine-tuning of the paper's appendix "Fine-tuning Phase"
(:mod:`pacp_training.finetune`): multi-λ training over the base's λ range on
random crops of K frames of one camera (a video file, or a folder of frames),
only the chosen parameter sets adapting, on the update's quantisation grid.
DIR gets the adapted model (``model.safetensors``, for every ``--checkpoint``),
when BASE has context tables the adapted ones (``model_context.safetensors``:
the base's with their CDFs refitted on the frames, :mod:`pacp_training.context_adapt`),
its λ table measured on the frames (``model_lut.json``, so ``--ratio`` and
``--bpp`` work), the update (``update.pacpu``: the quantised, entropy-coded
difference from BASE and its tables, which ``pacp apply`` turns back into the adapted model),
``finetune.json`` (what was done, its times, the update's size) and the
TensorBoard log (``tb/``).

With ``--heldout SOURCE`` (frames of the same camera it did not adapt on, e.g.
the same video from ``--heldout-start``), it also measures both models on
those frames and reports what the adaptation is worth with the update's bits
counted (:func:`pacp_eval.adaptation.heldout_gain`): BD-rate and BD-PSNR against
the base, gross and net of the update spread over each ``--over`` frame count,
and the break-even frame count; ``finetune.json`` gets them as ``heldout``.
"""

from __future__ import annotations

import argparse

from pacp_codec.lambda_table import MIN_GAIN_DB_PER_BPP, check_min_gain
from pacp_codec.parameter_sets import PARAMETER_SETS
from pacp_codec.precision import PRECISION_CHOICES

from ..arguments import add_threads_argument


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", required=True, metavar="SOURCE",
                   help="the camera's frames: a video file (anything OpenCV reads: mp4, avi, ...) or a folder of images")
    p.add_argument("--num-frames", type=int, required=True, metavar="K", help="how many frames to adapt on")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the model, its λ table, the update and the logs")
    p.add_argument("--checkpoint", metavar="BASE", help="model to adapt (default: the shipped model)")
    p.add_argument("--start", type=int, default=0, help="first frame (index in the video, or in the folder's name order; default 0)")
    p.add_argument("--every", type=int, default=1, metavar="N", help="take every N-th frame from --start (default 1)")
    p.add_argument("--adapt", default="all", metavar="SETS",
                   help="parameter sets that adapt, one or several joined by commas (default all): "
                        + "; ".join(f"{name}: {what}" for name, (_, what) in PARAMETER_SETS.items()))
    p.add_argument("--steps", type=int, help="optimiser steps (default 500 unless --budget-s; with both, whichever ends first)")
    p.add_argument("--budget-s", type=float, metavar="S",
                   help="wall-clock budget of the training in seconds (the λ table and the update come after it)")
    p.add_argument("--crop", type=int, default=256, help="side of the random training crops (multiple of 16; default 256)")
    p.add_argument("--batch-size", type=int, default=4, help="crops per step (default 4)")
    p.add_argument("--lr", type=float, default=5e-5, help="Adam's learning rate (default 5e-5, ramped in over 20 steps, "
                                                          "x0.3 at 80%% of the steps or budget)")
    p.add_argument("--update-step", type=float, metavar="REL",
                   help="the update's quantisation step for the large tensors (the four inner convolutions), as a "
                        "fraction of each one's RMS (default 0.1): larger gives a smaller update and a coarser adaptation")
    p.add_argument("--small-step", type=float, metavar="S",
                   help="the update's quantisation step for every other tensor, absolute (default 5e-4)")
    p.add_argument("--context-prior", type=float, default=64.0, metavar="N",
                   help="when the base has context tables: the weight of the base's pmf in each refitted CDF, in "
                        "symbols (default 64)")
    p.add_argument("--context-min-saving", type=float, default=16.0, metavar="BITS",
                   help="a refitted context CDF replaces the base's where it saves at least this many bits per CDF "
                        "entry on the frames (default 16): larger gives a smaller update")
    p.add_argument("--lut-points", type=int, default=16, help="λ grid of the rebuilt λ table (default 16)")
    p.add_argument("--lut-min-gain", type=float, default=MIN_GAIN_DB_PER_BPP, metavar="DB_PER_BPP",
                   help="the rebuilt table's cut: it ends below the first step that buys less PSNR than this per bpp "
                        f"(default {MIN_GAIN_DB_PER_BPP:g}; 0 keeps every step that buys quality)")
    p.add_argument("--seed", type=int, default=0, help="seed of the crops, the λ draws and the noise (default 0)")
    p.add_argument("--precision", choices=PRECISION_CHOICES, default="fp32",
                   help="arithmetic of the transforms in training (default fp32)")
    held = p.add_argument_group("held-out frames (break-even and net gain)")
    held.add_argument("--heldout", metavar="SOURCE", help="a video or folder of the camera's frames not adapted on")
    held.add_argument("--heldout-frames", type=int, default=18, metavar="N", help="how many (default 18)")
    held.add_argument("--heldout-start", type=int, default=0, help="first held-out frame (default 0)")
    held.add_argument("--heldout-every", type=int, default=1, metavar="N", help="every N-th from there (default 1)")
    held.add_argument("--heldout-lmbdas", type=int, default=6, metavar="N", help="λ per R-D curve (default 6)")
    held.add_argument("--over", type=int, nargs="+", default=[25, 100, 250], metavar="N",
                      help="frame counts the update's bits are spread over (default 25 100 250)")
    add_threads_argument(p)


def _report_heldout(args: argparse.Namespace, base: str, summary: dict) -> None:
    """Both models on the held-out frames: the figures of pacp_eval.adaptation, printed and added to finetune.json."""
    import json
    from pathlib import Path

    from pacp_codec.codec import Codec
    from pacp_codec.fileio import atomic_write_text
    from pacp_eval.adaptation import heldout_gain, json_safe
    from pacp_training.finetune import SUMMARY_NAME, load_frames

    frames, names = load_frames(args.heldout, args.heldout_frames, args.heldout_start, args.heldout_every)
    out = Path(args.out)
    gain = heldout_gain(Codec.from_checkpoint(base, "fp32"), Codec.from_checkpoint(out / summary["model"], "fp32"),
                        frames, names, summary["update_bytes"], args.heldout_lmbdas, tuple(args.over))
    atomic_write_text(out / SUMMARY_NAME, json.dumps(json_safe(summary | {"heldout": gain}), indent=1) + "\n")
    print(f"on {len(frames)} held-out frames ({names[0]} ... {names[-1]}), against the base:")
    for metric, label in (("psnr", "PSNR"), ("ms_ssim_db", "MS-SSIM")):
        if metric not in gain["vs_base"]:
            continue
        g, even = gain["vs_base"][metric], gain["break_even_frames"][metric]
        nets = ", ".join(f"over {n}: {v[metric]['bd_rate']:+.2f} %" for n, v in gain["net_vs_base"].items())
        print(f"  {label}: BD-rate {g['bd_rate']:+.2f} % (BD {g['bd_quality']:+.3f} dB) gross; net of the update {nets}; "
              + (f"break-even after {even:.1f} frames" if even is not None else "no break-even (no gross gain)"))


def run(args: argparse.Namespace) -> int:
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.errors import ConfigError
    from pacp_codec.parameter_sets import parse_sets
    from pacp_codec.update import DEFAULT_RELATIVE_STEP, DEFAULT_SMALL_STEP
    from pacp_training.finetune import FineTuneSettings, finetune

    if args.steps is not None and args.steps < 1:
        raise ConfigError(f"--steps must be at least 1, got {args.steps}")
    if args.lut_points < 2:
        raise ConfigError(f"--lut-points must be at least 2, got {args.lut_points}")
    check_min_gain(args.lut_min_gain, "--lut-min-gain")
    if not args.context_prior > 0 or not args.context_min_saving >= 0:
        raise ConfigError(f"--context-prior must be positive and --context-min-saving at least 0, got "
                          f"{args.context_prior} and {args.context_min_saving}")
    if args.threads < 1:
        raise ConfigError(f"--threads must be at least 1, got {args.threads}")
    if args.heldout is not None and (args.heldout_lmbdas < 2 or min(args.over) < 1):
        raise ConfigError("--heldout-lmbdas must be at least 2 and every --over at least 1")
    settings = FineTuneSettings(
        adapt=parse_sets(args.adapt), steps=args.steps, budget_s=args.budget_s, crop=args.crop,
        batch_size=args.batch_size, lr=args.lr, seed=args.seed, lut_points=args.lut_points,
        lut_min_gain=args.lut_min_gain, precision=args.precision,
        context_prior=args.context_prior, context_min_saving=args.context_min_saving,
        relative_step=DEFAULT_RELATIVE_STEP if args.update_step is None else args.update_step,
        small_step=DEFAULT_SMALL_STEP if args.small_step is None else args.small_step,
    )
    base = args.checkpoint or DEFAULT_CHECKPOINT
    s = finetune(base, args.frames, args.out, args.num_frames, settings, start=args.start, every=args.every,
                 threads=args.threads)
    print(f"adapted {', '.join(s['adapted_sets'])} ({s['adapted_weights']:,} weights, {s['changed_weights']:,} changed) "
          f"in {s['steps']} steps, {s['train_s']:.1f} s ({s['s_per_step']:.2f} s a step)")
    print(f"{args.out}/{s['model']}: model {s['adapted_model_id']}, λ table {s['table']} "
          f"({s['table_bpp'][0]:.4f} to {s['table_bpp'][1]:.4f} bpp on the frames)")
    print(f"{args.out}/{s['update']}: {s['update_bytes']:,} bytes for base {s['base_model_id']} "
          f"({8 * s['update_bytes'] / s['frames']['size'][0] / s['frames']['size'][1]:.4f} bits per pixel of one frame)")
    if "context" in s:
        c = s["context"]
        print(f"{args.out}/{s['context_tables']}: {c['refitted_cdfs']:,} of {c['cdfs']:,} context CDFs refitted "
              f"({c['bits_saved_on_frames'] / 8:,.0f} bytes saved on the frames), coding id {s['context_coding_id']}; "
              f"the update is {s['update_bytes_without_tables']:,} bytes without them")
    if args.heldout is not None:
        _report_heldout(args, base, s)
    return 0
