#!/usr/bin/env python
"""Wall time of the ``pacp`` command from a cold process, against the goals of issue #34; prints its figures.

    .venv/bin/python scripts/bench_cli.py [--image IMG] [--kodak DIR] [--lmbda L] [--repeats N] [--batch-repeats N]

* ``pacp encode IMG OUT.pacp`` and ``pacp decode OUT.pacp OUT.png`` of one
  768x512 image (default: Kodak kodim01 when ../shared/data is present, else
  a sample upscaled to 768x512), each a fresh process, median of
  ``--repeats`` runs; goal: at most 4 s each;
* the 24 Kodak images (``--kodak``, default ../shared/data/kodak; without it,
  24 copies of the one image) encoded in one ``pacp encode`` call and decoded
  in one ``pacp decode`` call, median of ``--batch-repeats`` runs; goal: at
  most 15 s each;
* ``pacp info`` and ``pacp --help``, which import no torch.

Each figure is the median wall time, with the median CPU time (user + system,
of the process and its range-decoder children) beside it: on a shared machine
the wall time grows with the load, which is printed before and after. The
last line is the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_codec import KODIM01, load_768x512  # noqa: E402  (the same test image as the codec's benchmark)

REPO = Path(__file__).resolve().parents[1]
#: the installed ``pacp`` command beside this interpreter, as a user runs it
PACP = [str(Path(sys.executable).with_name("pacp"))] if Path(sys.executable).with_name("pacp").is_file() \
    else [sys.executable, "-m", "pacp_cli"]
ONE_IMAGE_GOAL_S = 4.0
BATCH_GOAL_S = 15.0
BATCH_SIZE = 24


def timed_runs(args: list[str], repeats: int) -> dict:
    """Median wall and CPU seconds of ``pacp ARGS`` over ``repeats`` fresh processes (each must succeed)."""
    walls, cpus = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        proc = subprocess.run([*PACP, *args], capture_output=True, text=True, cwd=REPO)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        if proc.returncode != 0:
            raise SystemExit(f"pacp {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()}")
    return {"wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus), "walls_s": walls}


def batch_inputs(kodak: Path, image: Path, folder: Path) -> tuple[list[Path], str]:
    """The 24 images of the batch figures, and what they are."""
    files = sorted(kodak.glob("kodim*.png")) if kodak.is_dir() else []
    if len(files) == BATCH_SIZE:
        return files, f"the {BATCH_SIZE} Kodak images ({kodak})"
    folder.mkdir()
    copies = [folder / f"img{k:02d}.png" for k in range(1, BATCH_SIZE + 1)]
    for copy in copies:
        copy.write_bytes(image.read_bytes())
    return copies, f"{BATCH_SIZE} copies of {image.name} (no Kodak folder at {kodak})"


def line(name: str, figure: dict, goal_s: float | None = None) -> str:
    text = f"  {name:<44} {figure['wall_s']:6.2f} s wall (CPU {figure['cpu_s']:5.2f} s)"
    if goal_s is not None:
        text += f"   goal ≤ {goal_s:g} s: {'met' if figure['wall_s'] <= goal_s else 'NOT met'}"
    return text


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image", help="768x512 test image (default: kodim01 or a sample)")
    p.add_argument("--kodak", type=Path, default=KODIM01.parent, help="folder of the 24 Kodak images")
    p.add_argument("--lmbda", default="0.01", help="λ of every encode (default 0.01)")
    p.add_argument("--repeats", type=int, default=5, help="cold runs of each one-image command (default 5)")
    p.add_argument("--batch-repeats", type=int, default=3, help="runs of each 24-image call (default 3)")
    args = p.parse_args()

    with tempfile.TemporaryDirectory(prefix="bench_cli.") as tmp:
        tmp = Path(tmp)
        if args.image or KODIM01.is_file():
            image = Path(args.image or KODIM01)
            label = image.name
        else:
            from PIL import Image

            image = tmp / "sample_768x512.png"
            Image.fromarray(load_768x512(None)).save(image)
            label = "a sample, upscaled"
        coded, decoded = tmp / "one.pacp", tmp / "one.png"
        batch, batch_label = batch_inputs(args.kodak, image, tmp / "batch_in")
        load_before = os.getloadavg()[0]
        figures = {
            "encode_one": timed_runs(["encode", str(image), str(coded), "--lmbda", args.lmbda], args.repeats),
            "decode_one": timed_runs(["decode", str(coded), str(decoded)], args.repeats),
            "info": timed_runs(["info", str(coded)], args.repeats),
            "help": timed_runs(["--help"], args.repeats),
            "encode_batch": timed_runs(["encode", *map(str, batch), str(tmp / "batch_pacp"), "--lmbda", args.lmbda],
                                       args.batch_repeats),
            "decode_batch": timed_runs(["decode", str(tmp / "batch_pacp"), str(tmp / "batch_png")], args.batch_repeats),
        }
        load_after = os.getloadavg()[0]
    print(f"pacp from a cold process ({os.cpu_count()} CPUs; 1-minute load average {load_before:.2f} before, "
          f"{load_after:.2f} after), λ={args.lmbda}, median of {args.repeats} runs "
          f"({args.batch_repeats} for the batches):")
    print(line(f"encode one image ({label})", figures["encode_one"], ONE_IMAGE_GOAL_S))
    print(line("decode one image", figures["decode_one"], ONE_IMAGE_GOAL_S))
    print(line("info", figures["info"]))
    print(line("--help", figures["help"]))
    print(f"  batches: {batch_label}")
    print(line(f"encode {BATCH_SIZE} images in one call", figures["encode_batch"], BATCH_GOAL_S))
    print(line(f"decode {BATCH_SIZE} files in one call", figures["decode_batch"], BATCH_GOAL_S))
    print(json.dumps({"load_before": load_before, "load_after": load_after, "image": label, "batch": batch_label,
                      **figures}))


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main, malloc=False))
