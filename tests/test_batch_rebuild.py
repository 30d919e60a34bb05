"""``grade_batch`` builds the release only when it must (issue 19: grading does not build).

By default it regenerates ``build/course/release/<a>/`` when the release is
missing or not current (:func:`autograder.course.release.check_built`), and
leaves a current build alone; ``rebuild=True`` always builds. The grading
itself is faked (``task_fn``): what is tested is the coordinator's choice.
"""

from __future__ import annotations

from pathlib import Path

import _batch_helpers as helpers
import pytest

from autograder.batch import executor as batch
from autograder.qa import mutants as mut

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def course(tmp_path_factory) -> tuple[Path, Path]:
    root = helpers.toy_course(tmp_path_factory.mktemp("rebuild"))
    out = root / "build" / "samples"
    mut.write_samples("toy", out, root)
    return root, out / "folder" / "plus_two"


def _built(root: Path) -> Path:
    return root / "build" / "course" / "release" / "toy" / "toy.ipynb"


def _grade(root: Path, folder: Path, **kw) -> list:
    return batch.grade_batch(
        "toy", folder, root=root, workers=1, progress=False, task_fn=helpers.fake_result, **kw
    )


def test_a_current_release_is_not_rebuilt_and_a_stale_one_is(course):
    root, folder = course
    before = _built(root).stat().st_mtime_ns
    rows = _grade(root, folder)
    assert [r.student_id for r in rows] == ["plus_two"]
    assert _built(root).stat().st_mtime_ns == before, "a current release was rebuilt"

    master = root / "solutions" / "toy" / "toy.py"
    master.write_text(master.read_text(encoding="utf-8") + "\n", encoding="utf-8")
    _grade(root, folder)
    assert _built(root).stat().st_mtime_ns != before, "a stale release was not rebuilt"


def test_rebuild_true_always_builds(course):
    root, folder = course
    before = _built(root).stat().st_mtime_ns
    _grade(root, folder, rebuild=True)
    assert _built(root).stat().st_mtime_ns != before


def test_a_pool_warms_up_for_the_course_it_grades(course):
    """The pool's zygotes preload the graded course's setup imports, not this repository's:
    the toy course imports no torch (a pool of the real course's preloads costs ~20 CPU s)."""
    root, _ = course
    toy = batch.start_pool(1, root=root)
    try:
        toy_preloads = toy.submit(helpers.zygote_preloads).result(timeout=300)
    finally:
        toy.shutdown()
    assert "numpy" in toy_preloads
    assert "torch" not in toy_preloads, toy_preloads
