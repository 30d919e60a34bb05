"""Helpers shared by the assignments' visible and hidden tests.

A test cell of an assignment reads like this::

    report = grading.Report("value_iteration", points=6, disable=[mdp.value_iteration])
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
* :meth:`Report.call` runs the student's function with the course_lib
  references of the exercise switched off (``disable``), with reference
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
import hashlib
import io
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from course_lib import mdp

__all__ = [
    "GradingFailure",
    "ReferenceDisabled",
    "Report",
    "array_message",
    "bellman_optimality_message",
    "cases",
    "choice_message",
    "compare",
    "distribution_message",
    "flow_conservation_message",
    "policy_evaluation_message",
    "random_mdp",
    "random_policy",
    "reference_disabled",
    "require",
    "require_attempted",
    "seeds",
    "time_limit",
    "unpack",
]


#: Set only by the kit's trusted judge (:mod:`autograder.judge`), never in a student's
#: notebook: an object whose ``owns(x)`` says that ``x`` stands for a value living in the
#: sandbox that ran the student's code, and that performs :meth:`Report.call` and
#: :func:`require_attempted` there (see ``docs/grader_security.md``). ``None``: everything
#: runs in this process, as in a student's own kernel.
_REMOTE = None


class GradingFailure(AssertionError):
    """A failed check; its message is what the student reads."""


class ReferenceDisabled(RuntimeError):
    """Raised when graded code calls a course_lib reference that is switched off."""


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
    if _REMOTE is not None and _REMOTE.owns(answer):
        _REMOTE.require_attempted(answer)
        return
    code = getattr(answer, "__code__", None)
    if code is not None and set(code.co_names) <= {"NotImplementedError"} \
            and "NotImplementedError" in code.co_names:
        raise GradingFailure(f"{answer.__name__} is not implemented yet "
                             "(it still raises NotImplementedError)")


# --------------------------------------------------------------------------- #
# Seeded instances                                                            #
# --------------------------------------------------------------------------- #
def seeds(exercise: str, n: int) -> list[int]:
    """``n`` seeds derived from the exercise name: stable across runs and machines."""
    digest = hashlib.sha256(exercise.encode()).digest()
    base = int.from_bytes(digest[:4], "little") % 1_000_000
    return [base + 7919 * i for i in range(n)]


def cases(exercise: str, gammas: Sequence[float] = (0.0, 0.5, 0.9, 0.99),
          per_gamma: int = 2) -> list[tuple[int, float]]:
    """``(seed, gamma)`` pairs: ``per_gamma`` seeds for each discount."""
    all_seeds = seeds(exercise, len(gammas) * per_gamma)
    return [(all_seeds[i], g) for i, g in enumerate(np.repeat(gammas, per_gamma).tolist())]


def random_mdp(seed: int, n_states: int = 6, n_actions: int = 3, gamma: float = 0.9, *,
               n_terminal: int = 0, density: float = 0.6, sparse: bool = False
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
        terminal[S - n_terminal:] = True
        P[terminal] = 0.0
        P[terminal, :, :] = 0.0
        for s in np.flatnonzero(terminal):
            P[s, :, s] = 1.0
        R[terminal] = 0.0
    rho0 = rng.dirichlet(np.ones(S)) * ~terminal
    rho0 /= rho0.sum()
    P_out = sp.csr_matrix(P.reshape(S * A, S)) if sparse else P
    return mdp.TabularMDP(P_out, R, gamma, rho0, terminal, name=f"random MDP (seed={seed})")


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


def compare(actual, expected, name: str, *, atol: float = 1e-6, rtol: float = 1e-6,
            hint: str = "") -> str | None:
    """Check ``actual`` against ``expected``: type, shape, NaNs, then values.

    The message names the largest error, where it is, and both values.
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
    if np.isnan(arr).any() and not np.isnan(expected).any():
        where = tuple(int(i) for i in np.argwhere(np.isnan(arr))[0])
        return f"{name} contains NaN (first at index {where})"
    err = np.abs(arr - expected)
    bad = err > atol + rtol * np.abs(expected)
    if not bad.any():
        return None
    idx = np.unravel_index(np.argmax(np.where(bad, err, -1)), err.shape) if err.ndim else ()
    where = f" at index {tuple(int(i) for i in idx)}" if err.ndim else ""
    msg = (f"{name} differs from the reference: largest error {err[idx]:.3g}{where} "
           f"(yours {arr[idx]:.6g}, expected {expected[idx]:.6g}); {int(bad.sum())} of "
           f"{bad.size} entries are off")
    return f"{msg}. {hint}" if hint else msg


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
        return (f"{name} contains inf or NaN (first at index {where}): look for an overflow "
                "(exp of a large number) or a division by zero")
    return None


