"""``pacp pipeline``: scenario → allocation → each sender's codec → each receiver's decoder, on the sample frames.

    pacp pipeline [--scenario configs/scenarios/small.yaml] [--out DIR] [--checkpoint M] [--lut lut.json] [--exact]
        -> DIR/pipeline.json, DIR/pipeline.csv, DIR/links/tx{i}_rx{j}.pacp

1. The scenario is optimised as ``pacp optimize`` does (Algorithm 2, knapsack
   P1-2, verified against every constraint).
2. The sender i of each chosen link i→j compresses the bundled dash-camera
   frame ``samples/dashcam_*.png`` number ``i mod (number of frames)`` (in name
   order) at the link's compression ratio r_ij, with
   :func:`pacp_codec.rate_control.compress_to_rate`: table mode (λ = G(r) from the
   model's λ table, one encode; default) or exact mode (``--exact``: λ searched
   per frame to 2 % of the byte budget). The optimiser's r (compressed / raw
   size of the sender's data) and the codec's r (bpp / 24 of an 8-bit RGB image)
   are the same quantity.
3. The receiver j decodes the file (:meth:`~pacp_codec.codec.Codec.decompress`).
4. Per link: requested bits r · 24 · H · W, achieved bits 8 · (bytes of the
   whole ``.pacp`` file), bpp, PSNR of the decoded frame
   (:func:`pacp_codec.metrics.psnr`), λ, whether the ratio had to be clamped,
   and whether the frame fits the link in one frame interval.

"Fits", with T = 1 / ``compute.frames_per_s`` of the scenario (0.1 s in the
shipped scenarios) and C_ij the link's sub-channel capacity (Mbit/s): the
link carries C_ij · T bits per frame interval.

* ``fits_frame``: achieved bits ≤ C_ij · T, the sample frame as sent. A
  480x270 RGB frame is 3.1 Mbit raw, far smaller than the scenario's
  A_i · T = 40 Mbit of sensor data per frame, so this is a weak test.
* ``fits_scaled``: r_achieved · d_ij · T ≤ C_ij · T, the link's share of the
  sender's per-frame data (d_ij · T ≤ A_i · T) compressed at the ratio the
  codec actually reached on the sample frame: constraint (3) of the allocation
  re-checked with the codec's real ratio in place of the requested one.

Ratios the codec cannot produce (outside the λ table in table mode; beyond
the model's range for the frame in exact mode) are clamped, flagged
``clamped`` per link and summarised in one warning. Every output is written
atomically after all links are done.
"""

from __future__ import annotations

from pathlib import Path

#: The sample frames a sender compresses (in name order; sender i takes number i mod their count).
FRAME_GLOB = "dashcam_*.png"
FORMAT = "pacp-pipeline/1"
CSV_FIELDS = (
    "tx", "rx", "frame", "width", "height", "C", "d", "r", "requested_bits", "achieved_bits", "bpp", "r_achieved",
    "relative_error", "psnr", "lmbda", "mode", "encodes", "clamped", "budget_bits", "fits_frame", "scaled_bits",
    "fits_scaled", "file",
)
UNITS = {
    "C": "Mbit/s (one sub-channel)", "d": "Mbit/s (raw rate of the link)", "r": "1 (requested: compressed / raw)",
    "requested_bits": "bit (r · 24 · H · W of the sample frame)", "achieved_bits": "bit (8 · bytes of the .pacp file)",
    "bpp": "bit/pixel (achieved_bits / (H · W))", "r_achieved": "1 (bpp / 24)",
    "relative_error": "1 ((achieved - requested) / requested)", "psnr": "dB (RGB, peak 255)",
    "lmbda": "1 (the λ coded in the file)", "budget_bits": "bit (C · frame_interval)",
    "scaled_bits": "bit (r_achieved · d · frame_interval)", "frame_interval": "s", "width": "px", "height": "px",
}


def _frames(samples: Path) -> list[Path]:
    from pacp_codec.errors import ConfigError

    frames = sorted(samples.glob(FRAME_GLOB))
    if not frames:
        raise ConfigError(f"{samples}: no sample frames {FRAME_GLOB} (the pipeline runs from a checkout of the repository)")
    return frames


def _link_record(problem, alloc, l: int, frame: Path, image, result, decoded, frame_interval: float) -> dict:
    """One link's outcome; every number is measured from the file ``result.data`` and the decoded frame."""
    from pacp_codec.metrics import psnr
    from pacp_optimizer.output import json_number

    i, j = int(problem.tx[l]), int(problem.rx[l])
    h, w = image.shape[:2]
    achieved = 8 * len(result.data)
    budget = float(problem.C[l]) * 1e6 * frame_interval
    scaled = result.ratio * float(alloc.d[l]) * 1e6 * frame_interval
    return {
        "tx": i, "rx": j, "frame": frame.name, "width": w, "height": h,
        "C": json_number(problem.C[l]), "d": json_number(alloc.d[l]), "r": json_number(alloc.r[l]),
        "requested_bits": json_number(result.target_bpp * h * w, 3), "achieved_bits": achieved,
        "bpp": json_number(result.bpp, 6), "r_achieved": json_number(result.ratio), "relative_error": json_number(result.relative_error, 6),
        "psnr": json_number(psnr(image, decoded), 4), "lmbda": json_number(result.lmbda, 12), "mode": result.mode,
        "encodes": result.encodes, "clamped": result.clamped,
        "budget_bits": json_number(budget, 3), "fits_frame": achieved <= budget,
        "scaled_bits": json_number(scaled, 3), "fits_scaled": scaled <= budget,
        "file": f"links/tx{i}_rx{j}.pacp",
    }


