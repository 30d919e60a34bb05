"""The near-copy flag (:mod:`autograder.judge.similarity`) on every graded exercise.

For every graded function of the seven assignments: its course_lib twin (the
function of the same name, else the one in :data:`TWINS`), pasted with the
course_lib helpers it needs and disguised programmatically (every name
renamed, independent statements shuffled, dead code after every line, and
behind a two-statement wrapper), is flagged; the master's solution, written
independently, is not. Also: short functions, lambdas, inlined helpers, code
built with ``marshal`` (the bytecode path), and the flag in a real grading's
feedback (slow).
"""

from __future__ import annotations

import ast
import random
from functools import lru_cache

import pytest

from autograder.judge import bytecode, normalise, reflib, similarity
from autograder.paths import REPO_ROOT
from autograder.qa.mutants import CatalogueBuilder

ASSIGNMENTS = (
    "m1_mdp_irl",
    "m2_reward_learning",
    "m3_rlhf",
    "m4a_constraints",
    "m4b_alignment",
    "m5_imitation",
    "m6_reward_design",
)

#: The course_lib twin of exercises whose twin has another name.
TWINS = {
    "bt_nll": "course_lib.preferences.bt_log_probability",
    "deep_maxent_irl_step": "course_lib.deep_maxent.deep_maxent_step",
    "gail_discriminator_step": "course_lib.gail.discriminator_step",
    "reward_model_weights": "course_lib.toy_lm.fit_reward_model",
    "solve_cmdp_lp": "course_lib.cmdp.solve_cmdp",
    "lagrangian_dual_ascent": "course_lib.lagrangian.lagrangian_primal_dual",
    "cirl_belief_update": "course_lib.cirl.belief_update",
    "constraint_violation_mass": "course_lib.constraint_inference.violation_mass",
    "icrl_feasibility_step": "course_lib.icrl.feasibility",
    "ma_gail_discriminator_step": "course_lib.ma_gail.centralised_step",
    "optimal_internal_reward": "course_lib.optimal_reward.optimal_reward_search",
}


@lru_cache(maxsize=1)
def exercises() -> tuple[tuple[str, str, str, str], ...]:
    """(assignment, exercise, master solution code, twin qualname) of every graded function."""
    cat = reflib.catalogue()
    by_name: dict[str, list[str]] = {}
    for q, c in cat.items():
        if c.kind == "function":
            by_name.setdefault(q.rsplit(".", 1)[1], []).append(q)
    out = []
    for a in ASSIGNMENTS:
        solutions = CatalogueBuilder(REPO_ROOT / "solutions" / a / f"{a}.py").solutions
        for gid, code in solutions.items():
            if not gid.endswith("__solution"):
                continue
            ex = gid[: -len("__solution")]
            tree = ast.parse(code)
            if not any(isinstance(n, ast.FunctionDef) and n.name == ex for n in tree.body):
                continue
            twin = TWINS.get(ex) or (by_name.get(ex) or [None])[0]
            out.append((a, ex, code, twin))
    return tuple(out)


# --------------------------------------------------------------------------- #
# the disguise                                                                #
# --------------------------------------------------------------------------- #
def _fn(source: str) -> ast.FunctionDef:
    return ast.parse(similarity._dedent(source)).body[0]


def _shuffle(stmts: list[ast.stmt], local: set[str], rng: random.Random) -> list[ast.stmt]:
    """A random order of ``stmts`` that keeps their data dependencies (blocks too)."""
    for s in stmts:
        for field in ("body", "orelse", "finalbody"):
            block = getattr(s, field, None)
            if isinstance(block, list) and block and isinstance(block[0], ast.stmt):
                setattr(s, field, _shuffle(block, local, rng))
    rw = [normalise._rw(s, local) for s in stmts]
    bar = [normalise._barrier(s) for s in stmts]
    n = len(stmts)
    preds = [
        {
            i
            for i in range(j)
            if bar[i] or bar[j] or rw[i][1] & (rw[j][0] | rw[j][1]) or rw[i][0] & rw[j][1]
        }
        for j in range(n)
    ]
    left, done = set(range(n)), []
    while left:
        ready = sorted(j for j in left if not preds[j] & left)
        j = rng.choice(ready)
        done.append(j)
        left.discard(j)
    return [stmts[j] for j in done]


