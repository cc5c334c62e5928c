"""The environments behave as recorded: every observation, reward and info of short episodes on the default
intersection (several observation, estimator and reward settings), the arterial, RESCO's cologne1 and grid4x4
hash to the values 0.2.0's environment gave (tests/fingerprints.py, tests/data/fingerprints.json)."""

from __future__ import annotations

import json

import pytest

from tests.fingerprints import CASES, DATA, run_case

RECORDED = json.loads(DATA.read_text())


def test_every_case_is_recorded():
    assert sorted(RECORDED) == sorted(CASES)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_the_env_behaves_as_recorded(name):
    recorded = RECORDED[name]
    got = run_case(name, keys=recorded["keys"])["digests"]
    assert len(got) == recorded["steps"]
    first = next((i for i, (a, b) in enumerate(zip(got, recorded["digests"])) if a != b), None)
    assert first is None, f"{name}: step {first} differs (reset is step 0)"
