"""Tests of assignment M1 (``solutions/m1_mdp_irl``): its master copy, its mutants, its grades.

Two layers:

* **structure** (fast, no kernel): the master copy's cells follow the
  conventions (grade ids, points adding up to 100, one-line comment at the top
  of every test cell, ``report.score()`` as the last expression, ``disable=``
  in every report, signatures outside the solution regions), and the mutant
  catalogue has at least three plausible mistakes per graded function, each a
  real change of the reference that keeps the signature, and at least two
  correct variants (``VARIANTS``) per graded function that differ from it;
* **grading** (``slow``, one notebook execution each, through the autograder's
  fast path on a release built in a temporary copy of the course): the
  reference scores 100/100, the blank release 0/100, the same submission the
  same score twice, every mutant loses points in its own exercise and nowhere
  else, every correct variant gets full marks on every exercise (fairness),
  a function that delegates to its ``course_lib`` reference gets 0 with
  the "switched off" message, and warnings or stderr output cost nothing.

Run in parallel with ``pytest -n 2 tests/test_m1_assignment.py``; each xdist
worker builds its own release once (module-scoped fixture).
"""

from __future__ import annotations

import ast
import collections
import importlib.util
import re
import shutil
import time
from pathlib import Path

import pytest

from autograder import notebooks as nbs
from autograder import release
from autograder.execution import FAST_CELL_TIMEOUT, grading_form, run_notebook, score_cells
from autograder.mutants import (
    blank_submission,
    check_mutant,
    fast_grade,
    load_catalogue,
    reference_submission,
    solution_code,
)
from autograder.paths import REPO_ROOT, Layout
from autograder.submissions import prepare

ASSIGNMENT = "m1_mdp_irl"
MASTER = Layout(REPO_ROOT).master(ASSIGNMENT)
GRADED_FUNCTIONS = (
    "frozen_lake_mdp",
    "value_iteration",
    "policy_evaluation",
    "occupancy_measure",
    "feature_expectations",
    "max_margin_irl",
    "soft_value_iteration",
    "state_action_visitation",
    "maxent_irl",
)
QUESTIONS = ("q_shaping", "q_occupancy")
MUTANTS, SAMPLES = load_catalogue(ASSIGNMENT)


