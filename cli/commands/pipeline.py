"""``pacp pipeline``: scenario → allocations (PACP and the baselines) → each sender's codec → each receiver's decoder
(:mod:`pacp_pipeline.run`).

    pacp pipeline [--scenario v2v_sidelink] [--out DIR] [--frames VIDEO|FOLDER] [--exact] [--lut lut.json]
                  [--intervals N] [--move] [--codecs mae avif webp jpeg jxl] [--checkpoint M] [--threads 1]
        -> DIR/pipeline.json, DIR/pipeline.csv, DIR/pipeline.png, DIR/links/METHOD/tx{i}_rx{j}_cam{c}.{pacp,CODEC}
"""

from __future__ import annotations

import argparse

from ..arguments import add_model_arguments, add_threads_argument, output_folder
from ..table import table_row

DEFAULT_SCENARIO = "v2v_sidelink"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", help=f"a codec-coupled scenario YAML, or the name of a shipped one (default: {DEFAULT_SCENARIO})")
    p.add_argument("--out", default="out/pipeline", help="output folder (default out/pipeline)")
    p.add_argument("--frames", metavar="VIDEO|FOLDER",
                   help="the cameras' frames: a video (frames spaced evenly over it) or a folder of images, fitted to "
                        "the scenario's camera size (default: the bundled dash-camera samples)")
    add_model_arguments(p)
    p.add_argument("--lut", metavar="JSON", help="λ table of the model, replacing the scenario's")
    p.add_argument("--exact", action="store_true",
                   help="per frame, the largest λ whose file fits its share of the link's budget, within 3%% under it "
                        "(default: the table's λ, corrected from the measured size when over)")
    p.add_argument("--intervals", type=int, default=1, metavar="N",
                   help="frame intervals to run: in each, every camera shows the next frame of its own stream, the "
                        "allocation is recomputed and each link's rate control starts from its last frame (default 1)")
    p.add_argument("--move", action="store_true",
                   help="move the vehicles at their scenario speeds by one frame interval per interval, rebuilding "
                        "and re-allocating the problem each time")
    p.add_argument("--codecs", nargs="+", default=["mae"], metavar="NAME",
                   help="codecs every allocation is coded with, each frame at the highest setting that fits its "
                        "share: mae and any of jpeg, jpeg-cv, webp, avif, jxl, space- or comma-separated (default: mae)")
    p.add_argument("--update", metavar="FILE",
                   help="an RSU update (update.pacpu) of the shipped model, with --checkpoint the adapted model it makes: "
                        "each link carries it in half its budget until it is all there, then codes with the adapted "
                        "model; reported beside the base model (codec mae-adapted) with the break-even interval")
    add_threads_argument(p)


def _print_links(links: list[dict]) -> None:
    widths = [9, 6, 6, 8, 8, 10, 10, 10, 6, 9, 7, 7, 5]
    print(table_row(["method", "link", "d m", "C Mb/s", "r", "budget kb", "got kb", "C·T kb", "fill", "setting", "PSNR",
                     "MS-SSIM", "fits"], widths))
    for r in links:
        ssim = "n/a" if r["ms_ssim"] is None else f"{r['ms_ssim']:.4f}"
        setting = f"{r['lmbda']:.4g}" if "lmbda" in r else ("n/a" if r["quality"] is None else f"q {r['quality']:.0f}")
        print(table_row([r["method"], f"{r['tx']}→{r['rx']}", f"{r['distance']:.0f}", f"{r['C']:.2f}", f"{r['r']:.5f}",
                         f"{r['allocated_bits'] / 1e3:.1f}", f"{r['achieved_bits'] / 1e3:.1f}",
                         f"{r['channel_bits'] / 1e3:.1f}", f"{r['fill']:.3f}", setting,
                         "n/a" if r["psnr"] is None else f"{r['psnr']:.2f}", ssim, "yes" if r["fits"] else "NO"], widths))


def _print_methods(methods: dict) -> None:
    widths = [9, 5, 6, 12, 12, 9, 9, 8]
    print(table_row(["method", "links", "frames", "air kbit/T", "budget kbit", "PSNR_P", "MS-SSIM_P", "U"], widths))
    for name, m in methods.items():
        s = m["summary"]
        psnr = "n/a" if s["psnr_weighted"] is None else f"{s['psnr_weighted']:.2f}"
        ssim = "n/a" if s["ms_ssim_weighted"] is None else f"{s['ms_ssim_weighted']:.4f}"
        print(table_row([name, str(s["links"]), str(s["frames"]), f"{s['air_bits'] / 1e3:.1f}",
                         f"{s['allocated_bits'] / 1e3:.1f}", psnr, ssim, f"{m['utility']:.3f}"], widths))


