"""The trusted judge (autograder.judge.trusted): plain data, references off, sandboxed calls.

Unit tests of the plain-data codec and of the course_lib copy without the
disabled references, then whole gradings of a tiny assignment (written here)
through :func:`autograder.grading.worker.grade_one`: tampering with numpy, the Report
class or the channel in the student's process does not change a score;
substitutes (reference versions of earlier exercises) reach the student's
code through call-backs; direct calls from test code work (toy-course style).
"""

from __future__ import annotations

import ast
import io
import json
import re
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from autograder.grading.worker import SubmissionTask, grade_one
from autograder.judge import reflib, similarity
from autograder.judge import trusted as judge
from autograder.judge.trusted import NotPlain, SandboxObject, decode, encode
from autograder.notebook import notebooks as nbs
from autograder.sandbox import zygote as sandbox


# --------------------------------------------------------------------------- #
# plain data                                                                  #
# --------------------------------------------------------------------------- #
def roundtrip(value):
    tree, blobs = encode(value)
    json.dumps(tree)  # the tree is JSON
    return decode(tree, blobs)


@pytest.mark.parametrize(
    "value",
    [
        None,
        True,
        3,
        -(10**40),
        2.5,
        float("inf"),
        1 + 2j,
        "text",
        b"bytes",
        (1, [2.0, "x"], {"k": (None, False)}),
        {3: "int key", (1, 2): "tuple key"},
    ],
)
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


@pytest.mark.parametrize(
    "value, what",
    [
        (AlwaysEqual(), "AlwaysEqual"),
        ((np.zeros(3), AlwaysEqual()), "AlwaysEqual"),
        (np.zeros(3).view(Liar), "Liar"),
        (np.array([object()]), "dtype object"),
        (MyInt(3), "MyInt"),
        (MyDict(a=1), "MyDict"),
        (lambda: 0, "function"),
    ],
)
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


@pytest.mark.parametrize(
    "value",
    [
        np.arange(6.0).reshape(2, 3).T,  # Fortran order
        np.zeros((2, 0, 3), dtype=np.int8),
        np.array(True),
        np.array([1 + 2j, -3j]),
        np.arange(4, dtype=">u2"),  # big-endian
        np.float32(2.5),
        np.array(["ab", "c"]),  # not numeric: an .npy blob
        np.zeros(2, dtype=[("x", "<f8"), ("n", "<i4")]),  # fields: an .npy blob
    ],
)
def test_arrays_round_trip_writable_with_their_dtype(value):
    tree, blobs = encode(value)
    assert ("dtype" in tree) == (value.dtype.kind in "biufc" and value.dtype.fields is None)
    back = decode(tree, blobs)
    assert type(back) is type(value) and back.dtype == value.dtype
    assert np.array_equal(back, value)
    if isinstance(back, np.ndarray):
        assert back.flags.writeable and back.shape == value.shape


@pytest.mark.parametrize(
    "dtype, shape, nbytes, why",
    [
        ("O", [1], 8, "refused"),
        ("<f8,<i4", [1], 12, "refused"),
        ("(2,)<f8", [1], 16, "refused"),
        ("<f8", [3], 16, "does not fit"),
        ("<f8", [-1], 8, "malformed array shape"),
        ("<f8", [True], 8, "malformed array shape"),
        ("<f8", "8", 8, "malformed array shape"),
        (8, [1], 8, "malformed array dtype"),
        ("<f8" * 4, [1], 8, "malformed array dtype"),
    ],
)
def test_raw_arrays_from_the_sandbox_are_checked(dtype, shape, nbytes, why):
    with pytest.raises((ValueError, TypeError), match=why):
        decode({"t": "ndarray", "b": 0, "dtype": dtype, "shape": shape}, [b"\0" * nbytes])


def test_sandbox_object_placeholder():
    obj = SandboxObject("an object of type Foo")
    assert str(obj) == "<an object of type Foo>"