def _load_variants():
    """``VARIANTS`` of the catalogue: correct solutions written differently from the reference."""
    path = Layout(REPO_ROOT).mutants(ASSIGNMENT)
    spec = importlib.util.spec_from_file_location(f"_m1_variants_{ASSIGNMENT}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return list(module.VARIANTS)


VARIANTS = _load_variants()

#: Budgets of the syllabus (2-core laptop): solved notebook <= 60 s, grading <= 90 s.
SOLVED_NOTEBOOK_BUDGET = 60.0


def _master_nb():
    return nbs.read_source(MASTER)


def _cells_by_id(nb):
    return {nbs.grade_id(c): c for c in nb.cells if nbs.grade_id(c)}


def _per_exercise(scores):
    """``{exercise: (points, max_points)}`` from ``{grade_id: (score, max)}``."""
    out = collections.defaultdict(lambda: [0.0, 0.0])
    for gid, (score, top) in scores.items():
        out[nbs.exercise_of(gid)][0] += score or 0.0
        out[nbs.exercise_of(gid)][1] += top
    return {ex: tuple(v) for ex, v in out.items()}


# --------------------------------------------------------------------------- #
# structure of the master copy                                                #
# --------------------------------------------------------------------------- #
def test_master_exercises_and_points():
    nb = _master_nb()
    points = nbs.max_points(nb)
    assert tuple(points) == GRADED_FUNCTIONS + QUESTIONS
    assert sum(points.values()) == 100
    assert {ex: points[ex] for ex in QUESTIONS} == {"q_shaping": 2, "q_occupancy": 2}
    for ex in (
        GRADED_FUNCTIONS
    ):  # a visible and a hidden test cell each; the hidden one carries most points
        cells = _cells_by_id(nb)
        visible = cells[f"{ex}__visible"].metadata.nbgrader["points"]
        hidden = cells[f"{ex}__hidden"].metadata.nbgrader["points"]
        assert 0 < visible < hidden, ex


def test_master_nbgrader_metadata_round_trips():
    """jupytext keeps the nbgrader metadata of every cell (also through a second round trip)."""
    nb = _master_nb()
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


def test_master_test_cells_follow_the_conventions():
    for cell in _master_nb().cells:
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
            # answer is unwritten (so the blank release fails every test cell); the
            # rest is hidden
            assert lines[1].startswith("grading.require_attempted("), gid
            assert lines[2] == "### BEGIN HIDDEN TESTS" and lines[-1] == "### END HIDDEN TESTS", gid


def test_master_solution_cells_keep_signature_outside_the_region():
    cells = _cells_by_id(_master_nb())
    for ex in GRADED_FUNCTIONS:
        source = cells[f"{ex}__solution"].source
        head, _, rest = source.partition("### BEGIN SOLUTION")
        assert rest and "### END SOLUTION" in rest, ex
        tree = ast.parse(head.rstrip() + "\n    pass\n")
        assert [f.name for f in tree.body if isinstance(f, ast.FunctionDef)] == [ex], ex
        assert ast.get_docstring(tree.body[0]), (
            f"{ex}: docstring must stay outside the solution region"
        )
    for q in QUESTIONS:
        assert "### BEGIN SOLUTION" in cells[f"{q}__answer"].source


def test_master_setup_cell():
    setup = _cells_by_id(_master_nb())["assignment__setup"]
    assert setup.metadata.nbgrader["locked"]
    for module in ("numpy", "cvxpy", "gymnasium", "from course_lib import"):
        assert module in setup.source
    for forbidden in ("matplotlib.use", "np.random.seed", "random.seed"):
        assert forbidden not in setup.source


# --------------------------------------------------------------------------- #
# structure of the mutant catalogue                                           #
# --------------------------------------------------------------------------- #
def _signature(code: str, name: str) -> str:
    fn = next(n for n in ast.parse(code).body if isinstance(n, ast.FunctionDef) and n.name == name)
    return ast.unparse(fn.args)


def _normalised(code: str) -> str:
    return ast.unparse(ast.parse(code))


def test_catalogue_has_three_mutants_per_graded_function():
    counts = collections.Counter(nbs.exercise_of(m.cell) for m in MUTANTS)
    for ex in GRADED_FUNCTIONS:
        assert counts[ex] >= 3, f"only {counts[ex]} mutants of {ex}"
    for q in QUESTIONS:
        assert counts[q] >= 1, q
    assert set(counts) == set(GRADED_FUNCTIONS) | set(QUESTIONS)


def _check_replacement(entry) -> str:
    """Shared checks of a mutant or variant: it replaces a real solution cell with code that
    compiles, differs from the reference and keeps the signature. Returns its exercise."""
    cells = _cells_by_id(_master_nb())
    assert entry.cell in cells, entry.cell
    reference = solution_code(cells[entry.cell].source)
    compile(entry.code, entry.name, "exec")
    assert _normalised(entry.code) != _normalised(reference), f"{entry.name} is the reference"
    assert "BEGIN SOLUTION" not in entry.code and entry.description
    exercise = nbs.exercise_of(entry.cell)
    if exercise in GRADED_FUNCTIONS:
        assert _signature(entry.code, exercise) == _signature(reference, exercise)
        fn = next(n for n in ast.parse(entry.code).body if isinstance(n, ast.FunctionDef))
        assert ast.get_docstring(fn), f"{entry.name}: keep the docstring"
    return exercise


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m.name for m in MUTANTS])
def test_mutant_is_a_real_change_with_the_same_signature(mutant):
    exercise = _check_replacement(mutant)
    assert mutant.loses == (exercise,)
    assert mutant.name.startswith(exercise + "/")


def test_catalogue_has_two_correct_variants_per_graded_function():
    names = [v.name for v in VARIANTS]
    assert len(set(names)) == len(names), "duplicate variant names"
    assert not set(names) & {m.name for m in MUTANTS}, "a variant shares a name with a mutant"
    counts = collections.Counter(nbs.exercise_of(v.cell) for v in VARIANTS)
    for ex in GRADED_FUNCTIONS:
        assert counts[ex] >= 2, f"only {counts[ex]} correct variants of {ex}"
    assert set(counts) <= set(GRADED_FUNCTIONS) | set(QUESTIONS)


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_variant_differs_from_the_reference_with_the_same_signature(variant):
    exercise = _check_replacement(variant)
    assert variant.name.startswith(exercise + "/variant_")


