"""Every real assignment and lecture of the repo: in sync, no leaks, validates.

These tests are generic: a new module's master copy and lecture are picked up
by discovery, with no change here.
"""

import shutil
from pathlib import Path

import pytest

from autograder.course import release
from autograder.paths import REPO_ROOT, Layout, discover_assignments, discover_lectures

ASSIGNMENTS = discover_assignments(REPO_ROOT)
MARKERS = ("BEGIN SOLUTION", "END SOLUTION", "BEGIN HIDDEN TESTS", "END HIDDEN TESTS")


def test_the_repo_has_assignments_and_lectures():
    assert "m1_mdp_irl" in ASSIGNMENTS
    assert any(p.stem == "m1_mdp_irl" for p in discover_lectures(REPO_ROOT))


#: The tests below share one build of every assignment and one ``nbgrader validate`` process
#: per direction, so they run on one xdist worker (``--dist loadgroup``).
pytestmark = pytest.mark.xdist_group("release")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, dict[str, Exception]]:
    """A temporary copy of the repo's assignments, every release rebuilt in it.

    Returns the root and, per assignment, the error its build raised (a master
    copy out of sync raises ``SyncError``); one failed build leaves the others.
    """
    root = tmp_path_factory.mktemp("release")
    errors: dict[str, Exception] = {}
    for name in ASSIGNMENTS:
        for part in (f"solutions/{name}", f"assignments/{name}"):
            if (REPO_ROOT / part).exists():
                shutil.copytree(
                    REPO_ROOT / part, root / part, ignore=shutil.ignore_patterns("__pycache__")
                )
        try:
            release.build_release(name, check=True, root=root)
        except Exception as exc:  # noqa: BLE001  (reported by the test of that assignment)
            errors[name] = exc
    return root, errors


@pytest.fixture(scope="module")
def validated(built) -> dict[str, dict[str, tuple[bool, str]]]:
    """``nbgrader validate`` of every built master and ``--invert`` of every release."""
    root, errors = built
    layout = Layout(root)
    names = [n for n in ASSIGNMENTS if n not in errors]
    masters = [layout.course_source(n) / f"{n}.ipynb" for n in names]
    releases = [layout.course_release(n) / f"{n}.ipynb" for n in names]
    by_master = release.nbgrader_validate_all(masters)
    by_release = release.nbgrader_validate_all(releases, invert=True)
    return {
        "master": {n: by_master[p.resolve()] for n, p in zip(names, masters, strict=True)},
        "release": {n: by_release[p.resolve()] for n, p in zip(names, releases, strict=True)},
    }


def _built(built, name: str) -> Path:
    root, errors = built
    if name in errors:
        raise errors[name]
    return root


@pytest.mark.parametrize("name", ASSIGNMENTS)
def test_committed_student_copy_is_in_sync(built, name):
    root = _built(built, name)
    committed = (REPO_ROOT / "assignments" / name / f"{name}.ipynb").read_text()
    assert committed == (root / "assignments" / name / f"{name}.ipynb").read_text()


@pytest.mark.parametrize("name", ASSIGNMENTS)
def test_student_copy_has_no_solutions_and_no_hidden_tests(name):
    for path in (REPO_ROOT / "assignments" / name).rglob("*"):
        if path.is_file():
            text = path.read_text(errors="replace")
            leaked = [m for m in MARKERS if m in text]
            assert not leaked, f"{path} contains {leaked}"


@pytest.mark.parametrize("name", ASSIGNMENTS)
def test_the_release_ships_the_judges_allow_lists(name):
    """``allow_lists.json`` next to the student's notebook holds the master's allow-lists, and
    the judge grades with that file, so the visible tests switch off the same."""
    import json

    from autograder.grading.worker import _load_assignment
    from autograder.notebook import notebooks as nbs

    master = nbs.read_source(REPO_ROOT / "solutions" / name / f"{name}.py")
    shipped = json.loads((REPO_ROOT / "assignments" / name / "allow_lists.json").read_text())
    assert shipped["allow"] == nbs.allow_lists(master)
    judged = _load_assignment(REPO_ROOT, name).allow
    assert {e: list(a) for e, a in judged.items()} == shipped["allow"]


@pytest.mark.parametrize("name", ASSIGNMENTS)
def test_master_validates_and_unanswered_release_fails_every_test(built, validated, name):
    _built(built, name)
    ok, out = validated["master"][name]
    assert ok, f"nbgrader validate failed on the master copy of {name}:\n{out}"
    ok, out = validated["release"][name]
    assert ok, f"the unanswered release of {name} passes some test cell:\n{out}"


def test_lecture_notebooks_are_in_sync(tmp_path):
    shutil.copytree(REPO_ROOT / "lectures", tmp_path / "lectures")
    release.build_lectures(check=True, root=tmp_path)
