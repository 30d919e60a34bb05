"""An exercise declared once (:mod:`autograder.course.authoring`).

A small master copy with a function exercise, a question and a written answer: the
build writes the header lines, the intro table, the cells' points, the scoring calls,
the rubric line and the instructor notes' points from the exercises table, and
``check=True`` names the first line that disagrees. The real masters are checked in
``tests/test_master_format.py``.
"""

from __future__ import annotations

import pytest

from autograder.course import authoring
from autograder.course.release import ReleaseError, SyncError
from autograder.notebook import notebooks as nbs

HEADER = """\
# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     exercises: |
#       exercise     | title          | lecture  | stars | minutes | points | part
#       double       | doubling       | (T-1.1)  | ★     | 10      | <double>  |
#       q_pick       | which one?     | —        | ★     | 5       | <q>      |
#       explain_it   | why it doubles | (T-1.2)  | ★★    | 10      | <w>      |
#       triple       | tripling       | (T-2.1)  | ★★★   | 20      | <triple> | advanced
# ---
"""

BODY = """
# %% [markdown] assignment__intro
# # Toy
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | old | rows | are | replaced | 1 min | 0 |
#
# Good luck.

# %% [markdown] double__intro
# ## Exercise 9 — something else: `double` ★★★ (about 99 min, 1 points)
#
# Double it.

# %% double__solution allow=[]
def double(x):
    ### BEGIN SOLUTION
    return 2 * x
    ### END SOLUTION


# %% double__visible points=1
report = grading.Report("double", points=1)
report.score()

# %% double__hidden points=1
### BEGIN HIDDEN TESTS
report = grading.Report("double", points=1, call_timeout=5)
report.score()
### END HIDDEN TESTS

# %% [markdown] q_pick__intro
# ## Question 7 — which one? ★ (about 5 min, 1 points)

# %% q_pick__answer
answer_pick = "a"

# %% q_pick__hidden points=1
grading.multiple_choice(
    "q_pick", "answer_pick", answer_pick, _why_not, points=1, title="Question 4 (pick)"
)

# %% [markdown] explain_it__intro
# ## Written answer — why it doubles ★★ (about 10 min, 1 points)

# %% [markdown] explain_it__written points=1
# ### BEGIN SOLUTION
# **Rubric** (1 points)
#
# * {item1} points: the factor.
# * 5 points: the reason.
# ### END SOLUTION

# %% [markdown] triple__intro
# ## Exercise 1 — tripling: `triple` ★★★ (about 20 min, 1 points)

# %% triple__solution allow=[]
def triple(x):
    ### BEGIN SOLUTION
    return 3 * x
    ### END SOLUTION


# %% triple__visible points=1
report = grading.Report("triple", points=1)

# %% triple__hidden points=1
report = grading.Report("triple", points=1)
"""

NOTES = """\
# Instructor notes — toy

Assignment `toy` (100 points: 1 autograded, 1 for one written
answer graded by hand). More text.

Exercise 5 (`triple`, 1 points) is advanced; `explain_it__written` (3 points): a rubric.
`unrelated` (4 points) is not an exercise of the table.
"""


def _master(double="2 + 8", q="10", w="10", triple="30 + 40", item1="5") -> str:
    head = HEADER
    for key, value in {"double": double, "q": q, "w": w, "triple": triple}.items():
        head = head.replace(f"<{key}>", value)
    return head + BODY.replace("{item1}", item1)


