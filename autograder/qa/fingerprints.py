"""Mistake fingerprints: every catalogue mutant run on its exercise's visible and hidden cases.

For each exercise of an assignment, the master's cells run once in this process with the
reference (the setup, every solution cell, every test cell in order); before the
exercise's first test cell the namespace is kept, and for each catalogue mutant of the
exercise the mutant's code and then the exercise's test cells run on a copy of it. What
every ``report.call`` of a case returned is kept as a fingerprint
(:mod:`course_lib._diagnosis`), with whether the case failed.

The table goes to ``solutions/<a>/fingerprints.json`` (the grader's side: the worker copies
it into the judge's working folder, never into the release or a sandbox) and, restricted
to the visible cases, to ``solutions/<a>/files/fingerprints_visible.json``, which ships
with the release (those cases are visible anyway). Each exercise carries a hash of what
its outputs depend on (the setup, the reference solutions, its test cells, its mutants),
so :func:`stale` tells cheaply when a table must be rebuilt; ``course-kit qa`` rebuilds
stale ones before grading.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autograder.notebook import notebooks as nbs
from autograder.paths import REPO_ROOT, Layout
from autograder.qa.mutants import (
    Mutant,
    load_module,
    read_catalogue,
    read_master,
    solution_code,
)

GRADER_FILE = "fingerprints.json"
VISIBLE_FILE = "fingerprints_visible.json"
VERSION = 1


def grader_path(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    return Layout(root).solutions / assignment / GRADER_FILE


def visible_path(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    return Layout(root).files(assignment) / VISIBLE_FILE


def words(m: Mutant) -> str:
    """What the student reads about a mistake: its diagnosis, or its description without tag."""
    text = getattr(m, "diagnosis", "") or m.description
    if text.startswith("["):
        text = text.split("]", 1)[1].strip()
    return text


def tag(m: Mutant) -> str | None:
    if m.description.startswith("[") and "]" in m.description:
        return m.description[1 : m.description.index("]")]
    return None


def targets(m: Mutant) -> tuple[str, ...]:
    return m.loses or (nbs.exercise_of(m.cell),)


# --------------------------------------------------------------------------- #
# the master's cells                                                          #
# --------------------------------------------------------------------------- #
def _cells(assignment: str, root: Path) -> list[tuple[str | None, str | None, str]]:
    """``(grade id, kind, source)`` of the master's code cells, solution markers removed."""
    out = []
    for cell in read_master(Layout(root).master(assignment)).cells:
        if cell.cell_type != "code":
            continue
        gid = nbs.grade_id(cell)
        kind = nbs.cell_kind(cell)
        source = solution_code(cell.source) if kind == "answer" else cell.source
        out.append((gid, kind, source))
    return out


def _test_exercise(gid, kind) -> str | None:
    return nbs.exercise_of(gid) if kind == "test" and gid else None


def content_hashes(assignment: str, root: str | Path = REPO_ROOT) -> dict[str, str]:
    """Per exercise: a hash of the setup, the reference solutions, its test cells and mutants."""
    root = Path(root)
    cells = _cells(assignment, root)
    common = hashlib.sha256()
    for gid, kind, source in cells:
        if _test_exercise(gid, kind) is None:
            common.update(f"{gid}\0{source}\0".encode())
    mutants = read_catalogue(assignment, root).mutants
    out = {}
    last = {}
    for i, (gid, kind, _) in enumerate(cells):
        if (e := _test_exercise(gid, kind)) is not None:
            last[e] = i
    for ex, end in last.items():
        h = common.copy()
        for gid, kind, source in cells[: end + 1]:
            if _test_exercise(gid, kind) is not None:  # earlier tests may define helpers
                h.update(f"{gid}\0{source}\0".encode())
        for m in mutants:
            if ex in targets(m):
                h.update(f"{m.name}\0{m.cell}\0{m.code}\0{words(m)}\0".encode())
        out[ex] = h.hexdigest()[:16]
    return out


def stale(assignment: str, root: str | Path = REPO_ROOT) -> list[str]:
    """Exercises whose committed table is missing or out of date (empty: all fresh)."""
    hashes = content_hashes(assignment, root)
    path = grader_path(assignment, root)
    try:
        table = json.loads(path.read_text())
    except (OSError, ValueError):
        return sorted(hashes)
    have = table.get("exercises", {})
    return [e for e, h in hashes.items() if have.get(e, {}).get("hash") != h]


