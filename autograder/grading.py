"""Autograde a batch of submissions with nbgrader and collect the scores.

For each student, separately and with a clean slate (so that a re-run never
leaves stale grades):

1. delete the student's ``submitted/``, ``autograded/`` and ``feedback/``
   folders of the assignment and their submission in the gradebook;
2. pre-validate and repair the notebook (:mod:`autograder.submissions`);
   a problem ends here with status ``"failed to grade"`` and its reason;
3. copy it to ``submitted/<student>/<a>/<a>.ipynb``;
4. ``nbgrader autograde --force`` (through ``NbGraderAPI``), then
   ``generate_feedback`` (HTML without hidden-test code);
5. read per-cell scores from the SQLite gradebook; per-exercise scores are
   sums over the grade cells whose id starts with ``<exercise>__``.

One broken submission never stops the batch.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from nbformat import NotebookNode

from autograder import notebooks as nbs
from autograder.gradebook import clear_student
from autograder.nbgrader_config import CELL_TIMEOUT, nbgrader_api
from autograder.paths import REPO_ROOT, Layout
from autograder.release import build_source, generate_release
from autograder.report import FAILED, GRADED, GradeRow, by_exercise
from autograder.submissions import Submission, SubmissionError, collect, load_submission, prepare


def grade(
    assignment: str,
    submissions_path: str | Path,
    *,
    root: str | Path = REPO_ROOT,
    rebuild: bool = True,
    feedback: bool = True,
    cell_timeout: int = CELL_TIMEOUT,
    progress: Callable[[str], None] | None = None,
) -> list[GradeRow]:
    """Autograde every submission of ``assignment`` found at ``submissions_path``.

    Args:
        assignment: assignment name (``solutions/<a>/``).
        submissions_path: folder, LMS zip or single notebook (see
            :func:`autograder.submissions.collect`).
        root: repository root; the course directory is ``<root>/build/course``.
        rebuild: regenerate the nbgrader source and release from the master
            copy first (keeps the gradebook's master cells current).
        feedback: also generate feedback HTML under ``feedback/``.
        cell_timeout: per-cell execution timeout in seconds.
        progress: called with one short line per student (e.g. ``print``).

    Returns:
        One :class:`GradeRow` per student, sorted by student id.
    """
    layout = Layout(root)
    if rebuild or not (layout.course_release(assignment) / f"{assignment}.ipynb").is_file():
        build_source(assignment, root)
        generate_release(assignment, root)
    release = nbs.read_notebook(layout.course_release(assignment) / f"{assignment}.ipynb")
    rows = []
    with (
        tempfile.TemporaryDirectory(prefix="course-kit-subs-") as work,
        nbgrader_api(layout.course, cell_timeout=cell_timeout) as api,
    ):
        for sub in collect(submissions_path, assignment, work):
            start = time.perf_counter()
            try:
                row = _grade_one(api, layout, assignment, sub, release, feedback)
            except Exception as exc:  # noqa: BLE001  (the batch goes on, with a reason)
                row = _failed(
                    assignment, sub, f"internal error: {type(exc).__name__}: {exc}", release
                )
            row = _with_time(row, time.perf_counter() - start)
            rows.append(row)
            if progress:
                score = f"{round(row.score, 2):g}/{row.max_score:g}" if row.graded else row.reason
                line = f"{row.student_id:<24} {row.status:<16} {score} ({row.seconds:.1f} s)"
                progress(f"  {assignment}: {line}")
    return rows


def _with_time(row: GradeRow, seconds: float) -> GradeRow:
    return replace(row, seconds=seconds)


def _failed(assignment: str, sub: Submission, reason: str, release: NotebookNode) -> GradeRow:
    maxima = nbs.max_points(release)
    return GradeRow(
        student_id=sub.student_id,
        assignment=assignment,
        status=FAILED,
        score=None,
        max_score=sum(maxima.values()),
        exercises={e: None for e in maxima},
        max_exercises=maxima,
        reason=reason,
        origin=sub.origin,
    )


def clean_student(api, layout: Layout, assignment: str, student: str) -> None:
    """Remove every trace of an earlier grading of ``student`` for ``assignment``."""
    with api.gradebook as gb:
        clear_student(gb, layout, assignment, student)


def forget_students(assignment: str, students: list[str], root: str | Path = REPO_ROOT) -> None:
    """Remove the given students' grading of ``assignment`` (folders and gradebook rows)."""
    layout = Layout(root)
    if not (layout.course / "gradebook.db").is_file():
        return
    with nbgrader_api(layout.course) as api:
        for student in students:
            clean_student(api, layout, assignment, student)


def _grade_one(
    api, layout: Layout, assignment: str, sub: Submission, release: NotebookNode, feedback: bool
) -> GradeRow:
    clean_student(api, layout, assignment, sub.student_id)
    if sub.problem is not None or sub.path is None:
        return _failed(assignment, sub, sub.problem or "no notebook", release)
    try:
        loaded = load_submission(sub.path)
        prepared = prepare(loaded.nb, release)
    except SubmissionError as exc:
        return _failed(assignment, sub, str(exc), release)
    notes = loaded.notes + prepared.notes + (["marked late by the LMS"] if sub.late else [])

    target = layout.submitted(sub.student_id, assignment) / f"{assignment}.ipynb"
    nbs.write_notebook(prepared.nb, target)
    with api.gradebook as gb:
        gb.update_or_create_student(sub.student_id)
    result = api.autograde(assignment, sub.student_id, force=True, create=True)
    if not result["success"]:
        return _failed(
            assignment, sub, "nbgrader autograde failed: " + _error_reason(result), release
        )
    if feedback:
        fb = api.generate_feedback(assignment, sub.student_id, force=True)
        if not fb["success"]:
            notes.append("feedback not generated: " + _error_reason(fb))
    return _row_from_gradebook(api, assignment, sub, release, "; ".join(notes))


#: nbgrader/nbclient failures that deserve a plainer explanation.
_KNOWN_ERRORS = {
    "DeadKernelError": "the kernel died while running the notebook (os._exit, a crash or out of "
    "memory)",
    "UnresponsiveKernelError": "the kernel stopped responding and could not be interrupted",
}


def _error_reason(result: dict) -> str:
    """The most telling line of an nbgrader failure log."""
    text = result.get("log", "") + "\n" + result.get("error", "")
    for name, plain in _KNOWN_ERRORS.items():
        if name in text:
            return plain
    lines = [ln.strip() for ln in text.splitlines()]
    for marker in ("Error:", "Exception:", "[ERROR]"):
        hits = [
            ln
            for ln in lines
            if marker in ln and "Please see" not in ln and "There was an error" not in ln
        ]
        if hits:
            return hits[-1][:300]
    return (lines[-1] if lines else "unknown error")[:300]


def _row_from_gradebook(
    api, assignment: str, sub: Submission, release: NotebookNode, reason: str
) -> GradeRow:
    order = [c.grade_id for c in nbs.grade_cells(release)]
    cells: dict[str, tuple[float | None, float]] = {}
    pending = 0.0
    with api.gradebook as gb:
        submission = gb.find_submission_notebook(assignment, assignment, sub.student_id)
        for g in submission.grades:
            score = g.score if not (g.needs_manual_grade and g.manual_score is None) else None
            if score is None:
                pending += float(g.max_score)
            cells[g.name] = (None if score is None else float(score), float(g.max_score))
    cells = {gid: cells[gid] for gid in order if gid in cells} | cells
    totals, maxima = by_exercise(cells)
    if pending:
        reason = "; ".join(filter(None, [reason, f"{pending:g} points await manual grading"]))
    return GradeRow(
        student_id=sub.student_id,
        assignment=assignment,
        status=GRADED,
        score=sum(s for s, _ in cells.values() if s is not None),
        max_score=sum(maxima.values()),
        exercises=totals,
        max_exercises=maxima,
        cells=cells,
        reason=reason,
        pending_manual=pending,
        origin=sub.origin,
    )
