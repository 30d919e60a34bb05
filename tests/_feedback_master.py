"""Run an assignment's master in this process, for the tests of its feedback messages.

Shared by tests/test_feedback_m4.py, test_feedback_m5.py and test_feedback_m6.py: the
master's cells run once with the reference (no fingerprint table), keeping, per exercise,
the namespace before its first test cell, so that a test can run one planted variant of a
solution cell and then that exercise's test cells on a copy.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from autograder.judge.trusted import parse_cell
from autograder.paths import REPO_ROOT, Layout
from autograder.qa import fingerprints
from course_lib import grading


def run_master(assignment: str, folder: Path) -> tuple[dict, dict, dict, Path]:
    """(namespace before each exercise's first test cell, its test cells, the reference
    source of each solution cell, the folder the master ran in)."""
    cells = fingerprints._cells(assignment, REPO_ROOT)
    snapshots: dict[str, dict] = {}
    tests: dict[str, list] = {}
    solutions = {gid: src for gid, kind, src in cells if kind == "answer"}
    for f in Layout(REPO_ROOT).files(assignment).glob("*"):
        if f.is_file() and f.name != fingerprints.VISIBLE_FILE:
            (folder / f.name).write_bytes(f.read_bytes())
    ns: dict = {"__name__": "__main__"}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(folder)
        mp.delenv("COURSE_KIT_FINGERPRINTS", raising=False)
        for gid, kind, src in cells:
            ex = fingerprints._test_exercise(gid, kind)
            if ex is not None:
                snapshots.setdefault(ex, dict(ns))
                tests.setdefault(ex, []).append((gid, src))
            quiet(src, ns, gid)
    return snapshots, tests, solutions, folder


def quiet(src: str, ns: dict, gid) -> str:
    """Run one cell; what it printed or the message it failed with."""
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            exec(compile(parse_cell(src), f"<{gid or 'cell'}>", "exec"), ns)  # noqa: S102
    except grading.GradingFailure as failure:  # a test cell with 0 points raises its summary
        return out.getvalue() + str(failure)
    return out.getvalue()
