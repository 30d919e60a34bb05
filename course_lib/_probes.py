"""Evidence from the student's own function: does its result depend on a named parameter?

When a case fails and nothing foreseen explains it, one cheap experiment often does:
call the student's function again with one coefficient changed (``gamma``, ``beta``, a
temperature, a step size) and see whether the result moves. A result that stays exactly
the same while the coefficient changes by a fifth is a fact about the student's code, so
the feedback may say it ("your result did not change when beta went from 1 to 0.8"),
where a hint such as "did you forget beta?" without that experiment would be a guess.

:func:`insensitive_parameters` runs the experiment. It repeats the original call first
(a control): if the result changes without any change of input (a random draw, a global
counter), nothing is concluded. One case is not enough: at a special input (a zero
reward, equal returns) the right answer may not depend on the coefficient either, so
:class:`course_lib.grading.Report` probes the first two failed cases of a test cell and
names only a coefficient that moved neither result. It never changes points, and gives
the calls' time back.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence

import numpy as np

#: Coefficients whose value every course exercise's result depends on when it is given
#: (discounts, rationality and KL coefficients, temperatures, step sizes, ties' weight);
#: counts, seeds, tolerances and horizons are left out: a converged result may rightly
#: ignore a tolerance, and a seed changes nothing in a deterministic function.
PROBED = frozenset(
    {
        "gamma",
        "beta",
        "tau",
        "temperature",
        "alpha",
        "nu",
        "sigma",
        "lam",
        "lmbda",
        "lambda_",
        "l2",
        "lr",
        "eta",
        "kappa",
    }
)
#: the most parameters one failed case is probed on (each costs one call)
MAX_PROBED = 3
#: a coefficient is changed by this factor (a zero becomes :data:`FROM_ZERO`)
FACTOR = 0.8
FROM_ZERO = 0.5


def parameter_names(fn) -> tuple[str, ...]:
    """The names of ``fn``'s positional parameters, in order (``()`` when unknown).

    A stand-in for a function that lives elsewhere (the judge's proxy of a sandboxed
    student function) may give them as ``__grading_parameters__``.
    """
    if getattr(type(fn), "__grading_parameters__", None) is not None:
        return tuple(str(n) for n in fn.__grading_parameters__ or ())
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return ()
    return tuple(p.name for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD))


def same(a, b) -> bool:
    """Whether two results are exactly equal (arrays entry by entry, NaN equal to NaN)."""
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    try:
        x, y = np.asarray(a), np.asarray(b)
        if x.shape != y.shape:
            return False
        if np.issubdtype(x.dtype, np.number) and np.issubdtype(y.dtype, np.number):
            return bool(np.array_equal(x, y, equal_nan=True))
        return bool(np.array_equal(x, y))
    except Exception:  # noqa: BLE001  (results that numpy cannot compare are not "the same")
        return False


def _coefficients(
    names: Sequence[str], args: tuple, kwargs: dict, skip: Sequence[str] = ()
) -> list[tuple[str, object]]:
    """The probed coefficients of one call: ``(name, where)`` with ``where`` an index into
    ``args`` or a keyword, for real scalar values only, none of ``skip``."""
    probed = PROBED - set(skip)
    found: list[tuple[str, object]] = []
    for i, value in enumerate(args):
        if i < len(names) and names[i] in probed and _scalar(value):
            found.append((names[i], i))
    found += [(k, k) for k, v in kwargs.items() if k in probed and _scalar(v)]
    return found[:MAX_PROBED]


def continuous(result) -> bool:
    """Whether a result holds a real number that is not a whole number: only then does a
    change of a coefficient have to move it (indices, picks and flags may rightly stay)."""
    if isinstance(result, (tuple, list)):
        return any(continuous(r) for r in result)
    if isinstance(result, dict):
        return any(continuous(r) for r in result.values())
    try:
        x = np.asarray(result)
    except Exception:  # noqa: BLE001
        return False
    if not np.issubdtype(x.dtype, np.floating) or x.size == 0:
        return False
    finite = x[np.isfinite(x)]
    return bool(finite.size and np.any(finite != np.round(finite)))


def _scalar(value) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return False
    return isinstance(value, (int, float, np.integer, np.floating)) and np.isfinite(value)


def insensitive_parameters(
    call: Callable[[tuple, dict], object],
    names: Sequence[str],
    args: tuple,
    kwargs: dict,
    result,
    *,
    skip: Sequence[str] = (),
) -> list[tuple[str, float, float]] | None:
    """The coefficients the result did not move with: ``[(name, old, new), ...]``.

    ``None`` when nothing could be probed (no coefficient, a discrete result, a control
    call that returned something else, a call that failed); ``[]`` when every probed
    coefficient moved the result.

    Args:
        call: ``call(args, kwargs)`` runs the student's function once more and returns
            its result; it raises for a call that fails (then nothing is concluded).
        names: the function's positional parameter names (:func:`parameter_names`).
        args, kwargs: the failed case's call.
        result: what that call returned.
        skip: coefficients the right answer of this case does not depend on (the test
            says so: :meth:`course_lib.grading.Report.case`); they are not probed.
    """
    probed = _coefficients(names, args, kwargs, skip)
    if not probed or not continuous(result):
        return None
    try:
        if not same(call(args, kwargs), result):  # control: the same call, the same result?
            return None
        still = []
        for name, where in probed:
            old = args[where] if isinstance(where, int) else kwargs[where]
            new = float(old) * FACTOR if old != 0 else FROM_ZERO
            a, kw = list(args), dict(kwargs)
            if isinstance(where, int):
                a[where] = new
            else:
                kw[where] = new
            if same(call(tuple(a), kw), result):
                still.append((name, float(old), new))
    except Exception:  # noqa: BLE001  (a probe that fails proves nothing)
        return None
    return still


def sentence(found: Sequence[tuple[str, float, float]]) -> str:
    """The feedback's words for what :func:`insensitive_parameters` found (non-empty)."""
    moves = " or when ".join(f"{name} went from {old:g} to {new:g}" for name, old, new in found)
    return (
        f"your result did not change at all when {moves} (the rest of the call the same), "
        "here and in a second failed case: is it used, does the call reach the code that uses "
        "it, and is what it multiplies there already computed (not still 0, as a value not yet "
        "filled in)?"
    )
