"""Grade one submission, sandboxed and tamper-proof: the per-submission task.

:func:`grade_one` is a pure function of (submission bytes, master copy). It
reads straight, one step per line of :func:`_grade`:

1. **load**: read and validate the file (:func:`autograder.grading.submissions.load_submission`);
2. **prepare**: check it against the release, repair what is safe
   (:func:`autograder.grading.submissions.prepare`);
3. **grading form**: locked cells from the master, hence the hidden tests
   (:func:`autograder.notebook.execution.grading_form`), read once into an
   :class:`autograder.notebook.nbview.NotebookView`;
4. **run** (:func:`_run`): a trusted judge process (:mod:`autograder.judge.trusted`)
   runs the master's setup and test cells; the student's code runs only in
   sandboxes (:mod:`autograder.sandbox.zygote`), one per exercise, each in a
   throw-away folder with only the assignment's ``files/``;
5. **score** (:func:`_scored_notebook`): the judge's outputs become the test
   cells' outputs, scored with nbgrader's ``determine_grade``; all outputs of
   the submission together are capped at :data:`OUTPUT_CHARS` characters;
6. **feedback**: the page, hidden-test code stripped and student content
   made inert (:func:`autograder.reporting.feedback.render_feedback`).

The autograded notebook and the feedback page come back as strings in the
row (:class:`autograder.reporting.report.GradeRow`). Nothing is written to the course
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
import json
import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import nbformat
from nbformat import NotebookNode

from autograder.judge.messages import CellRecord, JobCell, JudgeJob, JudgeVerdict
from autograder.notebook import notebooks as nbs
from autograder.notebook.nbview import NotebookView, view
from autograder.reporting.report import FAILED, GRADED, GradeRow, by_exercise, failed_row
from autograder.sandbox.wire import ChannelClosed, receive, send
from autograder.sandbox.zygote import Limits, describe_exit
from course_lib._allow import ALLOW_FILE

__all__ = [
    "GRADED",
    "FAILED",
    "Limits",
    "SubmissionResult",
    "SubmissionTask",
    "grade_one",
    "warm_up",
]

#: Seconds one student cell (top-level code) may run before it is interrupted.
STUDENT_CELL_SECONDS = 60.0

#: Characters of output (all cells of one submission together) kept in the
#: autograded notebook and the feedback; the rest is replaced by a note.
OUTPUT_CHARS = 2_000_000
#: Characters of one test cell's printed output kept (the judge's messages).
TEST_OUTPUT_CHARS = 50_000

#: The worker's result is the row itself, carrying the autograded notebook
#: and the feedback page (:class:`autograder.reporting.report.GradeRow`).
SubmissionResult = GradeRow


@dataclass(frozen=True)
class SubmissionTask:
    """One submission to grade (fields from :func:`autograder.grading.submissions.collect`)."""

    assignment: str
    student: str
    notebook: Path | None
    problem: str | None
    root: Path
    limits: Limits = Limits()
    late: bool = False
    origin: str = ""
    #: render the feedback page (QA gradings, which only read the scores, skip it)
    feedback: bool = True
    #: QA only (:mod:`autograder.qa.rounds`): grade only these exercises; the test cells of
    #: the others are not run and score ``None`` ("not graded", never 0 points). ``None``:
    #: every exercise, as every grading of a student (``course-kit grade``, the submission
    #: service) does: those never set it, and a subset grading renders no feedback page.
    exercises: frozenset[str] | None = None

    def __post_init__(self) -> None:
        if self.exercises is not None and self.feedback:
            raise ValueError(
                "grading a subset of the exercises is for QA only: it renders no feedback "
                "(SubmissionTask(exercises=..., feedback=False))"
            )


# --------------------------------------------------------------------------- #
# the assignment, read once per process                                       #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class _Assignment:
    """One assignment as grading needs it: the master copy and the built release, read once.

    Everything a grading asks of the release (its cells, points, allow-lists) is
    read here, so that no step of :func:`_grade` re-derives it from the notebooks.

    Attributes:
        name: the assignment.
        master: the master copy (solutions, hidden tests).
        release: the committed student release ``assignments/<a>/<a>.ipynb``.
        cells: the release's cells (:func:`autograder.notebook.nbview.view`).
        maxima: points per exercise of the release.
        points: ``{grade_id: points}`` of the release's grade cells (a failed row's cells).
        sources: ``{grade_id: source}`` of the release (an unchanged written answer scores 0).
        files: the assignment's ``files/`` folder, or None.
        preload: the modules the master's locked cells import (those importable here).
        allow: ``{exercise: allow-list}``, from the release's ``allow_lists.json``.
        fingerprints: the mistake fingerprints (the judge's side only), or None.
        key: modification times of the master and the release (the cache's key).
    """

    name: str
    master: NotebookNode
    release: NotebookNode
    cells: NotebookView
    maxima: dict[str, float]
    points: dict[str, float]
    sources: dict[str, str]
    files: Path | None
    preload: tuple[str, ...]
    allow: dict[str, tuple[str, ...]]
    fingerprints: Path | None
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
    cells = view(release)
    setup = [c.source for c in view(master).of_kind("locked") if c.cell_type == "code"]
    files = layout.files(assignment)
    fingerprints = layout.solutions / assignment / "fingerprints.json"
    data = _Assignment(
        name=assignment,
        master=master,
        release=release,
        cells=cells,
        maxima=cells.max_points(),
        points={c.grade_id: c.points for c in cells.grade_cells() if c.grade_id is not None},
        sources={c.grade_id: c.source for c in cells.cells if c.grade_id},
        files=files if files.is_dir() else None,
        preload=tuple(_importable(_imports(setup))),
        allow=_allow_lists(master, release_path.parent / ALLOW_FILE),
        fingerprints=fingerprints if fingerprints.is_file() else None,
        key=key,
    )
    _ASSIGNMENTS[(str(root), assignment)] = data
    return data


def _imports(sources: Sequence[str]) -> list[str]:
    """The modules some cells import (of the master's setup: the zygote imports them once)."""
    preload: list[str] = []
    for source in sources:
        try:
            tree = ast.parse(source)
        except SyntaxError:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                preload += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                preload.append(node.module)
                preload += [f"{node.module}.{a.name}" for a in node.names]
    return list(dict.fromkeys(preload))


def _allow_lists(master: NotebookNode, shipped: Path | None = None) -> dict[str, tuple[str, ...]]:
    """``{exercise: allow-list}`` the judge grades with: the release's ``allow_lists.json``.

    Taken from the release built from the master (``shipped``), never from the
    submission, whose metadata the student controls. Without the file (a release
    built by an older kit, or ``shipped`` not given) the same table comes from
    the master, as the build writes it (:func:`autograder.notebook.notebooks.allow_lists`).
    """
    try:
        if shipped is None:
            raise OSError("no release given")
        table = json.loads(shipped.read_text(encoding="utf-8"))["allow"]
    except (OSError, ValueError, KeyError, TypeError):
        table = nbs.allow_lists(master)
    return {str(e): tuple(str(n) for n in names) for e, names in table.items()}


def _importable(names: Sequence[str]) -> list[str]:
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
    from autograder.paths import REPO_ROOT, discover_assignments
    from autograder.sandbox import zygote as sandbox

    root = Path(root or REPO_ROOT)
    preload: list[str] = []
    for name in discover_assignments(root):
        try:
            preload += _load_assignment(root, name).preload
        except Exception:  # noqa: BLE001  (an assignment without a release yet)
            continue
    sandbox.zygote(list(dict.fromkeys(preload)))


# --------------------------------------------------------------------------- #
# grading                                                                     #
# --------------------------------------------------------------------------- #
def grade_one(task: SubmissionTask, *, workdir: Path | None = None) -> GradeRow:
    """Grade one submission in throw-away sandboxes; never raises for the submission's sake.

    Args:
        task: what to grade (see :class:`SubmissionTask`).
        workdir: a scratch folder to use (and leave behind); default: a temporary one.

    Returns:
        A :class:`~autograder.reporting.report.GradeRow` (``status`` ``"graded"`` or
        ``"failed to grade"``) with the autograded notebook and the feedback page.
    """
    start = time.perf_counter()
    own = workdir is None
    scratch = (
        Path(tempfile.mkdtemp(prefix="course-kit-grade-")) if workdir is None else Path(workdir)
    )
    try:
        result = _grade(task, scratch)
    except Exception as exc:  # noqa: BLE001  (a row, never an exception)
        result = _failed(task, f"internal error: {type(exc).__name__}: {exc}", None)
    finally:
        if own:
            shutil.rmtree(scratch, ignore_errors=True)
    return _with(result, seconds=round(time.perf_counter() - start, 3))


def _with(result: GradeRow, **changes) -> GradeRow:
    from dataclasses import replace

    return replace(result, **changes)


def _failed(task: SubmissionTask, reason: str, data: _Assignment | None) -> GradeRow:
    """The failed row of ``task``: every grade cell of the release with score ``None``."""
    if data is None:
        try:
            data = _load_assignment(Path(task.root), task.assignment)
        except Exception:  # noqa: BLE001
            data = None
    return failed_row(
        task.student,
        task.assignment,
        reason,
        cells=data.points if data is not None else {},
        max_exercises=data.maxima if data is not None else None,
        origin=task.origin,
        late=task.late,
    )


def _job_cells(cells: NotebookView) -> tuple[tuple[JobCell, ...], ...]:
    """(setup, student, test) cells of a notebook in grading form, as the judge takes them.

    ``count`` is the cell's execution count in the autograded notebook, so
    that a traceback names the cell as the student sees it (``Cell In[29]``).
    """
    setup: list[JobCell] = []
    student: list[JobCell] = []
    tests: list[JobCell] = []
    for c in cells.code():
        if c.kind == "test":
            tests.append(
                JobCell(c.index, c.source, "test", c.count, c.grade_id or "", c.exercise or "")
            )
        elif c.kind == "locked":
            setup.append(JobCell(c.index, c.source, "setup"))
            student.append(JobCell(c.index, c.source, "setup", c.count))
        else:
            student.append(JobCell(c.index, c.source, "student", c.count))
    return tuple(setup), tuple(student), tuple(tests)


def _grade(task: SubmissionTask, scratch: Path) -> GradeRow:
    from autograder.grading import flags as flagging
    from autograder.grading.submissions import SubmissionError, load_submission, prepare
    from autograder.notebook.execution import grading_form
    from autograder.sandbox import zygote as sandbox

    data = _load_assignment(Path(task.root), task.assignment)
    if task.problem is not None or task.notebook is None:
        return _failed(task, task.problem or "no notebook", data)
    try:
        loaded = load_submission(task.notebook)  # 1. load
        prepared = prepare(loaded.nb, data.release)  # 2. prepare
    except SubmissionError as exc:
        return _failed(task, str(exc), data)
    notes = loaded.notes + prepared.notes + (["marked late by the LMS"] if task.late else [])
    ready = grading_form(prepared.nb, data.release, data.master)  # 3. grading form
    cells = view(ready)
    setup, student, tests = _job_cells(cells)
    verdict = _run(task, data, setup, student, tests, scratch)  # 4. run
    if isinstance(verdict, str):
        return _failed(task, verdict, data)
    nb, scores, messages, pending, cut = _scored_notebook(  # 5. score
        ready, cells, data.sources, verdict
    )
    if task.exercises is not None:
        skipped = sorted(
            {c.exercise or "" for c in cells.code() if c.kind == "test"} - set(task.exercises)
        )
        if skipped:
            notes.append(f"not graded (QA grades a subset of the exercises): {', '.join(skipped)}")
    exercises, maxima = by_exercise(scores)
    for e, m in data.maxima.items():
        maxima.setdefault(e, m)
        exercises.setdefault(e, 0.0)

    for ex, deaths in verdict.deaths.items():
        notes.append(f"{ex}: the sandbox ended ({deaths[0]})")
    for index, why in verdict.bad_cells.items():
        notes.append(f"cell {index} skipped in later runs ({why})")
    if cut:
        notes.append(f"outputs cut after {OUTPUT_CHARS:,} characters in total")
    if pending:
        notes.append(f"{pending:g} points await manual grading")

    student_sources = [(c.index, c.source) for c in student if c.kind == "student"]
    flags = (
        flagging.static_flags(student_sources)
        + list(verdict.near_copies)
        + list(verdict.observed)
        + [f"self-reported at run time: {e}" for e in verdict.events]
    )
    feedback = ""
    try:
        if task.feedback:
            feedback = feedback_html(nb, task, scores)  # 6. feedback
    except Exception as exc:  # noqa: BLE001
        notes.append(f"feedback not generated: {type(exc).__name__}: {exc}")
    return GradeRow(
        student_id=task.student,
        assignment=task.assignment,
        status=GRADED,
        reason="; ".join(notes),
        cells=scores,
        exercises=exercises,
        max_exercises=maxima,
        flags=tuple(dict.fromkeys(flags)),
        exercise_seconds=verdict.exercise_seconds,
        messages=messages,
        autograded_ipynb=nbformat.writes(nb),
        feedback_html=feedback,
        pending_manual=pending,
        notes=tuple(notes),
        isolation=sandbox.isolation_summary(),
        origin=task.origin,
        late=task.late,
    )


def _run(
    task: SubmissionTask,
    data: _Assignment,
    setup: tuple[JobCell, ...],
    student: tuple[JobCell, ...],
    tests: tuple[JobCell, ...],
    scratch: Path,
) -> JudgeVerdict | str:
    """Have the submission judged: the judge's verdict, or why it could not be had."""
    from autograder.judge.trusted import judge_entry  # the trusted judge's process
    from autograder.sandbox import zygote as sandbox

    limits = task.limits
    trusted_dir, files_dir = scratch / "trusted", scratch / "files"
    for d in (trusted_dir, files_dir):
        shutil.rmtree(d, ignore_errors=True)
        if data.files is not None:
            shutil.copytree(data.files, d)
        else:
            d.mkdir(parents=True)
    if data.fingerprints is not None:  # mistake fingerprints, hidden cases too: the judge's only
        shutil.copyfile(data.fingerprints, trusted_dir / "fingerprints.json")
    (scratch / "sandboxes").mkdir(exist_ok=True)
    z = sandbox.zygote(data.preload)
    job = JudgeJob(
        setup_cells=setup,
        student_cells=student,
        test_cells=tests,
        limits=limits,
        zygote=z.path,
        files=str(files_dir),
        scratch=str(scratch / "sandboxes"),
        cell_timeout=min(STUDENT_CELL_SECONDS, limits.wall_seconds),
        allow=data.allow,
        reflib_cache=os.environ.get("COURSE_KIT_REFLIB"),
        exercises=None if task.exercises is None else tuple(sorted(task.exercises)),
    )
    judge = z.spawn(
        judge_entry,
        {},
        kind="trusted",
        limits=limits,
        workdir=str(trusted_dir),
        wall=limits.wall_seconds + 120,
    )
    try:
        send(judge.chan, job)
        judge.chan.settimeout(None)  # the keeper ends the judge at its wall clock (load-scaled)
        verdict, _ = receive(judge.chan, JudgeVerdict)
    except (ChannelClosed, OSError, ValueError) as exc:  # MessageError is a ValueError
        judge.kill("no answer")
        status = judge.wait(10)
        detail = judge.stderr.strip().splitlines()[-3:]
        return (
            f"internal error: the judge failed ({describe_exit(status)}; "
            f"{type(exc).__name__}: {exc}) {' '.join(detail)}"
        )
    judge.wait(10)
    return verdict


def _stream(text: str) -> NotebookNode:
    return nbformat.v4.new_output("stream", name="stdout", text=text)


class _OutputBudget:
    """What is left of a submission's :data:`OUTPUT_CHARS` (student outputs count first).

    The judge's outputs of test cells are the evidence of a score and are
    always kept (their text capped at :data:`TEST_OUTPUT_CHARS` per cell);
    a student cell's printed text and error are cut once the budget is spent.
    """

    def __init__(self, total: int) -> None:
        self.left = total
        self.cut = False

    def take(self, text: str) -> str:
        if len(text) <= self.left:
            self.left -= len(text)
            return text
        kept, self.left = text[: max(self.left, 0)], 0
        self.cut = True
        return kept + (
            f"\n[output cut: this submission's outputs exceed {OUTPUT_CHARS:,} "
            "characters in total]\n"
        )


def _capped(text: str, limit: int) -> str:
    if len(text) <= limit:
        return text
    return text[:limit] + f"\n[... {len(text) - limit:,} more characters not shown]\n"


def _test_outputs(raw: Sequence[dict], count: int) -> list[NotebookNode]:
    """The judge's outputs of one test cell, text capped (types and scores unchanged)."""
    outputs = [nbformat.from_dict(o) for o in raw]
    for o in outputs:
        if o.output_type == "execute_result":
            o.execution_count = count
        elif o.output_type == "stream":
            o.text = _capped(
                "".join(o.text) if isinstance(o.text, list) else o.text, TEST_OUTPUT_CHARS
            )
        elif o.output_type == "error":
            o.evalue = _capped(str(o.get("evalue", "")), TEST_OUTPUT_CHARS)
            o.traceback = [_capped(str(t), TEST_OUTPUT_CHARS) for t in o.get("traceback", [])]
    return outputs


def _student_outputs(rec: CellRecord, budget: _OutputBudget) -> list[NotebookNode]:
    """A student cell's outputs from the sandbox's record, within the submission's budget."""
    outputs = []
    if rec.skipped:
        outputs.append(
            _stream("[not run again: this cell hung or ended the process in an earlier run]\n")
        )
    if rec.stdout:
        outputs.append(_stream(budget.take(rec.stdout)))
    if rec.error is not None:
        ename = rec.error.ename[:200]
        evalue = budget.take(rec.error.evalue)
        outputs.append(
            nbformat.v4.new_output(
                "error", ename=ename, evalue=evalue, traceback=[f"{ename}: {evalue}"]
            )
        )
    return outputs


def _scored_notebook(
    ready: NotebookNode, cells: NotebookView, release_src: dict[str, str], verdict: JudgeVerdict
):
    """The autograded notebook (judge outputs in the test cells) and its scores.

    Returns:
        ``(notebook, {grade_id: (score, max)}, messages, pending manual points,
        whether outputs were cut)``.
    """
    from nbgrader.utils import determine_grade

    nb = copy.deepcopy(ready)
    tests = verdict.test_outputs
    students = verdict.student_outputs
    secs = verdict.cell_seconds
    budget = _OutputBudget(OUTPUT_CHARS)
    scores: dict[str, tuple[float | None, float]] = {}
    messages: dict[str, list[str]] = {}
    pending = 0.0
    for c, cell in zip(cells.cells, nb.cells, strict=True):
        key = c.index
        if c.cell_type == "code":
            cell.execution_count = c.count
            outputs = []
            if key in tests:
                outputs = _test_outputs(tests[key], c.count)
                if key in secs and secs[key][0] > 0:
                    spent, allowed = secs[key]
                    budget_text = f" of this cell's {allowed:g} s budget" if allowed else ""
                    outputs.append(
                        _stream(f"[compute time of your code: {spent:.2f} s{budget_text}]\n")
                    )
            elif key in students:
                outputs = _student_outputs(students[key], budget)
            cell.outputs = outputs
        if c.grade_id is None:  # (submissions are checked: every graded cell has a grade id)
            continue
        if c.kind == "manual":  # a written answer: 0 if unchanged, else a TA grades it
            unchanged = c.source.strip() == release_src.get(c.grade_id, "").strip()
            scores[c.grade_id] = (0.0 if unchanged else None, c.points)
            pending += 0.0 if unchanged else c.points
        elif c.kind == "test" and key not in tests:  # not run (QA grading a subset)
            cell.outputs = [_stream("[not graded: this grading ran only some exercises]\n")]
            scores[c.grade_id] = (None, float(c.points))
        elif c.kind == "test":
            score, top = determine_grade(cell)
            scores[c.grade_id] = (None if score is None else float(score), float(top))
            if score is not None and score < top:
                messages[c.grade_id] = _failure_lines(cell)
    return nb, scores, messages, pending, budget.cut


def _failure_lines(cell: NotebookNode) -> list[str]:
    """What the student reads about a lost point: FAILED lines, 0-point reasons, errors."""

    def wanted(line: str) -> bool:
        return line.startswith(("Diagnosis:", "FAILED ", "0 points:", "not run:"))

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


def feedback_html(
    nb: NotebookNode, task: SubmissionTask, cells: dict[str, tuple[float | None, float]]
) -> str:
    """The feedback page of the scored notebook (:func:`.feedback.render_feedback`)."""
    from autograder.reporting.feedback import render_feedback

    return render_feedback(nb, task.assignment, task.student, cells)
