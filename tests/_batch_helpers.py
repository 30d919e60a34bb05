"""Task functions for the batch tests (module level: the pool and Dask workers import them)."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from autograder.batch.executor import SubmissionResult, grade_one, internal_failure
from autograder.course.release import build_release

#: The small course the batch, Dask and PostgreSQL tests grade.
TOY_COURSE = Path(__file__).parent / "fixtures" / "toy_course"


def row_key(rows):
    """What must not depend on how (or where) the batch ran."""
    return [(r.student_id, r.status, r.cells, r.exercises, r.score, r.reason) for r in rows]


def toy_course(folder: Path) -> Path:
    """A copy of the toy course in ``folder/repo`` with its release built."""
    path = folder / "repo"
    shutil.copytree(TOY_COURSE, path)
    build_release("toy", root=path)
    return path


#: Student whose grading kills the worker process (see :func:`crash_for_plus_two`).
CRASHER = "plus_two"


def light_warm_up(root: str | None = None) -> None:
    """Pool initializer for the fake task functions below: they never grade, so their workers
    skip :func:`autograder.batch.executor.warm_up`'s sandbox zygote (which imports every
    assignment's setup modules; a pool rebuilt after a crash or a hang paid it again per
    worker). Tests install it with ``monkeypatch.setattr(executor, "warm_up", light_warm_up)``:
    ``start_pool`` passes the module's ``warm_up`` (with the graded course's ``root``) to every
    pool it starts."""
    os.environ.setdefault("MPLBACKEND", "Agg")


def crash_for_plus_two(task):
    """Grade normally, except that grading ``plus_two`` kills the worker process."""
    if task.student == CRASHER:
        os._exit(17)
    return grade_one(task)


def crash_for_plus_two_fast(task):
    """A quick fake grade, except that ``plus_two`` kills the worker process."""
    if task.student == CRASHER:
        time.sleep(0.5)  # let the other worker be busy too
        os._exit(17)
    time.sleep(0.2)
    return fake_result(task)


def raise_for_plus_two(task):
    if task.student == CRASHER:
        raise RuntimeError("boom")
    return grade_one(task)


def fake_result(task, score: float = 1.0) -> SubmissionResult:
    return SubmissionResult(
        student_id=task.student,
        assignment=task.assignment,
        status="graded",
        reason="",
        cells={"double__visible": (score, 2.0)},
        exercises={"double": score},
        max_exercises={"double": 2.0},
        flags=(),
        seconds=0.01,
        exercise_seconds={},
        messages={},
        autograded_ipynb="",
        feedback_html="",
    )


def hang_for_plus_two(task):
    """A quick fake grade, except ``plus_two`` hangs (the coordinator's guard must stop it)."""
    if task.student == CRASHER:
        time.sleep(600)
    return fake_result(task)


def wrong_identity(task):
    """A worker that returns someone else's result."""
    return (
        internal_failure(task, "x")
        if task.student != CRASHER
        else fake_result(type(task)(**{**task.__dict__, "student": "someone_else"}))
    )


def zygote_preloads() -> list[str]:
    """What this process's sandbox zygote has imported (a pool task: what the warm-up chose)."""
    from autograder.sandbox import zygote

    return sorted(zygote.zygote().preloaded)
