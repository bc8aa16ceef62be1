"""``pacp pipeline``: a codec-coupled scenario → PACP's and the baselines' allocations → codec → decoder.

A tiny codec-coupled scenario (4 vehicles, two 176x176 cameras, a narrow channel so that capacities fall
inside the codec's range) with a λ table measured on its own frames keeps this fast. The outputs parse,
every number is re-measured from the written ``.pacp`` files, every chosen ratio lies inside the table and
none is clamped, no frame exceeds its share of the budget (exact mode fills it to within 3 %), and bad
input is a one-line error with nothing written.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from pacp_cli.main import main
from pacp_codec.lambda_table import LambdaTable
from pacp_codec.metrics import ms_ssim, psnr
from pacp_pipeline.camera import camera_frames, fit_to_camera

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "configs" / "scenarios"
CAMERA = (176, 176)  # MS-SSIM needs 161 px a side


@pytest.fixture(scope="module")
def tiny(codec, tmp_path_factory) -> Path:
    """v2v_sidelink cut down: 4 vehicles on 80 m, two 176x176 cameras, K = 4 sub-channels of 22.5 kHz (C·T in the
    table's range), and a λ table measured on the very frames the senders code (the bundled samples, fitted)."""
    from pacp_codec.rate_control import build_table

    tmp = tmp_path_factory.mktemp("tiny")
    images, _ = camera_frames(None, 4, *CAMERA)
    grid = list(np.geomspace(*codec.lmbda_range, 8))[1:-1]  # short of the model's ends: every frame reaches the table's
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "points left out of the λ table")
        build_table(codec, images, grid).save(tmp / "tiny_lut.json")
    data = yaml.safe_load((SCENARIOS / "v2v_sidelink.yaml").read_text())
    data.update(name="tiny", seed=0)
    data["traffic"]["vehicles"] = 4
    data["road"]["length_m"] = 80
    data["cameras"] = {"count": 2, "width_px": CAMERA[0], "height_px": CAMERA[1]}
    data["channel"].update(bandwidth_MHz=0.09, subchannels=4)
    data["compression"]["table"] = "tiny_lut.json"
    (tmp / "tiny.yaml").write_text(yaml.safe_dump(data))
    return tmp / "tiny.yaml"