# --------------------------------------------------------------------------- #
# running                                                                     #
# --------------------------------------------------------------------------- #
def _exec(source: str, ns: dict, label: str) -> None:
    from autograder.judge.trusted import parse_cell

    with contextlib.suppress(BaseException):  # a failing test cell (0 points) raises
        exec(compile(parse_cell(source), label, "exec"), ns)  # noqa: S102  (master/catalogue code)


def _record(reports: list, kind_of: dict[int, str]) -> dict[str, dict]:
    """``{case key: {"fail": bool, "out": [fingerprint...], "cell": visible|hidden}}``."""
    from course_lib import _diagnosis

    out: dict[str, dict] = {}
    for r in reports:
        failed = {label for label, _ in r.failed}
        for label, fps in r.outputs.items():
            key = _diagnosis.case_key(r.points, label)
            out[key] = {
                "fail": label in failed,
                "out": [_diagnosis.encode(f) for f in fps[: _diagnosis.MAX_CALLS]],
                "cell": kind_of.get(id(r), "hidden"),
            }
    return out


def _run_cells(cells, ns: dict, exercise: str | None = None) -> dict[str, dict]:
    """Run ``cells`` in ``ns``; the cases of ``exercise``'s reports (all when ``None``)."""
    from course_lib import _diagnosis

    reports: list = []
    kind_of: dict[int, str] = {}
    for gid, _kind, source in cells:
        before = len(reports)
        _diagnosis.RECORDER = reports
        try:
            with (
                contextlib.redirect_stdout(io.StringIO()),
                contextlib.redirect_stderr(io.StringIO()),
            ):
                _exec(source, ns, f"<{gid or 'cell'}>")
        finally:
            _diagnosis.RECORDER = None
        for r in reports[before:]:
            kind_of[id(r)] = "visible" if (gid or "").endswith("__visible") else "hidden"
    mine = [r for r in reports if exercise is None or r.exercise == exercise]
    return _record(mine, kind_of)


def build(
    assignment: str,
    root: str | Path = REPO_ROOT,
    *,
    exercises: list[str] | None = None,
    say: Callable[[str], None] | None = None,
) -> dict:
    """Run every catalogue mutant on its exercises' cases; write and return the table.

    ``exercises`` limits the work to those (the others are kept from the committed
    table); by default every exercise is rebuilt.
    """
    from course_lib import _diagnosis

    root = Path(root).resolve()
    cells = _cells(assignment, root)
    catalogue = read_catalogue(assignment, root)
    hashes = content_hashes(assignment, root)
    try:
        old = json.loads(grader_path(assignment, root).read_text())["exercises"]
    except (OSError, ValueError, KeyError):
        old = {}
    wanted = list(hashes) if exercises is None else exercises
    first: dict[str, int] = {}
    for i, (gid, kind, _) in enumerate(cells):
        ex = _test_exercise(gid, kind)
        if ex is not None:
            first.setdefault(ex, i)
    table: dict[str, dict] = {e: old[e] for e in hashes if e in old and e not in wanted}
    env = os.environ.pop("COURSE_KIT_FINGERPRINTS", None)
    cwd = os.getcwd()
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="course-kit-fp-") as tmp:
            files = Layout(root).files(assignment)
            for f in files.glob("*") if files.is_dir() else ():
                if f.is_file() and f.name != VISIBLE_FILE:
                    (Path(tmp) / f.name).write_bytes(f.read_bytes())
            os.chdir(tmp)
            ns: dict = {"__name__": "__main__"}
            snapshots: dict[str, dict] = {}
            reference: dict[str, dict] = {}
            for i, cell in enumerate(cells):
                ex = _test_exercise(cell[0], cell[1])
                if ex is not None and first[ex] == i:
                    snapshots[ex] = dict(ns)
                if ex is not None:
                    for k, v in _run_cells([cell], ns, ex).items():
                        reference.setdefault(ex, {})[k] = v
                else:
                    _run_cells([cell], ns)
            for ex in wanted:
                if ex not in snapshots:
                    continue
                tests = [c for c in cells if _test_exercise(c[0], c[1]) == ex]
                ref = reference.get(ex, {})
                entry: dict[str, Any] = {
                    "hash": hashes[ex],
                    "reference": {k: v["out"] for k, v in ref.items()},
                    "visible": sorted(k for k, v in ref.items() if v["cell"] == "visible"),
                    "mutants": {},
                }
                for m in catalogue.mutants:
                    if ex not in targets(m):
                        continue
                    ns_m = dict(snapshots[ex])
                    _run_cells([(m.cell, "answer", m.code)], ns_m)
                    cases = _run_cells(tests, ns_m, ex)
                    entry["mutants"][m.name] = {
                        "words": words(m),
                        "tag": tag(m),
                        "cases": {
                            k: {"fail": v["fail"], "out": v["out"]} for k, v in cases.items()
                        },
                    }
                _twins(entry)
                table[ex] = entry
                if say:
                    say(
                        f"  {assignment}:{ex}: {len(entry['mutants'])} mutants on "
                        f"{len(ref)} cases ({time.perf_counter() - t0:.0f} s)"
                    )
    finally:
        os.chdir(cwd)
        if env is not None:
            os.environ["COURSE_KIT_FINGERPRINTS"] = env
        _diagnosis.RECORDER = None
    data = {"version": VERSION, "assignment": assignment, "exercises": table}
    write(assignment, data, root)
    return data


