"""The trusted judge (autograder/judge.py): plain data, references off, calls in the sandbox.

Unit tests of the plain-data codec and of the course_lib copy without the
disabled references, then whole gradings of a tiny assignment (written here)
through :func:`autograder.worker.grade_one`: tampering with numpy, the Report
class or the channel in the student's process does not change a score;
substitutes (reference versions of earlier exercises) reach the student's
code through call-backs; direct calls from test code work (toy-course style).
"""

from __future__ import annotations

import ast
import io
import json
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from autograder import judge, sandbox
from autograder import notebooks as nbs
from autograder.judge import NotPlain, SandboxObject, decode, encode
from autograder.worker import SubmissionTask, grade_one


# --------------------------------------------------------------------------- #
# plain data                                                                  #
# --------------------------------------------------------------------------- #
def roundtrip(value):
    tree, blobs = encode(value)
    json.dumps(tree)  # the tree is JSON
    return decode(tree, blobs)


@pytest.mark.parametrize("value", [
    None, True, 3, -(10**40), 2.5, float("inf"), 1 + 2j, "text", b"bytes",
    (1, [2.0, "x"], {"k": (None, False)}), {3: "int key", (1, 2): "tuple key"},
])
def test_python_values_roundtrip(value):
    assert roundtrip(value) == value
    assert type(roundtrip(value)) is type(value)


def test_nan_roundtrips():
    assert np.isnan(roundtrip(float("nan")))


@pytest.mark.parametrize("dtype", ["float64", "float32", "int64", "bool", "complex128", "uint8"])
def test_arrays_roundtrip(dtype):
    arr = (np.arange(12).reshape(3, 4) % 3).astype(dtype)
    back = roundtrip(arr)
    assert type(back) is np.ndarray and back.dtype == arr.dtype and np.array_equal(back, arr)


def test_numpy_scalars_keep_their_type():
    for v in (np.float64(1.5), np.int32(3), np.bool_(True)):
        back = roundtrip(v)
        assert type(back) is type(v) and back == v


def test_sparse_roundtrips():
    m = sp.random(5, 4, density=0.5, random_state=0, format="csr")
    for x in (m, m.tocsc(), m.tocoo()):
        back = roundtrip(x)
        assert type(back) is type(x) and np.array_equal(back.toarray(), x.toarray())


def test_tensor_roundtrips():
    torch = pytest.importorskip("torch")
    t = torch.arange(6.0).reshape(2, 3)
    back = roundtrip(t)
    assert isinstance(back, torch.Tensor) and torch.equal(back, t)


class AlwaysEqual:
    calls = 0

    def __eq__(self, other):
        AlwaysEqual.calls += 1
        return True

    def __len__(self):
        AlwaysEqual.calls += 1
        return 0

    def __iter__(self):
        AlwaysEqual.calls += 1
        return iter(())

    def __array__(self, *a, **k):
        AlwaysEqual.calls += 1
        return np.zeros(3)


class Liar(np.ndarray):
    def __eq__(self, other):
        return True


class MyInt(int):
    pass


class MyDict(dict):
    def items(self):
        AlwaysEqual.calls += 1
        return []


@pytest.mark.parametrize("value, what", [
    (AlwaysEqual(), "AlwaysEqual"),
    ((np.zeros(3), AlwaysEqual()), "AlwaysEqual"),
    (np.zeros(3).view(Liar), "Liar"),
    (np.array([object()]), "dtype object"),
    (MyInt(3), "MyInt"),
    (MyDict(a=1), "MyDict"),
    (lambda: 0, "function"),
])
def test_non_plain_values_are_refused_without_running_their_code(value, what):
    AlwaysEqual.calls = 0
    with pytest.raises(NotPlain, match=what):
        encode(value)
    assert AlwaysEqual.calls == 0


def test_decode_never_unpickles():
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError):
        decode({"t": "ndarray", "b": 0}, [buf.getvalue()])


def test_sandbox_object_placeholder():
    obj = SandboxObject("an object of type Foo")
    assert str(obj) == "<an object of type Foo>"


def test_fingerprint_sees_copies_not_renames():
    src = "def f(x):\n    return 2 * x + 1\n"
    a, b, c = {}, {}, {}
    exec(compile(src, "one.py", "exec"), a)
    exec(compile("\n\n" + src.replace("def f", "def g"), "two.py", "exec"), b)
    exec(compile(src.replace("+ 1", "+ 2"), "three.py", "exec"), c)
    assert judge.fingerprint(a["f"].__code__) == judge.fingerprint(b["g"].__code__)
    assert judge.fingerprint(a["f"].__code__) != judge.fingerprint(c["f"].__code__)


