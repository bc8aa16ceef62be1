"""``pacp apply UPDATE --out MODEL``: apply an RSU update (``pacp finetune``'s ``update.pacpu``) to its base model.

Writes the adapted model, which decodes every file exactly as the fine-tuned
checkpoint does (same weights, same model id), and its context tables beside
it (``NAME_context.safetensors``): those the update carries (version 3), or,
for a version-2 update, the base's restamped with the adapted model's id
(:func:`pacp_codec.update.adapted_tables`); and, when the update carries one
measured with those tables, its λ table (``NAME_lut.json``), so
``--ratio``/``--bpp`` work with ``--checkpoint MODEL``. An update made for
another base (or other base tables) is refused.
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("update", help="the update file (update.pacpu)")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.safetensors)")
    p.add_argument("--checkpoint", metavar="BASE", help="the base model it was fine-tuned from (default: the shipped model)")


def _lambda_table(update, coding_id: bytes, where: str):
    """The update's λ table stamped with ``coding_id``, or None if it carries none or it was measured with other
    tables (a version-2 update's, measured without, when the base's tables are restamped)."""
    from pacp_codec.lambda_table import LambdaTable

    if update.table is None or (update.version == 2 and coding_id != update.adapted_id):
        return None
    psnrs = update.table.get("psnrs")
    return LambdaTable(coding_id.hex(), tuple(update.table["lmbdas"]), tuple(update.table["bpps"]),
                       tuple(psnrs) if psnrs is not None else None,
                       info={"calibration": {"data": "the adaptation frames (carried by the update)"}, "update": where})


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pacp_codec.checkpoint import load_model, save_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.context import context_path
    from pacp_codec.context_file import load_tables, save_tables
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import recorded_path
    from pacp_codec.lambda_table import default_table_path
    from pacp_codec.update import UpdateError, adapted_tables, apply_update, decode_update, read_update

    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise ConfigError(f"--out {out}: a model file is NAME.safetensors")
    if not out.parent.is_dir():
        raise ConfigError(f"--out {out}: folder {out.parent} does not exist")
    base_path = Path(args.checkpoint or DEFAULT_CHECKPOINT)
    data = read_update(args.update)
    base, _ = load_model(base_path)
    base_tables = load_tables(context_path(base_path)) if context_path(base_path).is_file() else None
    try:
        update = decode_update(data, base, base_tables)
        model = apply_update(base, update)
    except UpdateError as exc:
        raise UpdateError(f"{args.update}: {exc}") from None
    tables = adapted_tables(update, base_tables)
    coding_id = update.adapted_id if tables is None else tables.coding_id
    table = _lambda_table(update, coding_id, recorded_path(args.update))
    save_model(model, out, applied_update=recorded_path(args.update), base=recorded_path(base_path),
               base_model_id=update.base_id.hex(), adapted_sets=update.sets)
    print(f"{out}: model {update.adapted_id.hex()} (base {update.base_id.hex()} with {update.nonzero:,} of "
          f"{update.adapted:,} weights of {', '.join(update.sets)} changed)")
    if tables is not None:
        save_tables(tables, context_path(out))
        how = "carried by the update" if update.context is not None else "the base's, restamped (a version-2 update)"
        print(f"{context_path(out)}: its context tables ({how}), coding id {coding_id.hex()}")
    else:
        context_path(out).unlink(missing_ok=True)  # no stale tables beside the model
    if table is not None:
        table.save(default_table_path(out))
        print(f"{default_table_path(out)}: its λ table")
    elif update.table is not None:
        print(f"the update's λ table was measured without context tables: not written (pacp lut --checkpoint {out})")
    return 0
