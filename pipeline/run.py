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
from pacp_eval.codecs import ClassicalCodec, QualityFit, fit_quality, select
from pacp_optimizer.algorithm import pacp
from pacp_optimizer.baselines import BASELINES
from pacp_optimizer.output import json_bytes, json_number, reading_params
from pacp_optimizer.problem import Allocation, Problem, build_problem
from pacp_optimizer.scenario import Scenario, load_scenario
from pacp_optimizer.verify import verify
from pacp_optimizer.world import World

from .camera import camera_streams
from .outputs import DEFINITIONS, FORMAT, UNITS, links_csv, render, weighted_mean

#: The learned codec's name among ``--codecs``.
MAE = "mae"
#: With ``--update``: the MAE that codes with the base model until the update is on the link, then with the adapted one.
ADAPTED = "mae-adapted"
#: The share of a link's budget u·T that carries the update, each interval, until all of it is on the link.
UPDATE_SHARE = 0.5


@dataclass
class Instance:
    """What every stage reads: the scenario, its problem, the codec and its λ table, the classical codecs, and each
    camera's stream of frames (``streams[sender * count + camera][interval]``)."""

    scn: Scenario
    problem: Problem
    codec: Codec
    table: LambdaTable
    streams: list[list[np.ndarray]]
    names: list[list[str]]
    classical: dict[str, ClassicalCodec] = field(default_factory=dict)
    adapted: Codec | None = None  # with an update: the adapted model, its λ table, the update's size in bits
    adapted_table: LambdaTable | None = None
    update_bits: int = 0
    build_s: float = 0.0  # the time build_problem took for the first interval


@dataclass
class CodedFrame:
    """One camera frame coded into a share of a link's budget by one codec, decoded and measured; ``data`` is None
    for a frame no setting of a classical codec fits (not sent)."""

    data: bytes | None
    setting: float | None  # λ (the MAE) or quality
    encodes: int
    encode_s: float
    fits: bool
    reached: bool
    psnr: float | None
    ms_ssim: float | None
    decode_s: float | None
    memory: BudgetResult | int | None  # what the link's next frame starts from


@dataclass
class Coder:
    """Codes frames into shares of link budgets with rate control with memory (per codec, model and method, as
    one sender running one system would): an MAE frame starts from what the same picture cost on another of the
    sender's links in this interval, else (and a classical codec's frame first) from what the link's last frame
    cost (per link and camera), else from the camera's last frame on any link (a new link); a frame and share
    that several links (or methods) send in the same interval is coded once. ``files`` collects the first
    interval's files (path -> bytes)."""

    inst: Instance
    exact: bool
    frames: dict[tuple, CodedFrame] = field(default_factory=dict)
    memory: dict[tuple, BudgetResult | int] = field(default_factory=dict)
    # (codec, model, method, sender, camera) -> (interval, what its last coded frame cost)
    pictures: dict[tuple, tuple[int, BudgetResult | int]] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    update_sent: dict[tuple, int] = field(default_factory=dict)  # (method, tx, rx) -> update bits on the link

    def update_chunk(self, link: tuple, allocated: float) -> tuple[int, bool]:
        """(update bits ``link`` carries this interval, whether the whole update was on it before): at most
        :data:`UPDATE_SHARE` of its budget, until every bit of the update has gone. Called once per link and interval."""
        sent = self.update_sent.get(link, 0)
        if sent >= self.inst.update_bits:
            return 0, True
        chunk = min(self.inst.update_bits - sent, int(UPDATE_SHARE * allocated))
        self.update_sent[link] = sent + chunk
        return chunk, False

    def code(self, codec: str, interval: int, sender: int, camera: int, share: int, link: tuple,
             model: str = "base") -> CodedFrame:
        """Sender ``sender``'s camera ``camera`` in ``interval`` coded by ``codec`` (the MAE with the ``model``
        "base" or "adapted") into at most ``share`` bytes, starting from ``link``'s memory, decoded by the receiver."""
        key = (codec, model, interval, sender, camera, share)
        remember, picture = (codec, model, *link, camera), (codec, model, link[0], sender, camera)
        if key not in self.frames:
            image = self.inst.streams[sender * self.inst.scn.cameras.count + camera][interval]
            seen, last = self.pictures.get(picture, (None, None))
            # the MAE's memory is a scale of the λ table, whatever the share: the same picture is the best start;
            # a classical codec's is a quality, which only the link's own share makes a good start
            same_picture = seen == interval and codec in (MAE, ADAPTED)
            start = last if same_picture else self.memory.get(remember, last)
            self.frames[key] = self._code(codec, image, share, start, model)
        coded = self.frames[key]
        if coded.memory is not None:
            self.memory[remember] = coded.memory
            self.pictures[picture] = (interval, coded.memory)
        return coded

    def _code(self, codec: str, image: np.ndarray, share: int, last, model: str) -> CodedFrame:
        if codec in (MAE, ADAPTED):
            mae, table = ((self.inst.adapted, self.inst.adapted_table) if model == "adapted"
                          else (self.inst.codec, self.inst.table))
            res = compress_to_budget(mae, image, share, exact=self.exact, lut=table, last=last)
            if not res.fits:  # even the smallest λ is over the share: not sent, as for a classical codec
                return CodedFrame(None, res.lmbda, res.encodes, res.seconds, False, False, None, None, None, res)
            data, decode = res.data, mae.decompress
            head = (res.lmbda, res.encodes, res.seconds, res.fits, res.reached, res)
        else:
            fit: QualityFit = fit_quality(self.inst.classical[codec], image, share, start=last)
            if not fit.sent:
                return CodedFrame(None, None, fit.encodes, fit.seconds, False, False, None, None, None, None)
            data, decode = fit.data, self.inst.classical[codec].decode
            head = (fit.quality, fit.encodes, fit.seconds, True, True, fit.quality)
        t0 = time.perf_counter()
        decoded = decode(data)
        dt = time.perf_counter() - t0
        setting, encodes, seconds, fits, reached, memory = head
        return CodedFrame(data, setting, encodes, seconds, fits, reached, psnr(image, decoded), ms_ssim(image, decoded),
                          dt, memory)


