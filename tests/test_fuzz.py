"""The bad-input contract under fuzzing: mutated bundled configs through every command,
in-process (tests/fuzz.py). 4 examples per command in the default run (FAST_EXAMPLES: fewer for
the costly ones), 100 in the slow run
(``-m slow``; LEVTUNE_FUZZ_EXAMPLES=N runs N there, e.g. 5000 for a long run), and ``python
tests/fuzz.py --runs N`` counts outcomes with a fresh seed."""

from __future__ import annotations

import os
import random

import pytest
import slow
from hypothesis import strategies as st

import fuzz

EXAMPLES = int(os.environ.get("LEVTUNE_FUZZ_EXAMPLES", "100"))
"""Examples per command in the slow run."""


FAST_EXAMPLES = {"tune": 0, "export-header": 2, "check": 2}
"""Default-run examples of the commands whose one example costs seconds (tune searches, then
check judges the written config: up to 20 s on a scheduled config, so tune is fuzzed in the slow
run only and tests/test_tune.py holds its bad-input contract by default; export-header and check
judge the loop over the envelope); DEFAULT_EXAMPLES for the others."""
DEFAULT_EXAMPLES = 4


def _command_examples() -> list:
    return [pytest.param(command, *p.values, id=f"{' '.join(command).replace('{out}/', '')}-{p.id}", marks=p.marks)
            for command in fuzz.COMMANDS
            for p in slow.examples(FAST_EXAMPLES.get(command[0], DEFAULT_EXAMPLES), EXAMPLES)]


@pytest.mark.parametrize("command, examples", _command_examples())
def test_mutated_configs_keep_the_contract(command, examples, tmp_path_factory):
    slow.run_examples(_mutated_configs_keep_the_contract, examples, {"seed": st.integers(0, 2**32 - 1)},
                      fixed={"command": command, "tmp_path_factory": tmp_path_factory})


def _mutated_configs_keep_the_contract(command, seed, tmp_path_factory):
    case = fuzz.make_case(random.Random(seed), command)
    outcome = fuzz.run_case(case, tmp_path_factory.mktemp("fuzz"))
    assert not outcome.problem, (outcome.problem, case, outcome.stderr[-2000:])


@pytest.mark.parametrize("value", fuzz.NEVER_A_NUMBER, ids=repr)
def test_never_a_number_is_refused_for_every_numeric_key_kind(value, tmp_path):
    # one numeric key of each section kind, each with every never-a-number value
    for config, path in [(fuzz.CONFIGS[-1], ("drive", "dc_link")), (fuzz.CONFIGS[-1], ("actuator", "coil", "turns")),
                         (fuzz.CONFIGS[0], ("dob", "tau")), (fuzz.CONFIGS[-1], ("gap_loop", "kc"))]:
        case = fuzz.Case(config, path, "never-a-number", value, ("design",))
        folder = tmp_path / "-".join(path)
        folder.mkdir()
        outcome = fuzz.run_case(case, folder)
        assert outcome.code == 2 and not outcome.problem, (path, value, outcome)


@pytest.mark.parametrize("examples", slow.examples(20, EXAMPLES))
def test_mutated_measurements_keep_the_contract(examples, tmp_path_factory):
    slow.run_examples(_mutated_measurement_keeps_the_contract, examples, {"seed": st.integers(0, 2**32 - 1)},
                      fixed={"tmp_path_factory": tmp_path_factory})


@pytest.mark.parametrize("examples", slow.examples(10, EXAMPLES))
def test_mutated_logs_keep_the_contract(examples, tmp_path_factory):
    slow.run_examples(_mutated_log_keeps_the_contract, examples, {"seed": st.integers(0, 2**32 - 1)},
                      fixed={"tmp_path_factory": tmp_path_factory})


def _mutated_log_keeps_the_contract(seed, tmp_path_factory):
    case = fuzz.make_csv_case(random.Random(seed), log=True)
    outcome = fuzz.run_csv_case(case, tmp_path_factory.mktemp("fuzz-log"))
    assert not outcome.problem, (outcome.problem, case, outcome.stderr[-2000:])


def _mutated_measurement_keeps_the_contract(seed, tmp_path_factory):
    case = fuzz.make_csv_case(random.Random(seed))
    outcome = fuzz.run_csv_case(case, tmp_path_factory.mktemp("fuzz-csv"))
    assert not outcome.problem, (outcome.problem, case, outcome.stderr[-2000:])
