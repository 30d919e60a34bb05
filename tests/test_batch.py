"""Batch grading (autograder.batch): serial vs a process pool, crashes, re-runs, the gradebook.

Everything runs on a built copy of the toy course; grading goes through the
real worker (``grade_one``) and the real nbgrader gradebook.
"""

from __future__ import annotations

from pathlib import Path

import _batch_helpers as helpers
import pytest

from autograder.batch import executor as batch
from autograder.course import gradebook
from autograder.notebook import notebooks as nbs
from autograder.paths import Layout
from autograder.qa import mutants as mut

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    path = helpers.toy_course(tmp_path_factory.mktemp("batch"))
    return path


@pytest.fixture(scope="module")
def samples(root) -> Path:
    out = root / "build" / "samples"
    mut.write_samples("toy", out, root)
    return out / "folder"


@pytest.fixture(scope="module")
def serial_rows(root, samples):
    return batch.grade_batch("toy", samples, root=root, workers=1, progress=False)


def _grade(root: Path, path, *, workers: int = 1, **kw) -> list:
    """``grade_batch`` on the built toy course, without a progress bar or a rebuild."""
    kw.setdefault("progress", False)
    return batch.grade_batch("toy", path, root=root, workers=workers, rebuild=False, **kw)


def test_serial_batch_grades_every_submission(root, serial_rows):
    rows = {r.student_id: r for r in serial_rows}
    assert [r.student_id for r in serial_rows] == sorted(rows)
    assert rows["reference"].score == 10 and rows["blank"].score == 0
    assert rows["plus_two"].exercises["double"] == 2
    assert rows["bad_json"].status == "failed to grade" and rows["bad_json"].score is None
    assert all(r.seconds > 0 for r in serial_rows if r.graded)
    # the main gradebook holds exactly the graded ones, with the rows' scores
    scores = gradebook.read_scores(Layout(root).gradebook_url, "toy")
    assert set(scores) == {r.student_id for r in serial_rows if r.graded}
    for r in serial_rows:
        if r.graded:
            assert scores[r.student_id] == {g: s for g, (s, _) in r.cells.items()}
    layout = Layout(root)
    assert (layout.autograded("reference", "toy") / "toy.ipynb").is_file()
    assert (layout.feedback("reference", "toy") / "toy.html").is_file()
    assert (layout.submitted("reference", "toy") / "toy.ipynb").is_file()
    assert not layout.autograded("bad_json", "toy").exists()


def test_formgrader_sees_written_answers_as_needing_manual_grading(root, serial_rows):
    from nbgrader.api import Gradebook

    with Gradebook(Layout(root).gradebook_url) as gb:
        sub = gb.find_submission_notebook("toy", "toy", "reference")
        grades = {g.name: g for g in sub.grades}
        assert grades["explain__answer"].needs_manual_grade
        assert grades["explain__answer"].auto_score is None
        assert not grades["double__hidden"].needs_manual_grade
        assert grades["double__hidden"].auto_score == 3
        blank = gb.find_submission_notebook("toy", "toy", "blank")
        comments = {c.name: c.auto_comment for c in blank.comments}
        assert comments["double__solution"] == "No response."


def test_pool_of_two_gives_the_same_rows_as_serial(root, samples, serial_rows):
    pooled = _grade(root, samples, workers=2)
    assert helpers.row_key(pooled) == helpers.row_key(serial_rows)