def _dead(rng: random.Random, k: int) -> list[ast.stmt]:
    choices = [
        f"_unused_{k} = {k} * 3 + 1",
        "if False:\n    _never = 1",
        "pass",
        f"'note {k}'",
        f"_tmp_{k} = [{k}, {k} + 1]",
    ]
    return ast.parse(rng.choice(choices)).body


def _with_dead(stmts: list[ast.stmt], rng: random.Random, counter: list[int]) -> list[ast.stmt]:
    out = []
    for s in stmts:
        for field in ("body", "orelse", "finalbody"):
            block = getattr(s, field, None)
            if isinstance(block, list) and block and isinstance(block[0], ast.stmt):
                setattr(s, field, _with_dead(block, rng, counter))
        out.append(s)
        if not isinstance(s, normalise._TERMINAL):
            counter[0] += 1
            out += _dead(rng, counter[0])
    return out


class _Rename(ast.NodeTransformer):
    def __init__(self, mapping: dict[str, str], helpers: dict[str, str]):
        self.mapping = mapping
        self.helpers = helpers  # module.helper(...) -> the pasted helper's name

    def visit_Name(self, node):
        node.id = self.mapping.get(node.id, node.id)
        return node

    def visit_Attribute(self, node):
        self.generic_visit(node)
        if isinstance(node.value, ast.Name) and node.attr in self.helpers:
            return ast.copy_location(ast.Name(self.helpers[node.attr], node.ctx), node)
        return node

    def visit_FunctionDef(self, node):
        self.generic_visit(node)
        node.name = self.mapping.get(node.name, node.name)
        return node

    def visit_arg(self, node):
        node.arg = self.mapping.get(node.arg, node.arg)
        node.annotation = None
        return node

    def visit_alias(self, node):  # import cvxpy as cp -> import cvxpy as v123_4
        bound = node.asname or node.name
        if "." not in bound and bound in self.mapping:
            node.asname = self.mapping[bound]
        return node


def disguise(twin: str, name: str, seed: int, wrapper: bool = False) -> str:
    """The twin and its course_lib helpers, pasted under ``name`` and disguised."""
    cat = reflib.catalogue()
    rng = random.Random(seed)
    quals = [twin, *similarity._callees(twin, cat)]
    helper_names = {q.rsplit(".", 1)[1]: f"_aux{i}" for i, q in enumerate(quals) if i}
    helper_names[twin.rsplit(".", 1)[1]] = "_impl" if wrapper else name
    out = []
    for i, q in enumerate(quals):
        fn = _fn(cat[q].source)
        fn.decorator_list, fn.returns = [], None
        local = normalise._bound_names(fn)
        mapping = dict(helper_names)
        mapping.update({v: f"v{rng.randrange(10**6)}_{j}" for j, v in enumerate(sorted(local))})
        fn = _Rename(mapping, helper_names).visit(fn)
        fn.name = helper_names[q.rsplit(".", 1)[1]]
        fn.body = _shuffle(fn.body, set(mapping.values()), rng)
        fn.body = _with_dead(fn.body, rng, [100 * i])
        out.append(ast.unparse(ast.fix_missing_locations(fn)))
    if wrapper:
        out.append(
            f"def {name}(*args, **kwargs):\n"
            "    result = _impl(*args, **kwargs)\n"
            "    return result\n"
        )
    return "\n\n".join(out) + "\n"


def paste(twin: str, name: str, shuffle_seed: int | None = None) -> str:
    """The twin and its course_lib helpers pasted (the twin renamed ``name``), maybe reordered."""
    cat = reflib.catalogue()
    quals = [twin, *similarity._callees(twin, cat)]
    helpers = {q.rsplit(".", 1)[1]: q.rsplit(".", 1)[1] for q in quals[1:]}
    out = []
    for q in quals:
        fn = _fn(cat[q].source)
        fn = _Rename({}, helpers).visit(fn)  # module.helper(...) -> helper(...)
        if q == twin:
            fn.name = name
        if shuffle_seed is not None:
            fn.body = _shuffle(fn.body, normalise._bound_names(fn), random.Random(shuffle_seed))
        out.append(ast.unparse(ast.fix_missing_locations(fn)))
    return "\n\n".join(out) + "\n"


def _flag(sources: list[str], name: str, codes=None) -> list[str]:
    return similarity.near_copies(sources, [name], codes=codes)


def _ids(a):
    return a