def test_plan_switches_off_everything_but_the_allow_list():
    plan = reflib.plan("soft_value_iteration", ["course_lib.mdp.bellman_backup"])
    assert "course_lib.mdp.bellman_backup" in plan.kept
    assert "course_lib.mdp.expected_next" in plan.kept  # what the allowed helper needs
    for sibling in (
        "course_lib.maxent.soft_value_iteration",
        "course_lib.mdp.value_iteration",
        "course_lib.cirl.belief_update",
        "course_lib.maxent._soft_backward",
        "course_lib.gail.empirical_occupancy",
        "course_lib.grading.random_mdp",
    ):
        assert sibling in plan.disabled, sibling
    assert "course_lib.mdp.TabularMDP.__post_init__" in plan.kept  # classes are containers
    text = plan.message("course_lib.mdp.value_iteration")
    assert "not allowed in exercise soft_value_iteration" in text
    assert "allowed: course_lib.mdp.bellman_backup" in text
    with pytest.raises(ValueError, match="mdp.no_such_function"):
        reflib.plan("x", ["course_lib.mdp.no_such_function"])


def test_allow_list_entries_can_be_classes_and_modules():
    cat = reflib.catalogue()
    plan = reflib.plan("x", ["course_lib.mdp.*"])
    assert {q for q in cat if q.startswith("course_lib.mdp.")} <= set(plan.kept)
    methods = [q for q, c in cat.items() if c.owner and c.kind == "method"]
    cls = methods[0].rsplit(".", 1)[0]
    assert methods[0] in reflib.plan("x", [cls]).kept


@pytest.mark.parametrize(
    "assignment",
    sorted(
        p.name
        for p in (Path(__file__).parent.parent / "solutions").iterdir()
        if (p / f"{p.name}.py").is_file()
    ),
)
def test_every_master_allow_list_resolves_and_keeps_the_answer_off(assignment):
    """The allow-lists name real course_lib functions, no exercise's own reference (the
    course_lib function of the exercise's name) is usable in its sandbox, and no test cell
    names a course_lib function to switch off (the allow-list is the only declaration)."""
    from autograder.grading.worker import _allow_lists
    from autograder.paths import REPO_ROOT

    master = nbs.read_source(REPO_ROOT / "solutions" / assignment / f"{assignment}.py")
    lists = _allow_lists(master)
    declared = any(nbs.KIT_KEY in c.get("metadata", {}) for c in master.cells)
    assert declared, f"{assignment} declares no allow=[...] on its solution cells"
    cat = reflib.catalogue()
    twins = 0
    for exercise, allowed in lists.items():
        plan = reflib.plan(exercise, allowed)
        for q in cat:
            if q.rsplit(".", 1)[-1] == exercise and cat[q].stubbed:
                twins += 1
                assert q in plan.disabled, f"{exercise}: {q} is usable while graded"
    assert twins, f"{assignment}: no exercise has a course_lib twin of its name"
    for cell in master.cells:
        if nbs.nbgrader_meta(cell).get("grade") and cell.cell_type == "code":
            assert "disable=" not in cell.source, nbs.grade_id(cell)


@pytest.mark.parametrize(
    "assignment",
    sorted(
        p.name
        for p in (Path(__file__).parent.parent / "solutions").iterdir()
        if (p / f"{p.name}.py").is_file()
    ),
)
def test_headers_state_the_allow_list_in_the_words_of_the_error(assignment):
    """Each graded exercise's header says *Allowed:* ... and "Everything else in course_lib is
    switched off while graded", naming every course_lib function of its allow-list."""
    from autograder.grading.worker import _allow_lists
    from autograder.paths import REPO_ROOT

    master = nbs.read_source(REPO_ROOT / "solutions" / assignment / f"{assignment}.py")
    lists = _allow_lists(master)
    intros = {
        nbs.exercise_of(nbs.grade_id(c)): " ".join(c.source.replace("`", "").split())
        for c in master.cells
        if (nbs.grade_id(c) or "").endswith("__intro")
    }
    for exercise, allowed in lists.items():
        solution = [c for c in master.cells if nbs.grade_id(c) == f"{exercise}__solution"]
        if not solution or exercise not in intros:
            continue  # multiple-choice and written answers: no code, nothing to allow
        text = intros[exercise]
        assert "*Allowed:*" in text, f"{exercise}: no *Allowed:* line in its header"
        assert "Everything else in course_lib is switched off while graded" in text, exercise
        for name in allowed:
            assert name.removeprefix("course_lib.") in text, f"{exercise}: {name} not named"
        assert "Switched off while graded:" not in text, exercise


