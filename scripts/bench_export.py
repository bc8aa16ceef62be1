#!/usr/bin/env python
"""Speed of the exported codec (``pacp export``) against the eager model, in one run; prints its figures.

    .venv/bin/python scripts/bench_export.py [--export DIR] [--image IMG] [--repeats N] [--threads N]

One 768x512 image (default: Kodak kodim01 when ../shared/data is present,
else a bundled sample resized to 768x512, as in bench_codec.py) is encoded and decoded, median of
``--repeats`` runs after a warm-up, by

* ``eager``: :class:`~pacp_codec.codec.Codec` in fp32 (what ``pacp encode/decode
  --precision fp32`` run);
* ``torchscript`` and ``pt2``: the export's standalone code
  (``standalone_encode.encode`` / ``standalone_decode.decode``, loaded in this
  process) with the TorchScript modules or the ``torch.export`` programs.

Each path is the whole codec: transforms, tables, range coding, and for
decoding the forked, re-encoding-checked range decoder. The transforms alone
(analysis, synthesis) are timed too, and so is loading each kind of module.
The files and pixels of the three are compared (they must be identical), and
the export's size on disk is given by kind of file. Without ``--export`` the
shipped model is exported to a temporary folder first (its time is printed).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_codec import KODIM01, load_768x512, median_time  # noqa: E402  (the codec benchmark's test image and timer)

warnings.filterwarnings("ignore")


def folder_sizes(folder: Path) -> dict[str, int]:
    kinds = {"TorchScript (*.pt)": "*.pt", "torch.export (*.pt2)": "*.pt2", "entropy model (*.npz)": "*.npz",
             "scripts and manifest": "*.py"}
    sizes = {kind: sum(p.stat().st_size for p in folder.glob(pattern)) for kind, pattern in kinds.items()}
    sizes["scripts and manifest"] += (folder / "MANIFEST.json").stat().st_size
    sizes["total"] = sum(p.stat().st_size for p in folder.iterdir() if p.is_file())
    return sizes


def cold_runs(folder: Path, image: np.ndarray, lmbda: float, repeats: int, threads: int, tmp: Path) -> None:
    """Wall time of one encode and one decode as the user runs them: a fresh process each, imports and loading included."""
    import os
    import subprocess

    from PIL import Image

    Image.fromarray(image).save(tmp / "image.png")
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    pacp = [sys.executable, "-m", "pacp_cli"]
    commands = {
        "pacp encode --precision fp32": [*pacp, "encode", "image.png", "a.pacp", "--lmbda", repr(lmbda), "--precision", "fp32"],
        "pacp decode --precision fp32": [*pacp, "decode", "a.pacp", "a.png", "--precision", "fp32"],
    }
    for kind in ("torchscript", "pt2"):
        commands[f"standalone_encode.py ({kind})"] = [sys.executable, str(folder / "standalone_encode.py"), "image.png",
                                                    f"{kind}.pacp", "--lmbda", repr(lmbda), "--modules", kind]
        commands[f"standalone_decode.py ({kind})"] = [sys.executable, str(folder / "standalone_decode.py"), "a.pacp",
                                                    f"{kind}.png", "--modules", kind]
    commands = {"python -c 'import torch' (the floor)": [sys.executable, "-c", "import torch"], **commands}
    print(f"\none image as a fresh process (wall, median of {repeats} rounds, the commands in turn in each; "
          f"OMP_NUM_THREADS={threads}):")
    times = {name: [] for name in commands}
    for _ in range(repeats):  # in turn, so that the machine's load changing over the run weighs on all alike
        for name, command in commands.items():
            t = time.perf_counter()
            subprocess.run(command, cwd=tmp, env=env, check=True, capture_output=True)
            times[name].append(time.perf_counter() - t)
    for name, runs in times.items():
        print(f"  {name:38s} {statistics.median(runs):6.2f} s")
    same = all((tmp / f"{k}.pacp").read_bytes() == (tmp / "a.pacp").read_bytes() for k in ("torchscript", "pt2"))
    pixels = [np.asarray(Image.open(tmp / f"{k}.png")) for k in ("a", "torchscript", "pt2")]
    same = same and all(np.array_equal(pixels[0], p) for p in pixels[1:])
    print(f"  files and images of the commands: {'identical' if same else 'DIFFERENT'}")


def main() -> int:
    import os

    import torch

    from pacp_codec.codec import Codec
    from pacp_codec.export import export_checkpoint, load_scripts
    from pacp_codec.runtime import torch_threads

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--export", help="an export folder (default: export the shipped model to a temporary folder)")
    p.add_argument("--image", help="the image (default: kodim01, else a sample resized to 768x512)")
    p.add_argument("--lmbda", type=float, default=0.01)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=1, help="PyTorch threads (default 1)")
    p.add_argument("--cold", type=int, default=3, metavar="N",
                   help="also time each command as a fresh process, median of N runs (default 3; 0: not)")
    args = p.parse_args()

    image = load_768x512(args.image)
    name = args.image or ("shared/data/kodak/kodim01.png" if KODIM01.is_file() else "samples/dashcam_000.png resized to 768x512")
    h, w = image.shape[:2]
    print(f"image: {name} ({w}x{h}), λ={args.lmbda:g}, {args.threads} PyTorch thread(s), median of {args.repeats} runs; "
          f"torch {torch.__version__}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp, torch_threads(args.threads):
        folder = Path(args.export) if args.export else Path(tmp) / "export"
        if not args.export:
            t = time.perf_counter()
            export_checkpoint(None, folder)
            print(f"pacp export of the shipped model: {time.perf_counter() - t:.1f} s")
        decode, encode = load_scripts(folder)

        codec = Codec.from_checkpoint(precision="fp32")
        lmbda = codec.check_lmbda(args.lmbda)
        x = torch.from_numpy(image).permute(2, 0, 1)[None].float().div(255).contiguous(memory_format=torch.channels_last)
        lmbda_t = torch.tensor([lmbda], dtype=torch.float32)
        reference = codec.compress(image, lmbda)
        pixels = codec.decompress(reference)
        with torch.no_grad():
            y_hat = torch.round(codec.model.analysis(x, lmbda)[0])

        rows = {}
        with torch.no_grad():
            rows["eager"] = {
                "load": median_time(lambda: Codec.from_checkpoint(precision="fp32"), 1),
                "analysis": median_time(lambda: codec.model.analysis(x, lmbda), args.repeats),
                "synthesis": median_time(lambda: codec.model.synthesis(y_hat.contiguous(memory_format=torch.channels_last), lmbda), args.repeats),
                "encode": median_time(lambda: codec.compress(image, lmbda), args.repeats),
                "decode": median_time(lambda: codec.decompress(reference), args.repeats),
                "same": "reference",
            }
            for kind in ("torchscript", "pt2"):
                t = time.perf_counter()
                encoder = decode.Export(folder, ("analysis",), kind)
                decoder = decode.Export(folder, ("latent_gain", "synthesis"), kind)
                load = time.perf_counter() - t
                data = encode.encode(encoder, image, lmbda)
                same = data == reference and np.array_equal(decode.decode(decoder, reference), pixels)
                rows[kind] = {
                    "load": load,
                    "analysis": median_time(lambda: encoder.modules["analysis"](x, lmbda_t), args.repeats),
                    "synthesis": median_time(lambda: decoder.modules["synthesis"](y_hat, lmbda_t), args.repeats),
                    "encode": median_time(lambda: encode.encode(encoder, image, lmbda), args.repeats),
                    "decode": median_time(lambda: decode.decode(decoder, reference), args.repeats),
                    "same": "identical bytes and pixels" if same else "DIFFERENT",
                }
        print(f"\n{'':12s} {'load':>8s} {'analysis':>9s} {'synthesis':>9s} {'encode':>8s} {'decode':>8s}  vs eager")
        for kind, r in rows.items():
            print(f"{kind:12s} {r['load']:7.2f}s {1e3 * r['analysis']:7.0f}ms {1e3 * r['synthesis']:7.0f}ms "
                  f"{1e3 * r['encode']:6.0f}ms {1e3 * r['decode']:6.0f}ms  {r['same']}")
        print(f"\nfile: {len(reference)} bytes ({8 * len(reference) / (h * w):.4f} bpp)")
        if args.cold:
            cold_runs(folder, image, lmbda, args.cold, args.threads, Path(tmp))
        print("export on disk:")
        for kind, size in folder_sizes(folder).items():
            print(f"  {kind:24s} {size / 1e6:7.2f} MB")
        return 0 if all(r["same"] != "DIFFERENT" for r in rows.values()) else 1


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
