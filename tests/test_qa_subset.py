"""QA rounds that leave out the exercises no entry can affect (:func:`.rounds.round_exercises`).

Two layers: the static part (which exercises a round must grade, which test cells need
which in the judge's namespace) needs no grading; the grading part runs ``grade_one`` on a
copy of ``tests/fixtures/toy_course`` extended with two exercises (``triple``, ``negate``)
and with a hidden test of ``count_positive`` that reads the student's ``double``: so a
mutant of ``double`` reaches ``count_positive``, which no entry of its round targets.
"""

from __future__ import annotations

import ast
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import nbformat
import pytest

from autograder.course.release import build_release
from autograder.grading.worker import SubmissionTask, grade_one
from autograder.notebook import notebooks as nbs
from autograder.paths import Layout
from autograder.qa import rounds as qa
from autograder.qa.mutants import Mutant, load_catalogue, reference_submission

FIXTURE = Path(__file__).parent / "fixtures" / "toy_course"


def _cell(gid: str, kind: str, body: str, points: int = 0) -> str:
    meta = {
        "grade": kind == "test",
        "grade_id": gid,
        "locked": kind != "solution",
        **({"points": points} if points else {}),
        "schema_version": 3,
        "solution": kind == "solution",
        "task": False,
    }
    markdown = " [markdown]" if kind == "intro" else ""
    return f"# %%{markdown} nbgrader={json.dumps(meta)}\n{body}\n"


def _exercise(name: str, number: int, factor: str) -> str:
    return "\n".join(
        [
            _cell(
                f"{name}__intro",
                "intro",
                f"# ## Exercise {number}: `{name}` (easy, 1 min)\n#"
                f"\n# Return {factor} times the input.",
            ),
            _cell(
                f"{name}__solution",
                "solution",
                f'def {name}(x):\n    """Return {factor} * x."""\n    ### BEGIN SOLUTION\n'
                f"    return {factor} * x\n    ### END SOLUTION\n",
            ),
            _cell(
                f"{name}__hidden",
                "test",
                f"# Checks {name} on a few numbers (hidden tests, run when grading).\n"
                f"{name}(1)  # fails until {name} is implemented\n### BEGIN HIDDEN TESTS\n"
                f"for secret_case in (2, -1):\n"
                f"    assert {name}(secret_case) == {factor} * secret_case\n"
                "### END HIDDEN TESTS",
                points=2,
            ),
        ]
    )


PLUS_THREE = Mutant(
    "triple/plus_three",
    "triple__solution",
    "adds 3 instead of multiplying by 3",
    'def triple(x):\n    """Return 3 * x."""\n    return x + 3\n',
)


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """The toy repository with two more exercises; ``count_positive``'s tests read ``double``."""
    path = tmp_path_factory.mktemp("toy_subset") / "repo"
    shutil.copytree(FIXTURE, path)
    master = path / "solutions" / "toy" / "toy.py"
    text = master.read_text(encoding="utf-8")
    anchor = "secret_zeros = [0, 0, 1]\n"
    assert anchor in text
    text = text.replace(
        anchor,
        anchor
        + "assert count_positive([double(1) - 2, 1]) == 1, 'double(1) - 2 is not positive'\n",
    )
    extra = _exercise("triple", 4, "3") + "\n" + _exercise("negate", 5, "-1") + "\n"
    question = '# %% [markdown] nbgrader={"grade": false, "grade_id": "explain__question"'
    assert question in text
    text = text.replace(question, extra + question)
    master.write_text(text, encoding="utf-8")
    build_release("toy", root=path)
    return path


def _mutants(root: Path) -> dict[str, Mutant]:
    mutants = {m.name: m for m in load_catalogue("toy", root)[0]}
    return {**mutants, PLUS_THREE.name: PLUS_THREE}


