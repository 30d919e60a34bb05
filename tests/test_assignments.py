"""Tests of every assignment (``solutions/<a>/``): master copy, mutant catalogue, grades.

The assignments are discovered (:func:`autograder.paths.discover_assignments`),
so a new module is tested as soon as its master copy exists. Two layers:

* **structure** (fast, no kernel): the master copy's cells follow the
  conventions (grade ids, points adding up to 100, a one-line comment on top
  of every test cell, ``report.score()`` as the last expression, ``disable=``
  in every report, signatures and docstrings outside the solution regions), and
  the catalogue has at least three plausible mistakes per graded function (one
  per question), each a real change of the reference that keeps the
  signature, and at least two correct variants per graded function;
* **grading** (``slow``, through the autograder's fast path on a release built
  in a temporary copy of the course): the reference scores 100/100 within the
  budget, the blank release 0, the same submission the same score twice,
  every mutant loses points in its own exercise and nowhere else, and every
  correct variant gets full marks everywhere (fairness). Variants of different
  exercises are graded together, one submission per round, which is as strict
  (any lost point fails the round and names the variant) and much faster.

Assignment-specific checks (delegation, noisy output, the sample students of
M1) live in ``tests/test_m1_assignment.py``.
"""

from __future__ import annotations

import ast
import collections
import re
import time

import pytest
from assignment_support import (
    catalogue,
    cells_by_id,
    execute,
    graded_functions,
    master_nb,
    output_text,
    questions,
    with_cells,
)

from autograder import notebooks as nbs
from autograder import release
from autograder.mutants import (
    blank_submission,
    check_mutant,
    fast_grade,
    reference_submission,
    solution_code,
)
from autograder.paths import Layout, discover_assignments

ASSIGNMENTS = discover_assignments()

#: Budgets of the syllabus (2-core laptop): solved notebook <= 60 s, grading <= 90 s.
SOLVED_NOTEBOOK_BUDGET = 60.0


MUTANT_PARAMS = [
    pytest.param(a, m, id=f"{a}:{m.name}") for a in ASSIGNMENTS for m in catalogue(a)[0]
]
VARIANT_PARAMS = [
    pytest.param(a, v, id=f"{a}:{v.name}") for a in ASSIGNMENTS for v in catalogue(a)[2]
]


def variant_rounds(assignment: str) -> list[list]:
    """The variants in rounds holding at most one variant per exercise."""
    rounds: list[list] = []
    for variant in catalogue(assignment)[2]:
        for r in rounds:
            if all(v.cell != variant.cell for v in r):
                r.append(variant)
                break
        else:
            rounds.append([variant])
    return rounds


ROUND_PARAMS = [
    pytest.param(a, i, id=f"{a}:round{i}")
    for a in ASSIGNMENTS
    for i in range(len(variant_rounds(a)))
]