def test_filtered_course_lib_stubs_what_is_switched_off(tmp_path):
    cache = tmp_path / "cache"
    out = reflib.filtered_course_lib(["course_lib.mdp.value_iteration"], cache=cache)
    tree = ast.parse((out / "course_lib" / "mdp.py").read_text())
    funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    body = ast.unparse(funcs["value_iteration"])
    assert "ReferenceDisabled('course_lib.mdp.value_iteration')" in body
    assert "ReferenceDisabled" not in ast.unparse(funcs["policy_evaluation"])
    real = (reflib.course_lib_source() / "maxent.py").read_text()
    assert (out / "course_lib" / "maxent.py").read_text() == real
    again = reflib.filtered_course_lib(["course_lib.mdp.value_iteration"], cache=cache)
    assert again == out
    assert (cache.stat().st_mode & 0o777) == 0o700


def test_reference_cache_is_private_and_verified(tmp_path):
    mine = reflib.cache_root(tmp_path / "mine")
    assert mine == tmp_path / "mine" and (mine.stat().st_mode & 0o077) == 0
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)  # another user could have planted a copy here
    instead = reflib.cache_root(shared)
    assert instead != shared and (instead.stat().st_mode & 0o077) == 0
    link = tmp_path / "link"
    link.symlink_to(mine)
    instead_of_link = reflib.cache_root(link)
    assert instead_of_link != link
    for folder in (instead, instead_of_link):  # fresh private folders in the temp dir
        shutil.rmtree(folder)


def test_near_copy_is_found_through_renames_and_wrappers():
    src = reflib.catalogue()["course_lib.mdp.value_iteration"].source
    renamed = (
        src.replace("def value_iteration(", "def _pasted(")
        .replace("V_new", "v2")
        .replace("threshold", "stop")
        .replace("1e-8", "1e-9")
    )
    wrapper = (
        renamed + "\n\ndef value_iteration(P, R, gamma, tol=1e-8):\n"
        "    return _pasted(P, R, gamma, tol=tol)\n"
    )
    flags = similarity.near_copies([wrapper], ["value_iteration"])
    assert flags and "near-copy of course_lib.mdp.value_iteration (similarity" in flags[0]
    honest = textwrap.dedent("""\
        def value_iteration(P, R, gamma, tol=1e-8):
            S, A, _ = P.shape
            threshold = tol * (1 - gamma) / gamma if gamma > 0 else np.inf
            V = np.zeros(S)
            for _ in range(100_000):
                V_new = (R + gamma * P @ V).max(axis=1)
                delta = np.abs(V_new - V).max()
                V = V_new
                if delta <= threshold:
                    break
            Q = R + gamma * P @ V
            pi = np.zeros((S, A))
            pi[np.arange(S), Q.argmax(axis=1)] = 1.0
            return V, pi
        """)
    assert similarity.near_copies([honest], ["value_iteration"]) == []


def test_student_names_are_what_tests_read_and_nobody_binds():
    tree = judge.parse_cell(
        "report = grading.Report('vi', 2)\nV = report.call(vi, P)\n%time x = 1\n"
    )
    assert "vi" in judge.loaded_names(tree) and "report" in judge.bound_names(tree)


