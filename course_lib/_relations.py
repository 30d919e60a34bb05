"""What a wrong array has in common with the right one: evidence for a feedback line.

When a student's array differs from the reference, the grader can often say more than
"largest error 0.09 at index (2, 1)" without guessing the cause: it can test a few exact
relations between the two arrays and report the one that holds in *every* entry. Each
relation is a fact about the numbers (checked to the comparison's tolerance), phrased with
the kinds of mistake it is consistent with:

========================  =====================================================
relation                  sentence (shortened)
========================  =====================================================
``yours = -ref``          "the opposite sign in every entry"
``yours = c * ref``       "c times the reference in every entry" (c printed)
``yours = 1 - ref``       "1 minus the reference" (probabilities only)
``yours = ref + k``       "the reference plus k in every entry"
``yours = ref^T``         "the reference with axes i and j swapped"
``yours = ref / sum``     "the reference normalised along axis k" (or not normalised)
``sums to 1 on axis j``   "normalised over the wrong index: axis j instead of k?"
``yours = ref shifted``   "the reference shifted by one along axis k"
``yours = diff / cumsum``  "the increments (running total) of the reference along axis k"
``yours = permuted ref``  "the same entries in reverse (another) order" (1-D only)
``yours = log / exp ref``  "the log (exp) of the reference"
only one slice differs    "only the entries with index i on axis k differ"
========================  =====================================================

A relation is reported only when it holds to the tolerance in every entry and the arrays
have enough entries that it could not hold by chance (a scalar matches every factor);
otherwise :func:`relation` returns ``None`` and the feedback says only what differs. The
first relation in the table's order that holds wins. Pure numpy; arrays of any shape.
"""

from __future__ import annotations

import inspect
import re
from fractions import Fraction

import numpy as np

#: Fewest entries (informative ones, for a factor or an offset) before a relation is named: two
#: numbers with one ratio are already evidence; a scalar matches every factor.
MIN_ENTRIES = 2
#: Fewest entries along an axis before "only one slice differs" or a shift is named.
MIN_AXIS = 3


def _close(a: np.ndarray, b: np.ndarray, atol: float, rtol: float) -> bool:
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= atol + rtol * np.abs(b)))


def _number(x: float) -> str:
    """``1/3`` as "0.3333 (= 1/3)", ``0.9`` as "0.9", ``3.0`` as "3"."""
    text = f"{x:.4g}"
    frac = Fraction(x).limit_denominator(12)
    inexact = abs(float(text) - x) > 1e-12 * max(1.0, abs(x))
    if inexact and abs(float(frac) - x) <= 1e-9 * max(1.0, abs(x)) and frac.denominator > 1:
        text += f" (= {frac.numerator}/{frac.denominator})"
    return text


def _factor(arr, ref, atol, rtol) -> str | None:
    informative = np.abs(ref) > 10 * atol
    if informative.sum() < MIN_ENTRIES:
        return None
    c = float(
        np.dot(arr[informative], ref[informative]) / np.dot(ref[informative], ref[informative])
    )
    if not np.isfinite(c) or abs(c - 1) < 1e-3 or abs(c) < 1e-9:
        return None
    if not _close(arr, c * ref, atol, rtol):
        return None
    if abs(c + 1) < 1e-9:
        return "has the opposite sign of the reference in every entry (a sign flipped somewhere)"
    for value, shown, why in _LOG_BASES:
        if abs(c - value) <= 1e-6 * value:
            return (
                f"equals {shown} times the reference in every entry ({why}: a log in the wrong "
                "base, bits for nats or nats for bits?)"
            )
    shown = _number(c)
    if len(_EXACT) > 1024:
        _EXACT.clear()
    _EXACT[shown.split(" ")[0]] = c
    return f"equals {shown} times the reference in every entry {FACTOR_MENU}"


#: the exact factor behind each printed one (4 digits), for :func:`factor_candidates`: the
#: message is text by the time the factor is compared with the call's arguments
_EXACT: dict[str, float] = {}


#: the causes a bare constant factor is consistent with; :func:`explain_factor` replaces
#: them with the argument of the call the factor equals, when one does
FACTOR_MENU = (
    "(a constant factor too many or too few: a discount gamma or 1 - gamma, a temperature, "
    "a 1/N or a 1/2?)"
)
#: what replaces the menu when nothing of the call equals the factor (a student whose
#: function has no gamma was offered "a discount gamma", a blind tester found)
NO_QUANTITY = "(a constant factor too many or too few; no argument of the call equals it)"
_FACTOR_CLAUSE = re.compile(
    r"equals (?P<c>-?[0-9.]+(?:e[+-]?[0-9]+)?)(?: \(= -?[0-9]+/[0-9]+\))? times the reference "
    r"in every entry " + re.escape(FACTOR_MENU)
)
#: how close a factor must be to a quantity of the call to be named as equal to it
_EQUAL = 1e-6