def _twins(entry: dict) -> None:
    """Each mutant's diagnosis of its own hidden failed cases: itself and its twins."""
    from course_lib import _diagnosis

    decoded = _diagnosis.decode_table(entry)
    visible = set(entry["visible"])
    for name, m in entry["mutants"].items():
        found = self_diagnosis(decoded, name, visible)
        m["twins"] = [n for n in (found or []) if n != name]
        m["self"] = found is not None and name in found


def self_diagnosis(decoded: dict, name: str, visible: set[str]) -> list[str] | None:
    """What :func:`course_lib._diagnosis.diagnose_with` says of mutant ``name``'s hidden cases."""
    from course_lib import _diagnosis

    by_points: dict[str, dict] = {}
    passed: dict[str, dict] = {}
    for key, (fail, outs) in decoded["mutants"][name]["cases"].items():
        if key in visible:
            continue
        points, label = key.split("|", 1)
        into = by_points if fail else passed
        into.setdefault(points, {})[label] = [_as_student(o) for o in outs]
    found: list[str] | None = None
    for points, failed in by_points.items():
        got = _diagnosis.diagnose_with(
            decoded, float(points), failed, passed=passed.get(points, {})
        )
        if got is None:
            continue
        found = got if found is None else [n for n in found if n in got]
    return found


def _as_student(stored):
    """A stored fingerprint in the form a student's has (:class:`_diagnosis.Reduced`)."""
    from course_lib import _diagnosis

    if isinstance(stored, str):
        return stored
    sig, kind, vec = stored
    return sig, _diagnosis.Reduced(kind, vec)


def comparable(entry: dict, name: str) -> bool:
    """Whether mutant ``name`` fails a hidden case with a returned value (not only errors).

    A mistake whose calls only raise (or change their inputs, or time out) is told by
    the failure message itself; there is nothing to compare.
    """
    visible = set(entry.get("visible", []))
    return any(
        c["fail"] and any(o != "error" for o in c["out"])
        for k, c in entry["mutants"][name]["cases"].items()
        if k not in visible
    )


def undiagnosed(assignment: str, root: str | Path = REPO_ROOT) -> dict[str, str]:
    """``UNDIAGNOSED`` of ``solutions/<a>/mutants.py``: mutants exempt from the QA's
    diagnosed-as-itself check, each with the reason (say, outputs that follow rounding noise)."""
    path = Layout(root).mutants(assignment)
    if not path.is_file():
        return {}
    module = load_module(f"_course_kit_undiagnosed_{assignment}", path)
    return dict(getattr(module, "UNDIAGNOSED", {}))


def load(assignment: str, root: str | Path = REPO_ROOT) -> dict:
    """The committed table's exercises (``{}`` if there is none)."""
    try:
        return json.loads(grader_path(assignment, root).read_text()).get("exercises", {})
    except (OSError, ValueError):
        return {}


def write(assignment: str, data: dict, root: str | Path = REPO_ROOT) -> None:
    grader_path(assignment, root).write_text(json.dumps(data, separators=(",", ":")) + "\n")
    visible = {
        "version": data["version"],
        "assignment": assignment,
        "exercises": {
            ex: {
                "hash": e["hash"],
                "visible": e["visible"],
                "reference": {k: v for k, v in e["reference"].items() if k in e["visible"]},
                "mutants": {
                    n: {
                        "words": m["words"],
                        "tag": m["tag"],
                        "twins": m.get("twins", []),
                        "cases": {k: c for k, c in m["cases"].items() if k in e["visible"]},
                    }
                    for n, m in e["mutants"].items()
                },
            }
            for ex, e in data["exercises"].items()
        },
    }
    path = visible_path(assignment, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(visible, separators=(",", ":")) + "\n")
