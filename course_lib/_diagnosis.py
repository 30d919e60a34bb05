"""Mistake fingerprints: which known mistake a wrong result behaves like.

The catalogue of an assignment (``solutions/<a>/mutants.py``) holds, per exercise, plausible
wrong implementations. ``autograder.qa.fingerprints`` runs each of them on the exercise's
visible and hidden cases and writes what they return, per case, into a table
(``fingerprints.json`` on the grader's side; ``fingerprints_visible.json`` with the visible
cases only may ship with the release). When a student fails cases, :func:`diagnose`
compares the student's returned values on those cases with each mistake's: a mistake that
returns the same values (within a tolerance) on *every* failed case it can be compared on,
and is itself wrong there, is the diagnosis.

A table is found, in this order, at ``$COURSE_KIT_FINGERPRINTS``, ``./fingerprints.json``
(the judge's working folder when grading) and ``./fingerprints_visible.json`` (next to the
student's notebook). Without a table nothing is diagnosed. Everything here is deterministic
and cheap: values are flattened into float vectors once, a table is parsed once per process
and decoded per exercise only when a student fails a case of it.
"""

from __future__ import annotations

import base64
import json
import os
import zlib
from pathlib import Path
from typing import Literal, overload

import numpy as np

#: Values with more entries than this are stored as a sample (fixed indices) plus projections.
FULL_SIZE = 1024
#: Only the first calls of a case are kept and compared (a training loop calls hundreds of times).
MAX_CALLS = 6
_SAMPLE = 256
_PROJECTIONS = 16
#: Student and mistake agree when their largest difference is within this (relative to scale).
MATCH_RTOL = 1e-4
#: ... and when that difference is at most this fraction of the mistake's distance from the
#: reference (a mistake that is nearly right is not confused with a nearly-right student).
SEPARATION = 0.05

ERROR = "error"  # the call did not return (it raised or timed out)

#: While ``autograder.qa.fingerprints`` runs test cells: every new Report is appended here.
RECORDER: list | None = None


# --------------------------------------------------------------------------- #
# fingerprints of returned values                                             #
# --------------------------------------------------------------------------- #
def _leaves(value, out: list, sig: list) -> None:
    if isinstance(value, dict):
        sig.append("{")
        for k in sorted(value, key=str):
            sig.append(str(k))
            _leaves(value[k], out, sig)
        sig.append("}")
    elif isinstance(value, list | tuple):
        sig.append(f"({len(value)}")
        for v in value:
            _leaves(v, out, sig)
        sig.append(")")
    elif isinstance(value, str):
        sig.append(repr(value[:200]))
    elif value is None:
        sig.append("None")
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            sig.append(type(value).__name__)
            return
        sig.append(f"a{arr.shape}")
        out.append(arr.ravel())


def fingerprint(value) -> tuple[str, np.ndarray] | str:
    """``(structure, float vector)`` of a returned value (``"error"`` stays ``"error"``)."""
    if isinstance(value, str) and value == ERROR:
        return ERROR
    out: list[np.ndarray] = []
    sig: list[str] = []
    try:
        _leaves(value, out, sig)
    except RecursionError:
        return ERROR
    vec = np.concatenate(out) if out else np.zeros(0)
    return " ".join(sig), vec


def _reduce(vec: np.ndarray) -> tuple[str, np.ndarray]:
    """A stored form of ``vec``: all of it, or a fixed sample plus sign projections."""
    n = vec.size
    if n <= FULL_SIZE:
        return "full", vec
    rng = np.random.default_rng(n)
    idx = np.sort(rng.choice(n, _SAMPLE, replace=False))
    signs = rng.choice([-1.0, 1.0], size=(_PROJECTIONS, n)) / np.sqrt(n)
    finite = np.where(np.isfinite(vec), vec, 0.0)
    return f"sample{n}", np.concatenate([vec[idx], signs @ finite, [np.abs(finite).max()]])


class Reduced:
    """A vector of which only its stored form is known (a mistake's own outputs, in QA)."""

    def __init__(self, kind: str, data: np.ndarray):
        self.kind, self.data = kind, np.asarray(data, dtype=np.float64)


def encode(fp) -> object:
    """JSON form of a fingerprint (float64, zlib, base64)."""
    if isinstance(fp, str):
        return fp
    sig, vec = fp
    kind, data = _reduce(vec)
    raw = zlib.compress(np.asarray(data, dtype=np.float64).tobytes(), 6)
    return [sig, kind, base64.b64encode(raw).decode("ascii")]