def _near(c: float, value: float) -> bool:
    return value != 0 and abs(c - value) <= _EQUAL * abs(value)


def _exact(printed: str) -> float | None:
    """The factor behind ``printed``: the exact one :func:`relation` computed in this process,
    else the printed number itself when it has no more digits than it shows (a factor
    printed as "0.9004" is never taken for 0.9, nor "1.235e+04" for a count of 12,345)."""
    if printed in _EXACT:
        return _EXACT[printed]
    value = float(printed)
    return value if "e" not in printed and len(printed.lstrip("-").replace(".", "")) < 5 else None


def _quantities(named) -> list[tuple[float, str, str]]:
    """(value, what it is, the mistake a factor of it suggests) for a call's arguments.

    ``named`` holds (name, value) pairs; scalars give themselves, 1/x, 1 - x and 1/(1 - x);
    integers of 2 or more are counts (n and 1/n); arrays give the lengths of their axes and
    1/length; objects, and the object behind a bound method, their public numbers.
    """
    out: list[tuple[float, str, str]] = []

    def scalar(name: str, x: float) -> None:
        if not np.isfinite(x) or x in (0.0, 1.0):
            return
        out.append((x, name, f"one factor {name} too many?"))
        out.append((1 / x, f"1/{name}", f"a factor {name} missing, or a division by it?"))
        if 0 < x < 1:
            out.append((1 - x, f"1 - {name}", f"one factor 1 - {name} too many?"))
            out.append((1 / (1 - x), f"1/(1 - {name})", f"a factor 1 - {name} missing?"))

    seen: list[tuple[int, str]] = []  # (length, of what): for ratios of two lengths

    def lengths(name: str, shape: tuple[int, ...]) -> None:
        for axis, n in enumerate(shape):
            if n < 2:
                continue
            where = f"axis {axis} of {name}" if len(shape) > 1 else name
            seen.append((n, where))
            out.append(
                (float(n), f"the length of {where}", "a sum over it where the mean belongs?")
            )
            out.append(
                (1 / n, f"1 over the length of {where}", "a mean over it where the sum belongs?")
            )

    def number(name: str, value) -> bool:
        if isinstance(value, (bool, np.bool_)):
            return True
        if isinstance(value, (int, np.integer)) and abs(int(value)) >= 10**15:
            return True  # no factor is that large (and float() of a huge int overflows)
        if isinstance(value, (float, np.floating)) and not abs(float(value)) < 1e15:
            return True
        if isinstance(value, (int, np.integer)) and "seed" in name:
            return True  # a seed is a number, not a count
        if isinstance(value, (int, np.integer)) and int(value) >= 2:  # a count: a horizon
            n = int(value)
            out.append((float(n), name, f"a sum where the mean over the {name} belongs?"))
            out.append(
                (1 / n, f"1/{name}", f"a mean (a division by {name}) where the sum belongs?")
            )
        elif isinstance(value, (int, float, np.integer, np.floating)):
            scalar(name, float(value))
        else:
            return False
        return True

    for name, value in named:
        if number(name, value):
            continue
        if isinstance(value, np.ndarray) or hasattr(value, "toarray"):
            lengths(name, tuple(int(n) for n in value.shape))
            continue
        # an object's numbers (an MDP's gamma), or those of the object behind a bound method
        # (an agent passed as ``agent.lifetime``: its n_steps)
        owner = value.__self__ if inspect.ismethod(value) else value
        if callable(owner) or not hasattr(owner, "__dict__"):
            continue
        for attr, inner in sorted(vars(owner).items()):
            if not attr.startswith("_"):
                number(f"{name}.{attr}", inner)
    # a mean over one array's axis where another's belongs (a regulariser divided by the
    # batch size B instead of its own B'): the factor is the ratio of the two lengths
    for m, top in seen[:8]:
        for n, bottom in seen[:8]:
            if m != n:
                out.append(
                    (
                        m / n,
                        f"the length of {top} over the length of {bottom}",
                        f"a division by the length of {bottom} where that of {top} belongs?",
                    )
                )
    return out


