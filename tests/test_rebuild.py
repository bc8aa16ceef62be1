"""``pacp rebuild`` and ``pacp lut --scenario``: every model-stamped file is declared with the command that rebuilds
it, the command rebuilds and checks a table, and a scenario's table is measured on its own cameras."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from pacp_cli.commands.rebuild import load_artefacts
from pacp_cli.main import main
from pacp_codec.lambda_table import SHIPPED_TABLE, LambdaTable
from test_shipped_paths import _tracked_files

REPO = Path(__file__).resolve().parents[1]
#: Text that names the model's id without being a file it stamps.
PROSE = (".md",)


def test_every_tracked_file_stamped_with_the_model_id_is_declared():
    declared = load_artefacts()
    names = {a.out for a in declared.tables + declared.measurements}
    names |= {also for a in declared.tables + declared.measurements for also in a.also}
    stamp = LambdaTable.load(SHIPPED_TABLE).model_id
    stamped = set()
    for path in _tracked_files():
        if path.suffix not in PROSE and path.suffix in (".json", ".html", ".yaml", ".csv", ".txt"):
            if stamp in path.read_text(encoding="utf-8", errors="replace"):
                stamped.add(str(path.relative_to(REPO)))
    assert stamped and stamped <= names, sorted(stamped - names)
    assert {a.out for a in declared.tables} >= {"pacp_codec/pretrained/mae_default_lut.json",
                                                "configs/scenarios/v2v_sidelink_lut.json"}


def _scenario(tmp_path: Path, size: tuple[int, int]) -> Path:
    data = yaml.safe_load((REPO / "configs" / "scenarios" / "v2v_sidelink.yaml").read_text())
    data["cameras"] = {"count": 2, "width_px": size[0], "height_px": size[1]}
    data["compression"]["table"] = "missing_lut.json"  # not needed to build it
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
def test_rebuild_runs_the_declared_commands_and_checks_the_stamp(tmp_path, capsys):
    """A declared scenario table is built from the scenario's cameras (their size, the frames fitted to it, the grid
    less its bottom points); a failing command or an undeclared --only is one line, status 2."""
    scenario = _scenario(tmp_path, (48, 32))
    shutil.copytree(REPO / "samples", tmp_path / "frames", ignore=shutil.ignore_patterns("LICENSE*", "*.py", "__pycache__"))
    artefacts = tmp_path / "artefacts.yaml"
    artefacts.write_text(yaml.safe_dump({"tables": [{"out": "t.json", "command": [
        "pacp", "lut", "--scenario", str(scenario), "--frames", "frames", "--count", "3", "--points", "4",
        "--trim", "1", "--min-gain", "0", "--out", "t.json"]}]}))
    assert main(["rebuild", "--artefacts", str(artefacts), "--root", str(tmp_path)]) == 0
    table = json.loads((tmp_path / "t.json").read_text())
    assert table["calibration"]["size"] == [48, 32] and len(table["calibration"]["images"]) == 3
    assert table["calibration"]["grid"].startswith("4 log-spaced") and 1 <= len(table["points"]) <= 3
    assert table["model_id"] == LambdaTable.load(SHIPPED_TABLE).model_id
    out = capsys.readouterr().out
    assert "at the model's smallest λ the frames take" in out and "rebuilt 1 file(s)" in out

    assert main(["rebuild", "--artefacts", str(artefacts), "--only", "other.json"]) == 2
    artefacts.write_text(yaml.safe_dump({"tables": [{"out": "t.json", "command": ["pacp", "lut", "--data", "none",
                                                                                    "--out", "t.json"]}]}))
    assert main(["rebuild", "--artefacts", str(artefacts), "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "pacp rebuild: error: pacp lut --data none --out t.json: exit status 2" in err


def test_a_scenario_table_needs_the_frames_and_a_cameras_section(tmp_path, capsys):
    scenario = _scenario(tmp_path, (48, 32))
    assert main(["lut", "--scenario", str(scenario), "--out", str(tmp_path / "t.json")]) == 2
    assert "--scenario needs --frames" in capsys.readouterr().err
    data = yaml.safe_load(scenario.read_text())
    del data["cameras"]
    scenario.write_text(yaml.safe_dump(data))
    assert main(["lut", "--scenario", str(scenario), "--frames", str(REPO / "samples"), "--out", str(tmp_path / "t.json")]) == 2
    assert "no cameras section" in capsys.readouterr().err and not (tmp_path / "t.json").exists()