def test_the_build_writes_every_line_the_table_restates():
    out = authoring.render_master(_master())
    assert "# | 1 | `double` | (T-1.1) | ★ | 10 min | 10 |" in out
    assert "# | Q1 | which one? | — | ★ | 5 min | 10 |" in out
    assert "# | W1 | why it doubles (written) | (T-1.2) | ★★ | 10 min | 10 |" in out
    assert (
        "# | 2 | `triple` (advanced, optional in the session) | (T-2.1) | ★★★ | 20 min | 70 |"
        in (out)
    )
    assert "old | rows" not in out and "# Good luck." in out
    assert "# ## Exercise 1 — doubling: `double` ★ (about 10 min, 10 points)" in out
    assert "# ## Question 1 — which one? ★ (about 5 min, 10 points)" in out
    assert "# ## Written answer 1 — why it doubles ★★ (about 10 min, 10 points)" in out
    assert "# ## Exercise 2 — tripling: `triple` ★★★ (about 20 min, 70 points)" in out
    assert "# %% double__visible points=2\n" in out and "# %% double__hidden points=8\n" in out
    assert 'grading.Report("double", points=2)' in out
    assert 'grading.Report("double", points=8, call_timeout=5)' in out
    assert 'points=10, title="Question 1 (pick)"' in out
    assert "# %% [markdown] explain_it__written points=10\n" in out
    assert "# **Rubric** (10 points)" in out
    assert authoring.render_master(out) == out  # a fixed point
    # the notebook the pipeline reads from it: the table is not in it, the points are
    nb = nbs.source_to_notebook(out)
    assert "course_kit" not in nb.metadata
    points = {nbs.grade_id(c): nbs.nbgrader_meta(c).get("points") for c in nb.cells}
    assert points["double__visible"] == 2 and points["explain_it__written"] == 10


def test_a_new_exercise_is_written_without_any_number():
    """No header line, no points on its markers, Report and multiple_choice: the build adds them."""
    bare = (
        _master()
        .replace("# ## Exercise 9 — something else: `double` ★★★ (about 99 min, 1 points)\n#\n", "")
        .replace("# %% double__visible points=1", "# %% double__visible")
        .replace('grading.Report("double", points=1)', 'grading.Report("double")')
        .replace(
            'grading.Report("double", points=1, call_timeout=5)',
            'grading.Report("double", call_timeout=5)',
        )
        .replace("_why_not, points=1, title=", "_why_not, title=")
    )
    assert "# ## Exercise" not in bare.split("double__intro")[1].split("# %%")[0]
    out = authoring.render_master(bare)
    assert 'title="Question 1 (pick)", points=10\n)' in out  # appended after the arguments
    assert out == authoring.render_master(_master()).replace(
        'points=10, title="Question 1 (pick)"', 'title="Question 1 (pick)", points=10'
    )


def test_a_master_without_a_table_is_left_alone():
    text = BODY.replace("{item1}", "5")
    assert authoring.read_declaration(text) is None
    assert authoring.render_master(text) == text


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"double": "2 + 7"}, "add up to 99, not 100"),
        ({"double": "10"}, "are visible + hidden, e.g. 2 + 7"),
        ({"q": "4 + 6"}, "the points of q_pick (question) are one number"),
        ({"double": "two"}, "points is 'visible + hidden'"),
        ({"item1": "4"}, "rubric items of explain_it__written add up to 9, not 10"),
    ],
)
def test_what_cannot_be_regenerated_is_refused_with_a_reason(change, message):
    with pytest.raises(ReleaseError, match=r"toy.py(: |, line 8)") as err:
        authoring.render_master(_master(**change), "toy.py")
    assert message in str(err.value)


def test_cells_and_rows_must_match():
    undeclared = _master().replace("# %% triple__hidden points=1", "# %% other__hidden points=1")
    with pytest.raises(ReleaseError) as err:
        authoring.render_master(undeclared)
    assert "other__hidden belong to no declared exercise" in str(err.value)
    assert (
        "triple (function) needs the cells intro, solution, visible, hidden; missing: hidden"
        in (str(err.value))
    )
    swapped = _master().replace("#       double       |", "#       xx           |")
    with pytest.raises(ReleaseError, match="'xx' has no __solution, __answer or __written cell"):
        authoring.render_master(swapped)
    rows = _master().splitlines()
    rows[7], rows[10] = rows[10], rows[7]  # triple before double: numbers out of order
    with pytest.raises(ReleaseError, match="numbered in the table's order"):
        authoring.render_master("\n".join(rows) + "\n")
    two_reports = _master().replace(
        'report = grading.Report("triple", points=1)\n\n# %% triple__hidden',
        'report = grading.Report("double", points=1)\n\n# %% triple__hidden',
    )
    with pytest.raises(ReleaseError, match=r"triple__visible needs exactly one grading.Report"):
        authoring.render_master(two_reports)
    report_for_a_question = _master().replace(
        'grading.multiple_choice(\n    "q_pick", "answer_pick", answer_pick, _why_not, points=1,',
        'grading.Report("q_pick", points=1,',
    )
    assert report_for_a_question != _master()
    with pytest.raises(ReleaseError, match="a question is scored by grading.multiple_choice"):
        authoring.render_master(report_for_a_question)