def factor_candidates(text: str, named) -> list[tuple[str, str]]:
    """(what, the mistake it suggests) for each quantity of the call that the constant factor
    in ``text`` equals (see :func:`explain_factor`); ``[]`` without a factor clause."""
    match = _FACTOR_CLAUSE.search(text)
    if match is None:
        return []
    c = _exact(match.group("c"))
    if c is None:
        return []
    found = [(what, why) for value, what, why in _quantities(named) if _near(c, value)]
    if _near(c, 2.0):
        found.append((_PLAIN, "a 1/2 missing, or a 2 too many?"))
    if _near(c, 0.5):
        found.append((_PLAIN, "a 2 missing (the derivative of a square?), or a 1/2 too many?"))
    return list(dict.fromkeys(found))


#: what a factor of exactly 2 or 1/2 is when it is no quantity of the call
_PLAIN = "a plain constant"


def _listed(whats: list[str], most: int = 3) -> str:
    """ "the length of a, of b and of c" (at most ``most`` named, then "and of n more")."""
    lead = next(
        (
            p
            for p in ("1 over the length of ", "the length of ")
            if all(w.startswith(p) for w in whats)
        ),
        None,
    )
    if lead is None:
        return " or ".join(whats)
    names = [w[len(lead) :] for w in whats]
    shown, rest = names[:most], len(names) - most
    if rest > 0:
        return lead + ", of ".join(shown) + f" and of {rest} more"
    if len(shown) == 1:
        return lead + shown[0]
    return lead + ", of ".join(shown[:-1]) + " and of " + shown[-1]


def explain_factor(text: str, named, keep: set[str] | None = None) -> str:
    """``text`` with the constant-factor menu replaced by what the factor equals in the call.

    When a wrong array is ``c`` times the right one and ``c`` equals an argument of the
    call that produced it (a discount, a temperature), a simple function of one (``1/x``,
    ``1 - x``), a count argument or the length of one of an argument's axes (a batch size,
    a horizon), that is evidence for a cause, and the line names it; 2 and 1/2 are named as
    themselves. With no such quantity the menu stays.

    Args:
        text: a failure message, possibly with the factor clause of :func:`relation`.
        named: (name, value) pairs of the call's arguments.
        keep: name only these quantities (the ones the factor equals in every failed case
            of a cell, :meth:`course_lib.grading.Report`); ``None``: all.
    """
    found = [(w, why) for w, why in factor_candidates(text, named) if keep is None or w in keep]
    if not found:  # the menu's causes are guesses the call does not support
        return text.replace(FACTOR_MENU, NO_QUANTITY)
    by_cause: dict[str, list[str]] = {}
    for what, why in found:
        by_cause.setdefault(why, []).append(what)
    clauses = [f"{_listed(whats)}: {why}" for why, whats in by_cause.items() if _PLAIN not in whats]
    plain = [why for why, whats in by_cause.items() if _PLAIN in whats]
    match = _FACTOR_CLAUSE.search(text)
    assert match is not None  # found is not empty
    printed = text[match.start() : match.end() - len(FACTOR_MENU)]
    fraction = re.search(r"\(= (-?[0-9]+/[0-9]+)\)", printed)
    shown = fraction.group(1) if fraction else match.group("c")
    said = f"{shown} equals {' Or '.join(clauses)}" if clauses else ""
    if plain:
        said += (" Or it is " if said else f"{shown} is ") + f"{_PLAIN}: {plain[0]}"
    return text[: match.start()] + printed + f"({said})" + text[match.end() :]


#: factors that are a change of logarithm base: (value, how it is printed, what it is)
_LOG_BASES = (
    (1 / np.log(2), "1.443", "= 1/ln 2"),
    (np.log(2), "0.6931", "= ln 2"),
    (1 / np.log(10), "0.4343", "= 1/ln 10"),
    (np.log(10), "2.303", "= ln 10"),
)


def _offset(arr, ref, atol, rtol) -> str | None:
    if ref.size < MIN_ENTRIES or np.ptp(ref) <= 10 * atol:
        return None  # a constant reference: every relation is an offset
    k = float(np.mean(arr - ref))
    if abs(k) <= 10 * atol or not _close(arr, ref + k, atol, rtol):
        return None
    # no cause in brackets: a normaliser, a baseline and an iteration stopped early all
    # leave a constant offset behind (a blind tester was sent after a normaliser by one)
    return f"equals the reference plus {k:.4g} in every entry"


def _complement(arr, ref, atol, rtol) -> str | None:
    if ref.size < MIN_ENTRIES or np.any(ref < -atol) or np.any(ref > 1 + atol):
        return None  # only probabilities have a complement
    binary = bool(np.all((np.abs(ref) <= atol) | (np.abs(ref - 1) <= atol)))
    if binary and ref.size < MIN_AXIS:
        return None  # two 0/1 entries: every other wrong one-hot answer is "1 minus" it
    if _close(1.0 - ref, ref, atol, rtol) or not _close(arr, 1.0 - ref, atol, rtol):
        return None
    return (
        "equals 1 minus the reference in every entry (the probability of the opposite "
        "outcome: two outcomes or two labels swapped?)"
    )