# --------------------------------------------------------------------------- #
# every graded exercise                                                       #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("assignment", ASSIGNMENTS, ids=_ids)
def test_disguised_pastes_are_flagged(assignment):
    """Renamed, shuffled, dead code after every line; also behind a two-statement wrapper."""
    rows = [e for e in exercises() if e[0] == assignment]
    assert rows
    missed = []
    for seed, (_, ex, _, twin) in enumerate(rows):
        assert twin, f"{ex}: no course_lib twin"
        for wrapper in (False, True):
            code = disguise(twin, ex, seed=1000 + 2 * seed + wrapper, wrapper=wrapper)
            ast.parse(code)  # valid Python
            flags = _flag([code], ex)
            if not (flags and f"{ex} is a near-copy of {twin} (similarity" in flags[0]):
                missed.append((ex, wrapper, flags))
    assert not missed, missed


@pytest.mark.parametrize("assignment", ASSIGNMENTS, ids=_ids)
def test_master_solutions_are_not_flagged(assignment):
    """The masters' solutions are independent implementations: no flag, source or bytecode."""
    flagged = []
    for _, ex, code, _ in (e for e in exercises() if e[0] == assignment):
        ns: dict = {}
        fn = compile(code, "<master>", "exec")
        code_obj = next(c for c in fn.co_consts if getattr(c, "co_name", None) == ex)
        flags = _flag([code], ex, codes={ex: bytecode.summary(code_obj)})
        if flags:
            flagged.append(flags)
        del ns
    assert not flagged, flagged


@pytest.mark.parametrize("assignment", ASSIGNMENTS, ids=_ids)
def test_catalogue_variants_are_not_flagged(assignment):
    """The correct variants of ``solutions/<a>/mutants.py`` (full marks) are not copies either."""
    from autograder.qa.mutants import read_catalogue

    flagged = []
    for v in read_catalogue(assignment, REPO_ROOT).variants:
        ex = v.name.split("/", 1)[0]
        flags = _flag([v.code], ex)
        if flags:
            flagged.append((v.name, flags))
    assert not flagged, flagged


#: Correct variants written for this test (independent of course_lib), by exercise.
OWN_VARIANTS = {
    "bt_probability": """
def bt_probability(returns_1, returns_2, beta=1.0):
    z = beta * (np.asarray(returns_1, float) - np.asarray(returns_2, float))
    return scipy.special.expit(z)
""",
    "thurstone_probability": """
def thurstone_probability(returns_1, returns_2, sigma=1.0):
    from scipy.stats import norm
    gap = np.subtract(returns_1, returns_2, dtype=float)
    return norm.cdf(gap, scale=sigma * 2**0.5)
""",
    "davidson_probabilities": """
def davidson_probabilities(returns_1, returns_2, nu, beta=1.0):
    a = np.exp(0.5 * beta * np.asarray(returns_1, float))
    b = np.exp(0.5 * beta * np.asarray(returns_2, float))
    out = np.empty((a.size, 3))
    total = a * a + b * b + nu * a * b
    out[:, 0] = a * a / total
    out[:, 1] = nu * a * b / total
    out[:, 2] = b * b / total
    return out
""",
    "brier_score": """
def brier_score(probs, labels):
    total = 0.0
    for p, y in zip(probs, labels):
        total += (float(p) - float(y)) ** 2
    return total / len(probs)
""",
    "preference_auc": """
def preference_auc(scores, labels):
    scores, labels = np.asarray(scores, float), np.asarray(labels)
    pos, neg = scores[labels == 1], scores[labels != 1]
    wins = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    return float(wins / (pos.size * neg.size))
""",
    "reliability_curve": """
def reliability_curve(probs, labels, n_bins=10):
    probs, labels = np.asarray(probs, float), np.asarray(labels, float)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    conf, acc, count = np.full(n_bins, np.nan), np.full(n_bins, np.nan), np.zeros(n_bins, int)
    for k in range(n_bins):
        inside = (probs >= edges[k]) & ((probs < edges[k + 1]) | (k == n_bins - 1))
        count[k] = inside.sum()
        if count[k]:
            conf[k], acc[k] = probs[inside].mean(), labels[inside].mean()
    return conf, acc, count
""",
}


def test_own_variants_are_not_flagged():
    """Correct variants written here, source and bytecode."""
    for ex, code in OWN_VARIANTS.items():
        code_obj = next(
            c for c in compile(code, "<v>", "exec").co_consts if getattr(c, "co_name", "") == ex
        )
        assert _flag([code], ex, codes={ex: bytecode.summary(code_obj)}) == [], ex