def test_samples():
    assert SAMPLES["ref_alice"] == [] and SAMPLES["blank_bob"] is None
    for sid in ("carol", "dave", "erin"):
        chosen = SAMPLES[sid]
        exercises = [nbs.exercise_of(next(m.cell for m in MUTANTS if m.name == n)) for n in chosen]
        assert 2 <= len(chosen) <= 3 and len(set(exercises)) == len(exercises), sid


# --------------------------------------------------------------------------- #
# grading (slow): one notebook execution per test                             #
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def course(tmp_path_factory) -> Path:
    """A temporary course with only this assignment, its release built by nbgrader."""
    root = tmp_path_factory.mktemp("m1_course")
    shutil.copytree(
        MASTER.parent, root / "solutions" / ASSIGNMENT, ignore=shutil.ignore_patterns("__pycache__")
    )
    release.build_release(ASSIGNMENT, root=root)
    return root


def _execute(course: Path, nb):
    """Grade ``nb`` as the fast path does, but keep the executed notebook (for its messages)."""
    layout = Layout(course)
    rel = nbs.read_notebook(layout.release(ASSIGNMENT))
    master = nbs.read_notebook(layout.course_source(ASSIGNMENT) / f"{ASSIGNMENT}.ipynb")
    ready = grading_form(prepare(nb, rel).nb, rel, master)
    executed, seconds = run_notebook(ready, timeout=FAST_CELL_TIMEOUT, allow_errors=True)
    return executed, score_cells(executed), seconds


def _output_text(cell) -> str:
    parts = []
    for out in cell.get("outputs", []):
        if out.output_type == "stream":
            parts.append(out.text)
        elif out.output_type == "error":
            parts.append(f"{out.ename}: {out.evalue}")
        elif "data" in out:
            parts.append(out.data.get("text/plain", ""))
    return "\n".join(parts)


def _with_cells(course: Path, replacements: dict[str, str]):
    """The reference submission with some solution cells replaced by ``replacements[grade_id]``."""
    nb = reference_submission(ASSIGNMENT, course)
    cells = _cells_by_id(nb)
    for gid, code in replacements.items():
        cells[gid].source = code
    return nb


@pytest.fixture(scope="module")
def reference_run(course):
    start = time.perf_counter()
    scores = fast_grade(ASSIGNMENT, reference_submission(ASSIGNMENT, course), course)
    return scores, time.perf_counter() - start


@pytest.mark.slow
def test_reference_scores_full_marks_within_budget(reference_run):
    scores, seconds = reference_run
    short = {gid: s for gid, s in scores.items() if s[0] != s[1]}
    assert not short, f"the reference loses points: {short}"
    assert sum(top for _, top in scores.values()) == 100
    assert seconds < SOLVED_NOTEBOOK_BUDGET, f"grading the reference took {seconds:.1f} s"


@pytest.mark.slow
def test_grading_is_deterministic(course, reference_run):
    again = fast_grade(ASSIGNMENT, reference_submission(ASSIGNMENT, course), course)
    assert again == reference_run[0]


@pytest.mark.slow
def test_blank_release_scores_zero(course):
    nb = blank_submission(ASSIGNMENT, course)
    scores = fast_grade(ASSIGNMENT, nb, course)
    assert {gid: s for gid, s in scores.items() if s[0]} == {}, "the blank release earns points"


@pytest.mark.slow
@pytest.mark.parametrize("mutant", MUTANTS, ids=[m.name for m in MUTANTS])
def test_mutant_loses_points_in_its_own_exercise_only(course, mutant):
    result = check_mutant(ASSIGNMENT, mutant, root=course)
    assert result.ok, "; ".join(result.problems)


