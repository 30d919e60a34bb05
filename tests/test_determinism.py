"""Determinism audit of the sandboxed grading path, and the M1 mutant catalogue through it.

* Grading the same submission twice gives identical scores, messages,
  autograded notebook and feedback (the measured compute-time figures, the
  only run-dependent text, are masked).
* So does a graded mutant (two of them, each twice), and each loses points in
  its own exercise only. That every mutant of every catalogue does is checked
  by ``tests/test_assignments.py::test_catalogue_round`` (all 398 entries, in
  rounds); ``COURSE_KIT_FULL_CATALOGUE=1`` grades all of M1's mutants here as
  well, one at a time (about 5 minutes on 2 cores).

Gradings run two at a time (one zygote per pool process).
"""

from __future__ import annotations

import os
import re
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from autograder.grading.worker import SubmissionTask, grade_one
from autograder.notebook import notebooks as nbs
from autograder.paths import REPO_ROOT
from autograder.qa import mutants
from autograder.sandbox import zygote as sandbox

A = "m1_mdp_irl"
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(sandbox.probe().get("root") != "yes", reason="needs the full sandbox"),
]
_TIME = re.compile(r"compute time of your code: [0-9.]+ s")


def _grade(names: tuple[str, ...] | None) -> dict:
    nb = (
        mutants.reference_submission(A, REPO_ROOT)
        if not names
        else mutants.mutant_submission(A, list(names), REPO_ROOT)
    )
    with tempfile.TemporaryDirectory(prefix="course-kit-det-") as folder:
        path = Path(folder) / f"{A}.ipynb"
        nbs.write_notebook(nb, path)
        r = grade_one(SubmissionTask(A, "det", path, None, REPO_ROOT))
    return {
        "names": names,
        "status": r.status,
        "reason": r.reason,
        "cells": r.cells,
        "exercises": r.exercises,
        "max": r.max_exercises,
        "messages": r.messages,
        "flags": r.flags,
        "seconds": r.seconds,
        "notebook": _TIME.sub("compute time of your code: # s", r.autograded_ipynb),
        "feedback": _TIME.sub("compute time of your code: # s", r.feedback_html),
    }


def _sample() -> list:
    """Two mutants of different answer cells, the first and the last cell's (or all)."""
    catalogue, _ = mutants.load_catalogue(A, REPO_ROOT)
    if os.environ.get("COURSE_KIT_FULL_CATALOGUE"):
        return catalogue
    last = next(m for m in reversed(catalogue) if m.cell != catalogue[0].cell)
    return [catalogue[0], last]


@pytest.fixture(scope="module")
def graded():
    sample = _sample()
    jobs = [None, None] + [(m.name,) for m in sample] + [(sample[0].name,), (sample[-1].name,)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_grade, jobs))
    return sample, results


def test_reference_twice_identical_and_full(graded):
    _, results = graded
    first, second = results[0], results[1]
    assert first["status"] == "graded", first["reason"]
    manual = _manual(first)
    assert manual, "the M1 master has a written answer awaiting manual grading"
    assert all(first["exercises"][e] == first["max"][e] for e in first["max"] if e not in manual), (
        first["messages"]
    )
    for key in ("cells", "exercises", "messages", "flags", "notebook", "feedback", "reason"):
        assert first[key] == second[key], key


def test_mutants_twice_identical(graded):
    sample, results = graded
    by_name: dict[tuple, list[dict]] = {}
    for r in results[2:]:
        by_name.setdefault(r["names"], []).append(r)
    twice = [v for v in by_name.values() if len(v) == 2]
    assert len(twice) == 2
    for a, b in twice:
        for key in ("cells", "exercises", "messages", "notebook", "feedback"):
            assert a[key] == b[key], (a["names"], key)


def _manual(result: dict) -> set[str]:
    """Exercises awaiting a TA (written answers): no score (None) until graded by hand."""
    return {e for e, v in result["exercises"].items() if v is None}


def test_mutants_lose_points_in_their_own_exercise_only(graded):
    sample, results = graded
    manual = _manual(results[0])
    problems = []
    seen = set()
    for r in results[2:]:
        if r["names"] in seen:
            continue
        seen.add(r["names"])
        mutant = next(m for m in sample if m.name == r["names"][0])
        assert r["status"] == "graded", (mutant.name, r["reason"])
        for ex, top in r["max"].items():
            if ex in manual:
                continue
            got = r["exercises"][ex]
            if ex in mutant.loses and got is not None and got >= top:
                problems.append(f"{mutant.name} keeps full marks in {ex}")
            if ex not in mutant.loses and (got is None or got < top):
                problems.append(f"{mutant.name} loses points in {ex} ({got}/{top})")
    assert problems == []
