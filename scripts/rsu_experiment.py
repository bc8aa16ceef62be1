"""RSU fine-tuning on one dash-camera clip: the grid of ``pacp finetune`` runs, beside JPEG, WebP and Kodak.

What it does (docs/rsu_finetuning.md has the figures):

1. ``pacp finetune --heldout`` for each run of :data:`RUNS` (parameter set x time budget), 1 PyTorch
   thread: it adapts on the first ``--adapt-frames`` frames of ``--video`` and reports the product's figures
   on the unseen frames (every ``--eval-every``-th frame from ``--eval-start``): BD-rate and BD-PSNR /
   BD-MS-SSIM against the base, gross and net of the update spread over :data:`SERVED` frames, and the
   break-even frame count (:func:`pacp_eval.adaptation.heldout_gain`); the adapted model is checked to be
   what its update gives when applied to the base;
2. JPEG and WebP on the same frames (real files, bpp, PSNR, MS-SSIM), and each model (the base's and the
   adapted curves of ``finetune.json``) against them: BD, net of the update, and the PSNR and MS-SSIM gap
   at a few rates, beside the paper's claim;
3. the headline adapted model on Kodak against the base (the price of specialising).

Each step's result is kept under ``--work`` (a run, an evaluation), so the script
continues where it stopped; ``--out`` gets ``experiment.json``, and the tables
are printed as Markdown.

    nohup .venv/bin/python scripts/rsu_experiment.py > runs/rsu_experiment.log 2>&1 &
    python scripts/rsu_experiment.py --quick --work runs/rsuq --out runs/rsuq/out   # a smoke run (minutes)
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from pacp_eval.adaptation import METRICS, SERVED, bd, json_safe

REPO = Path(__file__).resolve().parents[1]
#: (name, parameter sets, training budget in seconds), in the order they run.
#: The headline run (also on Kodak).
HEADLINE = "all_600s"
RUNS = [
    ("all_600s", "all", 600),
    ("entropy_120s", "entropy", 120),
    ("decoder_120s", "decoder", 120),
    ("modulation_120s", "modulation", 120),
    ("all_120s", "all", 120),
    ("all_30s", "all", 30),
]
QUICK_RUNS = [("all_q", "all", 8), ("decoder_q", "decoder", 8)]
GAP_BPPS = (0.1, 0.2, 0.3, 0.5)
#: The paper (appendix "The Evaluation of R-D Performance"): fine-tuned PACP over JPEG.
PAPER_CLAIM = {"psnr_over_jpeg_db": [2.0, 5.0], "ms_ssim_over_jpeg_db_high_rates": 1.0,
               "text": "the fine-tuned PACP consistently improves PSNR over JPEG by 2-5 dB across all BPP levels; "
                       "at higher BPP levels it maintains at least a 1 dB MS-SSIM advantage"}
DEFINITIONS = {
    "net": "each frame's bpp plus 8 * update bytes / (N * H * W): the update's bits spread over N frames",
    "break_even_frames": "smallest N with net BD-rate against the base <= 0 (per metric)",
    "bd": "pacp_eval.bd.bd_delta: pchip over the overlapping range; bd_quality in dB",
    "gaps": "quality minus JPEG's at equal bpp, linear interpolation in log bpp, where both curves reach",
    "vs_base, net_vs_base, break_even_frames": "pacp finetune --heldout (finetune.json's heldout)",
}


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line; ``--quick`` also shrinks the λ grid, the tables and Kodak."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--video", type=Path, default=REPO.parent / "shared" / "data" / "dashcam" / "solidWhiteRight.mp4")
    p.add_argument("--kodak", type=Path, default=REPO.parent / "shared" / "data" / "kodak")
    p.add_argument("--kodak-limit", type=int, default=24, help="Kodak images for the specialisation check (default 24)")
    p.add_argument("--work", type=Path, default=REPO / "runs" / "rsu_experiment", help="runs and cached evaluations")
    p.add_argument("--out", type=Path, default=REPO / "results" / "rsu_dashcam", help="folder of experiment.json")
    p.add_argument("--adapt-frames", type=int, default=8)
    p.add_argument("--eval-start", type=int, default=50)
    p.add_argument("--eval-every", type=int, default=10)
    p.add_argument("--lmbdas", type=int, default=6, help="MAE λ per curve, log-spaced over the range, ends included (default 6)")
    p.add_argument("--lut-points", type=int, default=6, help="λ grid of each run's rebuilt table (default 6)")
    p.add_argument("--quick", action="store_true", help="two 8-s runs, 2 unseen frames, 4 λ, 2 Kodak images")
    p.add_argument("--only", nargs="*", help="only these runs (names of RUNS)")
    p.add_argument("--skip-kodak", action="store_true", help="leave out the Kodak check")
    args = p.parse_args(argv)
    if args.quick:
        args.lmbdas, args.kodak_limit, args.lut_points = 4, 2, 2
    return args


def cut_eval_frames(video: Path, folder: Path, start: int, every: int) -> list[int]:
    """Frames start, start + every, ... to the end of the video, as PNGs in ``folder`` (kept)."""
    import cv2

    from pacp_codec.image import save_image
    from pacp_training.frames import read_frames

    total = int(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT))
    count = len(range(start, total, every))
    folder.mkdir(parents=True, exist_ok=True)
    if len(list(folder.glob("*.png"))) != count:
        for i, rgb in read_frames(video, start, every, count).items():
            save_image(rgb, folder / f"frame_{i:05d}.png")
    return list(range(start, total, every))[:count]


def finetune_run(name: str, sets: str, budget: float, args, work: Path, heldout: Path, count: int) -> dict:
    """``finetune.json`` of one run of the grid (``pacp finetune --heldout``), run unless kept in ``work``."""
    out = work / name
    summary = out / "finetune.json"
    if not summary.is_file() or "heldout" not in json.loads(summary.read_text()):
        cmd = [sys.executable, "-m", "pacp_cli", "finetune", "--frames", str(args.video),
               "--num-frames", str(args.adapt_frames), "--out", str(out), "--adapt", sets,
               "--budget-s", str(budget), "--threads", "1", "--lut-points", str(args.lut_points),
               "--heldout", str(heldout), "--heldout-frames", str(count), "--heldout-lmbdas", str(args.lmbdas),
               "--over", *map(str, SERVED)]
        log("run: " + " ".join(cmd[2:]))
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=REPO)
        log(f"{name}: done in {time.perf_counter() - t0:.0f} s")
    return json.loads(summary.read_text())


def evaluate_models(name: str, checkpoint: Path | None, images, lmbdas_n: int, work: Path, classical=()) -> dict:
    """Per-image points and mean curves of one model (and the classical codecs given) on ``images``, cached."""
    cache = work / f"eval_{name}.json"
    if cache.is_file():
        return json.loads(cache.read_text())
    from pacp_codec.codec import Codec
    from pacp_codec.fileio import atomic_write_text
    from pacp_eval.codecs import select
    from pacp_eval.evaluate import default_lmbdas, evaluate, mean_curves

    codec = Codec.from_checkpoint(checkpoint, "fp32") if checkpoint is not None or not classical else None
    lmbdas = default_lmbdas(codec, lmbdas_n) if codec is not None else []
    t0 = time.perf_counter()
    ev = evaluate(images, select(list(classical)) if classical else [], codec, lmbdas)
    result = {"model_id": codec.model_id.hex() if codec else None, "lmbdas": lmbdas,
              "curves": mean_curves(ev.points), "points": ev.points, "seconds": time.perf_counter() - t0}
    atomic_write_text(cache, json.dumps(result) + "\n")
    log(f"evaluated {name} in {result['seconds']:.0f} s")
    return result


def gaps(test: list[dict], anchor: list[dict], metric: str, bpps=GAP_BPPS) -> dict:
    """Quality of ``test`` minus ``anchor`` at each rate inside both curves (linear in log bpp)."""
    out = {}
    for b in bpps:
        vals = []
        for c in (test, anchor):
            xs = [math.log(p["bpp"]) for p in sorted(c, key=lambda p: p["bpp"])]
            ys = [p[metric] for p in sorted(c, key=lambda p: p["bpp"])]
            vals.append(float(np.interp(math.log(b), xs, ys)) if xs[0] <= math.log(b) <= xs[-1] else math.nan)
        out[str(b)] = vals[0] - vals[1] if all(map(math.isfinite, vals)) else None
    return out


def kodak_base_points(rd_path: Path, model_hex: str, lmbdas: list[float], names: list[str]) -> list[dict] | None:
    """The base's per-image Kodak points from results/kodak/rd.json, if it was measured with this model at these λ."""
    if not rd_path.is_file():
        return None
    rd = json.loads(rd_path.read_text())
    mae = rd.get("codecs", {}).get("mae", {})
    if rd.get("checkpoint", {}).get("model_id") != model_hex or rd.get("settings", {}).get("lmbdas") != lmbdas:
        return None
    points = [p for p in mae.get("points", []) if p["image"] in names]
    return points if len(points) == len(names) * len(lmbdas) else None


