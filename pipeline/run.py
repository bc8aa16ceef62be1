"""``pacp pipeline``: scenario → allocation → each sender's codec → each receiver's decoder, for PACP and the baselines.

    pacp pipeline [--scenario v2v_sidelink] [--out DIR] [--frames VIDEO|FOLDER] [--exact] [--lut lut.json]
                  [--checkpoint M] [--threads 1]
        -> DIR/pipeline.json, DIR/pipeline.csv, DIR/pipeline.png, DIR/links/METHOD/tx{i}_rx{j}_cam{c}.pacp

The chain the paper is about, closed and measured with real files:

1. The scenario must be **codec-coupled** (``compression.ratios: codec``, a
   ``cameras`` section): its r_min and r_max are the ratio range of the codec's
   λ table (the scenario's, or ``--lut``), checked against the model, so every
   ratio an allocation decides is one the codec produces. A paper-reading
   scenario (r in the paper's (0.3, 0.95), far above what a learned codec makes
   of a camera frame) is refused with a one-line error.
2. The scenario is optimised by PACP (Algorithm 2, knapsack P_{1-2}) and by
   each baseline (DMDDA, FTS, No Fusion) on the same instance; every
   allocation is verified against every constraint (a ratio outside the table
   is a violation).
3. Each sender i of a chosen link i→j codes its cameras' frames: camera c shows
   frame ``i · count + c`` of ``--frames`` (a video, frames spaced evenly over
   it; or a folder of images; default: the bundled dash-camera samples, in name
   order and repeated), fitted to the camera size
   (:mod:`pacp_pipeline.camera`). The link's budget per frame interval is
   u_ij · T bits, shared equally by the ``count`` frames (each at the link's
   ratio r_ij = u_ij / A_i). Each frame is coded by
   :func:`pacp_codec.rate_control.compress_to_budget`, so that **no frame
   exceeds its share**: exact mode (``--exact``) takes the largest λ whose file
   fits, within 3 % under the share; table mode (default) encodes at the
   table's λ = G(r) and corrects from the measured size when that is over.
4. The receiver j decodes every file; per link the pipeline reports (and
   writes to ``pipeline.json`` and ``pipeline.csv``) the budget
   ``allocated_bits`` = u_ij · T, the channel's ``channel_bits`` = C_ij · T,
   ``achieved_bits`` = 8 · bytes of the link's whole files, ``fits`` =
   achieved ≤ C_ij · T (measured directly on the frames as sent), the table's λ
   for r_ij and the λ coded, PSNR and MS-SSIM of the decoded frames (means over
   the link's frames), and ``clamped`` (the ratio lies outside the table: never,
   in a codec-coupled scenario).
5. Per method, what the receivers actually get: links, frames, total air bits
   per frame interval, the priority-weighted mean PSNR and MS-SSIM of the
   received frames (weights P_ij of the method's allocation), and the paper's
   utility (Eq. (13)): the measured counterpart of the utility comparison.
   ``pipeline.png`` plots, per link, budget against achieved bits and PSNR
   against budget, coloured by method.

Bad input (a scenario that is not codec-coupled or whose cameras or channel are
missing or contradictory, a table from another model, frames that cannot be
read) is a one-line error before anything is written; every output is written
atomically once every link is done.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pacp_codec.codec import Codec
from pacp_codec.errors import ConfigError
from pacp_codec.fileio import atomic_write_bytes, atomic_write_text, recorded_path, recorded_paths
from pacp_codec.lambda_table import LambdaTable
from pacp_codec.metrics import ms_ssim, psnr
from pacp_codec.rate_control import BUDGET_TOLERANCE, BudgetResult, compress_to_budget, load_table_for
from pacp_codec.runtime import torch_threads
from pacp_optimizer.algorithm import pacp
from pacp_optimizer.baselines import BASELINES
from pacp_optimizer.output import json_bytes, json_number, reading_params
from pacp_optimizer.problem import Allocation, Problem, build_problem
from pacp_optimizer.scenario import Scenario, load_scenario
from pacp_optimizer.verify import verify

from .camera import camera_frames
from .outputs import DEFINITIONS, FORMAT, UNITS, links_csv, render, weighted_mean


@dataclass
class Instance:
    """What every stage reads: the scenario, its problem, the codec and its λ table, the cameras' frames."""

    scn: Scenario
    problem: Problem
    codec: Codec
    table: LambdaTable
    images: list[np.ndarray]
    names: list[str]


