"""``pacp optimize``: priority-aware link/rate allocation for one scenario, or the paper's sweeps.

    pacp optimize --scenario configs/scenarios/paper_default.yaml --out DIR [--lut lut.json]
        -> DIR/allocation.json, DIR/scenario.png
    pacp optimize --sweep power|bandwidth|vehicles|range|energy|noise|all [--scenario BASE] [--seeds 50] --out DIR
        -> DIR/sweep_KIND.csv, DIR/sweep_KIND_gains.csv, DIR/sweep_KIND.png

A codec-coupled scenario (``compression.ratios: codec``) takes r_min and r_max
from its λ table, and every chosen link gets the codec's λ for its ratio
(:func:`pacp_optimizer.output.codec_rates`), none clamped; ``--lut`` replaces
the scenario's table. For a paper-reading scenario ``--lut`` only annotates:
the paper's ratios lie outside any learned codec's table, and are clamped,
flagged per link, and summarised in one warning.

Nothing heavy is imported until :func:`run`, and torch never is. Every output is written to a
temporary file beside its target and renamed, after all of a run's results are
computed, so an error leaves no half-written file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..arguments import output_folder

_SWEEP_KINDS = ("power", "bandwidth", "vehicles", "range", "energy", "noise")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", help="scenario YAML, or the name of a shipped one (small, paper_default), to optimise "
                                     "(with --sweep: the base scenario; default: paper_default)")
    p.add_argument("--sweep", choices=(*_SWEEP_KINDS, "all"), help="reproduce a sweep of the paper's figures instead")
    p.add_argument("--seeds", type=int, default=50, help="scenarios per sweep point (default 50)")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--solver", choices=("knapsack", "lp"), default="knapsack",
                   help="P1-2 solver: closed-form fractional knapsack (default) or the cvxpy LP")
    p.add_argument("--lut", metavar="JSON",
                   help="λ table of the codec (from `pacp lut`): replaces a codec-coupled scenario's table; for a "
                        "paper-reading scenario it gives every link the λ for its ratio r (r = bpp / 24), clamped")
    p.add_argument("--out", default="out/optimize", help="output folder (default out/optimize)")


def _optimise(args, scn, out: Path) -> None:
    import warnings

    from pacp_codec.fileio import atomic_write_bytes, recorded_path
    from pacp_codec.lambda_table import LambdaTable, RateTargetWarning

    from pacp_optimizer.algorithm import pacp
    from pacp_optimizer.baselines import BASELINES
    from pacp_optimizer.output import allocation_record, json_bytes, render_scenario
    from pacp_optimizer.problem import build_problem
    from pacp_optimizer.verify import verify

    from pacp_optimizer.output import lmbda_spread

    codec = scn.compression.ratios == "codec"
    if codec:
        table = LambdaTable.load(scn.compression.table)
    else:
        table = LambdaTable.load(args.lut) if args.lut is not None else None
    problem = build_problem(scn)
    alloc = pacp(problem, args.solver)
    slack = verify(problem, alloc, gate=True)
    baselines = {}
    for name, solve in BASELINES.items():
        b = solve(problem)
        baselines[name] = (b, verify(problem, b))
    record = allocation_record(problem, alloc, slack, baselines, table)
    files = {
        "allocation.json": json_bytes(record),
        "scenario.png": render_scenario(problem, alloc),
    }
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        atomic_write_bytes(out / name, data)
    cm = scn.compression
    print(f"{scn.name}: N = {problem.n}, {problem.m} candidate links ({int(problem.feasible.sum())} feasible), K = {problem.K}; "
          f"ratios: {cm.ratios}, r in [{cm.r_min:.5g}, {cm.r_max:.5g}], η = {cm.eta:g}")
    print(f"PACP      U = {alloc.utility:.4f} (quality {alloc.quality:.4f}, coverage {alloc.coverage:.4f}), "
          f"throughput {alloc.throughput:.1f} Mbit/s, {int(alloc.s.sum())} links, "
          f"{alloc.iterations} iterations, {alloc.time_s * 1e3:.1f} ms")
    for name, (b, _) in baselines.items():
        print(f"{name:<9} U = {b.utility:.4f}, throughput {b.throughput:.1f} Mbit/s, {int(b.s.sum())} links")
    if codec:
        spread = lmbda_spread(table, alloc.r[alloc.s])
        lut = record["lut"]
        text = "no link" if spread is None else (f"λ from {spread[0]:.4g} to {spread[1]:.4g} (×{spread[1] / spread[0]:.3g}) "
                                                  f"over {lut['selected_links']} chosen links")
        predicted = [link["psnr_predicted"] for link in record["links"] if link["s"] and link["psnr_predicted"] is not None]
        if predicted:
            text += f", predicted PSNR {min(predicted):.2f}-{max(predicted):.2f} dB"
        print(f"λ table {recorded_path(cm.table)} (model {table.model_id}): {text}, none clamped")
    elif table is not None:
        lut = record["lut"]
        lo, hi = table.ratio_range
        print(f"λ table {args.lut} (model {table.model_id}, r in [{lo:.5f}, {hi:.5f}]): λ for {lut['selected_links']} chosen links")
        if lut["clamped_links"]:
            warnings.warn(
                f"{lut['clamped_links']} of {lut['selected_links']} chosen links ask for a ratio the codec cannot produce "
                f"(its table spans r in [{lo:.5f}, {hi:.5f}]); clamped to the nearest end, flagged 'clamped' in allocation.json",
                RateTargetWarning, stacklevel=2,
            )
    print(f"wrote {out / 'allocation.json'} and {out / 'scenario.png'}")


def _sweep(args, base, out: Path) -> None:
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import atomic_write_bytes
    from pacp_optimizer.sweep import gains_csv, gains_rows, render_sweep, run_sweep, summary_csv

    if args.seeds < 1:
        raise ConfigError(f"--seeds must be ≥ 1, got {args.seeds}")
    kinds = _SWEEP_KINDS if args.sweep == "all" else (args.sweep,)
    results = {}
    for kind in kinds:
        data = run_sweep(base, kind, args.seeds, args.solver)
        rows = gains_rows(kind, data)
        results[kind] = {
            f"sweep_{kind}.csv": summary_csv(kind, data).encode(),
            f"sweep_{kind}_gains.csv": gains_csv(rows).encode(),
            f"sweep_{kind}.png": render_sweep(kind, data, rows, args.seeds),
        }
        for r in rows:
            if r["paper_gain_pct"] is not None:
                measured = "n/a" if r["measured_gain_pct"] is None else f"{r['measured_gain_pct']:+.2f}%"
                print(f"{kind} @ {r['value']:g}: {r['metric']} PACP vs {r['baseline']}: measured {measured}, paper +{r['paper_gain_pct']:.2f}%")
    out.mkdir(parents=True, exist_ok=True)
    for files in results.values():
        for name, data in files.items():
            atomic_write_bytes(out / name, data)
    print(f"wrote {', '.join(sorted(n for f in results.values() for n in f))} to {out}")


def run(args: argparse.Namespace) -> int:
    from pacp_codec.errors import ConfigError

    from pacp_optimizer.scenario import load_scenario, scenario_path

    if args.scenario is None and args.sweep is None:
        raise ConfigError("give --scenario FILE (optimise one scenario) or --sweep KIND (reproduce a figure)")
    scn = load_scenario(scenario_path(args.scenario or "paper_default"), table=args.lut)
    if args.seed is not None:
        if args.seed < 0:
            raise ConfigError(f"--seed must be ≥ 0, got {args.seed}")
        scn = scn.replace(seed=args.seed)
    out = output_folder(args.out)
    if args.sweep is not None and args.lut is not None and scn.compression.ratios != "codec":
        raise ConfigError("--lut goes with --scenario (one allocation), not with --sweep, for a paper-reading scenario")
    if args.sweep is not None:
        _sweep(args, scn, out)
    else:
        _optimise(args, scn, out)
    return 0
