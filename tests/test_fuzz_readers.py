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