def load_instance(scenario, *, checkpoint, precision: str, lut, frames, intervals: int = 1,
                  codecs: tuple[str, ...] = (MAE,), update=None) -> Instance:
    """Stage 1: the scenario (refused unless codec-coupled), the model, its λ table (refused when from another
    model), the classical codecs of ``codecs`` (refused when unknown, without a quality scale or missing here),
    the optimisation problem and each camera's stream of ``intervals`` frames. With ``update`` (an update file),
    ``checkpoint`` is the adapted model, which the update must make of the shipped base model; the base codes
    the scenario's table's frames, the adapted one uses the table beside its checkpoint."""
    classical = _classical(tuple(c for c in codecs if c != ADAPTED))
    adapted = adapted_table = None
    update_bits = 0
    if update is not None:
        adapted, adapted_table, update_bits = _adapted(checkpoint, precision, update)
        checkpoint = None
    scn = load_scenario(scenario, table=lut)
    cm, cams = scn.compression, scn.cameras
    if cm.ratios != "codec":
        raise ConfigError(
            f"{scn.source or scn.name}: pacp pipeline needs a codec-coupled scenario (compression.ratios: codec, with a "
            f"λ table and a cameras section); this one reads ratios the paper's way, r in [{cm.r_min:g}, {cm.r_max:g}], "
            "which no learned codec produces for a camera frame (try --scenario v2v_sidelink)")
    codec = Codec.from_checkpoint(checkpoint, precision)
    table = load_table_for(codec, cm.table)
    t0 = time.perf_counter()
    problem = build_problem(scn)
    build_s = time.perf_counter() - t0
    streams, names = camera_streams(frames, problem.n * cams.count, intervals, cams.width_px, cams.height_px)
    return Instance(scn, problem, codec, table, streams, names, classical, adapted, adapted_table, update_bits, build_s)