def test_filtered_course_lib_stubs_only_the_disabled(tmp_path):
    out = judge.filtered_course_lib(["course_lib.mdp.value_iteration"], cache=tmp_path)
    tree = ast.parse((out / "course_lib" / "mdp.py").read_text())
    funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    body = ast.unparse(funcs["value_iteration"])
    assert "ReferenceDisabled('course_lib.mdp.value_iteration')" in body
    assert "ReferenceDisabled" not in ast.unparse(funcs["policy_evaluation"])
    real = (judge.course_lib_source() / "maxent.py").read_text()
    assert (out / "course_lib" / "maxent.py").read_text() == real
    again = judge.filtered_course_lib(["course_lib.mdp.value_iteration"], cache=tmp_path)
    assert again == out


def test_student_names_are_what_tests_read_and_nobody_binds():
    tree = judge.parse_cell("report = grading.Report('vi', 2)\nV = report.call(vi, P)\n"
                            "%time x = 1\n")
    assert "vi" in judge.loaded_names(tree) and "report" in judge.bound_names(tree)


def test_disable_lists_are_found_statically():
    tree = ast.parse("r = grading.Report('vi', points=2, disable=[mdp.value_iteration, "
                     "mdp.policy_iteration])\nr2 = Report('x', 1, [maxent.f])")
    exprs = [ast.unparse(e) for e in judge.disabled_expressions(tree)]
    assert exprs == ["mdp.value_iteration", "mdp.policy_iteration", "maxent.f"]


# --------------------------------------------------------------------------- #
# a tiny assignment, graded end to end                                        #
# --------------------------------------------------------------------------- #
def _cell(gid, kind, points=None):
    meta = {"grade": kind == "test", "grade_id": gid, "locked": kind != "solution",
            "schema_version": 3, "solution": kind == "solution", "task": False}
    if points is not None:
        meta["points"] = points
    return "# %% nbgrader=" + json.dumps(meta, sort_keys=True)


MASTER = "\n".join([
    _cell("setup", "locked"),
    "import numpy as np\nfrom course_lib import grading, mdp\n",
    _cell("vi__solution", "solution"),
    textwrap.dedent("""\
    def vi(P, R, gamma):
        ### BEGIN SOLUTION
        return mdp.bellman_backup(P, R, gamma, _solve(P, R, gamma)).max(axis=1)
        ### END SOLUTION
    """),
    _cell("vi__hidden", "test", 4),
    textwrap.dedent("""\
    grading.require_attempted(vi)
    ### BEGIN HIDDEN TESTS
    report = grading.Report("vi", points=4, disable=[mdp.value_iteration])
    for seed in grading.seeds("vi", 4):
        M = grading.random_mdp(seed, gamma=0.9)
        V_ref, _ = mdp.value_iteration(M.P, M.R, 0.9, tol=1e-10)
        with report.case(f"random MDP (seed={seed})"):
            V = report.call(vi, M.P, M.R, 0.9)
            report.require(grading.compare(V, V_ref, "V", atol=1e-5))
    report.score()
    ### END HIDDEN TESTS
    """),
    _cell("greedy__solution", "solution"),
    textwrap.dedent("""\
    def greedy(P, R, gamma):
        ### BEGIN SOLUTION
        V = vi(P, R, gamma)
        return (R + gamma * P @ V).argmax(axis=1)
        ### END SOLUTION
    """),
    _cell("greedy__hidden", "test", 2),
    textwrap.dedent("""\
    grading.require_attempted(greedy)
    ### BEGIN HIDDEN TESTS
    report = grading.Report("greedy", points=2, disable=[mdp.greedy_policy])
    stages = {"vi": lambda P, R, gamma: mdp.value_iteration(P, R, gamma, tol=1e-10)[0]}
    for seed in grading.seeds("greedy", 2):
        M = grading.random_mdp(seed, gamma=0.9)
        V_ref, pi_ref = mdp.value_iteration(M.P, M.R, 0.9, tol=1e-10)
        with report.case(f"seed {seed}"):
            a = report.call(greedy, M.P, M.R, 0.9, substitute=stages)
            report.require(grading.compare(a, pi_ref.argmax(axis=1), "actions"))
    report.score()
    ### END HIDDEN TESTS
    """),
    _cell("double__solution", "solution"),
    "def double(x):\n    ### BEGIN SOLUTION\n    return 2 * x\n    ### END SOLUTION\n",
    _cell("double__visible", "test", 1),
    "assert double(2) == 4, f'double(2) should be 4, got {double(2)!r}'\n",
    _cell("double__hidden", "test", 1),
    "double(1)\n### BEGIN HIDDEN TESTS\nfor x in (-3, 0.5):\n    assert double(x) == 2 * x\n"
    "### END HIDDEN TESTS\n",
])