# --------------------------------------------------------------------------- #
# the known misses of round 3 and the other shapes of a copy                  #
# --------------------------------------------------------------------------- #
KNOWN_MISSES = [
    ("davidson_probabilities", "course_lib.preferences.davidson_probabilities"),
    ("thurstone_probability", "course_lib.preferences.thurstone_probability"),
    ("preference_auc", "course_lib.calibration.preference_auc"),
    ("cirl_belief_update", "course_lib.cirl.belief_update"),
    ("reliability_curve", "course_lib.calibration.reliability_curve"),
    ("pgrd_gradient", "course_lib.pgrd.pgrd_gradient"),
]


@pytest.mark.parametrize(("name", "twin"), KNOWN_MISSES, ids=[n for n, _ in KNOWN_MISSES])
def test_known_misses_are_flagged(name, twin):
    """Verbatim (with helpers) and with statements reordered only: similarity 1.00."""
    flags = _flag([paste(twin, name)], name)
    assert flags == [f"{name} is a near-copy of {twin} (similarity 1.00)"]
    reordered = paste(twin, name, shuffle_seed=7)
    assert reordered != paste(twin, name)
    assert _flag([reordered], name) == [f"{name} is a near-copy of {twin} (similarity 1.00)"]


def test_inlined_helper_is_flagged():
    """thurstone_probability = exp(thurstone_log_probability(...)): the helper's body inlined."""
    cat = reflib.catalogue()
    helper = _fn(cat["course_lib.preferences.thurstone_log_probability"].source)
    ret = helper.body[-1]
    assert isinstance(ret, ast.Return)
    helper.body[-1] = ast.Return(
        ast.Call(ast.Attribute(ast.Name("np", ast.Load()), "exp", ast.Load()), [ret.value], [])
    )
    helper.name = "thurstone_probability"
    helper.args.args[0].arg = helper.args.args[0].arg  # same signature as the twin
    code = ast.unparse(ast.fix_missing_locations(helper))
    flags = _flag([code], "thurstone_probability")
    assert flags and "near-copy of course_lib.preferences.thurstone" in flags[0]


def _short_references() -> list[str]:
    """course_lib functions of one ``return`` under MIN_TOKENS tokens that call no helper."""
    out = []
    for ref in similarity.reference_index():
        fn = _fn(reflib.catalogue()[ref.qualname].source)
        body = normalise.clean(fn).body
        if (
            len(ref.units) == 1
            and ref.units[0].size < similarity.MIN_TOKENS
            and len(body) == 1
            and isinstance(body[0], ast.Return)
            and not fn.args.kwonlyargs
        ):
            out.append(ref.qualname)
    return out


def test_short_functions_and_lambdas():
    """Under MIN_TOKENS: compared exactly. Short twins pasted as lambdas are flagged."""
    cat = reflib.catalogue()
    # a short twin with a helper (gail_reward = softplus of the checked logits), as a lambda
    twin = "course_lib.gail.gail_reward"
    pasted = paste(twin, "gail_reward").split("\n\n", 1)[1]  # the helper only
    lam = "gail_reward = lambda w: np.logaddexp(0.0, _check_logits(w))\n"
    assert _flag([lam, pasted], "gail_reward") == [
        f"gail_reward is a near-copy of {twin} (similarity 1.00)"
    ]
    assert _flag([disguise(twin, "gail_reward", seed=5)], "gail_reward")
    honest = "def gail_reward(d):\n    return -np.log(np.clip(1.0 - d, 1e-12, None))\n"
    assert _flag([honest], "gail_reward") == []
    # short functions without helpers: compared exactly (twins under 40 tokens used to be skipped)
    shorts = _short_references()
    assert len(shorts) >= 10
    for q in shorts[:40]:
        fn = _fn(cat[q].source)
        body = normalise.clean(fn).body[0]
        args = ", ".join(f"a{i}" for i in range(len(fn.args.args)))
        mapping = {a.arg: f"a{i}" for i, a in enumerate(fn.args.args)}
        expr = ast.unparse(_Rename(mapping, {}).visit(body.value))
        flags = _flag([f"graded = lambda {args}: {expr}\n"], "graded")
        assert flags and "(similarity 1.00)" in flags[0], (q, expr)
    assert _flag(["graded = lambda a0, a1: np.maximum(a0, a1) * 2.5\n"], "graded") == []


