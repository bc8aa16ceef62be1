#!/usr/bin/env python
"""Speed and memory of the codec, and training throughput; prints its figures.

    .venv/bin/python scripts/bench_codec.py [--image IMG] [--checkpoint CKPT] [--threads N] [--train-config CFG] [--train-data DIR]

* encode/decode time of one 768x512 image (default: Kodak kodim01 when
  ../shared/data is present, else a sample upscaled to 768x512) for the MAE,
  Pillow JPEG (quality 75) and CompressAI's bmshj2018_factorized(quality=3)
  (untrained weights: the same cost as trained ones), median of several runs,
  the MAE's minor page faults and system time per encode and decode, and
  its decoder's stages timed one by one, each with the shipped causal-context
  coder (version-3 files) and with the factorized bottleneck of the same
  weights (version 2), in the same run; all of it first with glibc's
  malloc as it comes, then with the settings the ``pacp`` command runs with
  (:func:`pacp_codec.runtime.tune_malloc`);
* peak resident memory of a fresh process that encodes and decodes a
  2048x1536 image with those settings (the limit set for the project is
  3 GB), and of its range decoder's child processes (the largest, and all
  processes together);
* training steps per second at the last phase of ``--train-config`` (default:
  configs/default.yaml, whose last phase trains the shipped model's
  architecture, N = 128) and the share of step time spent outside the
  model's forward/backward/optimiser step.

The MAE and its training are timed in each precision of ``--precisions``
(default fp32 and bf16; :mod:`pacp_codec.precision`).
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from pacp_codec.precision import PRECISIONS
from pacp_codec.runtime import tune_malloc

REPO = Path(__file__).resolve().parents[1]
KODIM01 = REPO.parent / "shared" / "data" / "kodak" / "kodim01.png"
warnings.filterwarnings("ignore")


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def kernel_cost(fn, repeats: int) -> dict:
    """Minor page faults and system CPU time per call of ``fn`` (this process only), after a warm-up call."""
    import resource

    fn()
    before = resource.getrusage(resource.RUSAGE_SELF)
    for _ in range(repeats):
        fn()
    after = resource.getrusage(resource.RUSAGE_SELF)
    return {"minor_faults": (after.ru_minflt - before.ru_minflt) / repeats,
            "system_s": (after.ru_stime - before.ru_stime) / repeats}


def load_768x512(path: str | None) -> np.ndarray:
    from PIL import Image

    from pacp_codec.image import load_image

    if path:
        return load_image(path)
    if KODIM01.is_file():
        return load_image(KODIM01)
    img = Image.fromarray(load_image(REPO / "samples" / "dashcam_000.png")).resize((768, 512), Image.LANCZOS)
    return np.asarray(img)


def decode_stages(codec, data: bytes, repeats: int) -> dict:
    """Median time of each stage of ``Codec.decompress``, run one by one in this process.

    The stages of the decoder children (range decoding, the list -> int32
    copy, the re-encoding check) run here on the trusted streams just
    encoded; each figure is that of the slowest stream, as the streams run in
    parallel, one child each. In ``decompress`` the check overlaps the
    synthesis.
    """
    import torch

    from pacp_codec import bitstream
    from pacp_codec.isolated_coder import symbols_to_int32
    from pacp_codec.models import STRIDE

    header, streams = bitstream.unpack(data, STRIDE)
    model, eb = codec.model, codec.model.entropy_bottleneck
    size = header.latent_size(STRIDE)
    gain = model.latent_gain(header.lmbda)[0]
    if header.version == bitstream.VERSION:  # causal context: the plans hold the tables
        coder = model.context_coder.entropy_coder._coder
        indexes, tables = model.context_coder.keys(header.lmbda, size), ()
    else:
        indexes, tables = eb._indexes(size), eb.tables(gain)
        coder = eb.entropy_coder._coder  # CompressAI's own coder, in process
    values = [coder.decode_with_indexes(string, idx, *tables) for string, idx in zip(streams, indexes)]
    symbols = np.frombuffer(b"".join(map(symbols_to_int32, values)), dtype=np.int32)
    if header.version == bitstream.VERSION:  # the blocks' symbols in the latent's layout
        symbols = model.context_coder.decompress_then(streams, size, header.lmbda, lambda s: s.copy())
    y_hat = eb.latent(symbols, size, gain)[None]
    with torch.no_grad():
        synthesis = median_time(
            lambda: model.synthesis(y_hat.contiguous(memory_format=torch.channels_last), header.lmbda), repeats
        )

    def slowest_stream(stage) -> float:
        return max(median_time(lambda: stage(k), repeats) for k in range(len(streams)))

    return {
        "streams": len(streams),
        "range_decoding_s": slowest_stream(lambda k: coder.decode_with_indexes(streams[k], indexes[k], *tables)),
        "to_int32_s": slowest_stream(lambda k: symbols_to_int32(values[k])),
        "reencode_check_s": slowest_stream(lambda k: coder.encode_with_indexes(values[k], indexes[k], *tables)),
        "synthesis_s": synthesis,
    }


def bench_speed(image: np.ndarray, checkpoint: str | None, repeats: int, precisions: list[str]) -> dict:
    """Times JPEG, CompressAI's model and the MAE in each of ``precisions``
    (:mod:`pacp_codec.precision`), the MAE with its decoder's stages."""
    import torch
    from compressai.zoo import bmshj2018_factorized
    from PIL import Image

    from pacp_codec.codec import Codec
    from pacp_codec.image import pad_to_multiple, to_tensor

    results = {"image": f"{image.shape[1]}x{image.shape[0]}", "threads": torch.get_num_threads(), "mae": {}}
    variants = [(precision, coder) for precision in precisions for coder in ("context", "factorized")]
    for precision, coder in variants:
        codec = Codec.from_checkpoint(checkpoint, precision)
        if coder == "factorized":  # the same weights without their context tables: version-2 files
            codec = Codec(codec.model, codec.provenance, precision)
        elif codec.context is None:
            continue
        lmbda = (codec.lmbda_range[0] * codec.lmbda_range[1]) ** 0.5
        data = codec.compress(image, lmbda)
        results["mae"][f"{precision} {coder}"] = {
            "encode_s": median_time(lambda: codec.compress(image, lmbda), repeats),
            "decode_s": median_time(lambda: codec.decompress(data), repeats),
            "bpp": 8 * len(data) / (image.shape[0] * image.shape[1]),
            "encode_kernel": kernel_cost(lambda: codec.compress(image, lmbda), repeats),
            "decode_kernel": kernel_cost(lambda: codec.decompress(data), repeats),
            "stages": decode_stages(codec, data, repeats),
        }

    def jpeg_encode() -> bytes:
        buf = io.BytesIO()
        Image.fromarray(image).save(buf, format="JPEG", quality=75)
        return buf.getvalue()

    jpeg = jpeg_encode()
    results["jpeg_encode_s"] = median_time(jpeg_encode, repeats)
    results["jpeg_decode_s"] = median_time(lambda: np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB")), repeats)

    net = bmshj2018_factorized(quality=3, pretrained=False).eval()
    net.update(force=True)
    x, _ = pad_to_multiple(to_tensor(image), 64)
    with torch.no_grad():
        enc = net.compress(x)
        results["compressai_encode_s"] = median_time(lambda: net.compress(x), repeats)
        results["compressai_decode_s"] = median_time(lambda: net.decompress(enc["strings"], enc["shape"]), repeats)
    return results


MEMORY_CHILD = """
import gc, json, resource, sys, warnings
warnings.filterwarnings("ignore")
import numpy as np
from pacp_codec.runtime import tune_malloc
tune_malloc()  # as the pacp command runs
from pacp_codec.codec import Codec
codec = Codec.from_checkpoint(sys.argv[1] if sys.argv[1] != "-" else None)
rng = np.random.default_rng(0)
base = np.asarray(__import__("PIL.Image", fromlist=["Image"]).open(sys.argv[2]).convert("RGB").resize((2048, 1536)))
image = np.clip(base.astype(np.int16) + rng.integers(-3, 4, base.shape), 0, 255).astype(np.uint8)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
data = codec.compress(image, codec.lmbda_range[1])
after_encode = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
out = codec.decompress(data)
after_decode = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

def pss_MiB(pid):  # proportional set size: shared pages counted once across the processes
    with open(f"/proc/{pid}/smaps_rollup") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("Pss:")) / 1024

coders = [codec.model.entropy_bottleneck.entropy_coder] + ([codec.model.context_coder.entropy_coder] if codec.context else [])
children = [worker.pid for coder in coders for worker in coder._workers]
tree = pss_MiB("self") + sum(pss_MiB(pid) for pid in children)
del codec, out
gc.collect()  # ends (and reaps) the range decoder's child processes
decoder_child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(json.dumps({"rss_after_load_MiB": before / 1024, "peak_encode_MiB": after_encode / 1024,
                  "peak_decode_MiB": after_decode / 1024, "decoder_children": len(children),
                  "decoder_child_peak_MiB": decoder_child / 1024, "pss_all_after_decode_MiB": tree,
                  "bytes": len(data)}))
"""


def bench_memory(checkpoint: str | None, image_path: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", MEMORY_CHILD, checkpoint or "-", str(image_path)],
        capture_output=True, text=True, check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_training(config: Path, train_data: str | None, steps: int, precision: str) -> dict:
    from pacp_training.config import load_config
    from pacp_training.train import Trainer

    overrides = {"optim.max_steps": steps, "log.out": tempfile.mkdtemp(prefix="pacp_bench_train_"), "data.val": "",
                 "optim.precision": precision, "optim.warmup_steps": 0}
    if train_data:
        overrides["data.train"] = train_data
    last = len(load_config(config).phases)
    cfg = load_config(config, overrides, phases=str(last))
    trainer = Trainer(cfg)
    trainer.run()
    t = trainer.timing
    return {
        "train_steps": t["steps"], "train_steps_per_s": t["steps"] / t["wall_s"],
        "train_overhead_share": 1 - t["model_s"] / t["wall_s"], "batch": cfg.run_phases[0].optim.batch_size,
        "crop": cfg.run_phases[0].data.crop, "precision": precision, "config": str(config), "phase": last,
        "N": trainer.model.config.N,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image", help="768x512 test image (default: kodim01 or a sample)")
    p.add_argument("--checkpoint", help="model (default: shipped)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--threads", type=int, metavar="N", help="PyTorch CPU threads for the codec timings (default: PyTorch's)")
    p.add_argument("--precisions", nargs="+", choices=PRECISIONS, default=list(PRECISIONS),
                   help="the MAE's arithmetic to time (default: both)")
    p.add_argument("--train-config", type=Path, default=REPO / "configs" / "default.yaml",
                   help="training config to time (default: configs/default.yaml)")
    p.add_argument("--train-data", help="training folder (default: the config's, CID22)")
    p.add_argument("--train-steps", type=int, default=200)
    p.add_argument("--skip-training", action="store_true")
    args = p.parse_args()

    image = load_768x512(args.image)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    speed = {}
    for allocator in ("glibc_defaults", "pacp_malloc"):
        if allocator == "pacp_malloc" and not tune_malloc():
            print("(not glibc: no allocator settings to time)")
            break
        speed[allocator] = run = bench_speed(image, args.checkpoint, args.repeats, args.precisions)
        print(f"encode/decode of one {run['image']} image, {run['threads']} threads, median of {args.repeats}, "
              + ("glibc's malloc as it comes:" if allocator == "glibc_defaults"
                 else "malloc as the pacp command sets it (pacp_codec.runtime.tune_malloc):"))
        rows = [(f"mae {variant}", m["encode_s"], m["decode_s"]) for variant, m in run["mae"].items()]
        rows += [(name, run[name + "_encode_s"], run[name + "_decode_s"]) for name in ("jpeg", "compressai")]
        for name, encode_s, decode_s in rows:
            print(f"  {name:<22} encode {1000 * encode_s:8.1f} ms   decode {1000 * decode_s:8.1f} ms")
        print(f"  (MAE at the middle λ: {next(iter(run['mae'].values()))['bpp']:.3f} bpp; "
              "compressai = bmshj2018_factorized(quality=3), untrained)")
        for precision, m in run["mae"].items():
            print(f"  MAE {precision} per call, this process: "
                  + ", ".join(f"{step} {m[step + '_kernel']['minor_faults']:.0f} minor page faults and "
                              f"{1000 * m[step + '_kernel']['system_s']:.1f} ms of system time"
                              for step in ("encode", "decode")))
            stages = m["stages"]
            print(f"  MAE {precision} decode stages, each alone (the slowest of the {stages['streams']} streams, "
                  "which decode in parallel; the check overlaps the synthesis in decode): "
                  + ", ".join(f"{k[:-2].replace('_', ' ')} {1000 * v:.1f} ms" for k, v in stages.items()
                              if k != "streams"))

    mem_image = Path(args.image) if args.image else (KODIM01 if KODIM01.is_file() else REPO / "samples" / "dashcam_000.png")
    mem = bench_memory(args.checkpoint, mem_image)
    bound = mem["peak_decode_MiB"] + mem["decoder_children"] * mem["decoder_child_peak_MiB"]
    print(f"2048x1536: RSS after model load {mem['rss_after_load_MiB']:.0f} MiB, peak while encoding "
          f"{mem['peak_encode_MiB']:.0f} MiB, peak while decoding {mem['peak_decode_MiB']:.0f} MiB; "
          f"{mem['decoder_children']} range decoder processes, the largest peaked at "
          f"{mem['decoder_child_peak_MiB']:.0f} MiB resident, most of it pages shared with the parent; "
          f"upper bound for all processes together (every peak counted in full) {bound:.0f} MiB "
          f"(limit 3072 MiB); all together after the decode {mem['pss_all_after_decode_MiB']:.0f} MiB (PSS)")
    result = {"speed": speed, "memory": mem}
    if not args.skip_training:
        result["training"] = {}
        for precision in args.precisions:
            train = bench_training(args.train_config, args.train_data, args.train_steps, precision)
            print(f"training at {args.train_config.name} (N {train['N']}, batch {train['batch']}, "
                  f"crop {train['crop']}, {precision}): "
                  f"{train['train_steps_per_s']:.2f} steps/s over {train['train_steps']} steps, "
                  f"{100 * train['train_overhead_share']:.1f} % of the time outside the model's step")
            result["training"][precision] = train
    print(json.dumps(result))


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main, malloc=False))  # main times both settings
