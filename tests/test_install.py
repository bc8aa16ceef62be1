"""pacp installed from its wheel (not editable) runs the demo and the pipeline from another folder.

The wheel is built from this checkout and installed with ``pip --no-deps`` into
a scratch virtual environment that reaches the dependencies (torch,
CompressAI, ...) through a path file naming this interpreter's site-packages;
a path file's own path files are not processed, so this checkout's editable
install stays out of it. Every run starts in an empty folder outside the
checkout, so only package data (``pacp_configs``, ``pacp_samples``, the
shipped model) can be found.
"""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The scratch venv's ``bin`` folder, with pacp installed from its wheel."""
    root = tmp_path_factory.mktemp("install")
    wheels = root / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(REPO),
                    "-w", str(wheels)], check=True, capture_output=True, cwd=root)
    env_dir = root / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    scratch_site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                       check=True, capture_output=True, text=True).stdout.strip())
    (scratch_site / "dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    wheel = next(wheels.glob("pacp-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-compile", "--target", str(scratch_site),
                    str(wheel)], check=True, capture_output=True, cwd=root)
    return env_dir / "bin"


def _run(bin_dir: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(bin_dir / "python"), "-m", "pacp_cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_the_wheel_holds_its_code_and_data_and_loads_from_the_scratch_venv(installed, tmp_path):
    where = subprocess.run([str(installed / "python"), "-c",
                            "import pacp_cli, pacp_codec.codec as c, pacp_configs, pacp_samples, json; "
                            "print(json.dumps([pacp_cli.__file__, str(c.DEFAULT_CHECKPOINT), pacp_configs.__file__, pacp_samples.__file__]))"],
                           cwd=tmp_path, check=True, capture_output=True, text=True).stdout
    for path in json.loads(where):
        assert str(installed.parent) in path and not path.startswith(str(REPO)), path


def test_demo_runs_from_another_folder_and_its_figures_are_the_codecs(installed, tmp_path, codec):
    """The installed demo's rd.json holds what this checkout's codec measures (bytes, PSNR) for each sample and λ,
    and its decoded images are this codec's pixels."""
    from pacp_codec.image import load_image
    from pacp_codec.metrics import psnr

    proc = _run(installed, tmp_path, "demo", "--out", "demo")
    assert proc.returncode == 0, proc.stderr
    assert "BD-rate of the MAE vs JPEG" in proc.stdout and (tmp_path / "demo" / "report.html").is_file()
    record = json.loads((tmp_path / "demo" / "rd.json").read_text())
    assert record["checkpoint"]["model_id"] == codec.model_id.hex()
    points = record["codecs"]["mae"]["points"]
    assert len(points) == len(record["images"]) * len(record["settings"]["lmbdas"])
    for point in points[:: max(1, len(points) // 4)]:  # a few (image, λ) across the run
        image = load_image(REPO / "samples" / point["image"])
        data = codec.compress(image, point["param"])
        decoded = codec.decompress(data)
        assert point["bytes"] == len(data) and point["psnr"] == pytest.approx(psnr(image, decoded), abs=1e-9)
        png = tmp_path / "demo" / "decoded" / f"{Path(point['image']).stem}_lmbda{point['param']:.4g}.png"
        assert np.array_equal(load_image(png), decoded), png


def test_pipeline_and_optimize_run_from_another_folder(installed, tmp_path, codec):
    """The installed pipeline's files decode, with this checkout's codec, to the sizes and PSNRs its record gives;
    the installed optimiser's allocation is this checkout's."""
    from pacp_codec.metrics import psnr
    from pacp_pipeline.camera import camera_streams

    proc = _run(installed, tmp_path, "pipeline", "--out", "pipe")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "pipe" / "pipeline.json").read_text())
    cams = doc["cameras"]
    streams, names = camera_streams(None, len(doc["frames"]["names"]), 1, cams["width_px"], cams["height_px"])
    assert names == doc["frames"]["names"] and doc["links"]
    for link in doc["links"][:2]:
        first = [frame for frame in link["frames"] if frame["interval"] == 0]
        assert len(first) == len(link["files"]) == cams["count"]
        for frame, name in zip(first, link["files"]):
            data = (tmp_path / "pipe" / name).read_bytes()
            assert 8 * len(data) == frame["achieved_bits"] <= frame["budget_bits"]
            image = streams[link["tx"] * cams["count"] + frame["camera"]][0]
            assert round(psnr(image, codec.decompress(data)), 4) == frame["psnr"]
    proc = _run(installed, tmp_path, "optimize", "--scenario", "paper_default", "--out", "opt")
    assert proc.returncode == 0, proc.stderr
    mine = tmp_path / "mine"
    from pacp_cli.main import main

    assert main(["optimize", "--scenario", "paper_default", "--out", str(mine)]) == 0
    installed_alloc = json.loads((tmp_path / "opt" / "allocation.json").read_text())
    checkout_alloc = json.loads((mine / "allocation.json").read_text())
    assert installed_alloc["links"] == checkout_alloc["links"]