# --------------------------------------------------------------------------- #
# static: what a round must grade                                              #
# --------------------------------------------------------------------------- #
def test_judge_needs_follows_the_names_test_cells_leave_in_the_judge():
    def cells(*sources):
        return [(i, ex, ast.parse(src)) for i, (ex, src) in enumerate(sources)]

    needs = qa.judge_needs(
        cells(
            ("a", "shared = make()\nreport = Report()\n"),
            ("b", "report = Report()\nx = shared + 1\n"),  # reads a's ``shared``
            ("c", "for shared in range(3):\n    report = shared\n"),  # its own loop variable
            ("d", "report.check(1)\n"),  # reads the ``report`` of an earlier cell
            ("e", "import numpy as np\nv = np.random.rand()\n"),  # the global random state
        ),
        modules=frozenset({"np"}),
    )
    assert needs["a"] == frozenset()
    assert needs["b"] == {"a"}
    assert needs["c"] == frozenset()
    assert needs["d"] == {"a", "b", "c"}
    assert needs["e"] == {"a", "b", "c", "d"}


def test_a_round_leaves_out_only_the_exercises_no_entry_reaches(root):
    m = _mutants(root)
    master = qa.read_master("toy", root)
    assert master.exercises == ("double", "count_positive", "triple", "negate")

    def exercises(*names):
        checks = [qa.Check("toy", "mutant", m[n]) for n in names]
        (rnd,) = qa.plan_rounds("toy", root, entries=checks)
        assert len(rnd.checks) == len(names)
        return rnd.exercises

    # double's mutant reaches count_positive (its hidden test calls double): graded too
    assert exercises("double/plus_two", "triple/plus_three") == {
        "double",
        "triple",
        "count_positive",
    }
    assert exercises("count_positive/counts_zero", "triple/plus_three") == {
        "count_positive",
        "triple",
    }
    # a round of one entry leaves exercises out too (switched on), unless switched off
    assert exercises("triple/plus_three") == {"triple"}
    alone = [qa.Check("toy", "mutant", PLUS_THREE)]
    code = {PLUS_THREE.cell: qa.cell_names(PLUS_THREE.code, master.setup_bindings)}
    assert qa.round_exercises(master, alone, code, one_entry=True) == {"triple"}
    assert qa.round_exercises(master, alone, code, one_entry=False) is None
    plus_two = m["double/plus_two"]
    code = {plus_two.cell: qa.cell_names(plus_two.code, master.setup_bindings)}
    checks = [qa.Check("toy", "mutant", plus_two)]
    assert qa.round_exercises(master, checks, code, one_entry=True) == {"double", "count_positive"}
    # an entry that imports what the reference does not: every exercise
    importing = Mutant(
        "triple/imports_math",
        "triple__solution",
        "imports math for nothing",
        'import math\n\ndef triple(x):\n    """Return 3 * x."""\n    return x + 3\n',
    )
    checks = [qa.Check("toy", "mutant", m["count_positive/counts_zero"])]
    checks.append(qa.Check("toy", "mutant", importing))
    (rnd,) = qa.plan_rounds("toy", root, entries=checks)
    assert rnd.exercises is None


def test_an_entry_cell_that_raised_makes_a_subset_round_split(root):
    m = _mutants(root)
    checks = (
        qa.Check("toy", "mutant", m["count_positive/counts_zero"]),
        qa.Check("toy", "mutant", PLUS_THREE),
    )
    rnd = qa.Round("toy", 0, checks, frozenset({"count_positive", "triple"}))
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("def triple(x): ...")
    cell.metadata["nbgrader"] = {"grade_id": "triple__solution", "solution": True}
    cell.outputs = [nbformat.v4.new_output("error", ename="NameError", evalue="x", traceback=[])]
    nb.cells.append(cell)
    cells = {
        "count_positive__visible": (2.0, 2.0),
        "count_positive__hidden": (0.0, 3.0),
        "triple__hidden": (0.0, 2.0),
        "double__visible": (None, 2.0),
    }
    result = SimpleNamespace(
        graded=True,
        cells=cells,
        notes=(),
        seconds=1.0,
        reason="",
        messages={},
        autograded_ipynb=nbformat.writes(nb),
    )
    verdicts, why = qa.judge_round(rnd, result, root=root)
    assert verdicts is None and why.startswith("the cell triple__solution raised")
    cell.outputs = []
    verdicts, why = qa.judge_round(rnd, replace_ipynb(result, nb), root=root)
    assert why == "" and [v.ok for v in verdicts] == [True, True]
    assert set(verdicts[0].maxima) == {"count_positive", "triple"}
    # a round of one entry that left exercises out is split (graded alone, on every exercise)
    lone = qa.Round("toy", 1, checks[1:], frozenset({"triple"}))
    (verdict,), why = qa.judge_round(lone, replace_ipynb(result, nb), root=root)
    assert why == "" and verdict.decided_by == "round 1 (1 entry, 1 exercises graded)"
    _, why = qa.judge_round(lone, replace_ipynb(result, nb) | {"notes": ("x: the sandbox ended",)})
    assert why.startswith("exercises shared a fate")