_DELEGATING = {
    # the body calls the reference through the package
    "value_iteration__solution": '''
def value_iteration(P, R, gamma, tol=1e-8):
    """Delegates to the reference."""
    import course_lib.mdp
    return course_lib.mdp.value_iteration(P, R, gamma)
''',
    # an alias import at the top of the cell
    "policy_evaluation__solution": '''
from course_lib.mdp import policy_evaluation as evaluate


def policy_evaluation(P, R, gamma, pi):
    """Delegates to the reference through an alias."""
    return evaluate(P, R, gamma, pi)
''',
    # the reference function object itself
    "occupancy_measure__solution": "occupancy_measure = mdp.occupancy_measure\n",
    # the reference of a later exercise, module-qualified
    "soft_value_iteration__solution": '''
def soft_value_iteration(P, R, gamma, temperature=1.0, horizon=None):
    """Delegates to the reference."""
    return maxent.soft_value_iteration(P, R, gamma, temperature=temperature, horizon=horizon)
''',
}


@pytest.mark.slow
def test_delegating_to_the_reference_gets_zero_with_a_message(course):
    executed, scores, _ = _execute(course, _with_cells(course, _DELEGATING))
    delegated = {nbs.exercise_of(gid) for gid in _DELEGATING}
    for ex, (got, top) in _per_exercise(scores).items():
        assert got == (0 if ex in delegated else top), (ex, got, top)
    cells = _cells_by_id(executed)
    for ex in delegated:
        for kind in ("visible", "hidden"):
            text = _output_text(cells[f"{ex}__{kind}"])
            assert "switched off" in text and "course_lib" in text, (ex, kind, text[:500])


_NOISY = {
    "value_iteration__solution": '''
import sys
import warnings


def value_iteration(P, R, gamma, tol=1e-8):
    """Correct, but chatty: a RuntimeWarning, stderr output and a numpy overflow warning."""
    warnings.warn("value iteration may be slow", RuntimeWarning)
    print("starting value iteration", file=sys.stderr)
    np.exp(np.array([1000.0]))  # RuntimeWarning: overflow encountered in exp
    S, A, _ = P.shape
    V = np.zeros(S)
    threshold = tol * (1 - gamma) / gamma if gamma > 0 else np.inf
    while True:
        V_new = (R + gamma * P @ V).max(axis=1)
        delta = np.abs(V_new - V).max()
        V = V_new
        if delta <= threshold:
            break
    pi = np.eye(A)[(R + gamma * P @ V).argmax(axis=1)]
    return V, pi
''',
    "maxent_irl__solution": '''
import sys


def maxent_irl(P, phi, rho0, mu_E, gamma=1.0, horizon=None, lr=0.1, n_iter=200):
    """Correct, and prints its progress to stderr."""
    theta = np.zeros(phi.shape[2])
    for i in range(n_iter):
        _, _, pi = soft_value_iteration(P, phi @ theta, gamma, horizon=horizon)
        D = state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)
        grad = mu_E - np.einsum("sa,sak->k", D, phi)
        theta = theta + lr * grad
        print(f"iteration {i}: gap {np.linalg.norm(grad):.3g}", file=sys.stderr)
    return theta
''',
}


@pytest.mark.slow
def test_warnings_and_stderr_cost_nothing(course):
    executed, scores, _ = _execute(course, _with_cells(course, _NOISY))
    short = {gid: s for gid, s in scores.items() if s[0] != s[1]}
    assert not short, f"a correct but noisy submission loses points: {short}"
    text = _output_text(_cells_by_id(executed)["value_iteration__hidden"])
    assert "no points lost" in text


@pytest.mark.slow
def test_release_hides_solutions_and_hidden_tests(course):
    rel = nbs.read_notebook(Layout(course).release(ASSIGNMENT))
    master = _cells_by_id(_master_nb())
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
@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_correct_variant_gets_full_marks(course, variant):
    """A correct solution written differently from the reference loses nothing, anywhere."""
    executed, scores, _ = _execute(course, _with_cells(course, {variant.cell: variant.code}))
    cells = _cells_by_id(executed)
    short = {gid: s for gid, s in scores.items() if s[0] != s[1]}
    assert sum(top for _, top in scores.values()) == 100
    report = "\n\n".join(
        f"--- {gid}: {got} / {top} ---\n{_output_text(cells[gid])[:3000]}"
        for gid, (got, top) in short.items()
    )
    assert not short, (
        f"the correct variant {variant.name} ({variant.description}) loses points:\n{report}"
    )