def decode_table(raw: dict) -> dict:
    """An exercise's table as :func:`diagnose_with` reads it (from its JSON form)."""
    return {
        "reference": {k: [decode(f) for f in v] for k, v in raw["reference"].items()},
        "mutants": {
            name: {
                "words": m["words"],
                "tag": m.get("tag"),
                "twins": m.get("twins", []),
                "cases": {
                    k: (c["fail"], [decode(f) for f in c["out"]]) for k, c in m["cases"].items()
                },
            }
            for name, m in raw["mutants"].items()
        },
    }


def decode(obj) -> object:
    if isinstance(obj, str):
        return obj
    sig, kind, b64 = obj
    return sig, kind, np.frombuffer(zlib.decompress(base64.b64decode(b64)), dtype=np.float64)


def _comparable(fp, stored) -> np.ndarray | None:
    """The student's vector in the stored form of ``stored``, or ``None`` if they cannot agree."""
    if isinstance(fp, str) or isinstance(stored, str):
        return None
    sig, vec = fp
    ssig, kind, _ = stored
    if sig != ssig:
        return None
    if isinstance(vec, Reduced):
        return vec.data if vec.kind == kind else None
    if kind == "full":
        return vec if vec.size == stored[2].size else None
    return _reduce(vec)[1] if vec.size == int(kind[6:]) else None


def _vec_distance(mine: np.ndarray, theirs: np.ndarray) -> float:
    if mine.size != theirs.size:
        return np.inf
    if mine.size == 0:
        return 0.0
    if (np.isnan(mine) != np.isnan(theirs)).any():
        return np.inf
    ok = ~np.isnan(mine)
    a, b = mine[ok], theirs[ok]
    inf_a, inf_b = np.isinf(a), np.isinf(b)
    if (inf_a != inf_b).any() or (a[inf_a] != b[inf_b]).any():
        return np.inf
    a, b = a[~inf_a], b[~inf_b]
    if a.size == 0:
        return 0.0
    scale = max(1.0, float(np.abs(a).max()), float(np.abs(b).max()))
    return float(np.abs(a - b).max()) / scale


def distance(fp, stored) -> float:
    """Largest difference between a fingerprint and a stored one, relative to their scale."""
    if isinstance(fp, str) or isinstance(stored, str):
        return 0.0 if fp == stored else np.inf
    mine = _comparable(fp, stored)
    if mine is None:
        return np.inf
    return _vec_distance(mine, np.asarray(stored[2], dtype=np.float64))


def stored_distance(x, y) -> float:
    """:func:`distance` between two stored fingerprints."""
    if isinstance(x, str) or isinstance(y, str):
        return 0.0 if x == y else np.inf
    if x[0] != y[0] or x[1] != y[1]:
        return np.inf
    return _vec_distance(np.asarray(x[2], dtype=np.float64), np.asarray(y[2], dtype=np.float64))


# --------------------------------------------------------------------------- #
# the table                                                                   #
# --------------------------------------------------------------------------- #
_TABLES: dict[tuple[str, int], dict] = {}
_DECODED: dict[tuple[str, int, str], dict] = {}


def table_path() -> Path | None:
    env = os.environ.get("COURSE_KIT_FINGERPRINTS")
    for p in (env, "fingerprints.json", "fingerprints_visible.json"):
        if p and Path(p).is_file():
            return Path(p).resolve()
    return None


def exercise_table(exercise: str) -> dict | None:
    """The decoded table of ``exercise`` (``mutants``, ``reference``), or ``None``."""
    path = table_path()
    if path is None:
        return None
    try:
        key = (str(path), path.stat().st_mtime_ns)
        if key not in _TABLES:
            _TABLES.clear()
            _DECODED.clear()
            _TABLES[key] = json.loads(path.read_text())
        raw = _TABLES[key].get("exercises", {}).get(exercise)
        if raw is None:
            return None
        dkey = (*key, exercise)
        if dkey not in _DECODED:
            _DECODED[dkey] = decode_table(raw)
        return _DECODED[dkey]
    except (OSError, ValueError, KeyError, TypeError, zlib.error):
        return None


def case_key(points: float, label: str) -> str:
    """How a case is named in a table: the cell's points and the case's label."""
    return f"{points:g}|{label}"


# --------------------------------------------------------------------------- #
# the diagnosis                                                               #
# --------------------------------------------------------------------------- #
def _agrees(student: list, stored: list, reference: list | None) -> bool:
    student = student[:MAX_CALLS]
    if len(student) != len(stored):
        return False
    for i, (fp, st) in enumerate(zip(student, stored, strict=True)):
        d = distance(fp, st)
        if d > MATCH_RTOL:
            return False
        if reference is not None and i < len(reference) and not isinstance(st, str):
            sep = stored_distance(st, reference[i])
            if np.isfinite(sep) and d > SEPARATION * sep:
                return False
    return True


