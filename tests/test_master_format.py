"""The short cell markers of master copies (``# %% <exercise>__<kind> points=N allow=[...]``).

The reader (:func:`autograder.notebook.notebooks.expand_marker`) derives nbgrader's flags
from the grade id's kind and the cell type; these tests pin that table, the
errors for malformed markers, and that every master's allow-list names real
``course_lib`` functions.
"""

from __future__ import annotations

import importlib

import pytest

from autograder.notebook import notebooks as nbs
from autograder.paths import REPO_ROOT, Layout

MASTERS = sorted(p for p in (REPO_ROOT / "solutions").glob("*/*.py") if p.stem == p.parent.name)


def _meta(marker: str, body: str = "x = 1") -> dict:
    return dict(nbs.source_to_notebook(f"{marker}\n{body}\n").cells[0].metadata)


@pytest.mark.parametrize(
    ("marker", "flags"),
    [
        ("# %% [markdown] f__intro", {"grade": False, "locked": True, "solution": False}),
        ("# %% assignment__setup", {"grade": False, "locked": True, "solution": False}),
        ("# %% f__solution", {"grade": False, "locked": False, "solution": True}),
        ("# %% q_x__answer", {"grade": False, "locked": False, "solution": True}),
        (
            "# %% f__visible points=2",
            {"grade": True, "locked": True, "solution": False, "points": 2},
        ),
        (
            "# %% f__hidden points=7.5",
            {"grade": True, "locked": True, "solution": False, "points": 7.5},
        ),
        (
            "# %% [markdown] f__written points=5",
            {"grade": True, "locked": False, "solution": True, "points": 5},
        ),
    ],
)
def test_short_marker_flags_follow_the_kind(marker, flags):
    """Each kind expands to nbgrader's flags (schema 3, not a task), with the grade id."""
    gid = marker.split()[-1] if "points" not in marker else marker.split()[-2]
    assert _meta(marker)["nbgrader"] == {
        "grade_id": gid,
        "schema_version": 3,
        "task": False,
        **flags,
    }


def test_short_and_json_markers_give_the_same_notebook():
    """The long JSON form is still read, and means exactly what the short form means."""
    long = (
        '# %% nbgrader={"grade": true, "grade_id": "f__visible", "locked": true, "points": 2, '
        '"schema_version": 3, "solution": false, "task": false}'
    )
    assert _meta(long) == _meta("# %% f__visible points=2")


def test_allow_list_is_qualified_sorted_and_kept_on_the_solution_cell():
    meta = _meta(
        "# %% f__solution allow=[mdp.bellman_backup, course_lib.grading.random_mdp, mdp.*]"
    )
    assert nbs.allowed(
        nbs.source_to_notebook("# %% f__solution allow=[mdp.q_from_v]\nx\n").cells[0]
    ) == ["course_lib.mdp.q_from_v"]
    assert meta["course_kit"]["allow"] == [
        "course_lib.grading.random_mdp",
        "course_lib.mdp.*",
        "course_lib.mdp.bellman_backup",
    ]


@pytest.mark.parametrize(
    ("marker", "message"),
    [
        ("# %% f__visible", "is graded: give its points"),
        ("# %% f__solution points=3", "takes no points="),
        ("# %% [markdown] f__intro allow=[mdp.x]", "belongs on the exercise's solution cell"),
        ("# %% f__solution allow=[1x]", "is not a dotted name"),
        ("# %% f__hidden points=two", "is not a number"),
        ("# %% f__visible points=2 foo=3", "unknown marker option(s) ['foo']"),
        ("# %% f__written points=2", "a written answer is a markdown cell"),
        ("# %% f__hidden points=-1", "points must be >= 0"),
        ("# %% f__solution allow=mdp.x", "write allow=[name, name, ...]"),
    ],
)
def test_malformed_markers_are_refused_with_a_reason(marker, message):
    with pytest.raises(ValueError, match="cell 1: ") as err:
        nbs.source_to_notebook(f"{marker}\nx = 1\n")
    assert message in str(err.value)


def test_lecture_cells_without_a_grade_id_title_are_untouched():
    """A plain ``# %%`` cell or a cell titled like prose is not an nbgrader cell."""
    nb = nbs.source_to_notebook("# %%\nx = 1\n\n# %% Some title\ny = 2\n")
    assert all("nbgrader" not in c.metadata for c in nb.cells)


def _resolve(qualname: str) -> object:
    """Import ``course_lib.module[.sub].name`` (or check a ``module.*`` wildcard)."""
    parts = qualname.split(".")
    for split in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:split]))
        except ModuleNotFoundError:
            continue
        for attr in parts[split:]:
            if attr == "*":
                return obj
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(qualname)


@pytest.mark.parametrize("master", MASTERS, ids=[p.parent.name for p in MASTERS])
def test_every_allowed_name_exists(master):
    """A typo in ``allow=[...]`` would silently switch the helper off: every name resolves."""
    nb = nbs.read_source(master)
    missing = []
    for cell in nb.cells:
        for name in nbs.allowed(cell):
            try:
                _resolve(name)
            except (ModuleNotFoundError, AttributeError):
                missing.append(f"{nbs.grade_id(cell)}: {name}")
    assert not missing, (
        f"{Layout(REPO_ROOT).master(master.parent.name).name}: allow-list names "
        f"that do not exist in course_lib: {missing}"
    )


@pytest.mark.parametrize("master", MASTERS, ids=[p.parent.name for p in MASTERS])
def test_every_master_declares_its_exercises_once_and_is_in_sync(master):
    """The exercises table at the top of the master gives its headers, points and notes.

    (``course-kit build --check`` runs the same comparison; this one needs no nbgrader.)
    A question is scored by ``grading.multiple_choice``, a function by ``grading.Report``.
    """
    from autograder.course import authoring

    text = master.read_text(encoding="utf-8")
    exercises = authoring.read_declaration(text, master.name)
    assert exercises, f"{master.name} has no exercises table in its header"
    assert authoring.render_master(text, master.name) == text, (
        f"{master.name} is out of sync with its exercises table: run `course-kit build`"
    )
    resolved = authoring._render(text, master.name)[1]
    kinds = {e.kind for e in resolved}
    assert kinds <= {"function", "question", "written"} and "function" in kinds
    notes = authoring.notes_path(master.parent.name)
    if notes.is_file():
        old = notes.read_text(encoding="utf-8")
        assert authoring.render_notes(old, resolved, notes.name) == old, (
            f"{notes.name}: its points are out of sync with {master.name}: run `course-kit build`"
        )