def check_update(name: str, work: Path, base_model) -> None:
    """The run's update applied to the base (the shipped model, its context tables) gives its adapted model (the
    same model id)."""
    from pacp_codec.checkpoint import load_model, model_id
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.context import context_path
    from pacp_codec.context_file import load_tables
    from pacp_codec.update import apply_update, read_update

    tables = context_path(DEFAULT_CHECKPOINT)
    applied = apply_update(base_model, read_update(work / name / "update.pacpu"),
                           load_tables(tables) if tables.is_file() else None)
    adapted, _ = load_model(work / name / "model.safetensors")
    if model_id(applied) != model_id(adapted):
        raise RuntimeError(f"{name}: the update does not give the adapted model")


def run_row(sets: str, budget: float, summary: dict, classical: dict, pixels: int) -> dict:
    """One run's row of experiment.json: what ``pacp finetune --heldout`` reported, and the run against JPEG and
    WebP (gross, and net of the update over each of :data:`SERVED` frames for JPEG)."""
    held = summary["heldout"]
    c, jpeg_c, webp_c = held["adapted"], classical["jpeg"], classical["webp"]
    metrics = [m for m in METRICS if m in held["vs_base"]]
    bits = 8 * summary["update_bytes"]
    return {
        "sets": sets, "budget_s": budget, "steps": summary["steps"], "train_s": summary["train_s"],
        "s_per_step": summary["s_per_step"], "adapted_weights": summary["adapted_weights"],
        "changed_weights": summary["changed_weights"], "update_bytes": summary["update_bytes"],
        "update_symbol_entropy_bytes": summary["update_symbol_entropy_bytes"],
        "update_bpp_one_frame": bits / pixels, "model_id": summary["adapted_model_id"],
        "update_applied_gives_model": True, "curve": c,
        "vs_base": held["vs_base"], "net_vs_base": held["net_vs_base"], "break_even_frames": held["break_even_frames"],
        "vs_jpeg": {m: bd(jpeg_c, c, m) for m in metrics},
        "vs_webp": {m: bd(webp_c, c, m) for m in metrics},
        "net_vs_jpeg": {str(n): {m: bd(jpeg_c, c, m, bits / (n * pixels)) for m in metrics} for n in SERVED},
        "psnr_gap_to_jpeg_db": gaps(c, jpeg_c, "psnr"), "ms_ssim_gap_to_jpeg_db": gaps(c, jpeg_c, "ms_ssim_db"),
    }