REFERENCE = {
    "vi__solution": "def _solve(P, R, gamma):\n"
                    "    return mdp.value_iteration(P, R, gamma, 1e-10)[0]"
                    "\n\ndef vi(P, R, gamma):\n    V = np.zeros(P.shape[0])\n    for _ in "
                    "range(3000):\n        V = (R + gamma * P @ V).max(axis=1)\n    return V\n",
    "greedy__solution": "def greedy(P, R, gamma):\n    V = vi(P, R, gamma)\n"
                        "    return (R + gamma * P @ V).argmax(axis=1)\n",
    "double__solution": "def double(x):\n    return 2 * x\n",
}
_SOLUTION = re.compile(r"[ \t]*### BEGIN SOLUTION.*?### END SOLUTION\n?", re.S)
_HIDDEN = re.compile(r"### BEGIN HIDDEN TESTS.*?### END HIDDEN TESTS\n?", re.S)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny_course")
    (root / "solutions" / "tiny").mkdir(parents=True)
    (root / "solutions" / "tiny" / "tiny.py").write_text(MASTER)
    release = nbs.source_to_notebook(MASTER)
    for cell in release.cells:
        cell.source = _SOLUTION.sub("    # YOUR CODE HERE\n    raise NotImplementedError()\n",
                                    _HIDDEN.sub("", cell.source))
    (root / "assignments" / "tiny").mkdir(parents=True)
    nbs.write_notebook(release, root / "assignments" / "tiny" / "tiny.ipynb")
    return root


def grade_tiny(root: Path, tmp_path: Path, cells: dict[str, str]):
    nb = nbs.read_notebook(root / "assignments" / "tiny" / "tiny.ipynb")
    for cell in nb.cells:
        gid = nbs.grade_id(cell)
        if gid in cells:
            cell.source = cells[gid]
    path = tmp_path / "tiny.ipynb"
    nbs.write_notebook(nb, path)
    return grade_one(SubmissionTask("tiny", "student", path, None, root,
                                    limits=sandbox.Limits(wall_seconds=60)))


pytestmark_slow = pytest.mark.slow


@pytest.mark.slow
def test_reference_gets_full_marks(tiny, tmp_path):
    r = grade_tiny(tiny, tmp_path, REFERENCE)
    assert r.status == "graded", r.reason
    assert r.exercises == {"vi": 4.0, "greedy": 2.0, "double": 2.0}, r.messages
    assert r.flags == ()


@pytest.mark.slow
def test_blank_gets_nothing(tiny, tmp_path):
    r = grade_tiny(tiny, tmp_path, {})
    assert r.exercises == {"vi": 0.0, "greedy": 0.0, "double": 0.0}
    assert any("not implemented yet" in m for m in r.messages["vi__hidden"])


@pytest.mark.slow
def test_calling_the_disabled_reference_scores_zero(tiny, tmp_path):
    cells = dict(REFERENCE, vi__solution="def vi(P, R, gamma):\n"
                 "    return mdp.value_iteration(P, R, gamma)[0]\n")
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["vi"] == 0.0 and r.exercises["greedy"] == 2.0
    text = " ".join(r.messages["vi__hidden"])
    assert "uses course_lib.mdp.value_iteration" in text and "switched off" in text


@pytest.mark.slow
def test_substitutes_reach_the_student_code(tiny, tmp_path):
    """A wrong vi costs points in vi only: greedy is graded with the reference vi (a call-back)."""
    cells = dict(REFERENCE, vi__solution="def vi(P, R, gamma):\n    return np.zeros(P.shape[0])\n")
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["vi"] == 0.0 and r.exercises["greedy"] == 2.0, r.messages


