"""Every reader pacp has, fuzzed as the bitstream is (issue #43): .pacp files, update files, scenario and
training-config YAML, λ tables, and the export folder's files as the standalone decoder reads them.

Each case is a valid file damaged by hypothesis (``tests/hostile_inputs.py``). In this process, every case
must be read or refused with the reader's one-line error: never a traceback. A sample goes through the
command line, in a fresh process: exit status 0, or 2 with one line and nothing written, within a time limit
(a hang fails). The default run has a fixed small budget (derandomized: the same cases every run); the
``slow`` marker runs more, drawn afresh. ``scripts/fuzz_readers.py`` runs a bigger batch and prints its
figures (cases, refused, accepted, worst time and memory).
"""

from __future__ import annotations

import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hostile_inputs import READERS, judge, judge_cli, judge_main

#: (cases read, cases through the command in this process, cases through the command in a fresh process) per
#: reader: the default run's and the slow run's.
BUDGETS = [pytest.param((12, 3, 0), id="fixed"), pytest.param((150, 20, 4), id="long", marks=pytest.mark.slow)]
FIXED = BUDGETS[0].values[0]


@pytest.fixture(scope="module")
def readers(tmp_path_factory):
    made = {}
    for name, make in READERS.items():
        folder = tmp_path_factory.mktemp(name.replace(" ", "_"))
        built = make(folder)
        for reader in built if isinstance(built, list) else [built]:
            made[reader.name] = reader
    return made


def _fuzz(reader, budget: int, fixed: bool, check, tmp_path):
    @settings(max_examples=budget, deadline=None, derandomize=fixed, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
    @given(data=st.data())
    def case(data):
        check(reader, reader.case(data.draw), tmp_path)

    case()


NAMES = ["pacp", "pacp v2", "update", "scenario", "config", "lut", "export manifest", "export entropy model",
         "export context tables", "export .pacp", "export .pacp v2"]


@pytest.mark.parametrize("budget", BUDGETS)
@pytest.mark.parametrize("name", NAMES)
def test_every_damaged_file_is_read_or_refused_in_one_line(readers, name, budget, tmp_path):
    _fuzz(readers[name], budget[0], budget == FIXED, judge, tmp_path)


@pytest.mark.parametrize("budget", BUDGETS)
@pytest.mark.parametrize("name", NAMES)
def test_the_command_exits_0_or_2_with_one_line_and_writes_nothing_when_it_refuses(readers, name, budget, tmp_path):
    _fuzz(readers[name], budget[1], budget == FIXED, judge_main, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_in_a_fresh_process_too_within_a_time_limit(readers, name, tmp_path):
    _fuzz(readers[name], BUDGETS[1].values[0][2], False, judge_cli, tmp_path)


@pytest.mark.parametrize("name", NAMES)
def test_the_valid_file_is_read(readers, name, tmp_path):
    reader = readers[name]
    assert not judge(reader, reader.seed, tmp_path).refused


#: Crafted manifests (a value of MANIFEST.json replaced) and a part of the message refusing each. The first is
#: what scripts/fuzz_readers.py's batch of 1,000 found: a module's file name longer than the file system takes
#: (a nasty fragment spliced into "latent_gain.pt") raised OSError (ENAMETOOLONG) from Path.is_file.
MANIFEST_CASES = {
    "a file name too long": (("modules", "latent_gain", "torchscript"), "latent_gain" + "[" * 3000 + ".pt",
                             "which cannot be read \\(File name too long\\)"),
    "a file outside the export": (("modules", "synthesis", "torchscript"), "../synthesis.pt", "a file outside the export"),
    "an absolute path": (("entropy_model", "file"), "/etc/passwd", "a file outside the export"),
    "a file not there": (("modules", "synthesis", "torchscript"), "elsewhere.pt", "missing from the export"),
    "a name that is a number": (("entropy_model", "file"), 7, "entropy_model"),
    "model_id not hexadecimal": (("model_id",), "zz" * 8, "model_id is not .*hexadecimal"),
    "another format": (("format",), "x" * 5000, "not a pacp-export"),
}


@pytest.mark.parametrize("case", MANIFEST_CASES)
def test_a_crafted_manifest_is_refused_by_the_standalone_decoder_in_one_line(readers, tmp_path, case):
    import json

    reader = readers["export manifest"]
    keys, value, message = MANIFEST_CASES[case]
    manifest = json.loads(reader.seed)
    target = manifest
    for key in keys[:-1]:
        target = target[key]
    target[keys[-1]] = value
    outcome = judge(reader, json.dumps(manifest).encode(), tmp_path)
    assert outcome.refused and re.search(message, outcome.message), outcome.message
    assert judge_main(reader, json.dumps(manifest).encode(), tmp_path).refused


def test_a_damaged_npy_header_in_the_context_tables_is_refused_in_one_line(readers, tmp_path):
    """A .npy header numpy cannot parse as a literal, which its fallback then fails to tokenize (an open bracket):
    the case the slow run drew once (a flipped byte in ``weights.npy``'s header), refused by name."""
    import io
    import zipfile

    import numpy as np

    reader = readers["export context tables"]
    with np.load(io.BytesIO(reader.seed)) as npz:
        arrays = {name: npz[name] for name in npz.files}
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # uncompressed: the headers lie in the file as written
    with zipfile.ZipFile(buffer) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    header = members["weights.npy"]
    members["weights.npy"] = header.replace(b"'shape': (", b"'shape': ((", 1).replace(b"), }", b",  }", 1)
    crafted = io.BytesIO()
    with zipfile.ZipFile(crafted, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    outcome = judge(reader, crafted.getvalue(), tmp_path)
    assert outcome.refused and "not pacp context tables" in outcome.message, outcome.message