def kodak_check(args, head: str, base_model, work: Path) -> dict:
    """The headline adapted model against the base on Kodak (the base's points from results/kodak/rd.json
    when it was measured with the same model, λ and images)."""
    from pacp_codec.checkpoint import model_id
    from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec
    from pacp_eval.data import load_eval_images
    from pacp_eval.evaluate import default_lmbdas, mean_curves

    kimages, _ = load_eval_images(args.kodak, limit=args.kodak_limit)
    names = [im.name for im in kimages]
    lmbdas = default_lmbdas(Codec.from_checkpoint(DEFAULT_CHECKPOINT, "fp32"), args.lmbdas)
    base_points = kodak_base_points(REPO / "results" / "kodak" / "rd.json", model_id(base_model).hex(), lmbdas, names)
    if base_points is not None:
        kb = mean_curves(base_points)["mae"]
        base_source = "results/kodak/rd.json (same model id and λ, same images)"
    else:
        kb = evaluate_models(f"kodak{len(names)}_base", DEFAULT_CHECKPOINT, kimages, args.lmbdas, work)["curves"]["mae"]
        base_source = "measured here"
    ka = evaluate_models(f"kodak{len(names)}_{head}", work / head / "model.safetensors", kimages, args.lmbdas,
                         work)["curves"]["mae"]
    kodak = {"images": names, "base_points_from": base_source, "base": kb, "adapted": ka, "model": head,
             "vs_base": {m: bd(kb, ka, m) for m in METRICS}}
    log(f"Kodak ({len(names)} images): {head} vs base BD-PSNR {kodak['vs_base']['psnr']['bd_quality']:+.3f} dB")
    return kodak


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from pacp_codec.checkpoint import load_model, model_id
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import atomic_write_text, recorded_path, recorded_paths
    from pacp_eval.data import load_eval_images

    runs = QUICK_RUNS if args.quick else [r for r in RUNS if not args.only or r[0] in args.only]
    if not runs:
        raise ConfigError(f"--only names none of the runs ({', '.join(r[0] for r in RUNS)})")
    work, t_start = args.work, time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    frames = cut_eval_frames(args.video, work / "eval_frames", args.eval_start, args.eval_every)
    images, _ = load_eval_images(work / "eval_frames", limit=2 if args.quick else None)
    h, w = images[0].array.shape[:2]
    log(f"{len(images)} unseen frames ({frames[0]}, {frames[1]}, ..., every {args.eval_every}), {w}x{h}")
    base_model, _ = load_model(DEFAULT_CHECKPOINT)
    classical = evaluate_models("classical", None, images, 0, work, classical=("jpeg", "webp"))["curves"]
    results, held = {}, None
    for name, sets, budget in runs:
        summary = finetune_run(name, sets, budget, args, work, work / "eval_frames", len(images))
        check_update(name, work, base_model)
        results[name], held = run_row(sets, budget, summary, classical, h * w), summary["heldout"]
        g, n250 = results[name]["vs_base"]["psnr"], results[name]["net_vs_base"]["250"]["psnr"]
        log(f"{name}: {summary['steps']} steps, update {summary['update_bytes']} B; vs base BD-PSNR "
            f"{g['bd_quality']:+.3f} dB (BD-rate {g['bd_rate']:+.2f} %), net of 250 frames "
            f"{n250['bd_quality']:+.3f} dB ({n250['bd_rate']:+.2f} %)")
    head = HEADLINE if HEADLINE in results else runs[0][0]
    use_kodak = args.kodak.is_dir() and head in results and not args.skip_kodak
    base_c, jpeg_c, webp_c = held["base"], classical["jpeg"], classical["webp"]
    record = {
        "format": "pacp-rsu-experiment", "version": 2, "created": time.strftime("%Y-%m-%d %H:%M:%S"),
        "video": recorded_path(args.video), "frame_size": [w, h],
        "adaptation_frames": list(range(args.adapt_frames)), "eval_frames": frames[: len(images)],
        "lmbdas": held["lmbdas"], "threads": 1, "cpu": _cpu(),
        "base_model_id": model_id(base_model).hex(), "base": base_c, "jpeg": jpeg_c, "webp": webp_c,
        "base_vs_jpeg": {m: bd(jpeg_c, base_c, m) for m in METRICS},
        "base_vs_webp": {m: bd(webp_c, base_c, m) for m in METRICS},
        "base_psnr_gap_to_jpeg_db": gaps(base_c, jpeg_c, "psnr"),
        "base_ms_ssim_gap_to_jpeg_db": gaps(base_c, jpeg_c, "ms_ssim_db"),
        "served_frames": list(SERVED), "runs": results,
        "kodak": kodak_check(args, head, base_model, work) if use_kodak else None,
        "paper_claim": PAPER_CLAIM, "definitions": DEFINITIONS,
        # the runs and evaluations already in --work are read, not repeated: see each run's train_s and the
        # evaluations' seconds in --work/eval_*.json for what they cost
        "wall_s_this_invocation": time.perf_counter() - t_start, "command": recorded_paths(sys.argv),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "experiment.json", json.dumps(json_safe(record), indent=1) + "\n")
    log(f"wrote {args.out / 'experiment.json'}")
    print(tables(json_safe(record)))
    return 0


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def _f(x, fmt: str) -> str:
    return "n/a" if x is None else format(x, fmt)