def _print_delivered(doc: dict) -> None:
    widths = [9, 7, 11, 11, 7, 8, 9, 8, 9, 9]
    print(f"delivered over {len(doc['intervals'])} interval(s), per method and codec (P-weighted over the frames sent; "
          "encodes per frame after the first interval):")
    print(table_row(["method", "codec", "sent", "air kbit", "fill", "PSNR_P", "MS-SSIM_P", "U", "encodes", "enc s/fr"], widths))
    for method, per in doc["delivered"].items():
        for codec, d in per.items():
            if not d["frames"]:
                continue

            def f(v, spec):
                return "n/a" if v is None else format(v, spec)

            print(table_row([method, codec, f"{d['frames_sent']}/{d['frames']}", f"{d['air_bits'] / 1e3:.1f}",
                             f(d["fill"], ".3f"), f(d["psnr_weighted"], ".2f"), f(d["ms_ssim_weighted"], ".4f"),
                             f(d["utility"], ".3f"), f(d["encodes_per_frame_after_first"] or d["encodes_per_frame"], ".3f"),
                             f(d["encode_s_per_frame"], ".3f")], widths))


def run(args: argparse.Namespace) -> int:
    from pacp_pipeline.run import run_pipeline
    from pacp_optimizer.scenario import scenario_path

    out = output_folder(args.out)
    codecs = tuple(name for arg in args.codecs for name in arg.split(",") if name)
    doc = run_pipeline(scenario_path(args.scenario or DEFAULT_SCENARIO), out, checkpoint=args.checkpoint,
                       precision=args.precision, lut=args.lut, exact=args.exact, threads=args.threads, frames=args.frames,
                       intervals=args.intervals, codecs=codecs, move=args.move, update=args.update,
                       progress=print)
    p, cams, alloc = doc["params"], doc["cameras"], doc["allocation"]
    print(f"{doc['scenario']['name']}: ratios {doc['ratios']}, r in [{p['r_min']:.5f}, {p['r_max']:.5f}] (λ table "
          f"{doc['lut']['path']}), {cams['count']} cameras of {cams['width_px']}x{cams['height_px']}, T = "
          f"{doc['frame_interval']:g} s; {alloc['feasible_links']} of {alloc['candidate_links']} candidate links "
          f"feasible, K = {alloc['K']}; {doc['mode']} mode")
    rows = [link for m in doc["methods"].values() for link in m["links"]]
    _print_links(rows)
    _print_methods(doc["methods"])
    spread = doc["methods"]["PACP"]["summary"]["lmbda_range"]
    if spread:
        print(f"PACP's λ spread: {spread[0]:.4g} to {spread[1]:.4g} (×{spread[1] / spread[0]:.3g}) over its "
              f"{doc['methods']['PACP']['summary']['links']} links")
    _print_delivered(doc)
    if "update" in doc:
        u = doc["update"]
        for method, m in u["methods"].items():
            even = "not within the run" if m["break_even_interval"] is None else f"interval {m['break_even_interval'] + 1}"
            print(f"update ({u['bits'] / 1e3:.1f} kbit) on {method}'s links: every link adapted from interval "
                  f"{'never' if m['all_adapted_from'] is None else m['all_adapted_from'] + 1}; summed PSNR gain "
                  f"{m['cumulative_gain_db'][-1]:+.2f} dB·intervals; break-even {even}")
    t = doc["timing"]
    if t["frames_coded"]:
        print(f"MAE rate control: {t['encode_s_per_frame']:.3f} s and {t['encodes_per_frame']:.2f} encodes per frame, "
              f"decode {t['decode_s_per_frame']:.3f} s per frame ({t['frames_coded']} frames coded)")
    print(f"optimiser {t['optimiser_s_per_interval']:.3f} s per interval{' (problem rebuilt: vehicles moved)' if args.move else ''}; "
          f"whole pipeline {t['total_s']:.1f} s")
    files = sum(len(link["files"]) for link in rows)
    print(f"wrote {out / 'pipeline.json'}, pipeline.csv, pipeline.png and {files} files of the first interval in {out / 'links'}")
    return 0