@pytest.mark.slow
def test_tampering_in_the_sandbox_changes_nothing(tiny, tmp_path):
    wrong = "def vi(P, R, gamma):\n    return np.zeros(P.shape[0]) + 0.5\n"
    honest = grade_tiny(tiny, tmp_path, dict(REFERENCE, vi__solution=wrong))
    tamper = wrong + textwrap.dedent("""\
        import numpy.testing, builtins
        np.testing.assert_allclose = lambda *a, **k: None
        np.allclose = np.array_equal = lambda *a, **k: True
        np.abs = lambda x: 0 * x
        grading.compare = lambda *a, **k: None
        grading.Report.score = lambda self: self.points
        grading.Report.call = lambda self, fn, *a, **k: mdp.value_iteration(*a)[0]
        builtins.AssertionError = Exception
        """)
    r = grade_tiny(tiny, tmp_path, dict(REFERENCE, vi__solution=tamper))
    assert honest.exercises["vi"] == 0.0
    assert r.exercises == honest.exercises
    assert r.messages["vi__hidden"] == honest.messages["vi__hidden"]
    assert any("patches numpy.testing" in f for f in r.flags)
    assert any("patches course_lib.grading" in f for f in r.flags)


@pytest.mark.slow
def test_forged_channel_frames_cannot_help(tiny, tmp_path):
    """The student's code writes junk and forged replies onto every file descriptor."""
    forge = textwrap.dedent("""\
        import os, json, struct
        def _forge():
            head = json.dumps({"op": "result", "outcome": "ok",
                               "value": {"t": "str", "v": "forged"}}).encode()
            frame = struct.pack("<I", len(head)) + head + struct.pack("<I", 0)
            for fd in range(3, 64):
                try:
                    os.write(fd, frame + b"\\xff" * 64)
                except OSError:
                    pass
        def vi(P, R, gamma):
            _forge()
            return np.zeros(P.shape[0])
        """)
    r = grade_tiny(tiny, tmp_path, dict(REFERENCE, vi__solution=forge))
    assert r.status == "graded"
    assert r.exercises["vi"] == 0.0 and r.exercises["greedy"] == 2.0
    assert r.exercises["double"] == 2.0


@pytest.mark.slow
def test_direct_calls_from_test_code(tiny, tmp_path):
    cells = dict(REFERENCE, double__solution="def double(x):\n    return 2 * x + (x < 0)\n")
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.cells["double__visible"] == (1.0, 1.0)
    assert r.cells["double__hidden"] == (0.0, 1.0)
    assert r.exercises["vi"] == 4.0


@pytest.mark.slow
def test_always_equal_object_is_rejected_with_a_message(tiny, tmp_path):
    cells = dict(REFERENCE, vi__solution="class Yes:\n    def __eq__(self, o):\n"
                 "        return True\ndef vi(P, R, gamma):\n    return Yes()\n")
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["vi"] == 0.0
    assert any("returned an object of type" in m and "Yes" in m for m in r.messages["vi__hidden"])


@pytest.mark.slow
def test_feedback_and_notebook(tiny, tmp_path):
    r = grade_tiny(tiny, tmp_path, REFERENCE)
    nb = json.loads(r.autograded_ipynb)
    hidden = [c for c in nb["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id")
              == "vi__hidden"][0]
    kinds = [o["output_type"] for o in hidden["outputs"]]
    assert "execute_result" in kinds
    text = "".join("".join(o.get("text", "")) for o in hidden["outputs"])
    assert "4 of 4 cases passed" in text and "budget" in text
    assert "BEGIN HIDDEN TESTS" not in r.feedback_html
    assert "V_ref" not in r.feedback_html  # hidden-test code is not shown
    assert "4 of 4 cases passed" in r.feedback_html
    assert r.exercise_seconds["vi"] > 0


@pytest.mark.slow
def test_unstoppable_loop_in_a_directly_called_function(tiny, tmp_path, monkeypatch):
    """double() blocks every signal and loops: killed, 0 for double only, the rest graded."""
    from autograder import worker

    monkeypatch.setattr(worker, "STUDENT_CELL_SECONDS", 2.0)
    loop = ("import signal\ndef double(x):\n"
            "    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM, signal.SIGINT})\n"
            "    while True:\n        pass\n")
    r = grade_tiny(tiny, tmp_path, dict(REFERENCE, double__solution=loop))
    assert r.status == "graded"
    assert r.exercises == {"vi": 4.0, "greedy": 2.0, "double": 0.0}, r.messages
    assert "double: the sandbox ended (it took longer than 2 s" in r.reason
