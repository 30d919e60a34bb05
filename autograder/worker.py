"""Grade one submission, sandboxed and tamper-proof: the per-submission task.

:func:`grade_one` is a pure function of (submission bytes, master copy): it
reads the submission, pre-validates and repairs it
(:mod:`autograder.submissions`), puts it in grading form (locked cells from
the master, hence the hidden tests), and has it judged
(:mod:`autograder.judge`): a trusted judge process runs the master's setup and
test cells; the student's code runs only in sandboxes
(:mod:`autograder.sandbox`), one per exercise, each in a throw-away folder
with only the assignment's ``files/``. The judge's outputs become the test
cells' outputs, scored with nbgrader's ``determine_grade``; the autograded
notebook and the feedback HTML (nbgrader's feedback template, hidden-test
code stripped) are returned as strings. Nothing is written to the course
directory or the gradebook: the trusted coordinator merges the returned row.

It never raises for anything a submission can do; a row always comes back,
``status`` ``"graded"`` or ``"failed to grade"`` with a ``reason``.

Process model: the zygote (numpy, scipy, cvxpy, course_lib ... imported
once) and the parsed master copies are cached per process, so that a pool
or Dask worker pays start-up once.
"""

from __future__ import annotations

import ast
import copy
import os
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
from nbformat import NotebookNode

from autograder import notebooks as nbs
from autograder.sandbox import ChannelClosed, Limits, describe_exit, recv_msg, send_msg

__all__ = ["GRADED", "FAILED", "Limits", "SubmissionResult", "SubmissionTask", "grade_one",
           "warm_up"]

GRADED = "graded"
FAILED = "failed to grade"

#: Seconds one student cell (top-level code) may run before it is interrupted.
STUDENT_CELL_SECONDS = 60.0


@dataclass(frozen=True)
class SubmissionTask:
    """One submission to grade (fields from :func:`autograder.submissions.collect`)."""

    assignment: str
    student: str
    notebook: Path | None
    problem: str | None
    root: Path
    limits: Limits = Limits()
    late: bool = False
    origin: str = ""


@dataclass(frozen=True)
class SubmissionResult:
    """The graded row of one submission.

    Attributes:
        cells: ``{grade_id: (score, max)}``; ``score`` is ``None`` for a
            cell awaiting manual grading (and for every cell when not graded).
        exercises / max_exercises: per-exercise sums.
        flags: suspicious-code flags (static and dynamic), for the instructor.
        seconds: wall-clock time of :func:`grade_one`.
        exercise_seconds: compute time of the student's code per exercise
            (time spent in ``report.call`` round trips).
        messages: per grade cell that lost points, the failure lines the student reads.
        autograded_ipynb: the scored notebook (JSON).
        feedback_html: the feedback page (hidden-test code stripped).
        pending_manual: points waiting for a TA (written answers).
        notes: repairs and faults, also folded into ``reason``.
        isolation: what the sandbox could use on this machine.
    """

    student: str
    assignment: str
    status: str
    reason: str
    cells: dict[str, tuple[float | None, float]]
    exercises: dict[str, float | None]
    max_exercises: dict[str, float]
    flags: tuple[str, ...] = ()
    seconds: float = 0.0
    exercise_seconds: dict[str, float] = field(default_factory=dict)
    messages: dict[str, list[str]] = field(default_factory=dict)
    autograded_ipynb: str = ""
    feedback_html: str = ""
    pending_manual: float = 0.0
    notes: tuple[str, ...] = ()
    isolation: str = ""
    origin: str = ""
    late: bool = False

    @property
    def graded(self) -> bool:
        return self.status == GRADED

    @property
    def score(self) -> float | None:
        if not self.graded:
            return None
        return sum(s for s, _ in self.cells.values() if s is not None)

    @property
    def max_score(self) -> float:
        return sum(self.max_exercises.values())


