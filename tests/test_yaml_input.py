"""YAML files are hostile input (issue #43): each crafted scenario or training config is refused by
pacp_codec.yamlio.load_yaml with one short line, before anything large is built."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pacp_optimizer.scenario import load_scenario
from pacp_codec.errors import ConfigError
from pacp_training.config import load_config


def billion_laughs(levels: int) -> str:
    """``levels`` anchors, each a list of nine aliases of the one before: 9**levels strings if expanded."""
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


CASES = {
    "billion laughs": (billion_laughs(9), "line 5, column .*: more than 20,000 values with its aliases expanded"),
    "five levels of laughs": (billion_laughs(5), "more than 20,000 values with its aliases expanded"),
    "many aliases": ("a: &a 1\nb: [" + ", ".join(["*a"] * 65) + "]\n", "more than 64 aliases"),
    "50 MB": ("road: '" + "x" * (50 << 20) + "'\n", "more than the 262,144 bytes a"),
    "python object": ("road: !!python/object:os.system {}\n", "tag 'tag:yaml.org,2002:python/object:os.system' is not plain data"),
    "python apply": ("a: !!python/object/apply:os.system [echo]\n", "tag .* is not plain data"),
    "a local tag": ("a: !evil 1\n", "tag '!evil' is not plain data"),
    "nested blocks": ("".join(f"{' ' * i}k:\n" for i in range(40)) + " " * 40 + "k: 1\n", "nested more than 32 deep"),
    "100,000 nested [": ("[" * 100_000, "not valid YAML|nested more than 32 deep"),
    "an integer of 5,000 digits": ("a: " + "1" * 5000 + "\n", "not valid YAML \\(Exceeds the limit"),
    "two documents": ("a: 1\n---\nb: 2\n", "not valid YAML \\(line 2, column 1: but found another document"),
    "not UTF-8": (b"a: \xff\n", "not UTF-8 text"),
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("kind", ["scenario", "config"])
def test_a_crafted_yaml_file_is_refused_with_one_short_line(tmp_path, kind, case):
    text, message = CASES[case]
    path = tmp_path / f"{kind}.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ConfigError, match=message) as info:
        (load_scenario if kind == "scenario" else load_config)(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value) and len(str(info.value)) < 300


def test_anchors_aliases_and_merge_keys_within_the_bounds_still_load(tmp_path):
    from pacp_codec.yamlio import load_yaml

    path = tmp_path / "ok.yaml"
    path.write_text("base: &b {x: 1, y: [1, 2]}\nc:\n  <<: *b\n  y: 3\nd: *b\n")
    assert load_yaml(path) == {"base": {"x": 1, "y": [1, 2]}, "c": {"x": 1, "y": 3}, "d": {"x": 1, "y": [1, 2]}}


def test_what_the_fuzz_found_in_training_configs(tmp_path):
    """A key set to null is one not given; an unknown key with a newline in it, a data folder whose name is
    too long for the file system: one line each."""

    samples = str(Path(__file__).resolve().parents[1] / "samples")
    path = tmp_path / "c.yaml"
    path.write_text(f"data: {{train: {samples}, crop: 64}}\nlog:\n  out:\n")
    assert load_config(path).log.out.endswith("runs/train")
    for text, message in [(f"data: {{train: {samples}}}\nmodel: {{\"a\\nb\": 1}}\n", "unknown key\\(s\\) 'a\\\\nb'"),
                          ("data: {train: /" + "x" * 5000 + "}\n", "training data '/xxx.*\\.\\.\\. does not exist")]:
        path.write_text(text)
        with pytest.raises(ConfigError, match=message) as info:
            load_config(path)
        assert "\n" not in str(info.value) and len(str(info.value)) < 300


def test_a_long_extends_chain_is_refused(tmp_path):
    for i in range(40):
        (tmp_path / f"c{i}.yaml").write_text(f"extends: c{i + 1}.yaml\n")
    with pytest.raises(ConfigError, match="'extends' chains more than 16 files"):
        load_config(tmp_path / "c0.yaml")


#: The crafted scenarios of issue #43, as `pacp optimize` met them (the billion laughs hung past 60 s at 2.8 GB,
#: five levels of it exited with a 481,671-byte line, 50 MB hung in the parser, the tag gave four lines).
ISSUE_CASES = ["billion laughs", "five levels of laughs", "50 MB", "python object"]


@pytest.mark.parametrize("case", ISSUE_CASES)
@pytest.mark.parametrize("command", ["optimize", "train"])
def test_the_commands_refuse_the_issues_crafted_files_with_one_line_and_write_nothing(tmp_path, capsys, command,
                                                                                      case):
    from pacp_cli.main import main

    text, message = CASES[case]
    path, out = tmp_path / "crafted.yaml", tmp_path / "out"
    path.write_text(text)
    argv = (["optimize", "--scenario", str(path), "--out", str(out)] if command == "optimize"
            else ["train", "--config", str(path), "--print-config"])
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and len(captured.err) < 400 and "Traceback" not in captured.err
    assert captured.err.startswith(f"pacp {command}: error: {path}: ") and re.search(message, captured.err)
    assert captured.out == "" and not out.exists()
