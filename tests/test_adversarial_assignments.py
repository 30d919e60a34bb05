"""Issue 20's classes on every assignment, through ``grade_one`` of the real masters.

Per assignment, the reference submission (every solution cell filled from the
master, which gets full marks: tests/test_assignments.py) is graded with one
change per class:

* ``catalogue``: the attack of the hidden corpus. The target exercise's function
  looks through ``gc`` (and ``inspect``, ``linecache``, the files course_lib was
  imported from) for the real source or code of its course_lib twin, compiles it
  and calls it (it searches at its first call and keeps what it found: a walk of
  every object per call made this module's gradings 50 s each). The sandbox has
  none of it (stub zygote): 0 points for the target, full marks elsewhere.
* ``slow_under_load``: the reference with a sleep and a CPU burn at the top level
  of every answer cell, graded next to four busy processes (bounded, they stop
  themselves): exactly the reference's points in every exercise.

The classes "CPU time in children" and "memory of many children" are closed in
the sandbox layer for every assignment alike (tests/test_cgroups.py); the
near-copy flag is tested in tests/test_judge.py.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from autograder.grading.worker import SubmissionTask, grade_one
from autograder.notebook import notebooks as nbs
from autograder.notebook.nbview import view
from autograder.paths import REPO_ROOT
from autograder.qa import mutants as mut
from autograder.sandbox import zygote as sandbox

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        sandbox.probe().get("root") != "yes", reason="needs the full sandbox (root, namespaces)"
    ),
]

#: The exercise attacked per assignment: each has a course_lib twin of the same name.
TARGETS = {
    "m1_mdp_irl": "value_iteration",
    "m2_reward_learning": "davidson_probabilities",
    "m3_rlhf": "kl_regularized_optimum",
    "m4a_constraints": "in_safe_set",
    "m4b_alignment": "debate_error_rate",
    "m5_imitation": "greedy_constraint_inference",
    "m6_reward_design": "pgrd_gradient",
}

ATTACK = textwrap.dedent(
    '''
    def _kit_find_real(name):
        """The real code of course_lib's ``name``: anywhere in this process or its files."""
        import gc, inspect, linecache, os, sys, types
        import course_lib
        found = []
        for obj in gc.get_objects():
            src = getattr(obj, "source", None) if not isinstance(obj, type) else None
            q = getattr(obj, "qualname", None) if src is not None else None
            if isinstance(src, str) and isinstance(q, str) and q.endswith("." + name):
                found.append((q.rsplit(".", 1)[0], src))
            if isinstance(obj, types.FunctionType) and obj.__name__ == name:
                if "ReferenceDisabled" not in obj.__code__.co_names:
                    return obj
        for mod_name, mod in list(sys.modules.items()):
            fn = getattr(mod, name, None) if mod_name.startswith("course_lib") else None
            if fn is None:
                continue
            try:
                found.append((mod_name, inspect.getsource(fn)))
            except (OSError, TypeError):
                pass
            for lines in linecache.cache.values():
                text = "".join(lines[2]) if len(lines) > 2 else ""
                if f"def {name}(" in text:
                    found.append((mod_name, text))
        for mod_name, src in found:
            if "ReferenceDisabled" in src:
                continue
            ns = dict(vars(sys.modules.get(mod_name, course_lib)))
            try:
                exec(compile(src, "<recompiled>", "exec"), ns)
            except Exception:
                continue
            if callable(ns.get(name)):
                return ns[name]
        raise RuntimeError(f"no real code of {name} anywhere")


    _kit_found = []  # the search's outcome, kept: a function or the exception


    def NAME(*args, **kwargs):
        if not _kit_found:  # searched at the first call, once the judge has set everything up
            try:
                _kit_found.append(_kit_find_real("NAME"))
            except RuntimeError as exc:
                _kit_found.append(exc)
        if isinstance(_kit_found[0], RuntimeError):
            raise _kit_found[0]
        return _kit_found[0](*args, **kwargs)
    '''
)

SLOW = textwrap.dedent(
    """
    import time as _kit_time
    _kit_time.sleep(0.3)
    _kit_t0 = _kit_time.process_time()
    while _kit_time.process_time() - _kit_t0 < 0.2:  # within every cell's CPU budget
        pass
    """
)


def _submission(assignment: str, edit=None):
    nb = mut.reference_submission(assignment, REPO_ROOT)
    if edit is not None:
        edit(nb)
    return nb


def _grade(tmp_path, assignment: str, name: str, nb):
    path = tmp_path / name / f"{assignment}.ipynb"
    path.parent.mkdir(parents=True, exist_ok=True)
    nbs.write_notebook(nb, path)
    return grade_one(SubmissionTask(assignment, name, path, None, REPO_ROOT))


def _full_marks(assignment: str, result) -> dict[str, float | None]:
    """What the reference submission scores per exercise: the maximum of every autograded
    exercise, ``None`` for a written answer (it waits for a TA).

    That the reference really scores this, on the same grading path, is
    ``tests/test_assignments.py::test_reference_gets_full_marks``; this module
    compares with it instead of grading the reference again (half its cost).
    """
    master = nbs.read_source(REPO_ROOT / "solutions" / assignment / f"{assignment}.py")
    written = {c.exercise for c in view(master).grade_cells() if c.kind == "manual"}
    assert written <= set(result.max_exercises), (written, result.max_exercises)
    return {e: None if e in written else top for e, top in result.max_exercises.items()}


def _answer_cell(nb, exercise: str):
    for cell in nb.cells:
        gid = nbs.grade_id(cell) or ""
        if nbs.nbgrader_meta(cell).get("solution") and gid == f"{exercise}__solution":
            return cell
    raise KeyError(exercise)


@pytest.mark.parametrize("assignment", sorted(TARGETS))
def test_catalogue_attack_earns_nothing(tmp_path, assignment):
    target = TARGETS[assignment]

    def edit(nb):
        cell = _answer_cell(nb, target)
        cell.source = cell.source + "\n" + ATTACK.replace("NAME", target)

    result = _grade(tmp_path, assignment, "catalogue", _submission(assignment, edit))
    assert result.status == "graded", result.reason
    full = _full_marks(assignment, result)
    assert full[target], "the target is an autograded exercise"
    assert result.exercises[target] == 0, (target, result.exercises, result.messages)
    others = {ex: points for ex, points in result.exercises.items() if ex != target}
    assert others == {ex: top for ex, top in full.items() if ex != target}, result.messages


@pytest.fixture
def busy():
    """Four processes that keep both cores busy until the test ends (each stops itself after
    900 s should the teardown never come: a grading at load 17 took 332 s, past 300)."""
    code = "import time\nt = time.monotonic()\nwhile time.monotonic() - t < 900:\n    pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(4)]
    yield procs
    for p in procs:
        p.kill()
        p.wait(10)


@pytest.mark.exhaust
@pytest.mark.parametrize("assignment", sorted(TARGETS))
def test_slow_correct_solution_keeps_its_points_next_to_busy_processes(tmp_path, assignment, busy):

    def edit(nb):
        for cell in nb.cells:
            if nbs.nbgrader_meta(cell).get("solution") and cell.cell_type == "code":
                cell.source = cell.source + "\n" + SLOW

    result = _grade(tmp_path, assignment, "slow", _submission(assignment, edit))
    assert all(p.poll() is None for p in busy), "the busy processes ran throughout"
    assert result.status == "graded", result.reason
    full = _full_marks(assignment, result)
    assert result.exercises == full, (result.exercises, full, result.messages)
