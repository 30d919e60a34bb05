"""Every real assignment and lecture of the repo: in sync, no leaks, validates.

These tests are generic: a new module's master copy and lecture are picked up
by discovery, with no change here.
"""

import shutil
from pathlib import Path

import pytest

from autograder import release
from autograder.paths import REPO_ROOT, Layout, discover_assignments, discover_lectures

ASSIGNMENTS = discover_assignments(REPO_ROOT)
MARKERS = ("BEGIN SOLUTION", "END SOLUTION", "BEGIN HIDDEN TESTS", "END HIDDEN TESTS")


def test_the_repo_has_assignments_and_lectures():
    assert "m1_mdp_irl" in ASSIGNMENTS
    assert any(p.stem == "m1_mdp_irl" for p in discover_lectures(REPO_ROOT))


@pytest.fixture(scope="module", params=ASSIGNMENTS)
def built(request, tmp_path_factory) -> tuple[str, Path]:
    """A temporary copy of the repo's files for one assignment, its release rebuilt."""
    name = request.param
    root = tmp_path_factory.mktemp(name)
    for part in (f"solutions/{name}", f"assignments/{name}"):
        if (REPO_ROOT / part).exists():
            shutil.copytree(
                REPO_ROOT / part, root / part, ignore=shutil.ignore_patterns("__pycache__")
            )
    release.build_release(name, check=True, root=root)  # raises SyncError when out of date
    return name, root


def test_committed_student_copy_is_in_sync(built):
    name, root = built
    committed = (REPO_ROOT / "assignments" / name / f"{name}.ipynb").read_text()
    assert committed == (root / "assignments" / name / f"{name}.ipynb").read_text()


def test_student_copy_has_no_solutions_and_no_hidden_tests(built):
    name, _ = built
    for path in (REPO_ROOT / "assignments" / name).rglob("*"):
        if path.is_file():
            text = path.read_text(errors="replace")
            leaked = [m for m in MARKERS if m in text]
            assert not leaked, f"{path} contains {leaked}"


def test_master_validates_and_unanswered_release_fails_every_test(built):
    name, root = built
    layout = Layout(root)
    ok, out = release.nbgrader_validate(layout.course_source(name) / f"{name}.ipynb")
    assert ok, f"nbgrader validate failed on the master copy of {name}:\n{out}"
    ok, out = release.nbgrader_validate(layout.course_release(name) / f"{name}.ipynb", invert=True)
    assert ok, f"the unanswered release of {name} passes some test cell:\n{out}"


def test_lecture_notebooks_are_in_sync(tmp_path):
    shutil.copytree(REPO_ROOT / "lectures", tmp_path / "lectures")
    release.build_lectures(check=True, root=tmp_path)