def _csv(rows: list[dict]) -> str:
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def run_pipeline(scenario, out: Path, *, checkpoint=None, precision: str = "auto", lut=None, exact: bool = False,
                 threads: int = 1) -> dict:
    """Runs the pipeline on ``scenario`` (a YAML path), writes ``out``/pipeline.json, pipeline.csv and the
    links' files atomically once every link is done, and returns the pipeline.json record."""
    import warnings

    import numpy as np

    from pacp_codec.codec import Codec
    from pacp_codec.fileio import atomic_write_bytes, atomic_write_text, recorded_path, recorded_paths
    from pacp_codec.image import load_image
    from pacp_codec.lambda_table import RateTargetWarning
    from pacp_codec.rate_control import compress_to_rate, load_table_for
    from pacp_optimizer.algorithm import pacp
    from pacp_optimizer.output import json_number, json_bytes
    from pacp_optimizer.problem import build_problem
    from pacp_optimizer.scenario import load_scenario
    from pacp_optimizer.verify import verify

    from pacp_codec.runtime import torch_threads

    from .samples import SAMPLES

    frames = _frames(SAMPLES)
    scn = load_scenario(scenario)
    codec = Codec.from_checkpoint(checkpoint, precision)
    table = load_table_for(codec, lut, required=not exact)
    problem = build_problem(scn)
    alloc = pacp(problem)
    verify(problem, alloc)
    frame_interval = 1.0 / scn.compute.frames_per_s
    images = {}
    rows, files = [], {}
    with torch_threads(threads):
        for l in np.flatnonzero(alloc.s):
            frame = frames[int(problem.tx[l]) % len(frames)]
            image = images.setdefault(frame, load_image(frame))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RateTargetWarning)  # summarised below, one line for all links
                result = compress_to_rate(codec, image, ratio=float(alloc.r[l]), exact=exact, lut=table)
            decoded = codec.decompress(result.data)
            row = _link_record(problem, alloc, int(l), frame, image, result, decoded, frame_interval)
            rows.append(row)
            files[row["file"]] = result.data

    lut = None if table is None else {
        "path": recorded_paths(table.info.get("path")), "model_id": table.model_id,
        "ratio_range": [json_number(v) for v in table.ratio_range], "lmbda_range": [json_number(v, 12) for v in table.lmbda_range],
    }
    clamped = sum(r["clamped"] for r in rows)
    doc = {
        "format": FORMAT,
        "scenario": {"name": scn.name, "source": recorded_paths(scn.source), "seed": scn.seed},
        "model": {"model_id": codec.model_id.hex(), "checkpoint": recorded_path(codec.checkpoint_path)},
        "mode": "exact" if exact else "table",
        "lut": lut,
        "frame_interval": frame_interval,
        "scenario_data_per_frame_Mbit": scn.compute.local_data_Mbit_per_frame,
        "definitions": {
            "frame": f"sender i compresses samples/{FRAME_GLOB} number i mod {len(frames)} (name order)",
            "ratio": "r = compressed bits / raw bits = bpp / 24 for 8-bit RGB; the optimiser's r is the same quantity",
            "requested_bits": "r * 24 * H * W of the sample frame", "achieved_bits": "8 * bytes of the whole .pacp file",
            "fits_frame": "achieved_bits <= C * frame_interval (the sample frame as sent)",
            "fits_scaled": "r_achieved * d * frame_interval <= C * frame_interval (the link's per-frame data at the "
                           "ratio the codec reached)",
            "clamped": "the requested ratio is outside what the codec produces (table range in table mode, the "
                       "model's range for this frame in exact mode); the nearest achievable rate was used",
        },
        "units": UNITS,
        "allocation": {"solver": alloc.solver, "utility": json_number(alloc.utility), "links": len(rows),
                       "candidate_links": problem.m, "K": problem.K},
        "links": rows,
        "summary": {"links": len(rows), "clamped": clamped, "fits_frame": sum(r["fits_frame"] for r in rows),
                    "fits_scaled": sum(r["fits_scaled"] for r in rows)},
    }

    (out / "links").mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        atomic_write_bytes(out / name, data)
    atomic_write_bytes(out / "pipeline.json", json_bytes(doc))
    atomic_write_text(out / "pipeline.csv", _csv(rows))

    return doc