@dataclass
class CodedFrame:
    """One camera frame coded into a share of a link's budget, decoded and measured."""

    result: BudgetResult
    psnr: float
    ms_ssim: float
    decode_s: float


@dataclass
class Coder:
    """Codes frames into shares of link budgets; a frame and share that several links (or methods) send is coded
    once. ``files`` collects every link's files (path under the output folder -> bytes)."""

    inst: Instance
    exact: bool
    frames: dict[tuple[int, int, int], CodedFrame] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)

    def code(self, sender: int, camera: int, share: int) -> CodedFrame:
        """Sender ``sender``'s camera ``camera`` coded into at most ``share`` bytes, decoded by the receiver."""
        key = (sender, camera, share)
        if key not in self.frames:
            codec, image = self.inst.codec, self.inst.images[sender * self.inst.scn.cameras.count + camera]
            res = compress_to_budget(codec, image, share, exact=self.exact, lut=self.inst.table)
            t0 = time.perf_counter()
            decoded = codec.decompress(res.data)
            dt = time.perf_counter() - t0
            self.frames[key] = CodedFrame(res, psnr(image, decoded), ms_ssim(image, decoded), dt)
        return self.frames[key]


def load_instance(scenario, *, checkpoint, precision: str, lut, frames) -> Instance:
    """Stage 1: the scenario (refused unless codec-coupled), the model, its λ table (refused when from another
    model), the optimisation problem and the cameras' frames."""
    scn = load_scenario(scenario, table=lut)
    cm, cams = scn.compression, scn.cameras
    if cm.ratios != "codec":
        raise ConfigError(
            f"{scn.source or scn.name}: pacp pipeline needs a codec-coupled scenario (compression.ratios: codec, with a "
            f"λ table and a cameras section); this one reads ratios the paper's way, r in [{cm.r_min:g}, {cm.r_max:g}], "
            "which no learned codec produces for a camera frame (try --scenario v2v_sidelink)")
    codec = Codec.from_checkpoint(checkpoint, precision)
    table = load_table_for(codec, cm.table)
    problem = build_problem(scn)
    images, names = camera_frames(frames, problem.n * cams.count, cams.width_px, cams.height_px)
    return Instance(scn, problem, codec, table, images, names)


def allocate(problem: Problem) -> dict[str, Allocation]:
    """Stage 2: PACP's allocation and each baseline's on the same problem, each verified against every constraint
    (PACP's must pass)."""
    allocations = {"PACP": pacp(problem)}
    for name, solve in BASELINES.items():
        allocations[name] = solve(problem)
    for name, alloc in allocations.items():
        verify(problem, alloc, gate=name == "PACP")
    return allocations


def _frame_record(coded: CodedFrame, camera: int, name: str, share: int) -> dict:
    res = coded.result
    return {
        "camera": camera, "frame": name, "budget_bits": 8 * share, "achieved_bits": 8 * res.size,
        "lmbda": json_number(res.lmbda, 12), "encodes": res.encodes, "fits": res.fits,
        "reached": res.reached, "psnr": json_number(coded.psnr, 4), "ms_ssim": json_number(coded.ms_ssim, 6),
        "encode_s": json_number(res.seconds, 4), "decode_s": json_number(coded.decode_s, 4),
    }