def run_pipeline(*args) -> tuple[int, str, str]:
    """Runs ``pacp pipeline ARGS`` in this process; returns (exit status, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(), contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        warnings.simplefilter("always")
        rc = main(["pipeline", *map(str, args)])
    return rc, stdout.getvalue(), stderr.getvalue()


def _run(tiny, tmp_path_factory, *extra) -> tuple[Path, dict, str]:
    out = tmp_path_factory.mktemp("pipeline")
    rc, stdout, stderr = run_pipeline("--scenario", tiny, "--out", out, *extra)
    assert rc == 0, stderr
    return out, json.loads((out / "pipeline.json").read_text()), stdout


@pytest.fixture(scope="module")
def exact_run(tiny, tmp_path_factory):
    return _run(tiny, tmp_path_factory, "--exact")


@pytest.fixture(scope="module")
def table_run(tiny, tmp_path_factory):
    return _run(tiny, tmp_path_factory)


def _links(doc: dict) -> list[dict]:
    return [link for m in doc["methods"].values() for link in m["links"]]


def _filled(frame: dict, doc: dict) -> bool:
    """Whether exact mode filled a frame's budget to within 3 %, or, where the budget is more than the frame takes at
    the table's top λ (a frame simpler than the table's mean there), coded it at that λ, under the budget."""
    top = frame["lmbda"] >= doc["lut"]["lmbda_range"][1] * (1 - 1e-6)
    return frame["achieved_bits"] <= frame["budget_bits"] and (top or frame["achieved_bits"] >= 0.97 * frame["budget_bits"])


@pytest.mark.slow
def test_outputs_parse_and_name_every_field(exact_run):
    out, doc, stdout = exact_run
    assert doc["format"] == "pacp-pipeline/2" and doc["ratios"] == "codec" and doc["mode"] == "exact"
    assert doc["frame_interval"] == pytest.approx(0.1) and doc["cameras"] == {"count": 2, "width_px": 176, "height_px": 176}
    assert set(doc["methods"]) == {"PACP", "DMDDA", "FTS", "No Fusion"}
    assert doc["links"] == doc["methods"]["PACP"]["links"] and doc["links"]
    assert doc["methods"]["No Fusion"]["summary"]["links"] == 0
    for link in _links(doc):
        assert {"allocated_bits", "channel_bits", "achieved_bits", "clamped", "lmbda", "psnr", "ms_ssim"} <= set(link)
        assert f"{link['tx']}→{link['rx']}" in stdout
    rows = list(csv.DictReader((out / "pipeline.csv").open()))
    assert len(rows) == len(_links(doc))
    assert [int(r["achieved_bits"]) for r in rows] == [l["achieved_bits"] for l in _links(doc)]
    assert (out / "pipeline.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "λ spread" in stdout and "whole pipeline" in stdout
    for key in ("allocated_bits", "channel_bits", "achieved_bits", "psnr", "ms_ssim", "lmbda"):
        assert key in doc["units"]


@pytest.mark.slow
def test_every_number_is_measured_on_the_files(exact_run, codec):
    out, doc, _ = exact_run
    images, _ = camera_frames(None, 4 * 2, *CAMERA)
    T = doc["frame_interval"]
    for link in _links(doc):
        assert len(link["files"]) == 2 and len(link["frames"]) == 2
        sizes = [len((out / f).read_bytes()) for f in link["files"]]
        assert link["achieved_bits"] == 8 * sum(sizes)
        assert link["allocated_bits"] == pytest.approx(link["u"] * 1e6 * T, abs=0.1)
        assert link["channel_bits"] == pytest.approx(link["C"] * 1e6 * T, abs=0.1)
        assert link["fits"] == (link["achieved_bits"] <= link["channel_bits"])
        decoded_psnr = []
        for c, (name, frame) in enumerate(zip(link["files"], link["frames"])):
            data = (out / name).read_bytes()
            image = images[link["tx"] * 2 + c]
            assert codec.read_header(data).lmbda == pytest.approx(frame["lmbda"], rel=1e-6)
            decoded = codec.decompress(data)
            decoded_psnr.append(psnr(image, decoded))
            assert frame["psnr"] == pytest.approx(decoded_psnr[-1], abs=1e-3)
        assert link["psnr"] == pytest.approx(np.mean(decoded_psnr), abs=1e-3)
    first = doc["links"][0]
    data = (out / first["files"][0]).read_bytes()
    assert first["frames"][0]["ms_ssim"] == pytest.approx(ms_ssim(images[first["tx"] * 2], codec.decompress(data)), abs=1e-5)


def test_exact_mode_ratios_stay_in_the_table_and_every_budget_is_filled_to_within_3_percent(exact_run, tiny):
    _, doc, _ = exact_run
    table = LambdaTable.load(tiny.with_name("tiny_lut.json"))
    lo, hi = table.ratio_range
    assert doc["lut"]["ratio_range"] == pytest.approx([lo, hi])
    for link in _links(doc):
        assert lo - 1e-9 <= link["r"] <= hi + 1e-9 and link["clamped"] is False
        assert link["within_budget"] and link["fits"] and link["achieved_bits"] <= link["allocated_bits"]
        assert all(_filled(frame, doc) for frame in link["frames"])
    assert sum(link["reached"] for link in _links(doc)) >= len(_links(doc)) / 2  # most budgets are below the top
    pacp_lmbdas = doc["methods"]["PACP"]["summary"]["lmbda_range"]
    assert pacp_lmbdas[1] > pacp_lmbdas[0]  # different λ on different links


@pytest.mark.slow
def test_table_mode_never_exceeds_a_budget(table_run):
    _, doc, _ = table_run
    assert doc["mode"] == "table"
    for link in _links(doc):
        assert link["clamped"] is False and link["within_budget"] and link["fits"]
        assert all(f["achieved_bits"] <= f["budget_bits"] for f in link["frames"])


def test_the_allocations_are_the_optimisers_and_hold_every_constraint(exact_run, tiny):
    from pacp_optimizer.algorithm import pacp
    from pacp_optimizer.baselines import BASELINES
    from pacp_optimizer.problem import build_problem
    from pacp_optimizer.scenario import load_scenario
    from pacp_optimizer.verify import verify

    _, doc, _ = exact_run
    pb = build_problem(load_scenario(tiny))
    for name, solve in {"PACP": pacp, **BASELINES}.items():
        a = solve(pb)
        verify(pb, a, gate=name == "PACP")
        got = [(l["tx"], l["rx"]) for l in doc["methods"][name]["links"]]
        assert got == [(int(pb.tx[l]), int(pb.rx[l])) for l in np.flatnonzero(a.s)]
        assert doc["methods"][name]["utility"] == pytest.approx(a.utility, rel=1e-6)


def test_the_delivered_quality_summary_adds_up(exact_run):
    _, doc, _ = exact_run
    for name, method in doc["methods"].items():
        s, links = method["summary"], method["links"]
        assert s["links"] == len(links) and s["frames"] == 2 * len(links)
        assert s["air_bits"] == sum(l["achieved_bits"] for l in links)
        if links:
            weighted = sum(l["P"] * l["psnr"] for l in links) / sum(l["P"] for l in links)
            assert s["psnr_weighted"] == pytest.approx(weighted, abs=1e-3)
            assert 0 < s["ms_ssim_weighted"] <= 1
        else:
            assert s["psnr_weighted"] is None and method["utility"] == 0


def _bad(tmp_path, tiny, edit) -> Path:
    data = yaml.safe_load(tiny.read_text())
    data["compression"]["table"] = str(tiny.with_name("tiny_lut.json"))
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("cameras"), "ratios: codec needs a cameras section"),
        (lambda d: d["compute"].update(local_data_Mbit_per_frame=40), "must not be given: it follows from the cameras section"),
        (lambda d: d.pop("channel"), "channel is missing"),
        (lambda d: d["channel"].pop("subchannels"), "channel.subchannels is missing"),
    ],
)
def test_a_scenario_with_missing_or_contradictory_cameras_or_channel_exits_2(tmp_path, tiny, edit, message):
    out = tmp_path / "out"
    rc, _, stderr = run_pipeline("--scenario", _bad(tmp_path, tiny, edit), "--out", out)
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and message in lines[0] and not out.exists()


def test_a_paper_reading_scenario_exits_2(tmp_path):
    out = tmp_path / "out"
    rc, _, stderr = run_pipeline("--scenario", "small", "--out", out)
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "needs a codec-coupled scenario" in lines[0] and "[0.3, 0.95]" in lines[0]
    assert not out.exists()


def test_a_table_from_another_model_exits_2(tmp_path, tiny, other_model_file):
    out = tmp_path / "out"
    rc, _, stderr = run_pipeline("--scenario", tiny, "--checkpoint", other_model_file, "--out", out)
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "was measured with model" in lines[0] and not out.exists()


def test_missing_frames_exit_2(tmp_path, tiny):
    out = tmp_path / "out"
    rc, _, stderr = run_pipeline("--scenario", tiny, "--frames", tmp_path / "nothing.mp4", "--out", out)
    assert rc == 2 and "no such video file or folder" in stderr and not out.exists()


def test_camera_frames_from_a_video_and_a_folder(tmp_path):
    import cv2

    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for k in range(6):
        writer.write(np.full((48, 64, 3), 40 * k, np.uint8))
    writer.release()
    frames, names = camera_frames(video, 3, 32, 32)
    assert [f.shape for f in frames] == [(32, 32, 3)] * 3 and names == ["clip.avi#0", "clip.avi#2", "clip.avi#4"]
    assert [int(f.mean()) for f in frames] == pytest.approx([0, 80, 160], abs=3)  # spaced evenly, in order
    folder = tmp_path / "imgs"
    folder.mkdir()
    from pacp_codec.image import save_image

    save_image(np.zeros((20, 40, 3), np.uint8), folder / "a.png")
    frames, names = camera_frames(folder, 3, 16, 16)
    assert names == ["a.png"] * 3 and frames[0].shape == (16, 16, 3)


def test_fit_to_camera_covers_and_crops_without_stretching():
    image = np.zeros((270, 480, 3), np.uint8)
    image[:, 240:] = 255  # right half white
    fitted = fit_to_camera(image, 960, 540)  # 2x
    assert fitted.shape == (540, 960, 3) and fitted[:, :470].max() < 10 and fitted[:, 490:].min() > 245
    square = fit_to_camera(image, 200, 200)  # scaled to 200 high, the middle 200 columns kept
    assert square.shape == (200, 200, 3) and square[:, :90].max() < 10 and square[:, 110:].min() > 245
    assert fit_to_camera(image, 480, 270) is image


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    """Eight consecutive frames of a moving camera: a window of a bundled sample sliding 3 px a frame."""
    from pacp_codec.image import load_image, save_image

    folder = tmp_path_factory.mktemp("clip")
    image = load_image(ROOT / "samples" / "dashcam_000.png")
    for k in range(8):
        save_image(np.ascontiguousarray(image[40:240, 60 + 3 * k:260 + 3 * k]), folder / f"f{k:02d}.png")
    return folder


@pytest.fixture(scope="module")
def over_time(tiny, clip, tmp_path_factory):
    return _run(tiny, tmp_path_factory, "--exact", "--frames", clip, "--intervals", 3,
                "--codecs", "mae", "webp", "jpeg", "avif", "jxl")


@pytest.mark.slow
def test_no_frame_of_any_codec_is_over_its_budget_and_each_codec_codes_the_same_allocations(over_time):
    _, doc, stdout = over_time
    assert doc["codecs"] == ["mae", "webp", "jpeg", "avif", "jxl"] and len(doc["intervals"]) == 3
    records = doc["records"]
    assert {f["codec"] for f in records} == set(doc["codecs"])
    for f in records:
        assert {"interval", "codec", "method", "tx", "rx", "camera", "budget_bits", "achieved_bits", "encodes",
                "psnr", "ms_ssim", "encode_s", "decode_s"} <= set(f) and ("lmbda" in f or "quality" in f)
        assert f["achieved_bits"] <= f["budget_bits"]
        assert f["sent"] == (f["psnr"] is not None) and (f["achieved_bits"] > 0) == f["sent"]
    for t in range(3):
        for method in ("PACP", "DMDDA", "FTS"):
            per_codec = {c: sorted((f["tx"], f["rx"], f["camera"], f["budget_bits"]) for f in records
                                   if f["interval"] == t and f["method"] == method and f["codec"] == c) for c in doc["codecs"]}
            assert all(v == per_codec["mae"] for v in per_codec.values())  # same links, same budgets
    for method, per in doc["delivered"].items():
        for codec, d in per.items():
            mine = [f for f in records if f["method"] == method and f["codec"] == codec]
            sent = [f for f in mine if f["sent"]]
            assert d["frames"] == len(mine) and d["frames_sent"] == len(sent) and d["over_budget"] == 0
            assert d["air_bits"] == sum(f["achieved_bits"] for f in mine)
            if sent:
                weighted = sum(f["P"] * f["psnr"] for f in sent) / sum(f["P"] for f in sent)
                assert d["psnr_weighted"] == pytest.approx(weighted, abs=1e-3)
    assert all(e["optimiser_s"] > 0 for e in doc["intervals"])
    assert "delivered over 3 interval(s)" in stdout


@pytest.mark.slow
def test_memory_lowers_the_encodes_per_frame_on_consecutive_frames(over_time):
    _, doc, _ = over_time
    mae = [f for f in doc["records"] if f["codec"] == "mae" and f["sent"]]
    first = np.mean([f["encodes"] for f in mae if f["interval"] == 0])
    later = np.mean([f["encodes"] for f in mae if f["interval"] > 0])
    assert later < first, (first, later)
    assert all(_filled(f, doc) for f in mae)  # exact mode
    webp = [f for f in doc["records"] if f["codec"] == "webp" and f["sent"]]
    assert np.mean([f["encodes"] for f in webp if f["interval"] > 0]) < np.mean([f["encodes"] for f in webp if f["interval"] == 0])


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--codecs", "mae", "h266"], "unknown codec(s) h266"),
        (["--codecs", "mae,h266"], "unknown codec(s) h266"),  # commas separate names as spaces do
        (["--codecs", "jpeg2000"], "no quality setting"),
        (["--intervals", "5"], "--intervals 5: the bundled samples has only 4 frames"),
        (["--intervals", "0"], "--intervals must be at least 1"),
    ],
)
def test_an_unknown_codec_or_more_intervals_than_frames_exit_2(tmp_path, tiny, extra, message):
    out = tmp_path / "out"
    rc, _, stderr = run_pipeline("--scenario", tiny, "--out", out, *extra)
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and message in lines[0] and not out.exists(), stderr


def test_camera_streams_are_consecutive_frames_of_their_own(clip):
    from pacp_pipeline.camera import camera_streams

    streams, names = camera_streams(clip, 3, 4, 64, 64)
    assert names == [[f"f{k:02d}.png" for k in range(s, s + 4)] for s in (0, 1, 3)]  # starts k * (8 - 4 + 1) // 3
    assert all(len(s) == 4 and s[0].shape == (64, 64, 3) for s in streams)


@pytest.mark.slow
def test_moving_vehicles_are_re_allocated_every_interval(tiny, tmp_path_factory):
    """--move: the second interval's links are those of vehicles 0.1 s further on (other distances), allocated
    afresh; without it the allocation is the same in every interval."""
    _, moving, stdout = _run(tiny, tmp_path_factory, "--intervals", 2, "--move")
    _, still, _ = _run(tiny, tmp_path_factory, "--intervals", 2)

    def links(doc, t):
        return {(f["method"], f["tx"], f["rx"]): (f["distance"], f["budget_bits"]) for f in doc["records"] if f["interval"] == t}

    assert links(still, 0) == links(still, 1)
    assert links(moving, 0) != links(moving, 1)
    assert any(v[0] != links(moving, 0)[k][0] for k, v in links(moving, 1).items() if k in links(moving, 0))
    assert all(e["optimiser_s"] > 0 for e in moving["intervals"]) and "vehicles moved" in stdout


@pytest.fixture(scope="module")
def adapted(tiny, tmp_path_factory) -> tuple[Path, Path]:
    """An update of the shipped model that moves a few synthesis weights by one step, the adapted model it makes,
    and that model's λ table beside it (measured on the tiny scenario's frames)."""
    import torch

    from pacp_codec.checkpoint import load_model, save_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec
    from pacp_codec.lambda_table import default_table_path
    from pacp_codec.rate_control import build_table
    from pacp_codec.update import adapted_names, encode_update, fresh_copy, make_update, quantization_steps

    folder = tmp_path_factory.mktemp("adapted")
    base, _ = load_model(DEFAULT_CHECKPOINT)
    steps = quantization_steps(base, adapted_names(base, ["all"]))
    model = fresh_copy(base)
    with torch.no_grad():
        flat = dict(model.named_parameters())["g_s.0.weight"].view(-1)
        flat[:50] += 2 * steps["g_s.0.weight"]
    (folder / "update.pacpu").write_bytes(encode_update(make_update(base, model, ["all"], steps,
                                                                    {"relative": 0.1, "small": 5e-4})))
    save_model(model, folder / "model.safetensors")
    images, _ = camera_frames(None, 4, *CAMERA)
    codec = Codec.from_checkpoint(folder / "model.safetensors")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "points left out of the λ table")
        build_table(codec, images, list(np.geomspace(*codec.lmbda_range, 8))[1:-1]).save(
            default_table_path(folder / "model.safetensors"))
    return folder / "model.safetensors", folder / "update.pacpu"


@pytest.mark.slow
def test_the_updates_bits_are_taken_from_the_budgets_of_the_links_it_serves(tiny, adapted, tmp_path_factory):
    model, update = adapted
    _, doc, stdout = _run(tiny, tmp_path_factory, "--intervals", 2, "--checkpoint", model, "--update", update)
    bits = 8 * update.stat().st_size
    assert doc["codecs"] == ["mae", "mae-adapted"] and doc["update"]["bits"] == bits
    base = {(f["interval"], f["method"], f["tx"], f["rx"], f["camera"]): f for f in doc["records"] if f["codec"] == "mae"}
    carried: dict[tuple, float] = {}
    for f in (f for f in doc["records"] if f["codec"] == "mae-adapted"):
        b = base[(f["interval"], f["method"], f["tx"], f["rx"], f["camera"])]
        carried[(f["method"], f["tx"], f["rx"])] = carried.get((f["method"], f["tx"], f["rx"]), 0) + f["update_bits"]
        # the frame's share of the budget less its share of the update, to the byte
        assert abs(b["budget_bits"] - f["budget_bits"] - f["update_bits"]) < 8 * 2
        assert f["achieved_bits"] <= f["budget_bits"]
        assert (f["model"] == "adapted") == (f["interval"] == 1)  # this small update goes whole in the first interval
    assert carried and all(v == pytest.approx(bits) for v in carried.values())  # every link carried all of it
    assert "break-even" in stdout and set(doc["update"]["methods"]) == {"PACP", "DMDDA", "FTS"}


def test_a_missing_update_or_one_without_the_adapted_model_exits_2(tmp_path, tiny):
    out = tmp_path / "out"
    rc, _, stderr = run_pipeline("--scenario", tiny, "--out", out, "--checkpoint", tmp_path / "m.safetensors",
                                 "--update", tmp_path / "none.pacpu")
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "no such update file" in lines[0] and not out.exists(), stderr
    rc, _, stderr = run_pipeline("--scenario", tiny, "--out", out, "--update", tmp_path / "none.pacpu")
    assert rc == 2 and "--update needs --checkpoint ADAPTED" in stderr and not out.exists()


@pytest.mark.slow
def test_a_frame_starts_from_its_picture_on_another_of_the_senders_links_of_the_same_method(tiny, clip):
    from pacp_pipeline.run import Coder, load_instance

    inst = load_instance(tiny, checkpoint=None, precision="auto", lut=None, frames=clip, intervals=2)
    share = int(0.7 * CAMERA[0] * CAMERA[1] / 8)  # bytes, about 0.7 bpp
    cold = Coder(inst, exact=True).code("mae", 0, 0, 0, share, ("PACP", 0, 2))
    coder = Coder(inst, exact=True)
    coder.code("mae", 0, 0, 0, int(1.06 * share), ("DMDDA", 0, 1))  # another method: another sender's system
    again = coder.code("mae", 0, 0, 0, share, ("PACP", 0, 2))
    assert (again.data, again.encodes) == (cold.data, cold.encodes)
    coder.code("mae", 0, 0, 0, int(1.06 * share), ("PACP", 0, 1))
    other = int(0.97 * share)  # not a share coded before: no cached frame
    warm = coder.code("mae", 0, 0, 0, other, ("PACP", 0, 3))  # PACP 0→3: the same picture coded for 0→1 first
    cold = Coder(inst, exact=True).code("mae", 0, 0, 0, other, ("PACP", 0, 3))
    assert warm.encodes < cold.encodes and 0.97 * other <= len(warm.data) <= other
    new = coder.code("mae", 1, 0, 0, share, ("PACP", 0, 4))  # a link new in interval 1: from the camera's last frame
    fresh = Coder(inst, exact=True).code("mae", 1, 0, 0, share, ("PACP", 0, 4))
    assert new.encodes < fresh.encodes and 0.97 * share <= len(new.data) <= share
