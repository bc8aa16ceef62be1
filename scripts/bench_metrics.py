#!/usr/bin/env python
"""Speed of the quality metrics on large images, before and after :func:`pacp_codec.runtime.keep_in_heap`; prints its figures.

    .venv/bin/python scripts/bench_metrics.py [--repeats 3] [--sweep webp]

Two images: a Kodak-size one (kodim01, 768x512) and a CLIC-size one (2048x1507:
CID22 val 1025469.png, 512x512, upscaled with Lanczos; both fall back to the
bundled dash-camera sample upscaled when ../shared/data is absent), each
against its JPEG (Pillow, quality 40). For each image, in a fresh process per
setting, it times PSNR and MS-SSIM (:mod:`pacp_codec.metrics`; one warm-up
call, then the median wall time, and the user / system CPU time and minor page
faults per call), and one image of ``pacp eval --codecs webp`` (the sweep of
10 qualities: encodes, decodes and both metrics per point,
:func:`pacp_eval.evaluate.evaluate`), in two settings:

* ``before``: the allocator as ``pacp`` set it until now (``tune_malloc``:
  mmap threshold 32 MiB, trim threshold 256 MiB), the metrics not asking for
  more;
* ``after``: as ``pacp`` runs now: the metrics raise the thresholds to their
  working set (:func:`~pacp_codec.metrics._reuse_heap`).

The metric values of both settings are printed in full and must be equal (the
script fails otherwise): the allocator changes the time, never the numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
IMAGES = {
    "kodak-size 768x512": (DATA / "kodak" / "kodim01.png", (768, 512)),
    "CLIC-size 2048x1507": (DATA / "cid22" / "val" / "1025469.png", (2048, 1507)),
}
SAMPLE = REPO / "samples" / "dashcam_000.png"

CHILD = r"""
import io, json, resource, statistics, sys, time, warnings
warnings.filterwarnings("ignore")
import numpy as np, torch
from PIL import Image
torch.set_num_threads(1)
from pacp_codec.runtime import tune_malloc
assert tune_malloc()
import pacp_codec.metrics as metrics
if sys.argv[1] == "before":
    metrics.keep_in_heap = lambda *a: False
path, w, h, repeats, sweep = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), sys.argv[6]
with Image.open(path) as im:
    ref = np.asarray(im.convert("RGB").resize((w, h), Image.LANCZOS))
buf = io.BytesIO()
Image.fromarray(ref).save(buf, format="JPEG", quality=40)
test = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))

def cost(fn, n):
    value = fn()
    walls = []
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    for _ in range(n):
        t = time.perf_counter(); fn(); walls.append(time.perf_counter() - t)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return {"value": value, "wall_s": statistics.median(walls), "user_s": (r1.ru_utime - r0.ru_utime) / n,
            "system_s": (r1.ru_stime - r0.ru_stime) / n, "minor_faults": (r1.ru_minflt - r0.ru_minflt) / n}

out = {"psnr": cost(lambda: metrics.psnr(ref, test), repeats), "ms_ssim": cost(lambda: metrics.ms_ssim(ref, test), repeats)}
if sweep:
    from pacp_eval.codecs import select
    from pacp_eval.data import EvalImage
    from pacp_eval.evaluate import evaluate
    ev = None
    def run():
        global ev
        ev = evaluate([EvalImage("image", ref)], select([sweep]))
        return [(p["psnr"], p["ms_ssim"]) for p in ev.points]
    out["sweep"] = cost(run, 1)
    out["sweep"]["codec_s"] = sum(p["encode_s"] + p["decode_s"] for p in ev.points)
print(json.dumps(out))
"""


def measure(setting: str, path: Path, size: tuple[int, int], repeats: int, sweep: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, setting, str(path), str(size[0]), str(size[1]), str(repeats), sweep],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}")
    return json.loads(proc.stdout.splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="timed calls of each metric after a warm-up (default 3)")
    p.add_argument("--sweep", default="webp", help="classical codec of the one-image evaluation ('' to skip; default webp)")
    args = p.parse_args(argv)
    print(f"{'image':<20} {'setting':<7} {'metric':<8} {'wall s':>7} {'user s':>7} {'sys s':>7} {'faults':>9}  value")
    for label, (path, size) in IMAGES.items():
        if not path.is_file():
            label, path = f"{label} (sample upscaled)", SAMPLE
        results = {s: measure(s, path, size, args.repeats, args.sweep) for s in ("before", "after")}
        for setting, res in results.items():
            for metric, m in res.items():
                extra = f"  (codec encode+decode {m['codec_s']:.2f} s)" if metric == "sweep" else ""
                value = "per-point PSNR, MS-SSIM" if metric == "sweep" else repr(m["value"])
                print(f"{label:<20} {setting:<7} {metric:<8} {m['wall_s']:>7.3f} {m['user_s']:>7.3f} "
                      f"{m['system_s']:>7.3f} {m['minor_faults']:>9.0f}  {value}{extra}")
        for metric in results["before"]:
            if results["before"][metric]["value"] != results["after"][metric]["value"]:
                print(f"{label}: {metric} differs between the settings", file=sys.stderr)
                return 1
        print(f"{label}: values identical in both settings; MS-SSIM wall "
              f"{results['before']['ms_ssim']['wall_s'] / results['after']['ms_ssim']['wall_s']:.2f}x faster after")
    return 0


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
