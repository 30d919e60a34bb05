"""Helpers shared by the assignments' visible and hidden tests.

A test cell of an assignment reads like this::

    report = grading.Report("value_iteration", points=6)
    for seed, gamma in grading.cases("value_iteration", gammas=(0.0, 0.5, 0.9, 0.99)):
        M = grading.random_mdp(seed, gamma=gamma)
        V_ref, _ = mdp.value_iteration(M.P, M.R, M.gamma)      # reference, computed outside
        with report.case(f"random MDP (seed={seed}, gamma={gamma})"):
            V, pi = report.call(value_iteration, M.P, M.R, M.gamma)
            report.require(grading.compare(V, V_ref, "V"))
    report.score()

What the pieces guarantee:

* :class:`Report` gives partial credit (the fraction of passed cases, as
  nbgrader's partial-credit number), prints one line per failed case saying
  *what* is wrong, and raises when nothing passed (nbgrader shows 0 points).
* :meth:`Report.call` runs the student's function (when grading: in a
  sandbox where only the course_lib functions the exercise allows work, see
  ``docs/grader_security.md``), with reference
  implementations swapped in for the functions it depends on (``substitute``:
  one mistake costs points once), and with warnings and stderr captured, so a
  harmless warning never costs a correct answer its points (nbgrader scores a
  test cell that writes to stderr as 0).
* :func:`compare` and the ``*_message`` property checks return ``None`` when
  all is well and otherwise a sentence in the lecture's terms.
* :func:`random_mdp` and :func:`cases` make seeded random instances; the seed
  is part of every case label, so a failure can be reproduced.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import re
import time
import types
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

from course_lib import _allow, _call_guard, _diagnosis, _probes, _relations, mdp
from course_lib._call_guard import ReferenceDisabled

__all__ = [
    "GradingFailure",
    "JudgedValue",
    "ReferenceDisabled",
    "Report",
    "array_message",
    "bellman_optimality_message",
    "call_failure_message",
    "changed_input",
    "cases",
    "choice_message",
    "multiple_choice",
    "compare",
    "distribution_message",
    "flow_conservation_message",
    "policy_evaluation_message",
    "random_mdp",
    "random_policy",
    "require",
    "require_attempted",
    "seeds",
    "unpack",
]


#: How test code meets the trusted judge (``autograder.judge.trusted``): when a value that stands
#: for a student's function or answer in the judge has these methods, :meth:`Report.call`,
#: :func:`require_attempted` and :func:`choice_message` hand it over instead of running it
#: here (values computed by student code never have them: they reach the judge as plain
#: data). In a student's own kernel everything runs in this process.
_JUDGE_CALL = "__grading_call__"
_JUDGE_ATTEMPTED = "__grading_attempted__"
_JUDGE_MISSING = "__grading_missing__"


@runtime_checkable
class JudgedValue(Protocol):
    """The hook of a value that stands for a student's function or object in the trusted judge.

    The judge (``autograder.judge.trusted``) puts such stand-ins into the test cells'
    namespace; :meth:`Report.call` looks the method up on the value's *type* and hands
    the call over. Stand-ins for a student's answer may also have
    ``__grading_attempted__(self)`` (:func:`require_attempted`: raise
    :class:`GradingFailure` while the answer is the release's stub) and the class
    attribute ``__grading_missing__ = True`` (:func:`choice_message`: not answered).
    """

    def __grading_call__(
        self,
        report: Report,
        args: tuple,
        kwargs: dict,
        *,
        substitute: dict | None = None,
        check_inputs: bool = False,
    ):
        """Run the student's function in its sandbox as :meth:`Report.call` would; the result."""
        ...


class GradingFailure(AssertionError):
    """A failed check; its message is what the student reads.

    ``hint`` (optional) names a likely cause; :class:`Report` shows it only when the
    case's mistake is confirmed by a mistake fingerprint (see :class:`Message`).
    """

    def __init__(self, message: str = "", *, hint: str = ""):
        super().__init__(f"{message} ({hint})" if hint else message)
        self.bare = message if hint else getattr(message, "bare", None)


def require(message: str | None) -> None:
    """Raise :class:`GradingFailure` with ``message`` unless it is ``None``."""
    if message is not None:
        raise GradingFailure(message)


def require_attempted(answer) -> None:
    """Fail if ``answer`` is still the release's stub (a body that only raises NotImplementedError).

    Hidden-test cells call this in a visible line, so that the student copy,
    unanswered, fails every test cell (``nbgrader validate --invert``) and the
    student sees a plain "not implemented yet" instead of a list of failures.
    An undefined answer fails here with ``NameError`` before this is called.
    """
    hook = getattr(type(answer), _JUDGE_ATTEMPTED, None)
    if hook is not None:
        hook(answer)
        return
    code = getattr(answer, "__code__", None)
    if (
        code is not None
        and set(code.co_names) <= {"NotImplementedError"}
        and "NotImplementedError" in code.co_names
    ):
        raise GradingFailure(
            f"{answer.__name__} is not implemented yet (it still raises NotImplementedError)"
        )


# --------------------------------------------------------------------------- #
# Seeded instances                                                            #
# --------------------------------------------------------------------------- #
def seeds(exercise: str, n: int) -> list[int]:
    """``n`` seeds derived from the exercise name: stable across runs and machines."""
    digest = hashlib.sha256(exercise.encode()).digest()
    base = int.from_bytes(digest[:4], "little") % 1_000_000
    return [base + 7919 * i for i in range(n)]


def cases(
    exercise: str, gammas: Sequence[float] = (0.0, 0.5, 0.9, 0.99), per_gamma: int = 2
) -> list[tuple[int, float]]:
    """``(seed, gamma)`` pairs: ``per_gamma`` seeds for each discount."""
    all_seeds = seeds(exercise, len(gammas) * per_gamma)
    return [(all_seeds[i], g) for i, g in enumerate(np.repeat(gammas, per_gamma).tolist())]


def random_mdp(
    seed: int,
    n_states: int = 6,
    n_actions: int = 3,
    gamma: float = 0.9,
    *,
    n_terminal: int = 0,
    density: float = 0.6,
    sparse: bool = False,
) -> mdp.TabularMDP:
    """A seeded random MDP with Dirichlet transition rows.

    Each row keeps a random subset (about ``density`` of the states, at least
    one) of possible next states. The last ``n_terminal`` states are absorbing
    with zero reward. ``rho0`` puts mass on the non-terminal states only.
    """
    rng = np.random.default_rng(seed)
    S, A = n_states, n_actions
    mask = rng.random((S, A, S)) < density
    mask[np.arange(S)[:, None], np.arange(A)[None, :], rng.integers(0, S, (S, A))] = True
    P = rng.dirichlet(np.ones(S), size=(S, A)) * mask
    P /= P.sum(axis=2, keepdims=True)
    R = rng.normal(size=(S, A))
    terminal = np.zeros(S, bool)
    if n_terminal:
        terminal[S - n_terminal :] = True
        P[terminal] = 0.0
        P[terminal, :, :] = 0.0
        for s in np.flatnonzero(terminal):
            P[s, :, s] = 1.0
        R[terminal] = 0.0
    rho0 = rng.dirichlet(np.ones(S)) * ~terminal
    rho0 /= rho0.sum()
    P_out = sp.csr_matrix(P.reshape(S * A, S)) if sparse else P
    return mdp.TabularMDP(P_out, R, rho0, gamma, terminal, name=f"random MDP (seed={seed})")


def random_policy(seed_or_rng, n_states: int, n_actions: int) -> np.ndarray:
    """A seeded random stochastic policy ``(S, A)``."""
    rng = np.random.default_rng(seed_or_rng)
    return rng.dirichlet(np.ones(n_actions), size=n_states)


# --------------------------------------------------------------------------- #
# Comparisons and property checks (return None or a message)                  #
# --------------------------------------------------------------------------- #
def _as_array(value, name: str):
    if isinstance(value, np.ndarray):
        return value, None
    if sp.issparse(value):
        return value.toarray(), None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None, f"{name} should be a numpy array; got {type(value).__name__}"
    return arr, None


def compare(
    actual, expected, name: str, *, atol: float = 1e-6, rtol: float = 1e-6, hint: str = ""
) -> str | None:
    """Check ``actual`` against ``expected``: type, shape, inf/NaN, then values.

    The message names the largest error, where it is, and both values; an inf or NaN where
    the reference is finite is said as such (for a scalar loss too), with its usual sources.
    """
    arr, problem = _as_array(actual, name)
    if problem:
        return problem
    expected = np.asarray(expected, dtype=np.float64)
    if arr.shape != expected.shape:
        return f"{name} has shape {arr.shape}; expected {expected.shape}"
    if not np.issubdtype(arr.dtype, np.number) and arr.dtype != bool:
        return f"{name} should hold numbers; got dtype {arr.dtype}"
    arr = arr.astype(np.float64)
    blown = ~np.isfinite(arr) & np.isfinite(expected)  # inf or NaN where the reference is finite
    if blown.any():
        first = tuple(int(i) for i in np.argwhere(blown)[0])
        where = (
            f"{name} is {arr[first]}"
            if arr.ndim == 0
            else (f"{name} contains {arr[first]} (first at index {first})")
        )
        return (
            f"{where} where the reference is finite ({expected[first]:.6g}); inf and NaN usually "
            "come from exp of a large number, log of 0 or a division by zero"
        )
    with np.errstate(invalid="ignore"):  # inf - inf where both are inf
        err = np.abs(arr - expected)
    bad = err > atol + rtol * np.abs(expected)
    special = ~np.isfinite(expected)  # inf or NaN in the reference: only equal is right
    bad |= special & (arr != expected) & ~(np.isnan(arr) & np.isnan(expected))
    if not bad.any():
        return None
    idx = np.unravel_index(np.argmax(np.where(bad, err, -1)), err.shape) if err.ndim else ()
    at = f" at index {tuple(int(i) for i in idx)}" if err.ndim else ""
    msg = (
        f"{name} differs from the reference: largest error {err[idx]:.3g}{at} "
        f"(yours {arr[idx]:.6g}, expected {expected[idx]:.6g}); {int(bad.sum())} of "
        f"{bad.size} entries are off"
    )
    related = _relations.relation(arr, expected, atol=atol, rtol=rtol)
    if related:
        msg += f"; yours {related}"
    return Message(f"{msg}. {hint}", bare=msg, hint=hint) if hint else msg


class Message(str):
    """A failure sentence whose last part is a hint naming a likely cause.

    :class:`Report` shows the hint only when the case's mistake is confirmed (a mistake
    fingerprint matches, :mod:`course_lib._diagnosis`); otherwise only :attr:`bare`, the
    part that says what differs.
    """

    bare: str
    hint: str

    def __new__(cls, text: str, *, bare: str, hint: str):
        obj = super().__new__(cls, text)
        obj.bare, obj.hint = bare, hint
        return obj


def unpack(out, exercise: str, names: Sequence[str]) -> tuple:
    """Return ``out`` if it is a tuple of ``len(names)`` values, else fail saying what came back.

    ``V, pi = unpack(report.call(value_iteration, P, R, gamma), "value_iteration", ("V", "pi"))``
    turns "cannot unpack" errors into "value_iteration should return a tuple (V, pi);
    it returned a ndarray".
    """
    if isinstance(out, tuple) and len(out) == len(names):
        return out
    want = "(" + ", ".join(names) + ")"
    got = f"a tuple of {len(out)} values" if isinstance(out, tuple) else f"a {type(out).__name__}"
    raise GradingFailure(f"{exercise} should return a tuple {want}; it returned {got}")


def array_message(value, name: str, shape: Sequence[int]) -> str | None:
    """``None`` if ``value`` is a finite numeric array of ``shape``, else what is wrong.

    Checking this first keeps later property checks (residuals, sums) from
    tripping over inf/NaN.
    """
    if not isinstance(value, np.ndarray):
        return f"{name} should be a numpy array of shape {tuple(shape)}; got {type(value).__name__}"
    if value.shape != tuple(shape):
        return f"{name} has shape {value.shape}; expected {tuple(shape)}"
    if not (np.issubdtype(value.dtype, np.number) or value.dtype == bool):
        return f"{name} should hold numbers; got dtype {value.dtype}"
    finite = np.isfinite(value)
    if not finite.all():
        where = tuple(int(i) for i in np.argwhere(~finite)[0])
        return (
            f"{name} contains inf or NaN (first at index {where}); inf and NaN usually come "
            "from exp of a large number, log of 0 or a division by zero"
        )
    return None


def choice_message(name: str, given, why_not: dict[str, str], options: str = "abcd") -> str | None:
    """Grade a multiple-choice answer: ``None`` if right, else the chosen option's explanation.

    ``why_not`` maps every wrong option to its own explanation; the right one is
    the option it leaves out. ``"B"``, ``"(b)"`` and ``" b "`` all mean ``b``.
    """
    if getattr(type(given), _JUDGE_MISSING, False):
        listed = ", ".join(repr(o) for o in options)
        return (
            f"you have not answered this question yet: set {name} to one of {listed} "
            f"(for example {name} = {options[0]!r}) in its answer cell"
        )
    choice = str(given).strip().lower().strip("()")
    if choice not in set(options):
        listed = ", ".join(repr(o) for o in options)
        return f"set {name} to one of {listed}; got {given!r}"
    return why_not.get(choice)


def multiple_choice(
    question: str,
    name: str,
    given,
    why_not: dict[str, str],
    *,
    points: float,
    title: str,
    options: str = "abcd",
) -> float:
    """The test cell of a multiple-choice question: one case, scored (nbgrader reads the result).

    ``question`` is the exercise name of the question's cells (``"q_shaping"``),
    ``name`` the answer variable the student sets (``"answer_shaping"``) and
    ``given`` its value; ``why_not`` explains every wrong option
    (:func:`choice_message`). The cell's last line is this call, so its value,
    the points, is what nbgrader records.
    """
    report = Report(question, points=points, title=title)
    with report.case("your answer"):
        report.require(choice_message(name, given, why_not, options))
    return report.score()


def distribution_message(p, name: str, axis: int = -1, atol: float = 1e-6) -> str | None:
    """Check that ``p`` holds probability distributions along ``axis``."""
    p, problem = _as_array(p, name)
    if problem:
        return problem
    if (p < -atol).any():
        return f"{name} has negative entries (min {p.min():.3g}); probabilities are >= 0"
    sums = p.sum(axis=axis)
    bad = np.abs(sums - 1) > atol
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        return (
            f"{name} is not normalised: the entries at {idx} sum to "
            f"{np.asarray(sums)[idx]:.6g}, not 1"
        )
    return None


def bellman_optimality_message(P, R, gamma: float, V, atol: float = 1e-6) -> str | None:
    """Is ``V`` a fixed point of the Bellman optimality backup (lecture eq. 1.2)?"""
    Q = mdp.bellman_backup(P, R, gamma, np.asarray(V, dtype=np.float64))
    residual = np.abs(Q.max(axis=1) - V)
    s = int(residual.argmax())
    if residual[s] > atol:
        return (
            f"V is not a fixed point of the Bellman optimality backup "
            f"V(s) = max_a [R(s,a) + gamma sum_s' P(s'|s,a) V(s')]: largest residual "
            f"{residual[s]:.3g} at state {s}"
        )
    return None


def policy_evaluation_message(P, R, gamma: float, pi, V, atol: float = 1e-6) -> str | None:
    """Does ``V`` satisfy the Bellman expectation equation of ``pi`` (lecture eq. 1.3)?"""
    Q = mdp.bellman_backup(P, R, gamma, np.asarray(V, dtype=np.float64))
    residual = np.abs((pi * Q).sum(axis=1) - V)
    s = int(residual.argmax())
    if residual[s] > atol:
        return (
            f"V does not satisfy V(s) = sum_a pi(a|s) [R(s,a) + gamma E V(s')]: largest "
            f"residual {residual[s]:.3g} at state {s}"
        )
    return None


def stopped_early_message(
    backup,
    V,
    tol: float,
    *,
    V0=None,
    atol: float = 1e-6,
    min_sweeps: int = 5,
    max_sweeps: int = 100_000,
) -> str | None:
    """Evidence that ``V`` is an iteration of ``backup`` stopped before its stopping rule.

    ``backup`` is the exercise's operator ``T`` (a function of ``V``), ``tol`` the stopping
    rule's tolerance (quoted in the message) and ``V0`` the start the header gives (zeros by
    default). A sentence comes back only when both hold: one more backup changes ``V`` by
    more than ``atol`` (it is not a fixed point of ``T``), and ``V`` equals one of the
    iterates ``T^k V0``, ``k >= min_sweeps``, to ``1e-8`` relative (so a fixed point of another
    operator, a wrong discount say, or any other wrong ``V`` gets nothing). Otherwise ``None``.
    The first few iterates are left out: on a small deterministic instance they are exact
    finite sums that the fixed point of another operator can equal (M6's chain with a cost
    per step: the value that ignores the initiation sets is the 4th iterate of the right one).
    """
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 1 or not np.isfinite(V).all():
        return None
    residual = float(np.abs(np.asarray(backup(V), dtype=np.float64) - V).max())
    if not residual > atol:
        return None
    W = np.zeros_like(V) if V0 is None else np.asarray(V0, dtype=np.float64)
    tol_s = f"{tol:g}".replace("e-0", "e-")  # 1e-8, not 1e-08
    for k in range(1, max_sweeps + 1):
        W_next = np.asarray(backup(W), dtype=np.float64)
        if k >= min_sweeps and np.allclose(V, W_next, rtol=1e-8, atol=1e-10):
            return (
                f"your V is not a fixed point: one more backup changes it by up to "
                f"{residual:.3g} (the stopping rule asks < {tol_s}), and it equals the value "
                f"after {k} backup(s) from V = {'0' if V0 is None else 'V0'}: the loop stops "
                "too early, or runs a fixed number of sweeps"
            )
        step = float(np.abs(W_next - W).max())
        W = W_next
        if step <= 1e-12 * max(1.0, float(np.abs(W).max())):
            break  # converged: later iterates are all the fixed point
    return None


def flow_conservation_message(P, x, rho0, gamma: float, atol: float = 1e-6) -> str | None:
    """Does ``x`` satisfy ``sum_a x[s', a] = rho0[s'] + gamma sum_{s,a} P[s,a,s'] x[s,a]``?"""
    x = np.asarray(x, dtype=np.float64)
    residual = np.abs(x.sum(axis=1) - rho0 - gamma * mdp.push_forward(P, x))
    s = int(residual.argmax())
    if residual[s] > atol:
        swapped = ""
        if isinstance(P, np.ndarray) and P.ndim == 3 and P.shape[0] == P.shape[2]:
            Q = P.transpose(2, 1, 0)  # Q[s, a, s'] = P[s', a, s]: next and current swapped
            other = np.abs(x.sum(axis=1) - rho0 - gamma * mdp.push_forward(Q, x))
            if other.max() <= atol and not np.allclose(Q, P):
                swapped = (
                    "; x conserves the flow exactly when P's current and next states are "
                    "swapped, P[s', a, s] in place of P[s, a, s']: are P's axes transposed "
                    "the wrong way in the flow rows?"
                )
        return (
            f"x violates flow conservation sum_a x(s,a) = rho0(s) + gamma sum_(s',a') "
            f"P(s|s',a') x(s',a'): largest residual {residual[s]:.3g} at state {s}{swapped}"
        )
    return None


# --------------------------------------------------------------------------- #
# What a student reads when a call fails (one place: the kernel and the judge) #
# --------------------------------------------------------------------------- #
def call_failure_message(
    exercise: str, outcome: str, detail: str = "", *, limit: float = 10.0, note: str = ""
) -> str:
    """The sentence for a failed call of the student's ``exercise`` function.

    ``outcome`` is one of ``"timeout"`` (more than ``limit`` s of CPU time),
    ``"wall"`` (no answer within ``detail`` of wall-clock time), ``"notimpl"``,
    ``"error"`` (``detail``: the exception and the student's line), ``"disabled"``
    (``detail``: the sentence naming the switched-off function), ``"mutated"``
    (``detail``: which argument), ``"notplain"`` (``detail``: what came back),
    ``"died"`` (``detail``: how the process ended), ``"notfunction"``,
    ``"missing"`` (the name is not defined), ``"budget"`` (the cell's budget of
    ``limit`` s is used up). ``note`` adds a diagnosis (for a time-out: which
    values were NaN).
    """
    if outcome == "timeout":
        why = note or "an endless loop?"
        return (
            f"{exercise} took longer than {limit:g} s of CPU time on this case and was "
            f"stopped: {why}"
        )
    if outcome == "wall":
        return (
            f"{exercise} did not finish within {detail} of wall-clock time and was stopped "
            "(is it waiting for input or sleeping?)"
        )
    if outcome == "notimpl":
        return f"{exercise} is not implemented yet (it raises NotImplementedError)"
    if outcome == "error":
        return f"{exercise} raised {detail}"
    if outcome == "disabled":
        return f"{exercise} calls {detail}"
    if outcome == "mutated":
        return (
            f"{exercise} changed one of its input arrays ({detail}); functions must not "
            "modify their arguments: work on a copy"
        )
    if outcome == "notplain":
        return (
            f"{exercise} returned {detail}: graded functions must return plain data "
            "(numbers, strings, booleans, None, numpy arrays, or tuples, lists and dicts "
            "of those)"
        )
    if outcome == "died":
        return f"{exercise} could not finish: {detail}"
    if outcome == "notfunction":
        return f"{exercise} is not a function (got {detail})"
    if outcome == "missing":
        return (
            f"{exercise} is not defined in your notebook (did you delete or rename the "
            "cell that defines it, or not run it?)"
        )
    if outcome == "budget":
        return (
            f"not run: the {limit:g} s time budget of this test cell is used up (is your "
            "function very slow?)"
        )
    return f"{exercise}: {outcome} {detail}".strip()


_INDEX_ERROR = re.compile(
    r"raised IndexError: index (-?\d+) is out of bounds for axis (\d+) with size (\d+)"
    r".*?\(line \d+ in \w+: `(.*)`\)"
)


def index_error_note(message: str, names: Sequence[str], args, kwargs) -> str | None:
    """Which argument a student's ``IndexError`` ran past, with its shape (None: unknown).

    Evidence only: numpy's message gives the index, the axis and its size; the student's
    line (from ``message``, :func:`call_failure_message`) must subscript exactly one of the
    function's parameters, ``name[...]``, whose array in this call has that size on that
    axis. Then the shape is said, a fact the student can check against the exercise's
    conventions (a stationary ``pi`` of shape ``(S, A)`` indexed as ``pi[t]``, say):
    ``"in this call pi has shape (3, 1): index 3 on its axis 0 (3 entries) is past its
    end"``.
    """
    m = _INDEX_ERROR.search(message)
    if m is None:
        return None
    index, axis, size, line = int(m[1]), int(m[2]), int(m[3]), m[4]
    given = dict(zip(names, args, strict=False)) | dict(kwargs)
    hits = []
    for name in dict.fromkeys(re.findall(r"(?<![\w.])([A-Za-z_]\w*)\s*\[", line)):
        value = given.get(name)
        shape = getattr(value, "shape", None) if isinstance(value, np.ndarray) else None
        if shape is not None and len(shape) > axis and shape[axis] == size:
            hits.append((name, tuple(shape)))
    if len(hits) != 1:
        return None
    name, shape = hits[0]
    return (
        f"in this call {name} has shape {shape}: index {index} on its axis {axis} "
        f"({size} entries) is past its end"
    )


_NONE_VALUE = re.compile(
    r"raised TypeError: .*'NoneType'.*?\(line \d+ in \w+: `.*?\b([A-Za-z_]\w*)\.value\b.*`\)"
)


def none_value_note(message: str) -> str | None:
    """What a ``TypeError`` about ``None`` at a line that reads a cvxpy ``.value`` means.

    cvxpy leaves a variable's ``value`` at ``None`` when the solve found no solution, so an
    arithmetic ``TypeError`` on ``None`` in a line that uses ``x.value`` (the student's line,
    quoted in ``message``) says that the student's problem was not solved or had none: the
    fact, not its cause.
    """
    m = _NONE_VALUE.search(message)
    if m is None:
        return None
    return (
        f"{m[1]}.value is None there: cvxpy leaves a value None until a solve() finds a "
        "solution, so the problem your code built was not solved, or had no solution in this "
        "case (infeasible or unbounded)"
    )


# --------------------------------------------------------------------------- #
# The report: cases, partial credit, messages                                 #
# --------------------------------------------------------------------------- #
@dataclass
class Report:
    """Collects the cases of one test cell and turns them into points.

    Args:
        exercise: the name of the graded function (used in messages).
        points: the cell's points in nbgrader.
        title: what the cell checks, printed first.
        call_timeout: CPU seconds one call of the student's function may take
            (CPU time, so a busy machine does not cost points).
        budget: CPU seconds all calls of this cell may take together; later cases
            fail with a message once it is used up (grading stays within the
            kit's 90 s per submission).
    """

    exercise: str
    points: float
    title: str = ""
    call_timeout: float = 10.0
    budget: float = 40.0
    passed: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    delegated: str | None = None
    elapsed: float = 0.0
    #: per case label: fingerprints of what the student's calls returned (the diagnosis)
    outputs: dict[str, list] = field(default_factory=dict)
    #: per failed case label: the message without its hint (shown when not confirmed)
    bare: dict[str, str] = field(default_factory=dict)
    _open: list | None = field(default=None, repr=False)
    _near: bool = field(default=False, repr=False)
    #: what is switched off around a call in a student's kernel (from the allow-list)
    _off: tuple[str, ...] | None = field(default=None, repr=False)
    #: the open case's last successful call: (fn, args, kwargs, substitute, result, seconds)
    _last: tuple | None = field(default=None, repr=False)
    #: the last successful call of any case of this cell (same form as ``_last``)
    _cell_last: tuple | None = field(default=None, repr=False)
    _cell_calls: int = field(default=0, repr=False)
    #: coefficients the probe found that no failed result depends on (a factor is then never
    #: said to be one of them)
    _unused: set = field(default_factory=set, repr=False)
    #: per failed case label: (name, value) of its last call's arguments (a constant factor
    #: in its message is compared with them, :func:`course_lib._relations.explain_factor`)
    _named: dict[str, list] = field(default_factory=dict, repr=False)
    #: failed cases of this cell probed so far (:mod:`course_lib._probes`: at most two)
    _probed: int = field(default=0, repr=False)
    #: the first probed case: (its index in ``failed``, its label, what it found)
    _pending: tuple | None = field(default=None, repr=False)
    #: ids of open cases' output lists with a result that is not a bool (during the case)
    _not_bool: set = field(default_factory=set, repr=False)
    #: labels of the cases whose every result was a bool (True/False, not a 0/1 number)
    _bool_cases: set = field(default_factory=set, repr=False)

    def __post_init__(self) -> None:
        if _diagnosis.RECORDER is not None:
            _diagnosis.RECORDER.append(self)

    @contextlib.contextmanager
    def case(self, label: str, *, answer_ignores: Sequence[str] = ()) -> Iterator[None]:
        """One graded case; any failure inside it fails only this case.

        A :class:`GradingFailure` carries the message. Any other exception was
        raised by the test code on a result it could not handle (say, an index
        into an array of the wrong shape) and is reported as such.

        ``answer_ignores``: coefficients the right answer of this case does not depend on
        (``gamma`` at a look-ahead depth of 1, say). The probe (:meth:`_probe`) never asks
        about them here: that the student's result ignores them too is no evidence.
        """
        outer, self._open = self._open, []
        outer_last, self._last = self._last, None
        try:
            yield
        except GradingFailure as failure:
            self.failed.append((label, str(failure)))
            if failure.bare:
                self.bare[label] = failure.bare
            # a case that checks an earlier case's result (one call, several cases) makes no
            # call of its own: when the cell has made one call only, that call is what it
            # checks (with more, which one is not known: nothing is named)
            only = self._cell_last if self._cell_calls == 1 else None
            self._named[label] = _named_arguments(self._last or only)
            echo = _echoed_argument(self._last, self._named[label])
            if echo:  # the stronger fact: it replaces a relation's guess at a cause
                self.failed[-1] = (label, f"{_without_relation(self.failed[-1][1])}; {echo}")
                if label in self.bare:
                    self.bare[label] = f"{_without_relation(self.bare[label])}; {echo}"
            else:  # an input handed back ignores every coefficient: nothing to probe
                self._probe(label, tuple(answer_ignores))
        except Exception as exc:  # noqa: BLE001  (a check that broke on the student's value)
            self.failed.append(
                (label, f"your result could not be checked: {type(exc).__name__}: {exc}")
            )
        else:
            self.passed.append(label)
        finally:
            if self._open and id(self._open) not in self._not_bool:
                self._bool_cases.add(label)
            self._not_bool.discard(id(self._open))
            self.outputs[label], self._open = self._open, outer
            self._last = outer_last

    def call(
        self,
        fn: Callable,
        *args,
        substitute: dict[str, Callable] | None = None,
        check_inputs: bool = False,
        **kwargs,
    ):
        """Call the student's ``fn`` safely and return its result.

        ``substitute`` maps names in the student's notebook (``fn.__globals__``)
        to reference implementations used during the call, so that this
        exercise is graded with correct versions of the earlier ones.
        ``fn`` gets copies of the array arguments; with ``check_inputs=True`` the
        case fails if ``fn`` changed them. Exceptions, and calls using more than
        ``call_timeout`` s of CPU time, become a :class:`GradingFailure` that says
        so (:func:`call_failure_message`).

        When grading, ``fn`` stands for a function in the sandbox and the trusted
        judge makes the call (``docs/grader_security.md``); in a student's own
        kernel it runs here, with the same course_lib functions switched off as
        when graded: everything the exercise's allow-list does not allow
        (:mod:`course_lib._allow`, from the ``allow_lists.json`` the release puts
        next to the notebook). The callables a test hands over (``substitute``,
        lambdas, bound methods) run with everything on, as they run in the judge.
        """
        before = self.elapsed
        try:
            result = self._call(fn, args, kwargs, substitute, check_inputs)
        except GradingFailure as exc:
            if self._open is not None and len(self._open) < _diagnosis.MAX_CALLS:
                self._open.append(_diagnosis.ERROR)
            self._last = None  # the case ends on this call, not on an earlier one
            note = index_error_note(
                str(exc), _probes.parameter_names(fn), args, kwargs
            ) or none_value_note(str(exc))
            if note:
                raise GradingFailure(f"{exc}: {note}") from None
            raise
        if self._open is not None and len(self._open) < _diagnosis.MAX_CALLS:
            self._open.append(_diagnosis.fingerprint(result))
        if self._open is not None:
            self._last = (fn, args, kwargs, substitute, result, self.elapsed - before)
            self._cell_last = self._last
            self._cell_calls += 1
            if type(result) not in (bool, np.bool_):
                self._not_bool.add(id(self._open))
        return result

    #: a failed case's call is probed only when it took less CPU than this (seconds): the
    #: probe repeats it up to four times, and a submission's time limits must stay far away
    PROBE_CALL_SECONDS = 0.25

    def _probe(self, label: str, skip: tuple[str, ...] = ()) -> None:
        """Evidence from the first two failed cases that ended after a successful call: the
        coefficients neither result depends on (:mod:`course_lib._probes`) are named on the
        first of them. Two cases, because at a special input the right answer may not move
        with a coefficient either. The calls' time is given back; points never change."""
        if self._probed >= 2 or self._last is None or self.delegated:
            return
        fn, args, kwargs, substitute, result, seconds = self._last
        if seconds > self.PROBE_CALL_SECONDS:
            return
        saved = self.elapsed

        def again(a: tuple, kw: dict):
            return self._call(fn, a, kw, substitute, False)

        try:
            found = _probes.insensitive_parameters(
                again, _probes.parameter_names(fn), tuple(args), dict(kwargs), result, skip=skip
            )
        finally:
            self.elapsed = saved
        if found is None:
            return  # nothing could be probed here: another case may still be
        self._probed += 1
        if not found:
            self._probed = 2  # a coefficient moved this result: no case will name it
        elif self._pending is None:
            self._pending = (len(self.failed) - 1, label, found)
        else:
            index, first, before = self._pending
            names = {name for name, _, _ in found}
            common = [f for f in before if f[0] in names]
            if common:
                self._unused |= {name for name, _, _ in common}
                words = _probes.sentence(common)
                old_label, msg = self.failed[index]
                self.failed[index] = (old_label, f"{msg}; {words}")
                if first in self.bare:
                    self.bare[first] = f"{self.bare[first]}; {words}"

    def _call(self, fn, args, kwargs, substitute, check_inputs):
        hook = getattr(type(fn), _JUDGE_CALL, None)
        if hook is not None:
            return hook(fn, self, args, kwargs, substitute=substitute, check_inputs=check_inputs)
        if self.elapsed > self.budget:
            raise GradingFailure(call_failure_message(self.exercise, "budget", limit=self.budget))
        if not callable(fn):
            raise GradingFailure(
                call_failure_message(self.exercise, "notfunction", type(fn).__name__)
            )
        namespace = getattr(fn, "__globals__", {})
        originals = {name: namespace.get(name, _MISSING) for name in (substitute or {})}
        call_args, call_kwargs = _copy_arrays(args), _copy_arrays(kwargs)
        run_args, run_kwargs = _trusting(call_args), _trusting(call_kwargs)
        if self._off is None:
            self._off = _allow.switched_off_names(self.exercise)
        start = time.perf_counter()
        try:
            namespace.update({k: _call_guard.trusted(v) for k, v in (substitute or {}).items()})
            with (
                _call_guard.captured_stderr() as err,
                _call_guard.switched_off(self._off),
                _call_guard.cpu_limit(self.call_timeout),
            ):
                result = fn(*run_args, **run_kwargs)
        except _call_guard.TimeUp as exc:
            raise GradingFailure(
                call_failure_message(
                    self.exercise,
                    "timeout",
                    limit=self.call_timeout,
                    note=_call_guard.nonfinite_note(exc.__traceback__),
                )
            ) from None
        except ReferenceDisabled as exc:
            self.delegated = str(exc)
            plan = _allow.kernel_plan(self.exercise)  # the judge's words for it
            detail = plan.message(self.delegated) if plan is not None else self.delegated
            raise GradingFailure(call_failure_message(self.exercise, "disabled", detail)) from None
        except GradingFailure:
            raise
        except NotImplementedError:
            raise GradingFailure(call_failure_message(self.exercise, "notimpl")) from None
        except Exception as exc:  # noqa: BLE001  (the student's bug, reported, never fatal)
            raise GradingFailure(
                call_failure_message(self.exercise, "error", _call_guard.describe(exc))
            ) from None
        finally:
            self.elapsed += time.perf_counter() - start
            for name, value in originals.items():
                if value is _MISSING:
                    namespace.pop(name, None)
                else:
                    namespace[name] = value
        if check_inputs:
            changed = changed_input(args, kwargs, call_args, call_kwargs)
            if changed:
                raise GradingFailure(call_failure_message(self.exercise, "mutated", changed))
        self.note_stderr(err.getvalue())
        return result

    def note_stderr(self, text: str) -> None:
        """Keep a note (no points lost) that the student's code wrote to stderr or warned."""
        text = text.strip()
        if text:
            first = text.splitlines()[0][:200]
            note = f"your code wrote to stderr or warned (no points lost): {first}"
            if note not in self.notes:
                self.notes.append(note)

    def require(self, message: str | None) -> None:
        """Fail the current case with ``message`` unless it is ``None``."""
        require(message)

    def diagnosis(self) -> tuple[list[str] | None, set[str]]:
        """The known mistakes the failed cases match (:func:`course_lib._diagnosis.diagnose`)
        and the watch-out tag they confirm: the one tag all of them carry, if any."""
        failed = {label: self.outputs.get(label, []) for label, _ in self.failed}
        try:
            passed = {label: self.outputs.get(label, []) for label in self.passed}
            found, self._near = _diagnosis.diagnose_detail(
                self.exercise, self.points, failed, passed=passed
            )
        except Exception:  # noqa: BLE001  (a diagnosis is never worth a failed cell)
            found, self._near = None, False
        # a tag is confirmed only when every candidate mistake has it: when the cases cannot
        # tell two mistakes apart, the hint of one of them would name a cause without evidence
        tags = [_diagnosis.mistake(self.exercise, n).get("tag") for n in found or ()]
        weak = self._yes_no_only() or self._one_bit()
        confirmed = set(tags[:1]) if len(set(tags)) == 1 and not weak else set()
        return found, {t for t in confirmed if t}

    #: at most this many yes/no answers on the failed cases are weak evidence for a mistake
    YES_NO_EVIDENCE = 6

    def _yes_no_only(self) -> bool:
        """Whether the failed cases returned only a few yes/no answers (0/1 values, at most
        :data:`YES_NO_EVIDENCE` in all): many different mistakes give the same few answers
        (M6's consistency check: dropping gamma answers as averaging over actions does), so
        a match with a known mistake is a possibility, not a diagnosis."""
        return 0 < self._yes_no_answers() <= self.YES_NO_EVIDENCE

    def _one_bit(self) -> bool:
        """Whether the failed cases' evidence is a single flipped True/False answer (results
        that are bools, not 0/1 numbers: a candidate index is a pick among several)."""
        if not self.failed or not all(label in self._bool_cases for label, _ in self.failed):
            return False
        flips = self._yes_no_flips()
        return self._yes_no_answers() == 1 if flips is None else flips == 1

    def _yes_no_flips(self) -> int | None:
        """How many True/False answers of the failed cases differ from the reference's (from
        the mistake table), or None when they cannot all be compared. Answers that agree
        with the reference tell no mistake from another: only the flipped ones are evidence."""
        table = _diagnosis.exercise_table(self.exercise)
        if table is None or not self.failed:
            return None
        flips = 0
        for label, _ in self.failed:
            stored = table.get("reference", {}).get(_diagnosis.case_key(self.points, label))
            mine = [fp for fp in self.outputs.get(label, []) if isinstance(fp, tuple)]
            if stored is None or len(stored) < len(mine):
                return None
            for fp, st in zip(mine, stored, strict=False):
                if isinstance(st, str) or st[1] != "full" or np.size(st[2]) != np.size(fp[1]):
                    return None
                flips += int(np.sum(np.asarray(fp[1], dtype=np.float64) != np.asarray(st[2])))
        return flips

    def _yes_no_answers(self) -> int:
        """How many values the failed cases returned when all are yes/no (0/1), else 0."""
        values = []
        for label, _ in self.failed:
            for fp in self.outputs.get(label, []):
                if isinstance(fp, tuple):
                    values.append(np.asarray(fp[1], dtype=np.float64))
        if not values:
            return 0
        vec = np.concatenate(values)
        return int(vec.size) if bool(np.all((vec == 0) | (vec == 1))) else 0

    def _failure_lines(self) -> list[str]:
        """The diagnosis first, then the failed cases (tags and hints only where confirmed)."""
        if self.delegated:
            shown = [f for f in self.failed if self.delegated in f[1]][:1]
            return [f"  FAILED {label}: {msg}" for label, msg in shown]
        found, confirmed = self.diagnosis()
        strict = _diagnosis.exercise_table(self.exercise) is not None
        lines = []
        if found and self._one_bit():  # one True/False: every mistake that flips it agrees
            lines.append(
                "  Diagnosis: a single yes/no answer differs from the reference's, and one "
                "answer cannot tell mistakes apart; the lines below say what differs"
            )
        elif found and self._yes_no_only():
            perhaps = "; or ".join(
                f"{_diagnosis.mistake(self.exercise, n)['words']} [known mistake: {n}]"
                for n in found
            )
            lines.append(
                "  Diagnosis: your few yes/no answers on the failed cases are those of a known "
                f"mistake, but other mistakes give the same answers: perhaps {perhaps}"
            )
        elif found:
            words = [_diagnosis.mistake(self.exercise, n)["words"] for n in found]
            which = "all failed cases but one" if self._near else "the failed cases"
            if len(found) == 1:
                lines.append(
                    f"  Diagnosis: your results on {which} match a known mistake: "
                    f"{words[0]} [known mistake: {found[0]}]"
                )
            else:
                listed = "; ".join(
                    f"({i}) {w} [known mistake: {n}]"
                    for i, (n, w) in enumerate(zip(found, words, strict=True), 1)
                )
                lines.append(
                    f"  Diagnosis: your results on {which} match several known "
                    f"mistakes that these cases cannot tell apart: {listed}"
                )
        elif found == []:
            lines.append(
                "  Diagnosis: your results match none of the known mistakes; the lines "
                "below say what differs"
            )
        rows: list[tuple[bool, str, str]] = []
        try:
            keep = self._common_factor_quantities()
        except Exception:  # noqa: BLE001
            keep = set()
        for label, msg in self.failed:
            named = self._named.get(label, [])
            tags = _TAGS.match(label)
            own = set(re.findall(r"\[([A-Za-z0-9-]+)\]", tags.group(0))) if tags else set()
            if strict and not own & confirmed:  # an unconfirmed cause is not named
                msg = self.bare.get(label, msg)
                label = label[tags.end() :] if tags else label
            try:
                msg = _relations.explain_factor(msg, named, keep)
            except Exception:  # noqa: BLE001  (evidence is never worth a failed cell)
                pass
            rows.append((not (own & confirmed), label, msg))
        rows.sort(key=lambda r: r[0])  # the cases whose tag names the cause first
        first = rows[:5]
        lines += [f"  FAILED {label}: {msg}" for _, label, msg in first]
        if len(rows) > len(first):
            lines.append(f"  ... and {len(rows) - len(first)} more failed cases")
        return lines

    def _common_factor_quantities(self) -> set[str] | None:
        """The quantities that may be named for a constant factor: those it equals in every
        failed case whose line shows a factor (evidence across cases: N = 2 and gamma = 0.5
        explain a factor 2 in one case, only N the factor 4 of the next), never one made of
        a coefficient the probe found unused. A case whose factor equals nothing leaves
        nothing to name (``set()``); ``None``: a single such case names all of its own."""
        sets = [
            {
                what
                for what, _ in _relations.factor_candidates(msg, self._named.get(label, []))
                if not any(re.search(rf"\b{re.escape(u)}\b", what) for u in self._unused)
            }
            for label, msg in self.failed
            if _relations.FACTOR_MENU in msg
        ]
        if not sets:
            return None
        if len(sets) == 1 and not self._unused:
            return None
        return set.intersection(*sets)

    def score(self) -> float:
        """Print the summary and return the points (nbgrader partial credit).

        Raises :class:`GradingFailure` (0 points) when no case passed or when
        the exercise delegated to its course_lib reference.
        """
        total = len(self.passed) + len(self.failed)
        if total == 0:
            raise GradingFailure(f"no test case ran for {self.exercise}")
        earned = 0.0 if self.delegated else self.points * len(self.passed) / total
        earned = round(earned, 4)
        head = self.title or f"{self.exercise}"
        lines = [
            f"{head}: {len(self.passed)} of {total} cases passed "
            f"-> {earned:g} / {self.points:g} points"
        ]
        if self.delegated:
            lines.append(
                f"  0 points: {self.exercise} uses {self.delegated}, which is switched off "
                "while this exercise is graded (only the helpers its header allows may be "
                "used). Write your own implementation."
            )
        lines += self._failure_lines()
        lines += [f"  note: {n}" for n in self.notes]
        summary = "\n".join(lines)
        if earned == 0:
            raise GradingFailure("\n" + summary)
        print(summary)
        return earned


_MISSING = object()
_TAGS = re.compile(r"^(?:\[[A-Za-z0-9-]+\] )+")


def _named_arguments(last: tuple | None) -> list[tuple[str, object]]:
    """(name, value) of each argument of a case's last call (``Report._last``): positional
    ones named by the function's parameters (``arg<i>`` when unknown), then the keywords."""
    if last is None:
        return []
    fn, args, kwargs = last[:3]
    names = _probes.parameter_names(fn)
    named = [(names[i] if i < len(names) else f"arg{i}", a) for i, a in enumerate(args)]
    return named + list(kwargs.items())


#: the clause :func:`compare` adds for a relation (up to the next "; " or the hint's ". ")
_RELATION_CLAUSE = re.compile(r"; yours (?:(?!; |\. ).)*")


def _without_relation(message: str) -> str:
    """``message`` without the relation clause of :func:`compare` (a result handed back as it
    came in equals "1 minus" a two-entry reference by chance, and "two labels swapped?" is
    then a false lead)."""
    return _RELATION_CLAUSE.sub("", message, count=1)


def _echoed_argument(last: tuple | None, named: list[tuple[str, object]]) -> str | None:
    """Whether a failed case's call returned one of its own array arguments as given (a
    shortcut that hands back the input: the filter that lets ``u_ref`` through, a posterior
    that is the prior): a fact about the result of a case that failed.

    Only a result that is one array counts (of a tuple, the value the case failed on is not
    known), and only arguments with two or more different entries (an all-zero input equals
    every all-zero answer)."""
    if last is None:
        return None
    try:
        return _echo(last[4], named)
    except Exception:  # noqa: BLE001  (a value that cannot be compared says nothing)
        return None


def _echo(result, named) -> str | None:
    if not isinstance(result, np.ndarray) or result.size < 2:
        return None
    for name, value in named:
        if (
            isinstance(value, np.ndarray)
            and value.shape == result.shape
            and np.unique(value).size >= 2
            and np.array_equal(value, result)
        ):
            return f"your result is the argument {name} exactly as it was passed in"
    return None


def _copy_arrays(obj):
    """Deep-copy arrays in args so a student function that mutates its inputs hurts nobody."""
    if isinstance(obj, np.ndarray):
        return obj.copy()
    if sp.issparse(obj):
        return obj.copy()
    if isinstance(obj, tuple):
        return tuple(_copy_arrays(o) for o in obj)
    if isinstance(obj, list):
        return [_copy_arrays(o) for o in obj]
    if isinstance(obj, dict):
        return {k: _copy_arrays(v) for k, v in obj.items()}
    return obj


def _trusting(obj):
    """``obj`` with the callables a test hands over wrapped by :func:`_call_guard.trusted`
    (course_lib functions, lambdas and nested functions, bound methods, partials: what the
    judge runs in its own process); the student's own functions are left as they are."""
    if isinstance(obj, tuple):
        return tuple(_trusting(o) for o in obj)
    if isinstance(obj, list):
        return [_trusting(o) for o in obj]
    if isinstance(obj, dict):
        return {k: _trusting(v) for k, v in obj.items()}
    if isinstance(obj, functools.partial | types.MethodType):
        return _call_guard.trusted(obj)
    if isinstance(obj, types.FunctionType):
        module, qual = obj.__module__ or "", obj.__qualname__ or ""
        if module.startswith("course_lib") or "<" in qual:
            return _call_guard.trusted(obj)
    return obj


def changed_input(args, kwargs, call_args, call_kwargs) -> str | None:
    """Which array argument differs after the call (``"argument 2, shape (6, 3)"``), or ``None``.

    ``args``/``kwargs`` are the originals, ``call_*`` the copies the function
    got, nested in the same tuples, lists and dicts.
    """

    def walk(before, after, where):
        if isinstance(before, dict):
            for k in before:
                found = walk(before[k], after[k], f"{where}[{k!r}]")
                if found:
                    return found
        elif isinstance(before, list | tuple):
            for i, (b, a) in enumerate(zip(before, after, strict=True)):
                found = walk(b, a, f"{where}[{i}]")
                if found:
                    return found
        elif isinstance(before, np.ndarray) and not np.array_equal(before, after, equal_nan=True):
            return f"{where}, shape {before.shape}"
        return None

    for i, (b, a) in enumerate(zip(args, call_args, strict=True)):
        found = walk(b, a, "")
        if found:
            return f"argument {i + 1}{found}"
    for k in kwargs:
        found = walk(kwargs[k], call_kwargs[k], "")
        if found:
            return f"argument {k}{found}"
    return None


# --------------------------------------------------------------------------- #
# In a Jupyter kernel, a failed check reads as its message                    #
# --------------------------------------------------------------------------- #
#: modules whose frames a student's traceback of a failed check leaves out
_CHECK_FILES = frozenset({"grading.py", "_call_guard.py", "_diagnosis.py"})


def _without_check_frames(tb):
    """The traceback ``tb`` without the frames of :data:`_CHECK_FILES` in this package."""
    import os
    import types

    here = os.path.dirname(os.path.abspath(__file__))
    kept = []
    while tb is not None:
        path = os.path.abspath(tb.tb_frame.f_code.co_filename)
        if not (os.path.dirname(path) == here and os.path.basename(path) in _CHECK_FILES):
            kept.append(tb)
        tb = tb.tb_next
    out = None
    for t in reversed(kept):
        out = types.TracebackType(out, t.tb_frame, t.tb_lasti, t.tb_lineno)
    return out


def _show_failure(shell, etype, value, tb, tb_offset=None):
    """Show IPython's traceback of a :class:`GradingFailure`, less the checking machinery.

    IPython shows nothing itself for an exception with a custom handler; the kernel's
    ``_showtraceback`` sends the error output (nbgrader's Validate reads it).
    """
    stb = shell.InteractiveTB.structured_traceback(
        etype, value, _without_check_frames(tb), tb_offset=tb_offset
    )
    shell._showtraceback(etype, value, stb)
    return stb


def _short_failures_in_kernel() -> None:
    """In a Jupyter kernel (JupyterLab, nbgrader's Validate), a failed check shows the test
    cell's line and the message, not a traceback into this file. The grader's own
    shells (plain ``InteractiveShell``) are left as they are."""
    try:
        from IPython import get_ipython
    except ImportError:
        return
    shell = get_ipython()
    if shell is not None and type(shell).__name__ == "ZMQInteractiveShell":
        shell.set_custom_exc((GradingFailure,), _show_failure)


_short_failures_in_kernel()