_COLS = "exercise | title | lecture | stars | minutes | points\n#       "


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("exercise | title | stars", "starts with the columns"),
        (
            _COLS + "a | t | l | ★★★★ | 1 | 1",
            "stars is ★, ★★ or ★★★",
        ),
        (
            _COLS + "a | t | l | ★ | ten | 1",
            "minutes is a whole number",
        ),
        (
            _COLS + "a | t | l | ★ | 1 | 1 | x",
            "part is empty or 'advanced'",
        ),
        (
            _COLS + "A-b | t | l | ★ | 1 | 1",
            "is not an exercise name",
        ),
    ],
)
def test_malformed_rows_name_their_line(table, message):
    text = f"# ---\n# jupyter:\n#   course_kit:\n#     exercises: |\n#       {table}\n# ---\n"
    with pytest.raises(ReleaseError, match="m.py") as err:
        authoring.read_declaration(text, "m.py")
    assert message in str(err.value)


def test_instructor_notes_get_the_points_sentence_and_the_mentions():
    master = authoring.render_master(_master())
    exercises = authoring._render(master, "toy")[1]
    out = authoring.render_notes(NOTES, exercises)
    want = (
        "(100 points: 90 autograded, 10 for one written answer graded by hand; 70 of the 90 "
        "are the advanced exercise 2, `triple`, which students may finish after the session)"
    )
    # the old sentence's line break is kept after as many words: the paragraph stays wrapped
    assert want.replace("for one written answer", "for one written\nanswer") in out
    assert "Exercise 2 (`triple`, 70 points)" in out
    assert "`explain_it__written` (10 points)" in out
    assert "`unrelated` (4 points)" in out  # not declared: untouched
    assert authoring.render_notes(out, exercises) == out
    # a sentence that already says it, wrapped differently, is kept as it is
    wrapped = out.replace("written\nanswer", "written answer").replace(" graded by", "\ngraded by")
    assert authoring.render_notes(wrapped, exercises) == wrapped
    with pytest.raises(ReleaseError, match="has no points sentence"):
        authoring.render_notes("# Notes\n\nNo points here.\n", exercises)


def _repo(tmp_path, text: str, notes: str | None = NOTES):
    (tmp_path / "solutions" / "toy").mkdir(parents=True)
    (tmp_path / "solutions" / "toy" / "toy.py").write_text(text, encoding="utf-8")
    if notes is not None:
        (tmp_path / "docs" / "instructor").mkdir(parents=True)
        (tmp_path / "docs" / "instructor" / "toy.md").write_text(notes, encoding="utf-8")
    return tmp_path


def test_check_names_the_line_and_the_build_writes_it(tmp_path):
    root = _repo(tmp_path, _master())
    with pytest.raises(SyncError) as err:
        authoring.sync_declaration("toy", check=True, root=root)
    message = str(err.value)
    assert "solutions/toy/toy.py is out of sync with its exercises table: line " in message
    assert "docs/instructor/toy.md is out of sync" in message
    assert "edit the table, not the lines, and run `course-kit build`" in message
    written = authoring.sync_declaration("toy", root=root)
    assert sorted(p.name for p in written) == ["toy.md", "toy.py"]
    assert authoring.sync_declaration("toy", check=True, root=root) == []
    assert authoring.sync_declaration("toy", root=root) == []  # nothing left to write
    # a hand edit of a generated line is caught, with the line and what it should say
    master = root / "solutions" / "toy" / "toy.py"
    text = master.read_text(encoding="utf-8")
    master.write_text(text.replace("about 10 min, 10 points)", "about 10 min, 12 points)", 1))
    with pytest.raises(
        SyncError,
        match=r"line \d+: '# ## Exercise 1 — doubling: `double` ★ "
        r"\(about 10 min, 12 points\)' should be '# ## Exercise 1 — doubling: "
        r"`double` ★ \(about 10 min, 10 points\)'",
    ):
        authoring.sync_declaration("toy", check=True, root=root)


def test_without_instructor_notes_only_the_master_is_written(tmp_path):
    root = _repo(tmp_path, _master(), notes=None)
    assert [p.name for p in authoring.sync_declaration("toy", root=root)] == ["toy.py"]