def code_link(coder: Coder, method: str, alloc: Allocation, l: int) -> dict:
    """Stage 3: the chosen link ``l`` of ``method``'s allocation: its sender's frames coded into equal shares of the
    budget u·T, decoded and measured; returns the link's record (its files go to ``coder.files``)."""
    inst = coder.inst
    problem, count, T = inst.problem, inst.scn.cameras.count, inst.scn.frame_interval_s
    i, j = int(problem.tx[l]), int(problem.rx[l])
    u, r = float(alloc.u[l]), float(alloc.r[l])
    allocated = u * 1e6 * T
    share = int(allocated // (8 * count))  # bytes per frame: the link's budget shared equally
    per_frame, link_files = [], []
    for c in range(count):
        coded = coder.code(i, c, share)
        fname = f"links/{method.replace(' ', '_')}/tx{i}_rx{j}_cam{c}.pacp"
        coder.files[fname] = coded.result.data
        link_files.append(fname)
        per_frame.append(_frame_record(coded, c, inst.names[i * count + c], share))
    achieved = sum(f["achieved_bits"] for f in per_frame)
    channel = float(problem.C[l]) * 1e6 * T
    lmbdas = [f["lmbda"] for f in per_frame]
    lo, hi = inst.table.ratio_range
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lmbda_table = inst.table.lmbda_for_ratio(r)
    return {
        "method": method, "tx": i, "rx": j, "distance": json_number(problem.distance[l], 3),
        "C": json_number(problem.C[l]), "u": json_number(u), "r": json_number(r, 12), "P": json_number(alloc.P[l]),
        "allocated_bits": json_number(allocated, 1), "channel_bits": json_number(channel, 1),
        "achieved_bits": achieved, "fill": json_number(achieved / allocated, 6),
        "fits": achieved <= channel, "within_budget": achieved <= allocated, "reached": all(f["reached"] for f in per_frame),
        "clamped": not (lo * (1 - 1e-9) <= r <= hi * (1 + 1e-9)),
        "lmbda_table": json_number(lmbda_table, 12),
        "lmbda": json_number(math.exp(sum(math.log(v) for v in lmbdas) / len(lmbdas)), 12),
        "psnr": json_number(np.mean([f["psnr"] for f in per_frame]), 4),
        "ms_ssim": (None if any(f["ms_ssim"] is None for f in per_frame)
                    else json_number(np.mean([f["ms_ssim"] for f in per_frame]), 6)),
        "encodes": sum(f["encodes"] for f in per_frame), "files": link_files, "frames": per_frame,
    }


def summarise(alloc: Allocation, links: list[dict], count: int) -> dict:
    """Stage 4: a method's record: its solver, utility, links and what its receivers get (priority-weighted)."""
    weights = [l["P"] for l in links]
    spread = [l["lmbda_table"] for l in links]
    return {
        "solver": alloc.solver, "utility": json_number(alloc.utility), "links": links,
        "summary": {
            "links": len(links), "frames": len(links) * count,
            "air_bits": sum(l["achieved_bits"] for l in links),
            "allocated_bits": json_number(sum(l["allocated_bits"] for l in links), 1),
            "psnr_weighted": weighted_mean([l["psnr"] for l in links], weights, 4),
            "ms_ssim_weighted": weighted_mean([l["ms_ssim"] for l in links], weights, 6),
            "psnr_mean": json_number(np.mean([l["psnr"] for l in links]), 4) if links else None,
            "lmbda_range": [json_number(min(spread), 12), json_number(max(spread), 12)] if links else None,
            "fits": sum(l["fits"] for l in links), "within_budget": sum(l["within_budget"] for l in links),
            "reached": sum(l["reached"] for l in links), "clamped": sum(l["clamped"] for l in links),
            "utility": json_number(alloc.utility),
        },
    }


def _timing(coder: Coder) -> dict:
    coded = list(coder.frames.values())
    results = [f.result for f in coded]
    return {
        "frames_coded": len(coded),
        "encode_s_per_frame": json_number(np.mean([r.seconds for r in results]), 4) if coded else None,
        "encodes_per_frame": json_number(np.mean([r.encodes for r in results]), 3) if coded else None,
        "decode_s_per_frame": json_number(np.mean([f.decode_s for f in coded]), 4) if coded else None,
        "total_s": None,
    }


def document(coder: Coder, methods: dict, frames) -> dict:
    """Stage 5: the ``pipeline.json`` record (its ``timing.total_s`` is filled in last)."""
    inst = coder.inst
    scn, problem, table, cams = inst.scn, inst.problem, inst.table, inst.scn.cameras
    lo, hi = table.ratio_range
    return {
        "format": FORMAT,
        "scenario": {"name": scn.name, "source": recorded_paths(scn.source), "seed": scn.seed},
        "ratios": scn.compression.ratios,
        "params": reading_params(problem),
        "model": {"model_id": inst.codec.model_id.hex(), "checkpoint": recorded_path(inst.codec.checkpoint_path)},
        "mode": "exact" if coder.exact else "table",
        "tolerance": BUDGET_TOLERANCE if coder.exact else None,
        "lut": {"path": recorded_paths(table.info.get("path")), "model_id": table.model_id,
                "ratio_range": [json_number(lo, 12), json_number(hi, 12)],
                "lmbda_range": [json_number(v, 12) for v in table.lmbda_range]},
        "frames": {"source": recorded_path(frames) if frames is not None else "bundled samples (samples/dashcam_*.png)",
                   "names": inst.names},
        "cameras": {"count": cams.count, "width_px": cams.width_px, "height_px": cams.height_px},
        "frame_interval": scn.frame_interval_s,
        "A_Mbit_per_s": json_number(scn.A_Mbit_per_s),
        "definitions": DEFINITIONS,
        "units": UNITS,
        "allocation": {"candidate_links": problem.m, "feasible_links": int(problem.feasible.sum()), "K": problem.K},
        "links": methods["PACP"]["links"],
        "methods": methods,
        "timing": _timing(coder),
    }


def write(out: Path, doc: dict, files: dict[str, bytes], png: bytes) -> None:
    """Stage 6: every link's files, ``pipeline.csv``, ``pipeline.png`` and ``pipeline.json``, each atomically."""
    for name, data in files.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / name, data)
    atomic_write_text(out / "pipeline.csv", links_csv([link for m in doc["methods"].values() for link in m["links"]]))
    atomic_write_bytes(out / "pipeline.png", png)
    atomic_write_bytes(out / "pipeline.json", json_bytes(doc))


