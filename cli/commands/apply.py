"""``pacp apply UPDATE --out MODEL``: apply an RSU update (``pacp finetune``'s ``update.pacpu``) to its base model.

Writes the adapted model, which decodes every file exactly as the fine-tuned
checkpoint does (same weights, same model id), and, when the update carries
one, its λ table beside it (``NAME_lut.json``), so ``--ratio``/``--bpp`` work
with ``--checkpoint MODEL``. An update made for another base is refused.
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("update", help="the update file (update.pacpu)")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.safetensors)")
    p.add_argument("--checkpoint", metavar="BASE", help="the base model it was fine-tuned from (default: the shipped model)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pacp_codec.checkpoint import load_model, save_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import recorded_path
    from pacp_codec.lambda_table import LambdaTable, default_table_path
    from pacp_codec.update import UpdateError, apply_update, decode_update, read_update

    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise ConfigError(f"--out {out}: a model file is NAME.safetensors")
    if not out.parent.is_dir():
        raise ConfigError(f"--out {out}: folder {out.parent} does not exist")
    base_path = Path(args.checkpoint or DEFAULT_CHECKPOINT)
    data = read_update(args.update)
    base, _ = load_model(base_path)
    try:
        update = decode_update(data, base)
        model = apply_update(base, update)
    except UpdateError as exc:
        raise UpdateError(f"{args.update}: {exc}") from None
    table = None
    if update.table is not None:
        psnrs = update.table.get("psnrs")
        table = LambdaTable(update.adapted_id.hex(), tuple(update.table["lmbdas"]), tuple(update.table["bpps"]),
                            tuple(psnrs) if psnrs is not None else None,
                            info={"calibration": {"data": "the adaptation frames (carried by the update)"},
                                  "update": recorded_path(args.update)})
    save_model(model, out, applied_update=recorded_path(args.update), base=recorded_path(base_path),
               base_model_id=update.base_id.hex(), adapted_sets=update.sets)
    print(f"{out}: model {update.adapted_id.hex()} (base {update.base_id.hex()} with {update.nonzero:,} of "
          f"{update.adapted:,} weights of {', '.join(update.sets)} changed)")
    if table is not None:
        table.save(default_table_path(out))
        print(f"{default_table_path(out)}: its λ table")
    return 0
