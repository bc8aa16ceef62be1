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


def test_demo_runs_from_another_folder(installed, tmp_path):
    proc = _run(installed, tmp_path, "demo", "--out", "demo")
    assert proc.returncode == 0, proc.stderr
    assert "BD-rate of the MAE vs JPEG" in proc.stdout
    assert (tmp_path / "demo" / "report.html").is_file() and any((tmp_path / "demo" / "decoded").glob("*.png"))


def test_pipeline_and_optimize_run_from_another_folder(installed, tmp_path):
    proc = _run(installed, tmp_path, "pipeline", "--out", "pipe")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "pipe" / "pipeline.json").read_text())
    assert doc["links"] and all((tmp_path / "pipe" / f).is_file() for row in doc["links"] for f in row["files"])
    proc = _run(installed, tmp_path, "optimize", "--scenario", "paper_default", "--out", "opt")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "opt" / "allocation.json").is_file()
