"""What adapting the context tables is worth on the dash-camera clip (docs/rsu_finetuning.md, "Context tables").

The shipped RSU experiment's 10-minute adapted model (``results/rsu_dashcam/all_600s/update.pacpu`` applied to
the shipped model) codes the 18 unseen frames 50, 60, ..., 220 at 6 λ (log-spaced over the range, ends
included) with the same symbols three ways: factorized, the base's context tables (restamped with the adapted
model's id), and tables adapted on frames 0-7 (:mod:`pacp_training.context_adapt`) for each ``--prior`` and
``--min-saving``; it also writes each variant's update (version 3) and reports its size against the update
without tables. Real files (bytes of ``.pacp``). Writes ``results/rsu_dashcam/context_tables.json``.

    nice -n 10 .venv/bin/python scripts/rsu_context_tables.py        # 17 min here (2 cores, shared)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def heldout_bytes(model, tables, frames, lmbdas) -> list[int]:
    """Bytes of the ``.pacp`` files of ``frames`` at each of ``lmbdas`` (summed over frames), with ``tables`` (None: factorized)."""
    from pacp_codec.checkpoint import model_id
    from pacp_codec.codec import Codec
    from pacp_codec.update import fresh_copy

    codec = Codec(fresh_copy(model), precision="fp32", context=tables)
    assert codec.weights_id == model_id(model)
    return [sum(len(codec.compress(f, lmbda)) for f in frames) for lmbda in lmbdas]


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--video", type=Path, default=REPO.parent / "shared" / "data" / "dashcam" / "solidWhiteRight.mp4")
    p.add_argument("--priors", type=float, nargs="+", default=[64, 512])
    p.add_argument("--min-savings", type=float, nargs="+", default=[4, 16, 64])
    p.add_argument("--out", type=Path, default=REPO / "results" / "rsu_dashcam" / "context_tables.json")
    p.add_argument("--quick", action="store_true", help="2 unseen frames, 2 λ, one variant")
    args = p.parse_args(argv)

    import numpy as np
    import torch

    torch.set_num_threads(1)
    from pacp_codec.checkpoint import load_model, model_id
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.context import context_path
    from pacp_codec.context_file import load_tables
    from pacp_codec.fileio import atomic_write_text, recorded_path
    from pacp_codec.update import apply_update, decode_update, encode_update, read_update
    from pacp_training.context_adapt import cdf_counts, refit_cdfs
    from pacp_training.finetune import load_frames

    t0 = time.perf_counter()
    base, _ = load_model(DEFAULT_CHECKPOINT)
    base_tables = load_tables(context_path(DEFAULT_CHECKPOINT))
    v2 = read_update(REPO / "results" / "rsu_dashcam" / "all_600s" / "update.pacpu")
    old = decode_update(v2, base)
    adapted = apply_update(base, old)
    aid = model_id(adapted)
    frames, _ = load_frames(args.video, 8)
    heldout, names = load_frames(args.video, 2 if args.quick else 18, 50, 10)
    lo, hi = adapted.lmbda_range
    lmbdas = [float(v) for v in np.geomspace(lo, hi, 2 if args.quick else 6)]
    counts = cdf_counts(base_tables, adapted, frames)
    print(f"counted {int(counts.sum()):,} symbols in {time.perf_counter() - t0:.0f} s", flush=True)
    restamped = dataclasses.replace(base_tables, model_id=aid)
    rows = {"factorized": {"bytes": heldout_bytes(adapted, None, heldout, lmbdas)},
            "base tables": {"bytes": heldout_bytes(adapted, restamped, heldout, lmbdas)}}
    plain = dataclasses.replace(old, context=None, base_context=None)
    rows["factorized"]["update_bytes"] = len(encode_update(plain))
    variants = [(args.priors[0], args.min_savings[0])] if args.quick else [
        (pr, ms) for pr in args.priors for ms in args.min_savings]
    for prior, min_saving in variants:
        cdf, done = refit_cdfs(base_tables, counts, prior, min_saving)
        tables = dataclasses.replace(base_tables, cdf=cdf, model_id=aid, info={})
        tables.validate("adapted")
        update = dataclasses.replace(old, context=tables, base_context=base_tables)
        data = encode_update(update)
        assert decode_update(data, base, base_tables).context.coding_id == tables.coding_id
        rows[f"prior {prior:g}, min saving {min_saving:g}"] = done | {
            "prior": prior, "min_saving": min_saving, "bytes": heldout_bytes(adapted, tables, heldout, lmbdas),
            "update_bytes": len(data)}
        print(json.dumps({k: v for k, v in rows.items() if k.startswith("prior")}, indent=None)[-400:], flush=True)
    ref = rows["base tables"]["bytes"]
    for row in rows.values():
        row["saving_vs_base_tables_pct"] = [100 * (1 - b / r) for b, r in zip(row["bytes"], ref)]
        row["total_saving_vs_base_tables_pct"] = 100 * (1 - sum(row["bytes"]) / sum(ref))
    result = {"model_id": aid.hex(), "base_tables": base_tables.coding_id.hex(), "lmbdas": lmbdas,
              "adaptation_frames": "0-7", "heldout_frames": names, "video": recorded_path(args.video),
              "threads": 1, "seconds": time.perf_counter() - t0, "rows": rows}
    atomic_write_text(args.out, json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