def run_pipeline(scenario, out: Path, *, checkpoint=None, precision: str = "auto", lut=None, exact: bool = False,
                 threads: int = 1, frames=None, progress=None) -> dict:
    """Runs the pipeline on ``scenario`` (a YAML path) and writes ``out``/pipeline.json, pipeline.csv, pipeline.png
    and every link's files atomically once every link is done; returns the pipeline.json record.

    ``lut`` replaces the scenario's λ table, ``frames`` is the cameras' source (a video or a folder; None: the
    bundled samples), ``progress`` (optional) is called with a line of text after each link.
    """
    t_start = time.perf_counter()
    inst = load_instance(scenario, checkpoint=checkpoint, precision=precision, lut=lut, frames=frames)
    coder = Coder(inst, exact)
    methods = {}
    with torch_threads(threads), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MS-SSIM is undefined")  # small test cameras: reported as null
        for name, alloc in allocate(inst.problem).items():
            links = []
            for l in np.flatnonzero(alloc.s):
                links.append(code_link(coder, name, alloc, int(l)))
                if progress is not None:
                    link = links[-1]
                    progress(f"{name} {link['tx']}→{link['rx']}: {link['achieved_bits'] / 1e3:.1f} of "
                             f"{link['allocated_bits'] / 1e3:.1f} kbit, PSNR {link['psnr']:.2f} dB")
            methods[name] = summarise(alloc, links, inst.scn.cameras.count)
    unreachable = sum(not all(f["fits"] for f in link["frames"]) for m in methods.values() for link in m["links"])
    doc = document(coder, methods, frames)
    if unreachable:
        warnings.warn(f"{unreachable} link(s) have a frame whose smallest file is above its share of the budget "
                      "(frames unlike the λ table's); flagged within_budget = false", stacklevel=2)
    png = render(doc)
    doc["timing"]["total_s"] = json_number(time.perf_counter() - t_start, 3)
    write(out, doc, coder.files, png)
    return doc
