#!/usr/bin/env python
"""Bits the causal-context coder saves on the same symbols, per λ; prints its figures.

    .venv/bin/python scripts/context_savings.py --data ../shared/data/kodak [--lmbdas L ...] [--check] [--json OUT]

Every image of ``--data`` is coded at each λ (default: the 8 of ``pacp
eval``, log-spaced over the model's range) by the shipped codec (version 3,
its context tables) and by the same weights without them (version 2, the
factorized bottleneck). The two files hold the same symbols (``--check`` decodes
both and compares their pixels; tests/test_context.py compares the symbols),
so the difference is the entropy coder's alone.
Per λ: the mean bpp of each and the saving, ``1 − bytes(v3) / bytes(v2)``
summed over the images (the share of the bits saved), and the smallest and
largest saving of one image.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def measure(data: str, lmbdas: list[float] | None, limit: int | None, check: bool) -> dict:
    """Bytes of both coders per image and λ; with ``check``, the same pixels from both files, or AssertionError."""
    from pacp_codec.checkpoint import load_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec
    from pacp_codec.image import load_image
    from pacp_eval.evaluate import default_lmbdas

    context = Codec.from_checkpoint(precision="fp32")
    factorized = Codec(*load_model(DEFAULT_CHECKPOINT), precision="fp32")
    lmbdas = lmbdas or default_lmbdas(context)
    rows = []
    for path in sorted(p for p in Path(data).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))[:limit]:
        image = load_image(path)
        for lmbda in lmbdas:
            v3, v2 = context.compress(image, lmbda), factorized.compress(image, lmbda)
            if check and not np.array_equal(context.decompress(v3), factorized.decompress(v2)):
                raise AssertionError(f"{path.name} at λ {lmbda}: the two files decode to other pixels")
            rows.append({"image": path.name, "lmbda": lmbda, "pixels": image.shape[0] * image.shape[1],
                         "v3_bytes": len(v3), "v2_bytes": len(v2)})
        print(f"{path.name}: done", file=sys.stderr, flush=True)
    return {"data": data, "lmbdas": lmbdas, "rows": rows}


def summary(record: dict) -> list[dict]:
    """Per λ: mean bpp of each coder, the bits saved over all images, and the least and most saved on one."""
    out = []
    for lmbda in record["lmbdas"]:
        rows = [r for r in record["rows"] if r["lmbda"] == lmbda]
        v3, v2 = (np.array([r[k] for r in rows], dtype=float) for k in ("v3_bytes", "v2_bytes"))
        bpp = lambda b: float(np.mean(8 * b / np.array([r["pixels"] for r in rows])))  # noqa: E731
        saved = 1 - v3 / v2
        out.append({"lmbda": lmbda, "bpp_v2": bpp(v2), "bpp_v3": bpp(v3), "saved": float(1 - v3.sum() / v2.sum()),
                    "saved_min": float(saved.min()), "saved_max": float(saved.max())})
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="folder of images")
    p.add_argument("--lmbdas", nargs="+", type=float, help="λ values (default: pacp eval's 8)")
    p.add_argument("--limit", type=int, help="only the first N images")
    p.add_argument("--check", action="store_true", help="also decode both files and compare their pixels")
    p.add_argument("--json", help="write every measurement and the summary here")
    args = p.parse_args()
    record = measure(args.data, args.lmbdas, args.limit, args.check)
    record["summary"] = summary(record)
    print(f"{len(record['rows']) // len(record['lmbdas'])} images of {args.data}, the same symbols, fp32:")
    print("     λ   bpp v2   bpp v3   bits saved (one image: least / most)")
    for s in record["summary"]:
        print(f"{s['lmbda']:8.5f}  {s['bpp_v2']:.4f}   {s['bpp_v3']:.4f}   {100 * s['saved']:5.1f} %"
              f"   ({100 * s['saved_min']:.1f} / {100 * s['saved_max']:.1f} %)")
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
