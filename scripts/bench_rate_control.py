"""Rate control benchmark: how close table mode and exact mode land to a requested rate, and what exact mode costs.

For ``--targets`` rates log-spaced across the λ table's range (the model's
range as calibrated), every image of ``--data`` is compressed to each target
in table mode (λ = G(r), one encode) and in exact mode (per-image bisection on
λ to within 2 % of the byte budget). Prints, per target and overall, the mean
and worst relative error |achieved - requested| / requested on bpp, how many
exact-mode files met the 2 % budget, and the time per image of each mode.

    python scripts/bench_rate_control.py --data ../shared/data/kodak
    python scripts/bench_rate_control.py --data samples --lut out/lut.json --limit 2   # a quick check

Without ``--lut`` the table beside the checkpoint is used. Use a data set the
table was not calibrated on (the shipped table: CID22 val; benchmark: Kodak).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="folder of images")
    p.add_argument("--checkpoint", help="model file (default: the shipped model)")
    p.add_argument("--lut", help="λ table (default: the one beside the checkpoint)")
    p.add_argument("--limit", type=int, help="only the first N images")
    p.add_argument("--targets", type=int, default=8, help="number of target rates (default 8)")
    p.add_argument("--threads", type=int, default=1, help="PyTorch CPU threads (default 1)")
    p.add_argument("--json", help="also write every measurement to this JSON file")
    args = p.parse_args(argv)

    import torch

    from pacp_codec.codec import Codec
    from pacp_codec.fileio import atomic_write_text, recorded_path
    from pacp_codec.lambda_table import RateTargetWarning, ratio_from_bpp
    from pacp_codec.rate_control import EXACT_TOLERANCE, compress_to_rate, load_table_for
    from pacp_eval.data import load_eval_images

    torch.set_num_threads(args.threads)
    images, _ = load_eval_images(args.data, args.limit)
    codec = Codec.from_checkpoint(args.checkpoint)
    table = load_table_for(codec, args.lut)
    targets = [float(t) for t in np.geomspace(*table.bpp_range, args.targets)]
    rows = []
    for target in targets:
        for image in images:
            for exact in (False, True):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RateTargetWarning)  # counted below instead
                    r = compress_to_rate(codec, image.array, bpp=target, exact=exact, lut=table)
                rows.append({"target_bpp": target, "image": image.name, "mode": r.mode, "bpp": r.bpp,
                             "lmbda": r.lmbda, "error": abs(r.relative_error), "encodes": r.encodes,
                             "seconds": r.seconds, "met": r.within_tolerance})
        print(f"  target {target:.4f} bpp done", file=sys.stderr)

    def stats(sel: list[dict]) -> tuple[float, float, float]:
        errors = [s["error"] for s in sel]
        return float(np.mean(errors)), float(np.max(errors)), float(np.mean([s["seconds"] for s in sel]))

    print(f"{len(images)} images from {args.data}; model {codec.model_id.hex()}; table {table.info.get('path')} "
          f"({table.bpp_range[0]:.4f} to {table.bpp_range[1]:.4f} bpp)")
    print("relative error |achieved - requested| / requested on bpp; time per image")
    head = f"{'target bpp':>10} {'r':>8} | {'table mean':>10} {'worst':>7} {'s':>6} | {'exact mean':>10} {'worst':>7} {'met 2%':>7} {'encodes':>7} {'s':>6}"
    print(head)
    print("-" * len(head))
    for target in targets + [None]:
        sel = [s for s in rows if target is None or s["target_bpp"] == target]
        t, e = [s for s in sel if s["mode"] == "table"], [s for s in sel if s["mode"] == "exact"]
        (tm, tw, ts), (em, ew, es) = stats(t), stats(e)
        met = sum(bool(s["met"]) for s in e)
        label = ("all" if target is None else f"{target:.4f}").rjust(10)
        ratio = "" if target is None else f"{ratio_from_bpp(target):.5f}"
        if target is None:
            print("-" * len(head))
        print(f"{label} {ratio:>8} | {tm:>10.2%} {tw:>7.2%} {ts:>6.2f} | {em:>10.2%} {ew:>7.2%} "
              f"{f'{met}/{len(e)}':>7} {np.mean([s['encodes'] for s in e]):>7.1f} {es:>6.2f}")
    t_s = np.mean([s["seconds"] for s in rows if s["mode"] == "table"])
    e_s = np.mean([s["seconds"] for s in rows if s["mode"] == "exact"])
    print(f"exact mode costs {e_s - t_s:.2f} s more per image than table mode ({e_s / t_s:.1f}x the time); "
          f"tolerance {EXACT_TOLERANCE:.0%}")
    if args.json:
        atomic_write_text(args.json, json.dumps({"data": recorded_path(args.data), "model_id": codec.model_id.hex(),
                                                 "targets": targets, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