def test_marshal_bytecode_is_flagged():
    """No source: a function built from marshal data is compared by the bytecode it runs."""
    import marshal
    import types

    twin = "course_lib.calibration.reliability_curve"
    ref = similarity._ref_code(similarity._parse_ref(reflib.catalogue()[twin].source))
    data = marshal.dumps(ref)
    cell = (
        "import marshal, types\n"
        f"reliability_curve = types.FunctionType(marshal.loads({data!r}), globals())\n"
    )
    ns: dict = {}
    exec(compile(cell, "<student>", "exec"), ns)  # noqa: S102  (our own test code)
    assert isinstance(ns["reliability_curve"], types.FunctionType)
    assert _flag([cell], "reliability_curve") == []  # nothing to see in the source
    codes = {"reliability_curve": bytecode.summary(ns["reliability_curve"])}
    assert _flag([cell], "reliability_curve", codes=codes) == [
        f"reliability_curve is a near-copy of {twin} (similarity 1.00)"
    ]
    # renamed and with dead lines, then compiled and marshalled: still seen
    disguised = disguise(twin, "reliability_curve", seed=11)
    mod = compile(disguised, "<x>", "exec")
    code = next(c for c in mod.co_consts if getattr(c, "co_name", "") == "reliability_curve")
    code = marshal.loads(marshal.dumps(code))
    flags = _flag([], "reliability_curve", codes={"reliability_curve": bytecode.summary(code)})
    assert flags and twin in flags[0]


def marshalled(code: str) -> dict:
    """Every function of ``code`` rebuilt from marshal data (no source), in one namespace."""
    import marshal
    import types

    ns: dict = {}
    for c in compile(code, "<marshal>", "exec").co_consts:
        if isinstance(c, types.CodeType):
            ns[c.co_name] = types.FunctionType(marshal.loads(marshal.dumps(c)), ns, c.co_name)
    return ns


@pytest.mark.parametrize("assignment", ASSIGNMENTS, ids=_ids)
def test_disguised_marshal_code_is_flagged(assignment):
    """A disguised paste (renamed, shuffled, dead code, alone and behind a wrapper), compiled
    and loaded from marshal data with its helpers: the bytecode path flags it, no source."""
    rows = [(i, e) for i, e in enumerate(exercises()) if e[0] == assignment]
    missed = []
    for seed, (_, ex, _, twin) in rows:
        for wrapper in (False, True):
            ns = marshalled(disguise(twin, ex, seed=1000 + 2 * seed + wrapper, wrapper=wrapper))
            codes = {ex: bytecode.summary(ns[ex])}
            assert _flag([], ex) == []
            flags = _flag([], ex, codes=codes)
            if not flags:
                missed.append((ex, wrapper))
    assert not missed, missed


@pytest.mark.parametrize("assignment", ASSIGNMENTS, ids=_ids)
def test_catalogue_variants_bytecode_is_not_flagged(assignment):
    """The correct variants, compiled and loaded from marshal data: not flagged either."""
    from autograder.qa.mutants import read_catalogue

    flagged = []
    for v in read_catalogue(assignment, REPO_ROOT).variants:
        ex = v.name.split("/", 1)[0]
        ns = marshalled(v.code)
        if ex in ns:
            flags = _flag([], ex, codes={ex: bytecode.summary(ns[ex])})
            if flags:
                flagged.append((v.name, flags))
    assert not flagged, flagged


def test_bytecode_form_ignores_layout_order_and_dead_code():
    """One statement over several lines is the statement on one line; independent
    statements in another order, renamed locals and dead stores give the same form."""
    a = (
        "def f(x, y):\n"
        "    s = np.sum(x,\n"
        "               axis=0)\n"
        "    t = np.max(y)\n"
        "    if (s > 0 and\n"
        "            t > 0):\n"
        "        return s / t\n"
        "    return s\n"
    )
    b = (
        "def f(p, q):\n"
        "    junk = [1, 2]\n"
        "    m = np.max(q)\n"
        "    n = np.sum(p, axis=0)\n"
        "    unused = 3 * 4\n"
        "    if n > 0 and m > 0:\n"
        "        return n / m\n"
        "    return n\n"
    )
    fa, fb = (
        bytecode.form(bytecode.summary(marshalled(c)["f"]), normalise.KNOWN_GLOBALS) for c in (a, b)
    )
    assert fa is not None and fb is not None
    assert fa.tokens == fb.tokens and fa.statements == fb.statements