def _adapted(checkpoint, precision: str, update) -> tuple[Codec, LambdaTable, int]:
    """The adapted codec of ``checkpoint``, checked to be what ``update`` makes of the shipped base model (weights
    and context tables: the id its files carry), its λ table (beside the checkpoint) and the update's size in bits."""
    from pacp_codec.checkpoint import load_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.context import context_path
    from pacp_codec.context_file import load_tables
    from pacp_codec.update import adapted_tables, apply_update, decode_update, read_update

    if checkpoint is None:
        raise ConfigError("--update needs --checkpoint ADAPTED: the model the update makes of the shipped one")
    data = read_update(update)
    base, _ = load_model(DEFAULT_CHECKPOINT)
    base_tables = load_tables(context_path(DEFAULT_CHECKPOINT)) if context_path(DEFAULT_CHECKPOINT).is_file() else None
    read = decode_update(data, base, base_tables)
    apply_update(base, read)  # refuses unless it gives the adapted model the update names
    tables = adapted_tables(read, base_tables)
    made = read.adapted_id if tables is None else tables.coding_id
    adapted = Codec.from_checkpoint(checkpoint, precision)
    if made != adapted.model_id:
        raise ConfigError(f"--update {update} makes model {made.hex()} of the shipped one, but --checkpoint {checkpoint} "
                          f"is model {adapted.model_id.hex()}")
    return adapted, load_table_for(adapted), 8 * len(data)


def _classical(codecs: tuple[str, ...]) -> dict[str, ClassicalCodec]:
    """The classical codecs among ``codecs``, checked: each known, with a quality to search, installed here."""
    if not codecs:
        raise ConfigError("--codecs needs at least one codec")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a codec this installation lacks is an error here, not a skip
        try:
            chosen = select([c for c in codecs if c != MAE])
        except UserWarning as exc:
            raise ConfigError(str(exc)) from None
    unsearchable = [c.name for c in chosen if c.param != "quality"]
    if unsearchable:
        raise ConfigError(f"--codecs {', '.join(unsearchable)}: no quality setting to fit a budget with")
    return {c.name: c for c in chosen}


def moved(world: World, seconds: float) -> World:
    """The world ``seconds`` later: every connected vehicle moved along its heading at its speed (the rest stays)."""
    from dataclasses import replace

    n = world.n_vehicles
    step = world.speed_kmh / 3.6 * seconds
    x, y = world.x.copy(), world.y.copy()
    x[:n] += step * np.cos(world.theta[:n])
    y[:n] += step * np.sin(world.theta[:n])
    return replace(world, x=x, y=y)


def allocate(problem: Problem) -> dict[str, Allocation]:
    """Stage 2: PACP's allocation and each baseline's on the same problem, each verified against every constraint
    (PACP's must pass)."""
    allocations = {"PACP": pacp(problem)}
    for name, solve in BASELINES.items():
        allocations[name] = solve(problem)
    for name, alloc in allocations.items():
        verify(problem, alloc, gate=name == "PACP")
    return allocations


def _frame_record(coded: CodedFrame, codec: str, interval: int, camera: int, name: str, share: int) -> dict:
    return {
        "interval": interval, "codec": codec, "camera": camera, "frame": name, "budget_bits": 8 * share,
        "achieved_bits": 8 * len(coded.data) if coded.data is not None else 0, "sent": coded.data is not None,
        ("lmbda" if codec in (MAE, ADAPTED) else "quality"): json_number(coded.setting, 12) if coded.setting is not None else None,
        "encodes": coded.encodes, "fits": coded.fits, "reached": coded.reached,
        "psnr": json_number(coded.psnr, 4), "ms_ssim": json_number(coded.ms_ssim, 6),
        "encode_s": json_number(coded.encode_s, 4), "decode_s": json_number(coded.decode_s, 4),
    }


def _mean(values: list, nd: int) -> float | None:
    kept = [v for v in values if v is not None]
    return json_number(np.mean(kept), nd) if kept else None