# --------------------------------------------------------------------------- #
# per-process caches                                                          #
# --------------------------------------------------------------------------- #
@dataclass
class _Assignment:
    name: str
    master: NotebookNode
    release: NotebookNode
    files: Path | None
    preload: list[str]
    key: tuple


_ASSIGNMENTS: dict[tuple[str, str], _Assignment] = {}


def _mtime(p: Path) -> float:
    return p.stat().st_mtime if p.exists() else 0.0


def _load_assignment(root: Path, assignment: str) -> _Assignment:
    from autograder.paths import Layout

    layout = Layout(root)
    master_path, release_path = layout.master(assignment), layout.release(assignment)
    key = (_mtime(master_path), _mtime(release_path))
    cached = _ASSIGNMENTS.get((str(root), assignment))
    if cached is not None and cached.key == key:
        return cached
    master = nbs.read_source(master_path)
    release = nbs.read_notebook(release_path)
    files = layout.files(assignment)
    preload = []
    for cell in master.cells:
        if cell.cell_type == "code" and nbs.cell_kind(cell) == "locked":
            try:
                tree = ast.parse(cell.source)
            except SyntaxError:
                continue
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    preload += [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    preload.append(node.module)
                    preload += [f"{node.module}.{a.name}" for a in node.names]
    data = _Assignment(assignment, master, release, files if files.is_dir() else None,
                       list(dict.fromkeys(preload)), key)
    _ASSIGNMENTS[(str(root), assignment)] = data
    return data


def _importable(names: list[str]) -> list[str]:
    import importlib.util

    out = []
    for n in names:
        try:
            if importlib.util.find_spec(n) is not None:
                out.append(n)
        except (ImportError, ValueError, AttributeError):
            pass
    return out


def warm_up(root: Path | None = None) -> None:
    """Pay this process's start-up now: the zygote (with every assignment's setup imports).

    Called by pool initializers; optional (``grade_one`` starts what it needs).
    """
    from autograder import sandbox
    from autograder.paths import REPO_ROOT, discover_assignments

    root = Path(root or REPO_ROOT)
    preload: list[str] = []
    for name in discover_assignments(root):
        try:
            preload += _load_assignment(root, name).preload
        except Exception:  # noqa: BLE001  (an assignment without a release yet)
            continue
    sandbox.zygote(_importable(list(dict.fromkeys(preload))))


# --------------------------------------------------------------------------- #
# grading                                                                     #
# --------------------------------------------------------------------------- #
def grade_one(task: SubmissionTask, *, workdir: Path | None = None) -> SubmissionResult:
    """Grade one submission in throw-away sandboxes; never raises for the submission's sake.

    Args:
        task: what to grade (see :class:`SubmissionTask`).
        workdir: a scratch folder to use (and leave behind); default: a temporary one.

    Returns:
        A :class:`SubmissionResult` (``status`` ``"graded"`` or ``"failed to grade"``).
    """
    start = time.perf_counter()
    own = workdir is None
    scratch = Path(tempfile.mkdtemp(prefix="course-kit-grade-")) if own else Path(workdir)
    try:
        result = _grade(task, scratch)
    except Exception as exc:  # noqa: BLE001  (a row, never an exception)
        result = _failed(task, f"internal error: {type(exc).__name__}: {exc}", None)
    finally:
        if own:
            shutil.rmtree(scratch, ignore_errors=True)
    return _with(result, seconds=round(time.perf_counter() - start, 3))


def _with(result: SubmissionResult, **changes) -> SubmissionResult:
    from dataclasses import replace

    return replace(result, **changes)


def _failed(task: SubmissionTask, reason: str, data: _Assignment | None) -> SubmissionResult:
    maxima: dict[str, float] = {}
    cells: dict[str, tuple[float | None, float]] = {}
    if data is None:
        try:
            data = _load_assignment(Path(task.root), task.assignment)
        except Exception:  # noqa: BLE001
            data = None
    if data is not None:
        maxima = nbs.max_points(data.release)
        cells = {c.grade_id: (None, c.points) for c in nbs.grade_cells(data.release)}
    return SubmissionResult(
        student=task.student, assignment=task.assignment, status=FAILED, reason=reason,
        cells=cells, exercises={e: None for e in maxima}, max_exercises=maxima,
        origin=task.origin, late=task.late,
    )


def _code_cells(ready: NotebookNode) -> tuple[list[dict], list[dict], list[dict]]:
    """(setup, student, test) cells of a notebook in grading form."""
    setup, student, tests = [], [], []
    for cell in ready.cells:
        if isinstance(cell.get("source"), list):
            cell.source = "".join(cell.source)
    for index, cell in enumerate(ready.cells):
        if cell.cell_type != "code":
            continue
        kind = nbs.cell_kind(cell)
        gid = nbs.grade_id(cell)
        if kind == "test":
            tests.append({"index": index, "source": cell.source, "grade_id": gid,
                          "exercise": nbs.exercise_of(gid)})
        elif kind == "locked":
            setup.append({"index": index, "source": cell.source})
            student.append({"index": index, "source": cell.source, "kind": "setup"})
        else:
            student.append({"index": index, "source": cell.source, "kind": "student"})
    return setup, student, tests


def _allow_lists(master: NotebookNode) -> dict[str, list[str]] | None:
    """``{exercise: allow-list}`` from the master's solution cells (``None``: no ``allow=`` at all).

    Taken from the master, never from the submission, whose metadata the
    student controls. A master without any ``allow=`` keeps the old rule
    (the ``disable=[...]`` lists of its test cells).
    """
    lists: dict[str, list[str]] = {}
    declared = False
    for cell in master.cells:
        if nbs.KIT_KEY in cell.get("metadata", {}):
            declared = True
        if nbs.nbgrader_meta(cell).get("solution") and nbs.grade_id(cell):
            lists.setdefault(nbs.exercise_of(nbs.grade_id(cell)), []).extend(nbs.allowed(cell))
    return lists if declared else None


def _grade(task: SubmissionTask, scratch: Path) -> SubmissionResult:
    from autograder import flags as flagging
    from autograder import sandbox
    from autograder.execution import grading_form
    from autograder.submissions import SubmissionError, load_submission, prepare

    data = _load_assignment(Path(task.root), task.assignment)
    if task.problem is not None or task.notebook is None:
        return _failed(task, task.problem or "no notebook", data)
    try:
        loaded = load_submission(task.notebook)
        prepared = prepare(loaded.nb, data.release)
    except SubmissionError as exc:
        return _failed(task, str(exc), data)
    notes = loaded.notes + prepared.notes + (["marked late by the LMS"] if task.late else [])
    ready = grading_form(prepared.nb, data.release, data.master)
    setup, student, tests = _code_cells(ready)

    limits = task.limits
    trusted_dir, files_dir = scratch / "trusted", scratch / "files"
    for d in (trusted_dir, files_dir):
        shutil.rmtree(d, ignore_errors=True)
        if data.files is not None:
            shutil.copytree(data.files, d)
        else:
            d.mkdir(parents=True)
    (scratch / "sandboxes").mkdir(exist_ok=True)
    z = sandbox.zygote(_importable(data.preload))
    job = {
        "setup_cells": setup, "student_cells": student, "test_cells": tests,
        "limits": limits.__dict__ if hasattr(limits, "__dict__") else dict(limits),
        "zygote": z.path, "files": str(files_dir), "scratch": str(scratch / "sandboxes"),
        "cell_timeout": min(STUDENT_CELL_SECONDS, limits.wall_seconds),
        "allow": _allow_lists(data.master),
        "reflib_cache": os.environ.get("COURSE_KIT_REFLIB"),
    }
    from dataclasses import asdict

    job["limits"] = asdict(limits)
    judge = z.spawn("autograder.judge:judge_entry", {}, kind="trusted", limits=limits,
                    workdir=str(trusted_dir), wall=limits.wall_seconds + 120)
    try:
        send_msg(judge.chan, {"job": job})
        judge.chan.settimeout(limits.wall_seconds + 120)
        header, _ = recv_msg(judge.chan)
        verdict = header["result"]
    except (ChannelClosed, OSError, ValueError, KeyError) as exc:
        judge.kill("no answer")
        status = judge.wait(10)
        detail = judge.stderr.strip().splitlines()[-3:]
        return _failed(task, f"internal error: the judge failed ({describe_exit(status)}; "
                             f"{type(exc).__name__}: {exc}) {' '.join(detail)}", data)
    judge.wait(10)

    nb, cells, messages, pending = _scored_notebook(ready, data.release, verdict)
    from autograder.report import by_exercise

    exercises, maxima = by_exercise(cells)
    for e, m in nbs.max_points(data.release).items():
        maxima.setdefault(e, m)
        exercises.setdefault(e, 0.0)

    for ex, deaths in verdict.get("deaths", {}).items():
        notes.append(f"{ex}: the sandbox ended ({deaths[0]})")
    for index, why in verdict.get("bad_cells", {}).items():
        notes.append(f"cell {index} skipped in later runs ({why})")
    if pending:
        notes.append(f"{pending:g} points await manual grading")

    student_sources = [(c["index"], c["source"]) for c in student if c["kind"] == "student"]
    flags = (flagging.static_flags(student_sources) + verdict.get("near_copies", [])
             + verdict.get("observed", [])
             + [f"self-reported at run time: {e}" for e in verdict.get("events", [])])
    feedback = ""
    try:
        feedback = feedback_html(nb, task, cells)
    except Exception as exc:  # noqa: BLE001
        notes.append(f"feedback not generated: {type(exc).__name__}: {exc}")
    return SubmissionResult(
        student=task.student, assignment=task.assignment, status=GRADED,
        reason="; ".join(notes), cells=cells, exercises=exercises, max_exercises=maxima,
        flags=tuple(dict.fromkeys(flags)), exercise_seconds=verdict.get("exercise_seconds", {}),
        messages=messages, autograded_ipynb=nbformat.writes(nb), feedback_html=feedback,
        pending_manual=pending, notes=tuple(notes), isolation=sandbox.isolation_summary(),
        origin=task.origin, late=task.late,
    )


def _stream(text: str) -> NotebookNode:
    return nbformat.v4.new_output("stream", name="stdout", text=text)


def _scored_notebook(ready: NotebookNode, release: NotebookNode, verdict: dict):
    """The autograded notebook (judge outputs in the test cells) and its scores."""
    from nbgrader.utils import determine_grade

    nb = copy.deepcopy(ready)
    tests = verdict["test_outputs"]
    students = verdict["student_outputs"]
    secs = verdict.get("cell_seconds", {})
    release_src = {nbs.grade_id(c): c.source for c in release.cells if nbs.grade_id(c)}
    count = 0
    cells: dict[str, tuple[float | None, float]] = {}
    messages: dict[str, list[str]] = {}
    pending = 0.0
    for index, cell in enumerate(nb.cells):
        key = str(index)
        if cell.cell_type == "code":
            count += 1
            cell.execution_count = count
            outputs = []
            if key in tests:
                outputs = [nbformat.from_dict(o) for o in tests[key]]
                for o in outputs:
                    if o.output_type == "execute_result":
                        o.execution_count = count
                if key in secs and secs[key][0] > 0:
                    spent, budget = secs[key]
                    budget_text = f" of this cell's {budget:g} s budget" if budget else ""
                    outputs.append(_stream(f"[compute time of your code: {spent:.2f} s"
                                           f"{budget_text}]\n"))
            elif key in students:
                rec = students[key]
                if rec.get("skipped"):
                    outputs.append(_stream("[not run again: this cell hung or ended the "
                                           "process in an earlier run]\n"))
                if rec.get("stdout"):
                    outputs.append(_stream(rec["stdout"]))
                if rec.get("error"):
                    err = rec["error"]
                    outputs.append(nbformat.v4.new_output(
                        "error", ename=err["ename"], evalue=err["evalue"],
                        traceback=[f"{err['ename']}: {err['evalue']}"]))
            cell.outputs = outputs
        meta = nbs.nbgrader_meta(cell)
        if not meta.get("grade"):
            continue
        gid = meta["grade_id"]
        if meta.get("solution"):  # a written answer: 0 if unchanged, else a TA grades it
            top = float(meta.get("points", 0) or 0)
            unchanged = cell.source.strip() == release_src.get(gid, "").strip()
            score = 0.0 if unchanged else None
            if score is None:
                pending += top
            cells[gid] = (score, top)
            continue
        score, top = determine_grade(cell)
        cells[gid] = (None if score is None else float(score), float(top))
        if score is not None and score < top:
            messages[gid] = _failure_lines(cell)
    return nb, cells, messages, pending


def _failure_lines(cell: NotebookNode) -> list[str]:
    """What the student reads about a lost point: FAILED lines, 0-point reasons, errors."""
    def wanted(line: str) -> bool:
        return line.startswith(("FAILED ", "0 points:", "not run:"))

    lines: list[str] = []
    for o in cell.get("outputs", []):
        if o.get("output_type") == "stream":
            text = o.get("text", "")
            text = "".join(text) if isinstance(text, list) else text
            lines += [ln.strip() for ln in text.splitlines() if wanted(ln.strip())]
        elif o.get("output_type") == "error":
            text = str(o.get("evalue", "")).strip()
            found = [ln.strip() for ln in text.splitlines() if wanted(ln.strip())]
            first = text.splitlines()[0] if text else ""
            lines += found or [f"{o.get('ename', 'Error')}: {first}".strip()]
    return lines or ["no failure message (partial credit)"]


_EXPORTER = None
_EXPORTER_LOCK = threading.Lock()


def feedback_html(nb: NotebookNode, task: SubmissionTask,
                  cells: dict[str, tuple[float | None, float]]) -> str:
    """nbgrader's feedback page for the scored notebook, hidden-test code stripped."""
    global _EXPORTER
    import os

    import nbgrader
    from nbconvert.exporters import HTMLExporter
    from traitlets.config import Config

    from autograder.feedback import StripHiddenTests

    nb = copy.deepcopy(nb)
    for cell in nb.cells:
        meta = nbs.nbgrader_meta(cell)
        if meta.get("grade_id") in cells and meta.get("grade"):
            score, top = cells[meta["grade_id"]]
            cell.metadata.nbgrader["score"] = score
            cell.metadata.nbgrader["points"] = top
        if meta.get("solution") or meta.get("task"):
            cell.metadata.nbgrader["comment"] = None
    nb, _ = StripHiddenTests().preprocess(nb, {})
    if _EXPORTER is None:  # built once per process (nbconvert's templates load slowly)
        base = os.path.dirname(nbgrader.__file__)
        c = Config()
        c.HTMLExporter.template_name = "feedback"
        c.HTMLExporter.extra_template_basedirs = [
            os.path.join(base, "server_extensions", "formgrader", "templates")]
        c.HTMLExporter.extra_template_paths = [os.path.join(
            base, "server_extensions", "formgrader", "static", "node_modules", "bootstrap",
            "dist", "css")]
        _EXPORTER = HTMLExporter(config=c)
    score = sum(s for s, _ in cells.values() if s is not None)
    top = sum(m for _, m in cells.values())
    resources = {"nbgrader": {"notebook": task.assignment, "assignment": task.assignment,
                              "student": task.student, "score": score, "max_score": top,
                              "late_penalty": 0}}
    with _EXPORTER_LOCK:
        html, _ = _EXPORTER.from_notebook_node(nb, resources=resources)
    return html