#: A mistake that agrees on all failed cases but one still diagnoses when it agrees on at least
#: this many (a near-tie, an argmax between equal values, can break differently in the
#: student's process); the message then says "all but one". Cases whose results are all
#: zeros do not count (:func:`_informative`).
NEAR_MIN = 3


#: below this a result's entry counts as zero for :func:`_informative` (a QP solver's 0 is
#: 1e-10 or so, not 0.0)
ZERO = 1e-6


def _informative(fps: list) -> bool:
    """Whether a case's results say something: a result of zeros (a vector of them, or
    nothing at all) agrees with every mistake that also gives zeros there, so it does not count
    towards a near match (blind round E: a minimum-norm input, u = 0 in every case, was
    near-matched to a different mistake whose u is 0 in most of them)."""
    for fp in fps:
        if isinstance(fp, str):
            continue
        vec = fp[1].data if isinstance(fp[1], Reduced) else np.asarray(fp[1], dtype=np.float64)
        if np.any(np.isfinite(vec) & (np.abs(vec) > ZERO)):
            return True
    return False


@overload
def diagnose_with(
    table: dict,
    points: float,
    failed: dict[str, list],
    *,
    detail: Literal[False] = False,
    passed: dict[str, list] | None = None,
) -> list[str] | None: ...
@overload
def diagnose_with(
    table: dict,
    points: float,
    failed: dict[str, list],
    *,
    detail: Literal[True],
    passed: dict[str, list] | None = None,
) -> tuple[list[str] | None, bool]: ...
def diagnose_with(
    table: dict,
    points: float,
    failed: dict[str, list],
    *,
    detail: bool = False,
    passed: dict[str, list] | None = None,
) -> list[str] | None | tuple[list[str] | None, bool]:
    """:func:`diagnose` against a decoded exercise table (``detail``: also whether the
    match is on all failed cases but one; ``passed``: the fingerprints of the cases the
    student passed, see :func:`diagnose`)."""
    held = {case_key(points, label): fps for label, fps in (passed or {}).items() if fps}
    keys = {case_key(points, label): fps for label, fps in failed.items() if fps}
    keys = {
        k: v for k, v in keys.items() if any(k in m["cases"] for m in table["mutants"].values())
    }
    if not keys or all(all(f == ERROR for f in v) for v in keys.values()):
        return (None, False) if detail else None
    found, near = [], []
    for name, m in table["mutants"].items():
        if any(
            k in m["cases"] and m["cases"][k][0] and not _agrees(fps, m["cases"][k][1], None)
            for k, fps in held.items()
        ):
            continue  # it fails a case the student passed, with other results: not the student's
        ok = [
            k in m["cases"]
            and m["cases"][k][0]
            and _agrees(fps, m["cases"][k][1], table["reference"].get(k))
            for k, fps in keys.items()
        ]
        if all(ok):
            found.append(name)
        elif (
            len(ok) - sum(ok) == 1
            and sum(
                _informative(fps) for fps, agree in zip(keys.values(), ok, strict=True) if agree
            )
            >= NEAR_MIN
        ):
            near.append(name)
    names = found or near
    return (names, bool(near) and not found) if detail else names


def diagnose(
    exercise: str, points: float, failed: dict[str, list], passed: dict[str, list] | None = None
) -> list[str] | None:
    """The known mistakes whose outputs match the student's on every failed case.

    ``failed`` maps the labels of the student's failed cases to the fingerprints of what
    its calls returned. Returns the matching mistakes' names (several: twins or
    mistakes these cases cannot tell apart), ``[]`` when the cases were comparable and
    none matches, ``None`` when nothing could be compared (no table, no case in it, or
    every failed call raised).

    ``passed`` maps the labels of the cases the student passed to their fingerprints. A
    mistake that fails one of them, with results that differ from the student's there, is
    not the student's, however well it matches the failed ones (results that agree are a
    borderline case, which the build and the grading path may judge differently; blind round F: M4a
    budgets on the normalised scale, ``(1 - gamma) x C <= d``, returned the unconstrained
    optimum where ``x C >= d`` does, and was named so, although it passed the slack-budget
    case that ``>= d`` fails).
    """
    table = exercise_table(exercise)
    if table is None:
        return None
    return diagnose_with(table, points, failed, detail=True, passed=passed)[0]


def diagnose_detail(
    exercise: str, points: float, failed: dict[str, list], passed: dict[str, list] | None = None
) -> tuple[list[str] | None, bool]:
    """``(names, near)``: :func:`diagnose` and whether the match leaves out one failed case."""
    table = exercise_table(exercise)
    if table is None:
        return (None, False)
    return diagnose_with(table, points, failed, detail=True, passed=passed)


def mistake(exercise: str, name: str) -> dict:
    table = exercise_table(exercise) or {"mutants": {}}
    return table["mutants"].get(name, {"words": name, "tag": None, "twins": []})
