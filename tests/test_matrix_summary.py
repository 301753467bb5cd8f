"""Tier 1: ``make test-matrix`` reads pytest's closing line right and fails on any failure."""

from __future__ import annotations

import pytest

from scripts import run_matrix

pytestmark = pytest.mark.core


def test_closing_line_counts():
    out = (
        "....F\n=== short test summary info ===\nFAILED test_a.py::t\n"
        "1 failed, 180 passed, 2 errors in 61.20s (0:01:01)\n"
    )
    assert run_matrix.outcome_counts(out) == {"failed": 1, "passed": 180, "error": 2}
    assert run_matrix.outcome_counts("185 passed in 41.30s\n") == {"passed": 185}
    assert run_matrix.outcome_counts("no tests ran in 0.01s\n") == {}


def test_one_failing_version_fails_the_matrix(monkeypatch, capsys):
    results = {
        "4.2.23": (True, {"passed": 185}, []),
        "5.3.1": (False, {"failed": 1, "passed": 184}, ["FAILED test_x.py::t"]),
    }
    monkeypatch.setattr(run_matrix, "run_version", results.__getitem__)
    assert run_matrix.main(["4.2.23", "5.3.1"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "bpy 4.2.23: 185 passed"
    assert out[1] == "bpy 5.3.1: 1 failed, 184 passed"
    assert out[-1] == "matrix: 369 passed, 1 failed"
    monkeypatch.setattr(run_matrix, "run_version", lambda v: results["4.2.23"])
    assert run_matrix.main(["4.2.23", "4.5.17"]) == 0