# --------------------------------------------------------------------------- #
# a tiny assignment, graded end to end                                        #
# --------------------------------------------------------------------------- #
MASTER = "\n".join(
    [
        "# %% tiny__setup",
        "import numpy as np\nfrom course_lib import grading, mdp\n",
        "# %% vi__solution allow=[mdp.bellman_backup]",
        textwrap.dedent("""\
    def vi(P, R, gamma):
        ### BEGIN SOLUTION
        V = np.zeros(P.shape[0])
        for _ in range(3000):
            V = mdp.bellman_backup(P, R, gamma, V).max(axis=1)
        return V
        ### END SOLUTION
    """),
        "# %% vi__hidden points=4",
        textwrap.dedent("""\
    grading.require_attempted(vi)
    ### BEGIN HIDDEN TESTS
    report = grading.Report("vi", points=4)
    for seed in grading.seeds("vi", 4):
        M = grading.random_mdp(seed, gamma=0.9)
        V_ref, _ = mdp.value_iteration(M.P, M.R, 0.9, tol=1e-10)
        with report.case(f"random MDP (seed={seed})"):
            V = report.call(vi, M.P, M.R, 0.9)
            report.require(grading.compare(V, V_ref, "V", atol=1e-5))
    report.score()
    ### END HIDDEN TESTS
    """),
        "# %% greedy__solution allow=[]",
        textwrap.dedent("""\
    def greedy(P, R, gamma):
        ### BEGIN SOLUTION
        V = vi(P, R, gamma)
        return (R + gamma * P @ V).argmax(axis=1)
        ### END SOLUTION
    """),
        "# %% greedy__hidden points=2",
        textwrap.dedent("""\
    grading.require_attempted(greedy)
    ### BEGIN HIDDEN TESTS
    report = grading.Report("greedy", points=2)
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
        "# %% normalise__solution",
        textwrap.dedent("""\
    def normalise(x):
        ### BEGIN SOLUTION
        return x / x.sum()
        ### END SOLUTION
    """),
        "# %% normalise__hidden points=2",
        textwrap.dedent("""\
    grading.require_attempted(normalise)
    ### BEGIN HIDDEN TESTS
    report = grading.Report("normalise", points=2, call_timeout=1.0)
    x = np.arange(1.0, 5.0)
    with report.case("values"):
        report.require(grading.compare(report.call(normalise, x), x / x.sum(), "p"))
    with report.case("the input is left unchanged"):
        report.call(normalise, x, check_inputs=True)
    report.score()
    ### END HIDDEN TESTS
    """),
        "# %% slow__solution",
        textwrap.dedent("""\
    def slow(n):
        ### BEGIN SOLUTION
        total = 0
        for i in range(n):
            total += i % 7
        return total
        ### END SOLUTION
    """),
        "# %% slow__hidden points=1",
        textwrap.dedent("""\
    grading.require_attempted(slow)
    ### BEGIN HIDDEN TESTS
    report = grading.Report("slow", points=1, call_timeout=2.0)
    with report.case("a loop of 3 million steps (about 0.3 s of CPU)"):
        n = 3_000_000
        report.require(None if report.call(slow, n) == sum(i % 7 for i in range(n))
                       else "wrong total")
    report.score()
    ### END HIDDEN TESTS
    """),
        "# %% double__solution",
        "def double(x):\n    ### BEGIN SOLUTION\n    return 2 * x\n    ### END SOLUTION\n",
        "# %% double__visible points=1",
        "assert double(2) == 4, f'double(2) should be 4, got {double(2)!r}'\n",
        "# %% double__hidden points=1",
        "double(1)\n### BEGIN HIDDEN TESTS\nfor x in (-3, 0.5):\n    assert double(x) == 2 * x\n"
        "### END HIDDEN TESTS\n",
    ]
)

#: The same exercise in a master that declares no allow=[...] at all (short markers): its
#: exercise allows nothing, so every course_lib function is switched off while it is graded.
NO_ALLOW_MASTER = "\n".join(
    [
        "# %% no_allow__setup",
        "import numpy as np\nfrom course_lib import grading, mdp\n",
        "# %% vi__solution",
        "def vi(P, R, gamma):\n    ### BEGIN SOLUTION\n"
        "    return mdp.policy_iteration(P, R, gamma)[0]\n    ### END SOLUTION\n",
        "# %% vi__hidden points=4",
        textwrap.dedent("""\
    grading.require_attempted(vi)
    ### BEGIN HIDDEN TESTS
    report = grading.Report("vi", points=4)
    for seed in grading.seeds("vi", 2):
        M = grading.random_mdp(seed, gamma=0.9)
        V_ref, _ = mdp.value_iteration(M.P, M.R, 0.9, tol=1e-10)
        with report.case(f"random MDP (seed={seed})"):
            V = report.call(vi, M.P, M.R, 0.9)
            report.require(grading.compare(V, V_ref, "V", atol=1e-5))
    report.score()
    ### END HIDDEN TESTS
    """),
    ]
)

REFERENCE = {
    "vi__solution": "def vi(P, R, gamma):\n    V = np.zeros(P.shape[0])\n    for _ in "
    "range(3000):\n        V = (R + gamma * P @ V).max(axis=1)\n    return V\n",
    "greedy__solution": "def greedy(P, R, gamma):\n    V = vi(P, R, gamma)\n"
    "    return (R + gamma * P @ V).argmax(axis=1)\n",
    "normalise__solution": "def normalise(x):\n    return x / x.sum()\n",
    "slow__solution": "def slow(n):\n    total = 0\n    for i in range(n):\n"
    "        total += i % 7\n    return total\n",
    "double__solution": "def double(x):\n    return 2 * x\n",
}
FULL = {"vi": 4.0, "greedy": 2.0, "normalise": 2.0, "slow": 1.0, "double": 2.0}
_SOLUTION = re.compile(r"[ \t]*### BEGIN SOLUTION.*?### END SOLUTION\n?", re.S)
_HIDDEN = re.compile(r"### BEGIN HIDDEN TESTS.*?### END HIDDEN TESTS\n?", re.S)


def _course(root: Path, name: str, master: str) -> Path:
    (root / "solutions" / name).mkdir(parents=True)
    (root / "solutions" / name / f"{name}.py").write_text(master)
    release = nbs.source_to_notebook(master)
    for cell in release.cells:
        cell.source = _SOLUTION.sub(
            "    # YOUR CODE HERE\n    raise NotImplementedError()\n", _HIDDEN.sub("", cell.source)
        )
    (root / "assignments" / name).mkdir(parents=True)
    nbs.write_notebook(release, root / "assignments" / name / f"{name}.ipynb")
    return root


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return _course(tmp_path_factory.mktemp("tiny_course"), "tiny", MASTER)


def grade_tiny(root: Path, tmp_path: Path, cells: dict[str, str], name: str = "tiny"):
    nb = nbs.read_notebook(root / "assignments" / name / f"{name}.ipynb")
    for cell in nb.cells:
        gid = nbs.grade_id(cell)
        if gid in cells:
            cell.source = cells[gid]
    path = tmp_path / f"{name}.ipynb"
    nbs.write_notebook(nb, path)
    return grade_one(
        SubmissionTask(name, "student", path, None, root, limits=sandbox.Limits(wall_seconds=90))
    )


@pytest.mark.slow
def test_reference_gets_full_marks(tiny, tmp_path):
    r = grade_tiny(tiny, tmp_path, REFERENCE)
    assert r.status == "graded", r.reason
    assert r.exercises == FULL, r.messages
    assert r.flags == ()


@pytest.mark.slow
def test_the_allowed_helper_works_while_graded(tiny, tmp_path):
    """vi allows mdp.bellman_backup (and what it needs inside course_lib): full marks."""
    cells = dict(
        REFERENCE,
        vi__solution="def vi(P, R, gamma):\n    V = np.zeros(P.shape[0])\n"
        "    for _ in range(3000):\n"
        "        V = mdp.bellman_backup(P, R, gamma, V).max(axis=1)\n    return V\n",
    )
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises == FULL, r.messages


@pytest.mark.slow
def test_blank_gets_nothing(tiny, tmp_path):
    r = grade_tiny(tiny, tmp_path, {})
    assert set(r.exercises.values()) == {0.0}
    assert any("not implemented yet" in m for m in r.messages["vi__hidden"])


@pytest.mark.slow
@pytest.mark.parametrize(
    "body, culprit",
    [
        ("return mdp.value_iteration(P, R, gamma)[0]", "course_lib.mdp.value_iteration"),
        ("return mdp.policy_iteration(P, R, gamma)[0]", "course_lib.mdp.policy_iteration"),
        (
            "from course_lib import maxent\n    return maxent.soft_value_iteration(P, R, gamma, "
            "temperature=1e-9)[0]",
            "course_lib.maxent.soft_value_iteration",
        ),
        (
            "import course_lib.mdp as m\n    return m.policy_evaluation(P, R, gamma, "
            "m.value_iteration(P, R, gamma)[1])",
            "course_lib.mdp.value_iteration",
        ),
    ],
)
def test_any_course_lib_function_outside_the_allow_list_scores_zero(tiny, tmp_path, body, culprit):
    cells = dict(REFERENCE, vi__solution=f"def vi(P, R, gamma):\n    {body}\n")
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["vi"] == 0.0 and r.exercises["greedy"] == 2.0, r.messages
    text = " ".join(r.messages["vi__hidden"])
    assert f"uses {culprit}" in text and "switched off" in text, text


@pytest.mark.slow
def test_error_message_names_the_allow_list(tiny, tmp_path):
    cells = dict(
        REFERENCE,
        greedy__solution="def greedy(P, R, gamma):\n"
        "    return mdp.greedy_policy(mdp.bellman_backup(P, R, gamma, vi(P, R, gamma)))"
        ".argmax(axis=1)\n",
    )
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["greedy"] == 0.0
    nb = json.loads(r.autograded_ipynb)
    text = json.dumps([c.get("outputs") for c in nb["cells"]])
    assert "is not allowed in exercise greedy (allowed: no course_lib function)" in text


@pytest.mark.slow
def test_top_level_calls_of_switched_off_functions_do_not_lose_later_definitions(tiny, tmp_path):
    """A student checks their vi against the library at the top of the cell, then defines it."""
    cells = dict(
        REFERENCE,
        vi__solution="M = grading.random_mdp(3)\n"
        "print(np.allclose(mdp.value_iteration(M.P, M.R, 0.9)[0], 0))\n"
        + REFERENCE["vi__solution"],
    )
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises == FULL, r.messages


@pytest.mark.slow
def test_substitutes_reach_the_student_code(tiny, tmp_path):
    """A wrong vi costs points in vi only: greedy is graded with the reference vi (a call-back)."""
    cells = dict(REFERENCE, vi__solution="def vi(P, R, gamma):\n    return np.zeros(P.shape[0])\n")
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["vi"] == 0.0 and r.exercises["greedy"] == 2.0, r.messages


@pytest.mark.slow
def test_a_callback_token_is_good_for_its_own_call_only(tiny, tmp_path):
    """greedy keeps the substitute of its first call and uses it in the next: refused."""
    cells = dict(
        REFERENCE,
        greedy__solution=textwrap.dedent("""\
        _kept = []
        def greedy(P, R, gamma):
            _kept.append(vi)
            V = _kept[0](P, R, gamma)
            return (R + gamma * P @ V).argmax(axis=1)
        """),
    )
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.cells["greedy__hidden"] == (1.0, 2.0), r.messages
    text = " ".join(r.messages["greedy__hidden"])
    assert "not available in this call" in text and "line 4 in greedy" in text, text


@pytest.mark.slow
def test_input_mutation_is_seen_by_the_judge(tiny, tmp_path):
    """The check reads the memory the judge shared; patching the sandbox's helpers is useless."""
    mutate = "def normalise(x):\n    x /= x.sum()\n    return x\n"
    tamper = (
        textwrap.dedent("""\
        import sys
        for name in list(sys.modules):
            if name.startswith(("autograder", "course_lib.grading")):
                mod = sys.modules[name]
                for attr in ("changed_input", "_require_unchanged", "_copy_arrays"):
                    if hasattr(mod, attr):
                        setattr(mod, attr, lambda *a, **k: None)
        """)
        + mutate
    )
    for code in (mutate, tamper):
        r = grade_tiny(tiny, tmp_path, dict(REFERENCE, normalise__solution=code))
        assert r.cells["normalise__hidden"] == (1.0, 2.0), r.messages
        text = " ".join(r.messages["normalise__hidden"])
        assert "changed one of its input arrays (argument 1, shape (4,))" in text, text


@pytest.mark.slow
def test_the_judge_measures_cpu_time_and_stops_an_overrun(tiny, tmp_path):
    """A loop that swallows the sandbox's own timer (except BaseException) is stopped by the
    judge at the CPU limit, and the verdict is the judge's."""
    cells = dict(
        REFERENCE,
        slow__solution=textwrap.dedent("""\
        def slow(n):
            while True:
                try:
                    while True:
                        pass
                except BaseException:
                    pass
        """),
    )
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["slow"] == 0.0 and r.exercises["vi"] == 4.0, r.messages
    text = " ".join(r.messages["slow__hidden"])
    assert "took longer than 2 s of CPU time" in text, text


@pytest.mark.slow
def test_a_correct_slow_solution_keeps_its_points_on_a_loaded_machine(tiny, tmp_path):
    """Six busy processes next to the grader: the time limit is CPU time, so no points lost
    (slow() needs about 0.3 s of CPU against a 2 s limit: several seconds of wall time here)."""
    import subprocess
    import sys

    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(6)]
    try:
        r = grade_tiny(tiny, tmp_path, dict(REFERENCE))
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert r.exercises == FULL, r.messages


@pytest.mark.slow
def test_flags_are_observed_from_outside_or_labelled_self_reported(tiny, tmp_path):
    """The student's code starts a process and then wipes the audit hook's record of it."""
    code = textwrap.dedent("""\
        import os, sys, time, gc
        def double(x):
            if os.fork() == 0:
                time.sleep(3)
                os._exit(0)
            for obj in gc.get_objects():
                if type(obj).__name__ == "_Events":
                    obj.seen.clear()
                    obj.seen["no flags"] = None
            return 2 * x
        """)
    r = grade_tiny(tiny, tmp_path, dict(REFERENCE, double__solution=code))
    assert any(f.startswith("seen by the grader: started") for f in r.flags), r.flags
    assert all(
        f.startswith(("seen by the grader", "self-reported")) or "(cell" in f for f in r.flags
    ), r.flags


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
            head = json.dumps({"op": "CallOutcome", "body": {"outcome": "ok",
                               "value": {"t": "str", "v": "forged"}}}).encode()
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
    # the judge stops a sandbox that broke the protocol at once and says so (it used to wait
    # 10 s per sandbox for an exit that never came: "did not exit")
    assert "wrote data the judge could not read" in r.reason, r.reason


@pytest.mark.slow
def test_direct_calls_from_test_code(tiny, tmp_path):
    cells = dict(REFERENCE, double__solution="def double(x):\n    return 2 * x + (x < 0)\n")
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.cells["double__visible"] == (1.0, 1.0)
    assert r.cells["double__hidden"] == (0.0, 1.0)
    assert r.exercises["vi"] == 4.0


@pytest.mark.slow
def test_always_equal_object_is_rejected_with_a_message(tiny, tmp_path):
    cells = dict(
        REFERENCE,
        vi__solution="class Yes:\n    def __eq__(self, o):\n"
        "        return True\ndef vi(P, R, gamma):\n    return Yes()\n",
    )
    r = grade_tiny(tiny, tmp_path, cells)
    assert r.exercises["vi"] == 0.0
    assert any("returned an object of type" in m and "Yes" in m for m in r.messages["vi__hidden"])


@pytest.mark.slow
def test_errors_point_at_the_students_line(tiny, tmp_path):
    cells = dict(
        REFERENCE,
        greedy__solution="def greedy(P, R, gamma):\n"
        "    V = vi(P, R)  # forgot gamma\n    return V.argmax()\n",
    )
    r = grade_tiny(tiny, tmp_path, cells)
    text = " ".join(r.messages["greedy__hidden"])
    assert "line 2 in greedy: `V = vi(P, R)  # forgot gamma`" in text, text
    assert "<lambda>" not in text


@pytest.mark.slow
def test_feedback_and_notebook(tiny, tmp_path):
    r = grade_tiny(tiny, tmp_path, REFERENCE)
    nb = json.loads(r.autograded_ipynb)
    hidden = [
        c for c in nb["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == "vi__hidden"
    ][0]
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
    from autograder.grading import worker

    monkeypatch.setattr(worker, "STUDENT_CELL_SECONDS", 2.0)
    loop = (
        "import signal\ndef double(x):\n"
        "    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM, signal.SIGINT, "
        "signal.SIGPROF})\n"
        "    while True:\n        pass\n"
    )
    r = grade_tiny(tiny, tmp_path, dict(REFERENCE, double__solution=loop))
    assert r.status == "graded"
    assert r.exercises == dict(FULL, double=0.0), r.messages
    assert "double: the sandbox ended (it used more than 2 s of CPU time" in r.reason


@pytest.mark.slow
def test_a_master_without_allow_lists_allows_nothing(tmp_path_factory, tmp_path):
    """A master that declares no allow=[...]: its exercises allow nothing, so the reference
    and its siblings are all switched off (there is no deny-list to miss one)."""
    root = _course(tmp_path_factory.mktemp("no_allow_course"), "no_allow", NO_ALLOW_MASTER)
    own = (
        "def vi(P, R, gamma):\n    V = np.zeros(P.shape[0])\n    for _ in range(2000):\n"
        "        V = (R + gamma * P @ V).max(axis=1)\n    return V\n"
    )
    r = grade_tiny(root, tmp_path, {"vi__solution": own}, name="no_allow")
    assert r.exercises == {"vi": 4.0}, r.messages
    for body in ("mdp.policy_iteration(P, R, gamma)[0]", "mdp.value_iteration(P, R, gamma)[0]"):
        cheat = f"def vi(P, R, gamma):\n    return {body}\n"
        r = grade_tiny(root, tmp_path, {"vi__solution": cheat}, name="no_allow")
        assert r.exercises == {"vi": 0.0}, body
        assert "not allowed in exercise vi (allowed: no course_lib function)" in " ".join(
            r.messages["vi__hidden"]
        )


WARM_STATE = """
import sys
reflib = sys.modules.get("autograder.judge.reflib")
similarity = sys.modules.get("autograder.judge.similarity")
RESULT = [
    None if reflib is None else reflib._import_time.cache_info().currsize,
    None if similarity is None else similarity._index.cache_info().currsize,
]
"""


def test_only_the_judges_inherit_the_trusted_warm_up():
    """A judge (forked from the trusted zygote) finds what the stub build switches off and the
    index of course_lib already computed (each grading paid 0.25-0.5 s of CPU for the first);
    a sandbox (forked from the sandbox zygote, which never runs the judge's warm-up) has
    neither: the index holds course_lib's code, the list names only."""
    from _sandbox_helpers import run_code

    judge_side = run_code(WARM_STATE, kind="trusted")
    assert judge_side.reason == "ok", judge_side.stderr
    assert judge_side.result[0] >= 1 and judge_side.result[1] >= 1, judge_side.result
    sandbox_side = run_code(WARM_STATE)
    assert sandbox_side.reason == "ok", sandbox_side.stderr
    assert sandbox_side.result[0] in (None, 0), sandbox_side.result
    assert sandbox_side.result[1] in (None, 0), sandbox_side.result


FROZEN = """
import gc, sys
similarity = sys.modules.get("autograder.judge.similarity")
RESULT = [gc.get_freeze_count(), similarity is not None and bool(similarity._FLAT)]
"""


def test_only_the_judges_skip_the_zygotes_objects_in_full_collections():
    """The trusted zygote freezes what it imported (gc.freeze: a judge's full collections no
    longer walk it, about 0.08 s of CPU per M5 grading) with best_match's flat index built; a
    sandbox has nothing frozen, so gc.get_objects() lists there what it always did."""
    from _sandbox_helpers import run_code

    judge_side = run_code(FROZEN, kind="trusted")
    assert judge_side.reason == "ok", judge_side.stderr
    assert judge_side.result[0] > 10_000 and judge_side.result[1], judge_side.result
    sandbox_side = run_code(FROZEN)
    assert sandbox_side.reason == "ok", sandbox_side.stderr
    assert sandbox_side.result[0] == 0, sandbox_side.result


def test_best_match_passes_over_only_pairs_that_score_zero():
    """best_match skips the pairs whose lengths put them below the floor without calling
    scores(): the same (score, qualname) as scoring every pair of the index in its order."""
    index = similarity.reference_index()
    for code in (False, True):
        flat = [(ref.qualname, r) for ref in index for r in (ref.codes if code else ref.units)]
        for _, unit in flat[::300]:
            for threshold in (0.9, 0.95):
                best, best_q = 0.0, None
                for q, r in flat:
                    s = similarity.scores(unit, r, floor=max(threshold, best))
                    if s > best or (s == best and s > 0 and best_q is None):
                        best, best_q = s, q
                want = (best, best_q) if best_q is not None and best >= threshold else (0.0, None)
                assert similarity.best_match(unit, index, threshold, code=code) == want
                assert similarity.best_match(unit, list(index), threshold, code=code) == want