def code_link(coder: Coder, codec: str, method: str, problem: Problem, alloc: Allocation, l: int, interval: int) -> dict:
    """Stage 3: the chosen link ``l`` of ``method``'s allocation in ``interval``: its sender's frames coded by
    ``codec`` into equal shares of the budget u·T, decoded and measured; returns the link's record (the first
    interval's files go to ``coder.files``)."""
    inst = coder.inst
    count, T = inst.scn.cameras.count, inst.scn.frame_interval_s
    i, j = int(problem.tx[l]), int(problem.rx[l])
    u, r = float(alloc.u[l]), float(alloc.r[l])
    allocated = u * 1e6 * T
    update_bits, model = 0, "base"
    if codec == ADAPTED:
        update_bits, on_link = coder.update_chunk((method, i, j), allocated)
        model = "adapted" if on_link else "base"
    share = int((allocated - update_bits) // (8 * count))  # bytes per frame: the link's budget shared equally
    per_frame, link_files = [], []
    for c in range(count):
        coded = coder.code(codec, interval, i, c, share, (method, i, j), model)
        if interval == 0 and coded.data is not None:
            suffix = {MAE: "pacp", ADAPTED: "adapted.pacp"}.get(codec, codec)
            fname = f"links/{method.replace(' ', '_')}/tx{i}_rx{j}_cam{c}.{suffix}"
            coder.files[fname] = coded.data
            link_files.append(fname)
        per_frame.append({"method": method, "tx": i, "rx": j, "distance": json_number(problem.distance[l], 3),
                          "P": json_number(alloc.P[l]), "model": model, "update_bits": update_bits / count,
                          **_frame_record(coded, codec, interval, c, inst.names[i * count + c][interval], share)})
    achieved = sum(f["achieved_bits"] for f in per_frame)
    channel = float(problem.C[l]) * 1e6 * T
    link = {
        "method": method, "codec": codec, "interval": interval, "tx": i, "rx": j,
        "distance": json_number(problem.distance[l], 3), "C": json_number(problem.C[l]), "u": json_number(u),
        "r": json_number(r, 12), "P": json_number(alloc.P[l]),
        "allocated_bits": json_number(allocated, 1), "channel_bits": json_number(channel, 1),
        "achieved_bits": achieved, "fill": json_number(achieved / allocated, 6), "sent": sum(f["sent"] for f in per_frame),
        "fits": achieved <= channel, "within_budget": achieved <= allocated, "reached": all(f["reached"] for f in per_frame),
        "psnr": _mean([f["psnr"] for f in per_frame], 4),
        "ms_ssim": None if any(f["ms_ssim"] is None for f in per_frame) else _mean([f["ms_ssim"] for f in per_frame], 6),
        "encodes": sum(f["encodes"] for f in per_frame), "files": link_files, "frames": per_frame,
        "update_bits": update_bits, "model": model,
    }
    if codec in (MAE, ADAPTED):
        lo, hi = inst.table.ratio_range
        lmbdas = [f["lmbda"] for f in per_frame]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            link["lmbda_table"] = json_number(inst.table.lmbda_for_ratio(r), 12)
        link["lmbda"] = json_number(math.exp(sum(math.log(v) for v in lmbdas) / len(lmbdas)), 12)
        link["clamped"] = not (lo * (1 - 1e-9) <= r <= hi * (1 + 1e-9))
    else:
        link["quality"] = _mean([f["quality"] for f in per_frame], 2)
    return link


def summarise(alloc: Allocation, links: list[dict], count: int) -> dict:
    """Stage 4: a method's record in one interval for one codec: its solver, utility, links and what its receivers
    get (priority-weighted)."""
    weights = [l["P"] for l in links]
    spread = [l["lmbda_table"] for l in links if "lmbda_table" in l]
    return {
        "solver": alloc.solver, "utility": json_number(alloc.utility), "links": links,
        "summary": {
            "links": len(links), "frames": len(links) * count, "frames_sent": sum(l["sent"] for l in links),
            "air_bits": sum(l["achieved_bits"] for l in links),
            "allocated_bits": json_number(sum(l["allocated_bits"] for l in links), 1),
            "psnr_weighted": weighted_mean([l["psnr"] for l in links], weights, 4),
            "ms_ssim_weighted": weighted_mean([l["ms_ssim"] for l in links], weights, 6),
            "psnr_mean": _mean([l["psnr"] for l in links], 4),
            "lmbda_range": [json_number(min(spread), 12), json_number(max(spread), 12)] if spread else None,
            "fits": sum(l["fits"] for l in links), "within_budget": sum(l["within_budget"] for l in links),
            "reached": sum(l["reached"] for l in links), "clamped": sum(l.get("clamped", False) for l in links),
            "utility": json_number(alloc.utility),
        },
    }


def delivered(frames: list[dict], utilities: list[float]) -> dict:
    """A method × codec over every interval: frames sent, air bits, fill, P-weighted PSNR and MS-SSIM of the
    frames received (weights P of each frame's link), utility (mean over the intervals), encodes and times."""
    sent = [f for f in frames if f["sent"]]
    later = [f["encodes"] for f in frames if f["interval"] > 0]
    budget = sum(f["budget_bits"] for f in frames)
    air = sum(f["achieved_bits"] for f in frames)
    return {
        "frames": len(frames), "frames_sent": len(sent), "air_bits": air, "budget_bits": budget,
        "fill": json_number(air / budget, 6) if budget else None,
        "over_budget": sum(f["achieved_bits"] > f["budget_bits"] for f in frames),
        "psnr_weighted": weighted_mean([f["psnr"] for f in sent], [f["P"] for f in sent], 4),
        "ms_ssim_weighted": weighted_mean([f["ms_ssim"] for f in sent], [f["P"] for f in sent], 6),
        "utility": json_number(np.mean(utilities), 6) if utilities else None,
        "encodes_per_frame": _mean([f["encodes"] for f in frames], 3),
        "encodes_per_frame_after_first": _mean(later, 3),
        "encode_s_per_frame": _mean([f["encode_s"] for f in frames], 4),
        "decode_s_per_frame": _mean([f["decode_s"] for f in sent], 4),
    }


def update_record(inst: Instance, per_interval: list[dict], records: list[dict], update) -> dict:
    """What the update cost and bought, per method: the update's bits each interval, the interval from which every
    link codes with the adapted model, the delivered P-weighted PSNR of the base and the adapted run per interval,
    their difference summed over the intervals, and the break-even: the first interval by whose end that sum is
    at least 0 (None: not within the run)."""
    out = {"file": recorded_path(update), "bits": inst.update_bits, "adapted_model": inst.adapted.model_id.hex(),
           "schedule": f"each chosen link carries the update in {UPDATE_SHARE:.0%} of its budget u*T each interval "
                       "until all of it is on the link; its frames share the rest and are coded by the base model "
                       "until the interval after the last bit", "methods": {}}
    for method in per_interval[0]["methods"]:
        base = [e["methods"][method]["codecs"][MAE]["psnr_weighted"] for e in per_interval]
        adapted = [e["methods"][method]["codecs"][ADAPTED]["psnr_weighted"] for e in per_interval]
        mine = [f for f in records if f["method"] == method and f["codec"] == ADAPTED]
        if not mine:
            continue
        bits = [sum(f["update_bits"] for f in mine if f["interval"] == t) for t in range(len(per_interval))]
        all_adapted = next((t for t in range(len(per_interval))
                            if all(f["model"] == "adapted" for f in mine if f["interval"] >= t)), None)
        gain, total, even = [], 0.0, None
        for t, (b, a) in enumerate(zip(base, adapted)):
            total += (a or 0.0) - (b or 0.0)
            gain.append(json_number(total, 4))
            if even is None and total >= 0 and t >= (all_adapted or 0):
                even = t
        out["methods"][method] = {"update_bits_per_interval": bits, "all_adapted_from": all_adapted,
                                  "psnr_base": base, "psnr_adapted": adapted, "cumulative_gain_db": gain,
                                  "break_even_interval": even}
    return out


def _timing(coder: Coder) -> dict:
    coded = [f for (codec, *_), f in coder.frames.items() if codec == MAE]
    return {
        "frames_coded": len(coded),
        "encode_s_per_frame": _mean([f.encode_s for f in coded], 4),
        "encodes_per_frame": _mean([f.encodes for f in coded], 3),
        "decode_s_per_frame": _mean([f.decode_s for f in coded], 4),
        "total_s": None,
    }


def document(coder: Coder, methods: dict, frames, history: dict) -> dict:
    """Stage 5: the ``pipeline.json`` record (its ``timing.total_s`` is filled in last); ``history`` holds the
    intervals' records (``codecs``, ``intervals``, ``delivered``, ``records``)."""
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
        **history,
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
                 threads: int = 1, frames=None, intervals: int = 1, codecs: tuple[str, ...] = (MAE,), move: bool = False,
                 update=None, progress=None) -> dict:
    """Runs the pipeline on ``scenario`` (a YAML path) over ``intervals`` frame intervals and writes
    ``out``/pipeline.json, pipeline.csv, pipeline.png and the first interval's files atomically once every
    interval is done; returns the pipeline.json record.

    ``lut`` replaces the scenario's λ table, ``frames`` is the cameras' source (a video or a folder; None: the
    bundled samples), ``codecs`` the codecs every allocation is coded with (:data:`MAE` and classical ones of
    :mod:`pacp_eval.codecs` with a quality scale), ``move`` moves the vehicles at their speeds by one frame
    interval per interval (the problem rebuilt and re-allocated each time), ``update`` (an update file, with
    ``checkpoint`` the adapted model) adds the codec :data:`ADAPTED` beside the base MAE (:func:`update_record`),
    ``progress`` (optional) is called with a line of text after each interval.
    """
    t_start = time.perf_counter()
    codecs = tuple(dict.fromkeys(codecs))
    if update is not None:
        if MAE not in codecs:
            raise ConfigError("--update compares the adapted model with the base one: mae must be among --codecs")
        codecs = tuple(c for name in codecs for c in ((MAE, ADAPTED) if name == MAE else (name,)))
    inst = load_instance(scenario, checkpoint=checkpoint, precision=precision, lut=lut, frames=frames,
                         intervals=intervals, codecs=codecs, update=update)
    coder = Coder(inst, exact)
    first: dict = {}
    records: list[dict] = []
    per_interval: list[dict] = []
    utilities: dict[str, list[float]] = {}
    with torch_threads(threads), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MS-SSIM is undefined")  # small test cameras: reported as null
        problem = inst.problem
        for t in range(intervals):
            t0 = time.perf_counter()
            if move and t > 0:
                problem = build_problem(inst.scn, world=moved(inst.problem.world, t * inst.scn.frame_interval_s))
            allocations = allocate(problem)
            built = inst.build_s if t == 0 else 0.0  # interval 0's instance was built by load_instance
            entry = {"interval": t, "optimiser_s": json_number(time.perf_counter() - t0 + built, 4), "methods": {}}
            for name, alloc in allocations.items():
                utilities.setdefault(name, []).append(float(alloc.utility))
                entry["methods"][name] = {"utility": json_number(alloc.utility), "links": int(alloc.s.sum()), "codecs": {}}
                for codec in codecs:
                    links = [code_link(coder, codec, name, problem, alloc, int(l), t) for l in np.flatnonzero(alloc.s)]
                    method = summarise(alloc, links, inst.scn.cameras.count)
                    if t == 0 and codec == codecs[0]:
                        first[name] = method
                    records += [f for link in links for f in link["frames"]]
                    keep = ("frames_sent", "air_bits", "psnr_weighted", "ms_ssim_weighted")
                    entry["methods"][name]["codecs"][codec] = {k: method["summary"][k] for k in keep}
            per_interval.append(entry)
            if progress is not None:
                progress(f"interval {t + 1}/{intervals}: " + ", ".join(
                    f"{m} {c} {v['psnr_weighted']:.2f} dB" for m, e in entry["methods"].items()
                    for c, v in e["codecs"].items() if v["psnr_weighted"] is not None))
    history = {
        "codecs": list(codecs),
        "intervals": per_interval,
        "delivered": {m: {c: delivered([f for f in records if f["method"] == m and f["codec"] == c], utilities[m])
                          for c in codecs} for m in utilities},
        "records": records,
    }
    if update is not None:
        history["update"] = update_record(inst, per_interval, records, update)
    unsent = sum(not f["sent"] for f in records)
    doc = document(coder, first, frames, history)
    if unsent:
        warnings.warn(f"{unsent} of {len(records)} coded frame(s) not sent: even the codec's smallest file is above "
                      "the frame's share of its link's budget", stacklevel=2)
    png = render(doc)
    doc["timing"]["total_s"] = json_number(time.perf_counter() - t_start, 3)
    doc["timing"]["optimiser_s_per_interval"] = _mean([e["optimiser_s"] for e in per_interval], 4)
    write(out, doc, coder.files, png)
    return doc