def choice_message(name: str, given, why_not: dict[str, str],
                   options: str = "abcd") -> str | None:
    """Grade a multiple-choice answer: ``None`` if right, else the chosen option's explanation.

    ``why_not`` maps every wrong option to its own explanation; the right one is
    the option it leaves out. ``"B"``, ``"(b)"`` and ``" b "`` all mean ``b``.
    """
    choice = str(given).strip().lower().strip("()")
    if choice not in set(options):
        listed = ", ".join(repr(o) for o in options)
        return f"set {name} to one of {listed}; got {given!r}"
    return why_not.get(choice)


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
        return (f"{name} is not normalised: the entries at {idx} sum to "
                f"{np.asarray(sums)[idx]:.6g}, not 1")
    return None


def bellman_optimality_message(P, R, gamma: float, V, atol: float = 1e-6) -> str | None:
    """Is ``V`` a fixed point of the Bellman optimality backup (lecture eq. 1.2)?"""
    Q = mdp.bellman_backup(P, R, gamma, np.asarray(V, dtype=np.float64))
    residual = np.abs(Q.max(axis=1) - V)
    s = int(residual.argmax())
    if residual[s] > atol:
        return (f"V is not a fixed point of the Bellman optimality backup "
                f"V(s) = max_a [R(s,a) + gamma sum_s' P(s'|s,a) V(s')]: largest residual "
                f"{residual[s]:.3g} at state {s}")
    return None


def policy_evaluation_message(P, R, gamma: float, pi, V, atol: float = 1e-6) -> str | None:
    """Does ``V`` satisfy the Bellman expectation equation of ``pi`` (lecture eq. 1.3)?"""
    Q = mdp.bellman_backup(P, R, gamma, np.asarray(V, dtype=np.float64))
    residual = np.abs((pi * Q).sum(axis=1) - V)
    s = int(residual.argmax())
    if residual[s] > atol:
        return (f"V does not satisfy V(s) = sum_a pi(a|s) [R(s,a) + gamma E V(s')]: largest "
                f"residual {residual[s]:.3g} at state {s}")
    return None


def flow_conservation_message(P, x, rho0, gamma: float, atol: float = 1e-6) -> str | None:
    """Does ``x`` satisfy ``sum_a x[s', a] = rho0[s'] + gamma sum_{s,a} P[s,a,s'] x[s,a]``?"""
    x = np.asarray(x, dtype=np.float64)
    residual = np.abs(x.sum(axis=1) - rho0 - gamma * mdp.push_forward(P, x))
    s = int(residual.argmax())
    if residual[s] > atol:
        return (f"x violates flow conservation sum_a x(s,a) = rho0(s) + gamma sum_(s',a') "
                f"P(s|s',a') x(s',a'): largest residual {residual[s]:.3g} at state {s}")
    return None


# --------------------------------------------------------------------------- #
# Switching the reference off                                                 #
# --------------------------------------------------------------------------- #
def _disabled_stub(*args, **kwargs):
    raise __import__("course_lib.grading", fromlist=["_"]).ReferenceDisabled("__QUALNAME__")


@contextlib.contextmanager
def reference_disabled(functions: Sequence[Callable]) -> Iterator[None]:
    """Make the given course_lib functions raise :class:`ReferenceDisabled` while active.

    The function objects themselves are changed (their ``__code__``), so
    every alias a student made (``from course_lib.mdp import value_iteration
    as vi``, ``f = mdp.value_iteration``) is switched off too.
    """
    saved = []
    try:
        for fn in functions:
            qualname = f"{fn.__module__}.{fn.__qualname__}"
            consts = tuple(qualname if c == "__QUALNAME__" else c
                           for c in _disabled_stub.__code__.co_consts)
            saved.append((fn, fn.__code__))
            fn.__code__ = _disabled_stub.__code__.replace(co_consts=consts, co_name=fn.__name__)
        yield
    finally:
        for fn, code in saved:
            fn.__code__ = code