def _accumulates(x: np.ndarray, axis: int, atol: float) -> bool:
    """Two or more non-zero steps in one slice along ``axis``: a running total that adds up."""
    return int(np.count_nonzero(np.abs(x) > 10 * atol, axis=axis).max()) >= 2


def _cumulative(arr, ref, atol, rtol) -> str | None:
    for axis in range(ref.ndim):
        if ref.shape[axis] < MIN_AXIS:
            continue
        where = f" along axis {axis}" if ref.ndim > 1 else ""

        # (a gradient that is -1/B everywhere against one that is -1/B in its first entry and
        # 0 after it "is the running total" by accident: blind round E, M3's clamped hinge)
        steps = np.diff(ref, axis=axis, prepend=0.0)
        if _accumulates(arr, axis, atol) and _close(arr, steps, atol, rtol):
            return (
                f"equals the step-by-step increments of the reference{where} (the reference "
                "is their running total)"
            )
        if _accumulates(ref, axis, atol) and _close(arr, np.cumsum(ref, axis=axis), atol, rtol):
            return (
                f"is the running total of the reference{where} (the reference is the "
                "per-step amount)"
            )
    return None


def _swapped(arr, ref, atol, rtol) -> str | None:
    if arr.ndim < 2:
        return None
    for i in range(arr.ndim):
        for j in range(i + 1, arr.ndim):
            if ref.shape[i] != ref.shape[j] or ref.shape[i] < 2:
                continue
            swapped = np.swapaxes(ref, i, j)
            if not _close(swapped, ref, atol, rtol) and _close(arr, swapped, atol, rtol):
                what = "transposed" if arr.ndim == 2 else f"with axes {i} and {j} swapped"
                return f"is the reference {what} (two indices used in the wrong order)"
    return None


def _normalised(arr, ref, atol, rtol) -> str | None:
    if ref.size < MIN_ENTRIES:
        return None
    for axis in range(ref.ndim):
        if ref.shape[axis] < 2:
            continue
        ref_sum = ref.sum(axis=axis, keepdims=True)
        arr_sum = arr.sum(axis=axis, keepdims=True)
        where = f" along axis {axis}" if ref.ndim > 1 else ""
        ref_is_one = _close(ref_sum, np.ones_like(ref_sum), atol, rtol)
        arr_is_one = _close(arr_sum, np.ones_like(arr_sum), atol, rtol)
        if not ref_is_one and np.all(np.abs(ref_sum) > 10 * atol):
            if _close(arr, ref / ref_sum, atol, rtol):
                return f"is the reference rescaled to sum to 1{where} (the reference is not)"
        if ref_is_one and not arr_is_one and np.all(np.abs(arr_sum) > 10 * atol):
            if _close(arr / arr_sum, ref, atol, rtol):
                sums = np.unique(np.round(arr_sum, 4))
                shown = ", ".join(f"{x:.4g}" for x in sums[:3]) + (", ..." if sums.size > 3 else "")
                return (
                    f"is proportional to the reference{where} but its sums are {shown}, "
                    "not 1 (a normalisation left out)"
                )
    return None


def _other_axis(arr, ref, atol, rtol) -> str | None:
    """The reference's slices along one axis sum to 1, the student's along another instead:
    a distribution over the wrong index (a softmax over states instead of actions, say)."""
    if arr.ndim < 2 or ref.size < MIN_ENTRIES or np.any(arr < -atol):
        return None

    def sums_to_one(x, axis, singleton=False):
        total = x.sum(axis=axis)
        if x.shape[axis] < (1 if singleton else 2):
            return False
        return _close(total, np.ones_like(total), atol, rtol)

    for k in range(ref.ndim):
        if not sums_to_one(ref, k) or sums_to_one(arr, k):
            continue
        for j in range(ref.ndim):
            # an axis of length 1 (one state): normalising over it makes every entry 1
            if j != k and sums_to_one(arr, j, singleton=True) and not sums_to_one(ref, j, True):
                return (
                    f"sums to 1 along axis {j}, where the reference sums to 1 along axis {k} "
                    f"(normalised over the wrong index: axis {j} instead of {k}?)"
                )
    return None