# --------------------------------------------------------------------------- #
# structure of the master copy                                                #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_master_exercises_and_points(assignment):
    nb = master_nb(assignment)
    points = nbs.max_points(nb)
    expected = graded_functions(assignment) + questions(assignment)
    assert sorted(points) == sorted(expected) and len(points) == len(expected)
    assert sum(points.values()) == 100
    assert len(graded_functions(assignment)) >= 4
    cells = cells_by_id(nb)
    for ex in graded_functions(assignment):  # a visible and a hidden cell; hidden carries most
        visible = cells[f"{ex}__visible"].metadata.nbgrader["points"]
        hidden = cells[f"{ex}__hidden"].metadata.nbgrader["points"]
        assert 0 < visible < hidden, ex
    for q in questions(assignment):
        assert f"{q}__hidden" in cells and f"{q}__intro" in cells, q


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_master_nbgrader_metadata_round_trips(assignment):
    """jupytext keeps the nbgrader metadata of every cell (also through a second round trip)."""
    nb = master_nb(assignment)
    again = nbs.source_to_notebook(nbs.notebook_to_source(nb))
    assert [c.metadata.get("nbgrader") for c in again.cells] == [
        c.metadata.get("nbgrader") for c in nb.cells
    ]
    for cell in nb.cells:
        meta = cell.metadata.nbgrader
        assert meta["schema_version"] == 3 and "__" in meta["grade_id"], meta
        if meta["grade"]:
            assert meta["locked"] and not meta["solution"] and meta["points"] > 0
        if meta["solution"]:
            assert not meta["locked"]
    release.check_master(nb)


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_master_test_cells_follow_the_conventions(assignment):
    for cell in master_nb(assignment).cells:
        meta = cell.metadata.nbgrader
        if not meta["grade"]:
            continue
        gid, lines = meta["grade_id"], cell.source.strip().splitlines()
        assert lines[0].startswith("# ") and not lines[0].startswith("# %%"), (
            f"{gid}: no comment line on top"
        )
        code = [ln for ln in lines if not ln.strip().startswith("#")]
        assert code[-1] == "report.score()", f"{gid}: report.score() must be the last expression"
        assert re.search(r"grading\.Report\([^)]*disable=", cell.source, re.S), (
            f"{gid}: Report without disable="
        )
        hidden = "### BEGIN HIDDEN TESTS" in cell.source
        assert hidden == gid.endswith("__hidden"), gid
        if hidden:
            # the release keeps the comment and one visible line that fails while the
            # answer is unwritten (so the blank release fails every test cell)
            assert lines[1].startswith("grading.require_attempted("), gid
            assert lines[2] == "### BEGIN HIDDEN TESTS" and lines[-1] == "### END HIDDEN TESTS", gid


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_master_solution_cells_keep_signature_outside_the_region(assignment):
    cells = cells_by_id(master_nb(assignment))
    for ex in graded_functions(assignment):
        source = cells[f"{ex}__solution"].source
        head, _, rest = source.partition("### BEGIN SOLUTION")
        assert rest and "### END SOLUTION" in rest, ex
        tree = ast.parse(head.rstrip() + "\n    pass\n")
        assert [f.name for f in tree.body if isinstance(f, ast.FunctionDef)] == [ex], ex
        assert ast.get_docstring(tree.body[0]), (
            f"{ex}: docstring must stay outside the solution region"
        )
    for q in questions(assignment):
        assert "### BEGIN SOLUTION" in cells[f"{q}__answer"].source


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_master_setup_cell(assignment):
    setup = cells_by_id(master_nb(assignment))["assignment__setup"]
    assert setup.metadata.nbgrader["locked"]
    assert "from course_lib import" in setup.source and "grading" in setup.source
    for forbidden in ("matplotlib.use", "np.random.seed", "random.seed("):
        assert forbidden not in setup.source


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_exercise_headers(assignment):
    """Every exercise says its equation, difficulty, time, points, and what is allowed."""
    nb = master_nb(assignment)
    cells = cells_by_id(nb)
    points = nbs.max_points(nb)
    for ex in graded_functions(assignment):
        intro = cells[f"{ex}__intro"].source
        head = re.search(r"^## Exercise \d+ — .*`(\w+)` (★+) \(about \d+ min, (\d+) points?\)",
                         intro, re.M)
        assert head and head.group(1) == ex, f"{ex}: header line"
        assert int(head.group(3)) == points[ex], f"{ex}: header points vs cell points"
        cited = re.search(r"\(\d+\.\d+\)|array conventions|conventions", intro)
        assert cited, f"{ex}: cites neither a lecture equation (k.n) nor the conventions"
        assert "*Allowed:*" in intro and "*Switched off while graded:*" in intro, ex


# --------------------------------------------------------------------------- #
# structure of the mutant catalogue                                           #
# --------------------------------------------------------------------------- #
def _signature(code: str, name: str) -> str:
    fn = next(n for n in ast.parse(code).body if isinstance(n, ast.FunctionDef) and n.name == name)
    return ast.unparse(fn.args)


def _normalised(code: str) -> str:
    return ast.unparse(ast.parse(code))


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_catalogue_has_three_mutants_per_graded_function(assignment):
    counts = collections.Counter(nbs.exercise_of(m.cell) for m in catalogue(assignment)[0])
    for ex in graded_functions(assignment):
        assert counts[ex] >= 3, f"only {counts[ex]} mutants of {ex}"
    for q in questions(assignment):
        assert counts[q] >= 1, q
    assert set(counts) == set(graded_functions(assignment)) | set(questions(assignment))


def _check_replacement(assignment: str, entry) -> str:
    """Shared checks of a mutant or variant: it replaces a real solution cell with code that
    compiles, differs from the reference and keeps the signature. Returns its exercise."""
    cells = cells_by_id(master_nb(assignment))
    assert entry.cell in cells, entry.cell
    reference = solution_code(cells[entry.cell].source)
    compile(entry.code, entry.name, "exec")
    assert _normalised(entry.code) != _normalised(reference), f"{entry.name} is the reference"
    assert "BEGIN SOLUTION" not in entry.code and entry.description
    exercise = nbs.exercise_of(entry.cell)
    if exercise in graded_functions(assignment):
        assert _signature(entry.code, exercise) == _signature(reference, exercise)
        fn = next(n for n in ast.parse(entry.code).body
                  if isinstance(n, ast.FunctionDef) and n.name == exercise)
        assert ast.get_docstring(fn), f"{entry.name}: keep the docstring"
    return exercise