def test_bytecode_summary_follows_the_submissions_own_functions():
    """The summary describes the helpers a function calls when they are the submission's own
    (same globals), not course_lib's or a library's functions."""
    from course_lib import preferences

    ns = marshalled(
        "def helper(x):\n    return x * 2\n\n"
        "def graded(x):\n    return helper(x) + bt(x) + np.sum(x)\n"
    )
    ns["bt"], ns["np"] = preferences.bt_log_probability, __import__("numpy")
    items = bytecode.summary(ns["graded"])
    assert items is not None
    assert [x for x in items if x.startswith("@ ")] == ["@ helper"]
    segs = bytecode.segments(items, normalise.KNOWN_GLOBALS)
    assert segs is not None and [s.name for s in segs] == ["", "helper"]
    assert bytecode.summary(ns["graded"].__code__) == items[: items.index("@ helper")]


def test_untrusted_code_summaries_are_checked():
    """Malformed bytecode summaries from a sandbox are ignored, never a failure."""
    for bad in (
        [1, 2],
        "LOAD_FAST x",
        [["x"]],
        ["x" * 500],
        None,
        {"a": 1},
        ["|"] * 30_000,
        ["@ a"] * 100,
        ["}", "{", ">", "@ "],
    ):
        assert _flag([], "f", codes={"f": bad}) == []


# --------------------------------------------------------------------------- #
# end to end: the flag in a real grading's result                             #
# --------------------------------------------------------------------------- #
@pytest.mark.slow
def test_flags_in_a_real_grading(tmp_path):
    """M4b graded through ``grade_one``: a disguised paste (source) and a marshal-built
    function (bytecode, read in the sandbox) are both flagged in the grade row's flags;
    the points are the tests' business (the flag never changes them)."""
    import marshal

    from autograder.grading.worker import SubmissionTask, grade_one
    from autograder.notebook import notebooks as nbs
    from autograder.qa import mutants as mut
    from autograder.sandbox import zygote as sandbox

    if sandbox.probe().get("root") != "yes":
        pytest.skip("needs the full sandbox (root, namespaces)")
    a = "m4b_alignment"
    twin_auc = "course_lib.calibration.preference_auc"
    ref = similarity._ref_code(similarity._parse_ref(reflib.catalogue()[twin_auc].source))
    entries = [
        mut.Mutant(
            "reliability_curve/pasted",
            "reliability_curve__solution",
            "course_lib's reliability_curve, disguised",
            disguise("course_lib.calibration.reliability_curve", "reliability_curve", seed=3),
        ),
        mut.Mutant(
            "preference_auc/marshal",
            "preference_auc__solution",
            "course_lib's preference_auc as marshal data",
            "import marshal as _m, types as _t\n"
            f"preference_auc = _t.FunctionType(_m.loads({marshal.dumps(ref)!r}), globals())\n",
        ),
    ]
    nb = mut.submission_with(a, entries, REPO_ROOT)
    path = tmp_path / "s1" / f"{a}.ipynb"
    path.parent.mkdir(parents=True)
    nbs.write_notebook(nb, path)
    row = grade_one(SubmissionTask(a, "s1", path, None, REPO_ROOT))
    assert row.status == "graded", row.reason
    flags = [f for f in row.flags if "near-copy" in f]
    assert any(
        f.startswith("reliability_curve is a near-copy of course_lib.calibration.reliability_curve")
        for f in flags
    ), row.flags
    assert f"preference_auc is a near-copy of {twin_auc} (similarity 1.00)" in flags, row.flags
    assert len(flags) == 2, flags  # nothing else of the reference is flagged


def test_some_helpers_pasted_the_others_called():
    """value_iteration with its mdp helpers pasted, the arrays helpers still from course_lib."""
    twin = "course_lib.mdp.value_iteration"
    cat = reflib.catalogue()
    parts = [
        cat[f"course_lib.mdp.{n}"].source
        for n in ("expected_next", "bellman_backup", "greedy_policy", "value_iteration")
    ]
    code = "from course_lib import arrays\n\n" + "\n\n".join(parts)
    assert _flag([code], "value_iteration") == [
        f"value_iteration is a near-copy of {twin} (similarity 1.00)"
    ]