def _shifted(arr, ref, atol, rtol) -> str | None:
    for axis in range(ref.ndim):
        n = ref.shape[axis]
        if n < MIN_AXIS:
            continue
        head = [slice(None)] * ref.ndim
        tail = [slice(None)] * ref.ndim
        head[axis], tail[axis] = slice(0, n - 1), slice(1, n)
        a_head, a_tail = arr[tuple(head)], arr[tuple(tail)]
        r_head, r_tail = ref[tuple(head)], ref[tuple(tail)]
        if _close(r_head, r_tail, atol, rtol):
            continue  # constant along the axis: a shift changes nothing
        where = f" along axis {axis}" if ref.ndim > 1 else ""
        # evidence only where the matched part varies: [1, 1, 1] against [0, 1, 1] matches
        # "one place earlier" on two equal entries, as any answer of ones would
        if np.ptp(r_head) > 10 * atol and _close(a_tail, r_head, atol, rtol):
            return f"is the reference shifted one place later{where} (an index off by one?)"
        if np.ptp(r_tail) > 10 * atol and _close(a_head, r_tail, atol, rtol):
            return f"is the reference shifted one place earlier{where} (an index off by one?)"
    return None


def _log_exp(arr, ref, atol, rtol) -> str | None:
    if ref.size < MIN_ENTRIES:
        return None
    with np.errstate(all="ignore"):
        if np.all(ref > 0) and _close(arr, np.log(ref), atol, rtol):
            return "is the log of the reference (a log too many, or an exp left out)"
        if np.all(arr > 0) and _close(np.log(arr), ref, atol, rtol):
            return "is the exp of the reference (an exp too many, or a log left out)"
    return None


def _permuted(arr, ref, atol, rtol) -> str | None:
    if ref.ndim != 1 or ref.size < MIN_ENTRIES:
        return None
    if _close(arr, ref[::-1], atol, rtol):
        return "holds the reference's entries in reverse order (a sort or a ranking reversed?)"
    if _close(np.sort(arr), np.sort(ref), atol, rtol):
        return "holds the same entries as the reference in a different order"
    return None


def _one_slice(arr, ref, bad, atol, rtol) -> str | None:
    """One slice wrong, every other entry right: "right" means within a hundredth of the
    tolerance, since an iteration stopped early is off a little everywhere and only its
    largest error passes the tolerance (blind round H: a policy evaluation by iteration
    was told to look at one index)."""
    if ref.ndim == 0 or bad.sum() == 0:
        return None
    tight = np.abs(arr - ref) <= 0.01 * (atol + rtol * np.abs(ref))
    for axis in range(ref.ndim):
        n = ref.shape[axis]
        if n < MIN_AXIS:
            continue
        rows = np.flatnonzero(np.moveaxis(bad, axis, 0).reshape(n, -1).any(axis=1))
        if rows.size == 1:
            i = int(rows[0])
            others = np.delete(np.moveaxis(tight, axis, 0), i, axis=0)
            if not others.all():
                continue
            name = "the last" if i == n - 1 else ("the first" if i == 0 else f"index {i}")
            where = f" on axis {axis}" if ref.ndim > 1 else ""
            return (
                f"is right except at {name} entry{where} (index {i}): every other entry "
                "matches, so look at what your code does differently there"
            )
    return None


_RELATIONS = (
    _factor,
    _complement,
    _offset,
    _swapped,
    _normalised,
    _other_axis,
    _shifted,
    _cumulative,
    _log_exp,
    _permuted,
)


def relation(actual, expected, *, atol: float = 1e-6, rtol: float = 1e-6) -> str | None:
    """The first exact relation between two same-shape arrays that differ, or ``None``.

    Args:
        actual: the student's array, any shape.
        expected: the reference, same shape.
        atol, rtol: the tolerance of the comparison (a relation must hold to it everywhere).

    Returns:
        A clause to append to "yours ..." (e.g. ``"is the reference transposed (...)"``), or
        ``None`` when no relation holds or the arrays are too small to tell.
    """
    arr = np.asarray(actual, dtype=np.float64)
    ref = np.asarray(expected, dtype=np.float64)
    if arr.shape != ref.shape or arr.size < MIN_ENTRIES:
        return None
    if not (np.all(np.isfinite(arr)) and np.all(np.isfinite(ref))):
        return None
    bad = np.abs(arr - ref) > atol + rtol * np.abs(ref)
    if not bad.any():
        return None
    for test in _RELATIONS:
        found = test(arr, ref, atol, rtol)
        if found:
            return found
    if bad.size >= 2 * MIN_AXIS:
        return _one_slice(arr, ref, bad, atol, rtol)
    return None


__all__ = ["FACTOR_MENU", "NO_QUANTITY", "explain_factor", "factor_candidates", "relation"]