def tables(r: dict) -> str:
    """The Markdown tables of docs/rsu_finetuning.md."""
    lines = ["| run | sets | budget | steps | s/step | changed weights | update | update bpp (1 frame) | "
             "BD-PSNR vs base | BD-rate vs base | net 25 | net 100 | net 250 (BD-PSNR / BD-rate) | break-even frames |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in r["runs"].items():
        g = row["vs_base"]["psnr"]
        nets = [row["net_vs_base"][str(n)]["psnr"] for n in r["served_frames"]]
        lines.append(
            f"| {name} | {row['sets']} | {row['budget_s']} s | {row['steps']} | {row['s_per_step']:.2f} | "
            f"{row['changed_weights']:,} of {row['adapted_weights']:,} | {row['update_bytes']:,} B | "
            f"{row['update_bpp_one_frame']:.4f} | {_f(g['bd_quality'], '+.3f')} dB | {_f(g['bd_rate'], '+.2f')} % | "
            + " | ".join(f"{_f(n['bd_quality'], '+.3f')} dB / {_f(n['bd_rate'], '+.2f')} %" for n in nets)
            + f" | {_f(row['break_even_frames']['psnr'], '.1f')} |")
    lines += ["", "| run | MS-SSIM: BD vs base | net 250 | vs JPEG BD-PSNR / BD-rate | vs JPEG BD-MS-SSIM / BD-rate | "
              "net 250 vs JPEG (PSNR) | vs WebP BD-PSNR / BD-rate |", "|---|---|---|---|---|---|---|"]
    rows = [("base", None)] + list(r["runs"].items())
    for name, row in rows:
        if row is None:
            vj, vw = r["base_vs_jpeg"], r["base_vs_webp"]
            lines.append(f"| base | - | - | {_f(vj['psnr']['bd_quality'], '+.3f')} dB / {_f(vj['psnr']['bd_rate'], '+.2f')} % | "
                         f"{_f(vj['ms_ssim_db']['bd_quality'], '+.3f')} dB / {_f(vj['ms_ssim_db']['bd_rate'], '+.2f')} % | - | "
                         f"{_f(vw['psnr']['bd_quality'], '+.3f')} dB / {_f(vw['psnr']['bd_rate'], '+.2f')} % |")
            continue
        m, n = row["vs_base"]["ms_ssim_db"], row["net_vs_base"]["250"]["ms_ssim_db"]
        vj, vw, nj = row["vs_jpeg"], row["vs_webp"], row["net_vs_jpeg"]["250"]["psnr"]
        lines.append(f"| {name} | {_f(m['bd_quality'], '+.3f')} dB / {_f(m['bd_rate'], '+.2f')} % | "
                     f"{_f(n['bd_quality'], '+.3f')} dB / {_f(n['bd_rate'], '+.2f')} % | "
                     f"{_f(vj['psnr']['bd_quality'], '+.3f')} dB / {_f(vj['psnr']['bd_rate'], '+.2f')} % | "
                     f"{_f(vj['ms_ssim_db']['bd_quality'], '+.3f')} dB / {_f(vj['ms_ssim_db']['bd_rate'], '+.2f')} % | "
                     f"{_f(nj['bd_quality'], '+.3f')} dB / {_f(nj['bd_rate'], '+.2f')} % | "
                     f"{_f(vw['psnr']['bd_quality'], '+.3f')} dB / {_f(vw['psnr']['bd_rate'], '+.2f')} % |")
    bpps = list(r["base_psnr_gap_to_jpeg_db"])
    lines += ["", "| PSNR / MS-SSIM (dB) over JPEG at | " + " | ".join(f"{b} bpp" for b in bpps) + " |",
              "|---|" + "---|" * len(bpps)]
    lines.append("| base | " + " | ".join(f"{_f(r['base_psnr_gap_to_jpeg_db'][b], '+.2f')} / "
                                          f"{_f(r['base_ms_ssim_gap_to_jpeg_db'][b], '+.2f')}" for b in bpps) + " |")
    for name, row in r["runs"].items():
        lines.append(f"| {name} | " + " | ".join(f"{_f(row['psnr_gap_to_jpeg_db'][b], '+.2f')} / "
                                               f"{_f(row['ms_ssim_gap_to_jpeg_db'][b], '+.2f')}" for b in bpps) + " |")
    lines.append("| paper (fine-tuned PACP) | PSNR +2 to +5 dB at every rate; MS-SSIM >= +1 dB at high rates |")
    lines += ["", "| λ | base bpp / PSNR / MS-SSIM dB | " + " | ".join(r["runs"]) + " |",
              "|---|---|" + "---|" * len(r["runs"])]
    for i, pt in enumerate(r["base"]):
        cells = [f"{row['curve'][i]['bpp']:.4f} / {row['curve'][i]['psnr']:.2f} / {row['curve'][i]['ms_ssim_db']:.2f}"
                 for row in r["runs"].values()]
        lines.append(f"| {pt['param']:.4g} | {pt['bpp']:.4f} / {pt['psnr']:.2f} / {pt['ms_ssim_db']:.2f} | "
                     + " | ".join(cells) + " |")
    if r["kodak"]:
        k = r["kodak"]
        lines += ["", f"Kodak ({len(k['images'])} images), {k['model']} vs base: BD-PSNR "
                      f"{_f(k['vs_base']['psnr']['bd_quality'], '+.3f')} dB (BD-rate {_f(k['vs_base']['psnr']['bd_rate'], '+.2f')} %), "
                      f"BD-MS-SSIM {_f(k['vs_base']['ms_ssim_db']['bd_quality'], '+.3f')} dB "
                      f"(BD-rate {_f(k['vs_base']['ms_ssim_db']['bd_rate'], '+.2f')} %); base from {k['base_points_from']}"]
    lines.append(f"\nwall time of this invocation {r['wall_s_this_invocation'] / 60:.1f} min")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded("rsu_experiment", main))
