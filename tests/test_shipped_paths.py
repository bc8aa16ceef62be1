"""Shipped files record no path of the machine they were made on: the writers record paths with
pacp_codec.fileio.recorded_path(s), and no tracked text file or model file's metadata holds one."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from pacp_codec import fileio
from pacp_codec.fileio import recorded_path, recorded_paths

REPO = Path(__file__).resolve().parents[1]

#: Suffixes of the tracked files scanned as text: records, configs and documentation.
TEXT_SUFFIXES = {".json", ".yaml", ".yml", ".md", ".html", ".csv", ".txt", ".toml"}

#: An absolute path of a machine: a POSIX one under a folder of users, machines or scratch space, or a Windows drive.
MACHINE_PATH = re.compile(r"(?<![\w.~/-])(?:/(?:work|home|tmp|root|Users|mnt|media|scratch|private)/|[A-Za-z]:[\\/]+\w)")


@pytest.fixture
def tree(tmp_path, monkeypatch):
    """A repository at TREE/repo, with a data folder beside it in TREE/shared."""
    repo = tmp_path / "tree" / "repo"
    (repo / "pacp_codec").mkdir(parents=True)
    (tmp_path / "tree" / "shared" / "data" / "kodak").mkdir(parents=True)
    monkeypatch.setattr(fileio, "REPO_ROOT", repo)
    return repo


def test_recorded_path_is_relative_to_the_repository_or_its_tree(tree, tmp_path, monkeypatch):
    assert recorded_path(tree / "pacp_codec" / "m.safetensors") == "pacp_codec/m.safetensors"
    assert recorded_path(tree.parent / "shared" / "data" / "kodak") == "shared/data/kodak"
    assert recorded_path(tmp_path / "elsewhere" / "kodak") == "kodak"
    monkeypatch.chdir(tree / "pacp_codec")
    assert recorded_path("../../shared/data/kodak") == "shared/data/kodak"
    assert recorded_path("x.json") == "pacp_codec/x.json"


def test_recorded_paths_changes_absolute_paths_only(tree):
    argv = [str(tree / ".venv" / "bin" / "pacp"), "eval", "--data", str(tree.parent / "shared" / "data" / "kodak"),
            f"--out={tree / 'results' / 'kodak'}", "--limit", "2", "../rel", "a=/b"]
    assert recorded_paths(argv) == [".venv/bin/pacp", "eval", "--data", "shared/data/kodak", "--out=results/kodak",
                                    "--limit", "2", "../rel", "a=/b"]
    nested = {"data": {"train": str(tree / "d"), "crop": 128, "none": None}, "config": tree / "c.yaml", "runs": ("runs/x",)}
    assert recorded_paths(nested) == {"data": {"train": "d", "crop": 128, "none": None}, "config": "c.yaml", "runs": ["runs/x"]}


def test_model_files_record_provenance_paths_relative(tree, tmp_path):
    from pacp_codec.checkpoint import load_model, save_model
    from pacp_codec.models import MAEConfig, ModulatedAutoencoder

    path = tmp_path / "m.safetensors"
    save_model(ModulatedAutoencoder(MAEConfig(N=8, M=8, hidden=8)), path, config=str(tree / "configs" / "a.yaml"),
               train_config={"data": {"train": str(tree.parent / "shared" / "data" / "kodak"), "val": ""},
                             "log": {"out": str(tree / "runs" / "a")}})
    provenance = load_model(path)[1]
    assert provenance == {"config": "configs/a.yaml",
                          "train_config": {"data": {"train": "shared/data/kodak", "val": ""}, "log": {"out": "runs/a"}}}


def test_evaluation_notes_and_reasons_name_no_folder(tmp_path):
    import numpy as np
    from PIL import Image

    from pacp_eval.data import load_eval_images

    Image.fromarray(np.zeros((32, 32, 4), np.uint8)).save(tmp_path / "a.png")
    (tmp_path / "b.png").write_bytes(b"junk")
    with pytest.warns(UserWarning, match=re.escape(str(tmp_path))):
        images, skipped = load_eval_images(tmp_path)
    assert images[0].notes[0].startswith("alpha channel dropped")
    assert skipped == [{"file": "b.png", "reason": skipped[0]["reason"]}] and skipped[0]["reason"].startswith("not a readable image")


def _tracked_files() -> list[Path]:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return [REPO / name for name in out.split("\0") if name and (REPO / name).is_file()]


def test_machine_path_pattern():
    folders = ("work", "home", "tmp", "root", "Users", "mnt", "media", "scratch", "private")
    for text in [f'"/{f}/a/x"' for f in folders] + [f"--out /{folders[2]}/ev", '"C:\\\\a\\\\b"', "D:/data"]:
        assert MACHINE_PATH.search(text), text
    for text in ("../shared/data/kodak", "runs/v2s27", "https://github.com/tmp/x", "shared/data/tmp/x", "a:b", "/usr/bin/env"):
        assert not MACHINE_PATH.search(text), text


def test_no_tracked_text_file_holds_a_machine_path():
    found = []
    for path in _tracked_files():
        if path.suffix.lower() not in TEXT_SUFFIXES:
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for match in MACHINE_PATH.finditer(line):
                found.append(f"{path.relative_to(REPO)}:{number}: {line[match.start():match.start() + 60]}")
    assert not found, "\n".join(found)


def test_no_tracked_model_file_records_a_machine_path():
    from safetensors import safe_open

    found = []
    for path in _tracked_files():
        if path.suffix == ".safetensors":
            with safe_open(str(path), framework="pt") as fh:
                for key, value in (fh.metadata() or {}).items():
                    found += [f"{path.relative_to(REPO)} {key}: {m.group(0)}" for m in MACHINE_PATH.finditer(value)]
    assert not found, "\n".join(found)