@pytest.mark.parametrize(("assignment", "mutant"), MUTANT_PARAMS)
def test_mutant_is_a_real_change_with_the_same_signature(assignment, mutant):
    exercise = _check_replacement(assignment, mutant)
    assert mutant.loses == (exercise,)
    assert mutant.name.startswith(exercise + "/")


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_catalogue_has_two_correct_variants_per_graded_function(assignment):
    mutants, _, variants = catalogue(assignment)
    names = [v.name for v in variants]
    assert len(set(names)) == len(names), "duplicate variant names"
    assert not set(names) & {m.name for m in mutants}, "a variant shares a name with a mutant"
    counts = collections.Counter(nbs.exercise_of(v.cell) for v in variants)
    for ex in graded_functions(assignment):
        assert counts[ex] >= 2, f"only {counts[ex]} correct variants of {ex}"
    assert set(counts) <= set(graded_functions(assignment)) | set(questions(assignment))


@pytest.mark.parametrize(("assignment", "variant"), VARIANT_PARAMS)
def test_variant_differs_from_the_reference_with_the_same_signature(assignment, variant):
    exercise = _check_replacement(assignment, variant)
    assert variant.name.startswith(exercise + "/variant_")


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_samples(assignment):
    mutants, samples, _ = catalogue(assignment)
    assert [] in samples.values() and None in samples.values(), "a reference and a blank sample"
    by_name = {m.name: m for m in mutants}
    others = {sid: chosen for sid, chosen in samples.items() if chosen}
    assert len(others) >= 3, "at least three sample students with mistakes"
    for sid, chosen in others.items():
        exercises = [nbs.exercise_of(by_name[n].cell) for n in chosen]
        assert 1 <= len(chosen) <= 3 and len(set(exercises)) == len(exercises), sid


# --------------------------------------------------------------------------- #
# grading (slow): one notebook execution per test                             #
# --------------------------------------------------------------------------- #
@pytest.mark.slow
@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_reference_full_marks_within_budget_and_deterministic(course, assignment):
    root = course(assignment)
    start = time.perf_counter()
    scores = fast_grade(assignment, reference_submission(assignment, root), root)
    seconds = time.perf_counter() - start
    short = {gid: s for gid, s in scores.items() if s[0] != s[1]}
    assert not short, f"the reference loses points: {short}"
    assert sum(top for _, top in scores.values()) == 100
    assert seconds < SOLVED_NOTEBOOK_BUDGET, f"grading the reference took {seconds:.1f} s"
    again = fast_grade(assignment, reference_submission(assignment, root), root)
    assert again == scores, "the same submission got a different score the second time"


@pytest.mark.slow
@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_blank_release_scores_zero(course, assignment):
    root = course(assignment)
    scores = fast_grade(assignment, blank_submission(assignment, root), root)
    assert {gid: s for gid, s in scores.items() if s[0]} == {}, "the blank release earns points"


@pytest.mark.slow
@pytest.mark.parametrize(("assignment", "mutant"), MUTANT_PARAMS)
def test_mutant_loses_points_in_its_own_exercise_only(course, assignment, mutant):
    result = check_mutant(assignment, mutant, root=course(assignment))
    assert result.ok, "; ".join(result.problems)


@pytest.mark.slow
@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_release_hides_solutions_and_hidden_tests(course, assignment):
    rel = nbs.read_notebook(Layout(course(assignment)).release(assignment))
    master = cells_by_id(master_nb(assignment))
    for cell in rel.cells:
        gid = nbs.grade_id(cell)
        assert "BEGIN SOLUTION" not in cell.source and "BEGIN HIDDEN TESTS" not in cell.source, gid
        if gid and gid.endswith(("__solution", "__answer")):
            assert "raise NotImplementedError()" in cell.source, gid
            if gid.endswith("__solution"):  # the signature and docstring stay
                assert master[gid].source.split("### BEGIN SOLUTION")[0].strip() in cell.source
        if gid and gid.endswith("__hidden"):  # the comment and the "not attempted" guard only
            lines = cell.source.strip().splitlines()
            assert len(lines) == 2 and lines[0].startswith("# "), gid
            assert lines[1].startswith("grading.require_attempted("), gid


@pytest.mark.slow
@pytest.mark.parametrize(("assignment", "index"), ROUND_PARAMS)
def test_correct_variants_get_full_marks(course, assignment, index):
    """Correct solutions written differently from the reference lose nothing, anywhere."""
    chosen = variant_rounds(assignment)[index]
    root = course(assignment)
    executed, scores, _ = execute(root, assignment, with_cells(
        root, assignment, {v.cell: v.code for v in chosen}))
    cells = cells_by_id(executed)
    short = {gid: s for gid, s in scores.items() if s[0] != s[1]}
    assert sum(top for _, top in scores.values()) == 100
    culprits = {nbs.exercise_of(v.cell): v.name for v in chosen}
    report = "\n\n".join(
        f"--- {gid}: {got} / {top} (variant {culprits.get(nbs.exercise_of(gid), '-')}) ---\n"
        f"{output_text(cells[gid])[:3000]}"
        for gid, (got, top) in short.items()
    )
    assert not short, f"correct variants lose points:\n{report}"
