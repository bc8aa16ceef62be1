"""Evaluating a folder of images end to end: every codec at every setting, then the report files.

Imports nothing heavy until :func:`evaluate_folder` runs, so the command line
can offer :data:`CODEC_NAMES` without loading PyTorch.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: Names of the codecs an evaluation can run: the MAE, then the classical ones of :data:`pacp_eval.codecs.CODECS`.
CODEC_NAMES = ("mae", "jpeg", "jpeg-cv", "webp", "avif", "jxl", "jpeg2000")


def evaluate_folder(data, out, *, checkpoint=None, precision="auto", factorized: bool = False, codecs=None, lmbdas=None,
                    n_lmbdas: int = 8, limit=None, reference=None, crops: int = 3, keep_mae: bool = False,
                    report_non_images: bool = True):
    """Runs the whole evaluation and writes the report files; returns (Evaluation, rd.json record).

    Without ``lmbdas`` the MAE is run at ``n_lmbdas`` log-spaced λ over its range.
    ``keep_mae`` keeps every decoded MAE image in the returned evaluation (the
    demo writes them out); otherwise only those the crops need are kept.
    ``report_non_images`` is passed to :func:`pacp_eval.data.load_eval_images`;
    ``precision`` to :meth:`pacp_codec.codec.Codec.from_checkpoint`; ``factorized`` codes the MAE without its
    context tables (format version 2: the same symbols and pixels, what the context coder saves).
    """
    from pacp_codec.codec import Codec
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import recorded_path, recorded_paths

    from .codecs import select
    from .data import load_eval_images
    from .evaluate import MAE, bd_table, default_lmbdas, evaluate, mean_curves
    from .report import CROP_JPEG, load_reference, write_outputs

    names = list(dict.fromkeys(codecs)) if codecs else list(CODEC_NAMES)
    classical = select([n for n in names if n != MAE])
    if lmbdas and MAE not in names:
        raise ConfigError("--lmbdas sets the MAE's λ, but mae is not among --codecs")
    if crops < 0:
        raise ConfigError(f"--crops must be 0 or more, got {crops}")
    ref = load_reference(reference) if reference else None
    images, skipped = load_eval_images(data, limit, report_non_images)
    codec = Codec.from_checkpoint(checkpoint, precision, context=not factorized) if MAE in names else None
    if codec is not None:
        try:
            lmbdas = sorted({codec.check_lmbda(l) for l in lmbdas}) if lmbdas else default_lmbdas(codec, n_lmbdas)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create {out}: {exc}") from None

    def keep(name: str, index: int) -> bool:
        return (name == MAE and keep_mae) or (index < crops and name in (MAE, *CROP_JPEG))

    ev = evaluate(images, classical, codec, lmbdas or [], keep)
    curves = mean_curves(ev.points)
    settings = {
        "data": recorded_path(data), "limit": limit, "codecs": list(ev.labels),
        "lmbdas": lmbdas if codec is not None else None,
        "sweeps": {c.name: c.settings() for c in classical},
        "bd": {"method": "pchip (piecewise cubic Hermite, overlapping range)", "package": "bjontegaard",
               "curves": "mean over images per setting"},
        "metrics": {"bpp": "8 * bytes of the whole file / (H * W)", "psnr": "RGB, 8-bit, peak 255",
                    "ms_ssim": "pytorch-msssim, 5 scales, data_range 255; NaN under 161 px a side",
                    "ms_ssim_db": "-10 log10(1 - MS-SSIM); mean curve: dB of the mean MS-SSIM"},
        "command": recorded_paths(sys.argv),
    }
    bd = bd_table(curves, ref["curves"] if ref else None)
    record = write_outputs(out, ev, curves, bd, settings, skipped, codec, ref)
    return ev, record
