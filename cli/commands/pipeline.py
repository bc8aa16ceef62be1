"""``pacp pipeline``: scenario → allocation → each sender's codec → each receiver's decoder (:mod:`pacp_eval.pipeline`).

    pacp pipeline [--scenario SCENARIO.yaml] [--out DIR] [--checkpoint M] [--lut lut.json] [--exact]
        -> DIR/pipeline.json, DIR/pipeline.csv, DIR/links/tx{i}_rx{j}.pacp
"""

from __future__ import annotations

import argparse

from ..arguments import add_model_arguments, add_threads_argument, output_folder
from ..table import table_row


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", help="scenario YAML, or the name of a shipped one (default: small)")
    p.add_argument("--out", default="out/pipeline", help="output folder (default out/pipeline)")
    add_model_arguments(p)
    p.add_argument("--lut", metavar="JSON", help="λ table of the model (default: the one beside the checkpoint)")
    p.add_argument("--exact", action="store_true",
                   help="search λ per frame to within 2%% of each link's byte budget instead of one encode at G(r)")
    add_threads_argument(p)


def _print_table(rows: list[dict]) -> None:
    widths = [6, 15, 7, 7, 9, 9, 6, 6, 8, 7, 8, 4, 8]
    print(table_row(["link", "frame", "r req", "r got", "req kbit", "got kbit", "bpp", "PSNR", "λ", "clamped",
                "C·T kbit", "fits", "fits d·T"], widths))
    for r in rows:
        psnr = "n/a" if r["psnr"] is None else f"{r['psnr']:.2f}"
        print(table_row([f"{r['tx']}→{r['rx']}", r["frame"], f"{r['r']:.4f}", f"{r['r_achieved']:.4f}",
                    f"{r['requested_bits'] / 1e3:.1f}", f"{r['achieved_bits'] / 1e3:.1f}", f"{r['bpp']:.3f}", psnr,
                    f"{r['lmbda']:.4g}", "yes" if r["clamped"] else "no", f"{r['budget_bits'] / 1e3:.0f}",
                    "yes" if r["fits_frame"] else "NO", "yes" if r["fits_scaled"] else "NO"], widths))


def run(args: argparse.Namespace) -> int:
    import warnings

    from pacp_codec.lambda_table import RateTargetWarning
    from pacp_eval.pipeline import run_pipeline
    from pacp_optimizer.scenario import scenario_path

    out = output_folder(args.out)
    doc = run_pipeline(scenario_path(args.scenario or "small"), out, checkpoint=args.checkpoint, precision=args.precision,
                       lut=args.lut, exact=args.exact, threads=args.threads)
    rows, lut, clamped = doc["links"], doc["lut"], doc["summary"]["clamped"]
    alloc = doc["allocation"]
    source = f"table mode, λ table {lut['path']}" if not args.exact else "exact mode"
    print(f"{doc['scenario']['name']}: {len(rows)} of {alloc['candidate_links']} candidate links chosen (K = {alloc['K']}), "
          f"U = {alloc['utility']:.4f}; {source}; frame interval T = {doc['frame_interval']:g} s")
    _print_table(rows)
    if clamped:
        reach = (f"the table spans r in [{lut['ratio_range'][0]:.5f}, {lut['ratio_range'][1]:.5f}]" if not args.exact
                 else "no λ of the model's range reaches them")
        warnings.warn(f"{clamped} of {len(rows)} links ask for a ratio the codec cannot produce ({reach}); "
                      "coded at the nearest achievable rate, flagged 'clamped' in pipeline.json", RateTargetWarning, stacklevel=2)
    print(f"wrote {out / 'pipeline.json'}, {out / 'pipeline.csv'} and {len(rows)} files in {out / 'links'}")
    return 0