def test_a_crashing_worker_fails_only_its_submission(root, samples, serial_rows, monkeypatch):
    # the other submissions get a quick fake grade: this is about the pool, not grading
    monkeypatch.setattr(batch, "warm_up", helpers.light_warm_up)  # so no zygote in the pools
    rows = _grade(root, samples, workers=2, task_fn=helpers.crash_for_plus_two_fast)
    by_id = {r.student_id: r for r in rows}
    crashed = by_id.pop(helpers.CRASHER)
    assert crashed.status == "failed to grade"
    assert crashed.reason.startswith("internal error: ") and "died" in crashed.reason
    assert crashed.score is None and crashed.max_score == 12
    assert set(by_id) == {r.student_id for r in serial_rows} - {helpers.CRASHER}
    assert all(r.graded and r.score == 1 for r in by_id.values())  # nobody else blamed
    # its earlier grades are gone: no stale score in the gradebook
    scores = gradebook.read_scores(Layout(root).gradebook_url, "toy")
    assert helpers.CRASHER not in scores and scores["reference"]["double__visible"] == 1
    assert not Layout(root).autograded(helpers.CRASHER, "toy").exists()


def test_an_exception_in_the_task_is_a_failed_row(root, samples):
    rows = _grade(root, samples / "plus_two", workers=1, task_fn=helpers.raise_for_plus_two)
    assert [(r.student_id, r.status) for r in rows] == [("plus_two", "failed to grade")]
    assert rows[0].reason == "internal error: RuntimeError: boom"


def test_a_hung_worker_is_stopped_and_the_batch_goes_on(root, samples, monkeypatch):
    monkeypatch.setattr(batch, "GUARD_SECONDS", 6.0)
    monkeypatch.setattr(batch, "warm_up", helpers.light_warm_up)  # fake grades: no zygote
    limits = batch.Limits(wall_seconds=1)
    rows = _grade(root, samples, workers=2, task_fn=helpers.hang_for_plus_two, limits=limits)
    by_id = {r.student_id: r for r in rows}
    assert "longer than 7 s" in by_id[helpers.CRASHER].reason
    assert all(r.graded for s, r in by_id.items() if s != helpers.CRASHER)


def test_a_result_for_another_student_is_rejected(root, samples):
    rows = _grade(root, samples / "plus_two", workers=1, task_fn=helpers.wrong_identity)
    assert rows[0].status == "failed to grade" and "someone_else" in rows[0].reason


def test_rerun_leaves_no_stale_grades(root, tmp_path):
    layout = Layout(root)
    subs = tmp_path / "subs"
    subs.mkdir()
    nbs.write_notebook(mut.reference_submission("toy", root), subs / "again_a.ipynb")
    nbs.write_notebook(mut.reference_submission("toy", root), subs / "again_b.ipynb")
    first = {r.student_id: r for r in _grade(root, subs)}
    assert first["again_a"].score == 10 and first["again_b"].score == 10

    nbs.write_notebook(mut.blank_submission("toy", root), subs / "again_a.ipynb")
    (subs / "again_b.ipynb").write_text("{ broken")
    second = {r.student_id: r for r in _grade(root, subs)}
    assert second["again_a"].score == 0
    assert second["again_b"].status == "failed to grade"
    scores = gradebook.read_scores(layout.gradebook_url, "toy")
    assert set(scores["again_a"].values()) == {0.0}
    assert "again_b" not in scores
    assert not layout.autograded("again_b", "toy").exists()
    assert not layout.feedback("again_b", "toy").exists()


def test_progress_bar_goes_to_stderr_with_an_eta(root, samples, capsys):
    batch.grade_batch(
        "toy", samples / "bad_json", root=root, workers=1, progress="always", rebuild=False
    )
    err = capsys.readouterr().err
    assert "toy" in err and "1/1" in err
    batch.grade_batch(
        "toy", samples / "bad_json", root=root, workers=1, progress=True, rebuild=False
    )
    assert "1/1" not in capsys.readouterr().err  # not a terminal: no bar


def test_grade_table_shows_status_flags_and_runtime(serial_rows):
    from dataclasses import replace

    from autograder.reporting.report import format_table

    rows = [replace(serial_rows[0], flags=("patches numpy",)), *serial_rows[1:]]
    lines = format_table(rows).splitlines()
    head = lines[0].split()
    assert head[:3] == ["student", "status", "score"] and "time" in head and "flags" in head
    assert "patches numpy" in lines[2]
    assert any("s  " in ln for ln in lines[2:])