class _Result(SimpleNamespace):
    def __or__(self, changes: dict) -> _Result:
        return _Result(**{**vars(self), **changes})


def replace_ipynb(result, nb) -> _Result:
    return _Result(**{**vars(result), "autograded_ipynb": nbformat.writes(nb)})


# --------------------------------------------------------------------------- #
# grading a subset on the grading path                                         #
# --------------------------------------------------------------------------- #
@pytest.mark.slow
def test_grading_a_subset_runs_only_the_listed_exercises(root, tmp_path):
    path = tmp_path / "toy.ipynb"
    nbs.write_notebook(reference_submission("toy", root), path)
    with pytest.raises(ValueError, match="for QA only"):
        SubmissionTask("toy", "qa", path, None, root, exercises=frozenset({"double"}))
    task = SubmissionTask(
        "toy", "qa", path, None, root, feedback=False, exercises=frozenset({"double", "negate"})
    )
    row = grade_one(task)
    assert row.graded, row.reason
    assert row.cells["double__visible"] == (2.0, 2.0)
    assert row.cells["double__hidden"] == (3.0, 3.0)
    assert row.cells["negate__hidden"] == (2.0, 2.0)
    for gid in ("count_positive__visible", "count_positive__hidden", "triple__hidden"):
        assert row.cells[gid][0] is None, gid  # not graded: never 0 points
    assert row.exercises["count_positive"] is None and row.exercises["triple"] is None
    assert set(row.exercise_seconds) == {"double", "negate"}  # no other sandbox started
    assert any("not graded" in n and "count_positive, triple" in n for n in row.notes)
    graded = nbformat.reads(row.autograded_ipynb, as_version=4)
    by_id = {nbs.grade_id(c): c for c in graded.cells if nbs.grade_id(c)}
    assert "not graded" in json.dumps(by_id["triple__hidden"].outputs)
    full = grade_one(SubmissionTask("toy", "qa", path, None, root, feedback=False))
    assert all(s == m for s, m in (full.cells[g] for g in full.cells if "explain" not in g))
    assert set(full.exercise_seconds) == {"double", "count_positive", "triple", "negate"}


@pytest.mark.slow
def test_an_untargeted_exercise_a_mutant_reaches_is_graded_and_splits_the_round(root):
    m = _mutants(root)
    checks = [qa.Check("toy", "mutant", m[n]) for n in ("double/plus_two", "triple/plus_three")]
    (rnd,) = qa.plan_rounds("toy", root, entries=checks)
    assert "count_positive" in (rnd.exercises or ()) and "negate" not in (rnd.exercises or ())
    plus_two, plus_three = qa.check_round(rnd, root)
    # count_positive, which no entry targets, lost points to plus_two: the round split,
    # and plus_two graded alone (every exercise) is not isolated
    assert plus_two.decided_by.startswith("alone (round 0 split: 'count_positive'")
    assert not plus_two.ok and "loses points in 'count_positive'" in plus_two.problems[0]
    assert set(plus_two.maxima) == {"double", "count_positive", "triple", "negate"}
    assert plus_three.ok, plus_three.problems


@pytest.mark.slow
def test_a_subset_round_decides_on_its_exercises(root):
    m = _mutants(root)
    names = ("count_positive/counts_zero", "triple/plus_three")
    (rnd,) = qa.plan_rounds("toy", root, entries=[qa.Check("toy", "mutant", m[n]) for n in names])
    verdicts = qa.check_round(rnd, root)
    assert [v.decided_by for v in verdicts] == ["round 0 (2 entries, 2 exercises graded)"] * 2
    assert all(v.ok for v in verdicts), [v.problems for v in verdicts]
    assert set(verdicts[0].maxima) == {"count_positive", "triple"}
    assert Layout(root).release("toy").is_file()