def _is_copy_of(fn: Callable, references: Sequence[Callable]) -> Callable | None:
    code = getattr(fn, "__code__", None)
    for ref in references:
        if code is not None and code.co_code == ref.__code__.co_code \
                and code.co_consts == ref.__code__.co_consts:
            return ref
    return None


# --------------------------------------------------------------------------- #
# Capturing what the student's code prints to stderr                         #
# --------------------------------------------------------------------------- #
@contextlib.contextmanager
def captured_stderr() -> Iterator[io.StringIO]:
    """Capture Python-level and file-descriptor-level stderr and all warnings."""
    buffer = io.StringIO()
    sys.stderr.flush()
    with tempfile.TemporaryFile(mode="w+b") as tmp, warnings.catch_warnings(record=True) as ws:
        warnings.simplefilter("always")
        try:
            saved_fd = os.dup(2)
        except OSError:
            saved_fd = None
        if saved_fd is not None:
            os.dup2(tmp.fileno(), 2)
        try:
            with contextlib.redirect_stderr(buffer):
                yield buffer
        finally:
            sys.stderr.flush()
            if saved_fd is not None:
                os.dup2(saved_fd, 2)
                os.close(saved_fd)
            tmp.seek(0)
            buffer.write(tmp.read().decode(errors="replace"))
            for w in ws:
                buffer.write(f"{w.category.__name__}: {w.message}\n")


# --------------------------------------------------------------------------- #
# Time limits                                                                 #
# --------------------------------------------------------------------------- #
class _TimeUp(BaseException):
    """Raised by the alarm; a BaseException so a student's ``except Exception`` can't eat it."""


@contextlib.contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`_TimeUp` in the block after ``seconds`` (Unix main thread; else no limit).

    Uses ``SIGALRM``: pure-Python loops are interrupted at once, a single long
    numpy call when it returns. nbgrader's cell timeout stays the last resort.
    """
    usable = (seconds is not None and hasattr(signal, "setitimer")
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield
        return

    def _expired(signum, frame):
        raise _TimeUp

    previous = signal.signal(signal.SIGALRM, _expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


# --------------------------------------------------------------------------- #
# The report: cases, partial credit, messages                                 #
# --------------------------------------------------------------------------- #
@dataclass
class Report:
    """Collects the cases of one test cell and turns them into points.

    Args:
        exercise: the name of the graded function (used in messages).
        points: the cell's points in nbgrader.
        disable: course_lib functions that compute this exercise's answer;
            they are switched off while the student's code runs.
        title: what the cell checks, printed first.
        call_timeout: seconds one call of the student's function may take.
        budget: seconds all calls of this cell may take together; later cases
            fail with a message once it is used up (grading stays within the
            kit's 90 s per submission).
    """

    exercise: str
    points: float
    disable: Sequence[Callable] = ()
    title: str = ""
    call_timeout: float = 10.0
    budget: float = 40.0
    passed: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    delegated: str | None = None
    elapsed: float = 0.0

    @contextlib.contextmanager
    def case(self, label: str) -> Iterator[None]:
        """One graded case; any failure inside it fails only this case.

        A :class:`GradingFailure` carries the message. Any other exception was
        raised by the test code on a result it could not handle (say, an index
        into an array of the wrong shape) and is reported as such.
        """
        try:
            yield
        except GradingFailure as failure:
            self.failed.append((label, str(failure)))
        except Exception as exc:
            self.failed.append((label, f"your result could not be checked: "
                                       f"{type(exc).__name__}: {exc}"))
        else:
            self.passed.append(label)

    def call(self, fn: Callable, *args, substitute: dict[str, Callable] | None = None,
             check_inputs: bool = False, **kwargs):
        """Call the student's ``fn`` safely and return its result.

        ``substitute`` maps names in the student's notebook (``fn.__globals__``)
        to reference implementations used during the call, so that this
        exercise is graded with correct versions of the earlier ones.
        ``fn`` gets copies of the array arguments; with ``check_inputs=True`` the
        case fails if ``fn`` changed them. Exceptions, and calls longer than
        ``call_timeout``, become a :class:`GradingFailure` that says so.
        """
        if _REMOTE is not None and _REMOTE.owns(fn):
            return _REMOTE.call(self, fn, args, kwargs, substitute=substitute,
                                check_inputs=check_inputs)
        if self.elapsed > self.budget:
            raise GradingFailure(f"not run: the {self.budget:g} s time budget of this test cell "
                                 "is used up (is your function very slow?)")
        if not callable(fn):
            raise GradingFailure(f"{self.exercise} is not a function (got {type(fn).__name__})")
        copied = _is_copy_of(fn, self.disable)
        if copied is not None:
            self.delegated = f"{copied.__module__}.{copied.__qualname__}"
            raise GradingFailure(f"{self.exercise} is the reference solution itself")
        namespace = getattr(fn, "__globals__", {})
        originals = {name: namespace.get(name, _MISSING) for name in (substitute or {})}
        call_args, call_kwargs = _copy_arrays(args), _copy_arrays(kwargs)
        start = time.perf_counter()
        try:
            namespace.update(substitute or {})
            with captured_stderr() as err, reference_disabled(self.disable), \
                    time_limit(self.call_timeout):
                result = fn(*call_args, **call_kwargs)
        except _TimeUp:
            raise GradingFailure(f"{self.exercise} took longer than {self.call_timeout:g} s "
                                 "on this case and was stopped: an endless loop?") from None
        except ReferenceDisabled as exc:
            self.delegated = str(exc)
            raise GradingFailure(f"{self.exercise} calls {exc}") from None
        except GradingFailure:
            raise
        except NotImplementedError:
            raise GradingFailure(f"{self.exercise} is not implemented yet (it raises "
                                 "NotImplementedError)") from None
        except Exception as exc:  # the student's bug, reported, never fatal
            raise GradingFailure(f"{self.exercise} raised {_describe(exc)}") from None
        finally:
            self.elapsed += time.perf_counter() - start
            for name, value in originals.items():
                if value is _MISSING:
                    namespace.pop(name, None)
                else:
                    namespace[name] = value
        if check_inputs:
            _require_unchanged(self.exercise, (args, kwargs), (call_args, call_kwargs))
        text = err.getvalue().strip()
        if text:
            first = text.splitlines()[0][:200]
            note = f"your code wrote to stderr or warned (no points lost): {first}"
            if note not in self.notes:
                self.notes.append(note)
        return result

    def require(self, message: str | None) -> None:
        """Fail the current case with ``message`` unless it is ``None``."""
        require(message)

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
        lines = [f"{head}: {len(self.passed)} of {total} cases passed "
                 f"-> {earned:g} / {self.points:g} points"]
        if self.delegated:
            lines.append(
                f"  0 points: {self.exercise} uses {self.delegated}, the course_lib reference "
                "of this very exercise, which is switched off while it is graded. Write "
                "your own implementation (numpy and the helpers named in the exercise are fine).")
        shown = [] if self.delegated else self.failed[:5]
        lines += [f"  FAILED {label}: {msg}" for label, msg in shown]
        if len(self.failed) > len(shown) and shown:
            lines.append(f"  ... and {len(self.failed) - 5} more failed cases")
        lines += [f"  note: {n}" for n in self.notes]
        summary = "\n".join(lines)
        if earned == 0:
            raise GradingFailure("\n" + summary)
        print(summary)
        return earned


_MISSING = object()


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


def _require_unchanged(exercise: str, before, after) -> None:
    """Fail if an array argument differs after the call (the student mutated it).

    ``before``/``after`` are the original and the copied arguments, nested in
    the same tuples, lists and dicts.
    """
    if isinstance(before, dict):
        before, after = list(before.values()), list(after.values())
    if isinstance(before, list | tuple):
        for b, a in zip(before, after, strict=True):
            _require_unchanged(exercise, b, a)
    elif isinstance(before, np.ndarray) and not np.array_equal(before, after, equal_nan=True):
        raise GradingFailure(f"{exercise} changed one of its input arrays (shape "
                             f"{before.shape}); functions must not modify their arguments: "
                             "work on a copy")


def _describe(exc: BaseException) -> str:
    """``ValueError: message (line 12 in value_iteration)`` for the student's frame."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = ""
    for frame in reversed(frames):
        if "course_lib" not in frame.filename and "site-packages" not in frame.filename:
            where = f" (line {frame.lineno} in {frame.name}: `{(frame.line or '').strip()}`)"
            break
    return f"{type(exc).__name__}: {exc}{where}"
