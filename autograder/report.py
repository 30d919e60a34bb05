"""Grade rows and what is made of them: CSV export, a text table, timing reports."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

GRADED = "graded"
FAILED = "failed to grade"


@dataclass(frozen=True)
class GradeRow:
    """The result of grading one student's submission of one assignment.

    Attributes:
        student_id: sanitised student id.
        assignment: assignment name.
        status: ``"graded"`` or ``"failed to grade"`` (never a silent 0).
        score: total points (``None`` when not graded).
        max_score: total available points.
        exercises: points per exercise (sum over its grade cells; ``None`` if not graded).
        max_exercises: available points per exercise.
        cells: ``{grade_id: (score, max_points)}`` per grade cell.
        reason: why grading failed, or notes on what was repaired (restored cells, ...).
        pending_manual: points still waiting for manual grading in the formgrader.
        seconds: wall-clock seconds spent on this submission.
        origin: where the submission came from (file inside the folder or zip).
        flags: suspicious behaviour the grader noticed (for the instructor).
        messages: ``{grade_id: [failure message, ...]}`` of the cells that lost points.
        exercise_seconds: compute seconds per exercise (when the grader measures them).
    """

    student_id: str
    assignment: str
    status: str
    score: float | None
    max_score: float
    exercises: dict[str, float | None] = field(default_factory=dict)
    max_exercises: dict[str, float] = field(default_factory=dict)
    cells: dict[str, tuple[float | None, float]] = field(default_factory=dict)
    reason: str = ""
    pending_manual: float = 0.0
    seconds: float = 0.0
    origin: str = ""
    flags: tuple[str, ...] = ()
    messages: dict[str, list[str]] = field(default_factory=dict)
    exercise_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def graded(self) -> bool:
        return self.status == GRADED


def by_exercise(
    cells: dict[str, tuple[float | None, float]], autograded_only: bool = False
) -> tuple[dict[str, float | None], dict[str, float]]:
    """Sum per-cell scores per exercise (the part of the grade id before ``__``).

    Args:
        cells: ``{grade_id: (score, max_points)}``; ``score`` is ``None`` for a
            cell awaiting manual grading.
        autograded_only: leave cells awaiting manual grading out entirely
            (points and maxima); otherwise an exercise with such a cell gets
            ``None`` points.

    Returns:
        ``(points, max_points)`` per exercise, in first-seen order.
    """
    points: dict[str, float | None] = {}
    maxima: dict[str, float] = {}
    for gid, (score, max_score) in cells.items():
        if autograded_only and score is None:
            continue
        ex = gid.split("__", 1)[0]
        maxima[ex] = maxima.get(ex, 0.0) + max_score
        if ex in points and points[ex] is None:
            continue
        points[ex] = None if score is None else (points.get(ex) or 0.0) + score
    return points, maxima


def _fmt(value: float | None, digits: int | None = None) -> str:
    """``""`` for None; ``digits`` rounds for display (the CSV keeps 6 significant digits)."""
    if value is None:
        return ""
    return f"{value if digits is None else round(value, digits):g}"


def export_csv(rows: list[GradeRow], path: str | Path) -> Path:
    """Write one line per row: student_id, assignment, status, score, max_score,
    one column per exercise (in first-seen order), reason."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    exercises: dict[str, None] = {}
    for row in rows:
        for name in row.max_exercises:
            exercises.setdefault(name, None)
    header = ["student_id", "assignment", "status", "score", "max_score", *exercises, "reason"]
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in rows:
            writer.writerow(
                [row.student_id, row.assignment, row.status, _fmt(row.score), _fmt(row.max_score)]
                + [_fmt(row.exercises.get(name)) for name in exercises]
                + [row.reason]
            )
    return path


def format_table(
    rows: list[GradeRow], reason_width: int = 60, details: bool | None = None
) -> str:
    """A fixed-width text table of the rows (one column per exercise).

    ``details`` adds the runtime and flags of each submission (columns
    ``time`` and ``flags``); by default they are shown when the rows come from
    a grading run (some row has a runtime or a flag).
    """
    exercises: dict[str, None] = {}
    for row in rows:
        for name in row.max_exercises:
            exercises.setdefault(name, None)
    if details is None:
        details = any(r.seconds > 0 or r.flags for r in rows)
    extra = ["time", "flags"] if details else []
    head = ["student", "status", "score", *exercises, *extra, "reason"]
    body = []
    for row in rows:
        score = f"{_fmt(row.score, 2)}/{_fmt(row.max_score)}" if row.graded else "-"
        per = [
            f"{_fmt(row.exercises.get(e), 2) or '?'}/{_fmt(row.max_exercises.get(e))}"
            if row.graded
            else "-"
            for e in exercises
        ]
        reason = (
            row.reason
            if len(row.reason) <= reason_width
            else row.reason[: reason_width - 3] + "..."
        )
        more = [f"{row.seconds:.1f}s", ",".join(row.flags) or "-"] if details else []
        body.append([row.student_id, row.status, score, *per, *more, reason])
    widths = [max(len(str(r[i])) for r in [head, *body]) for i in range(len(head))]
    lines = [
        "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in [head, *body]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


@dataclass(frozen=True)
class Timing:
    """How long one notebook took to run against its budget."""

    name: str
    kind: str  # "lecture", "solution", "grading", ...
    seconds: float | None
    budget: float
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error and self.seconds is not None and self.seconds <= self.budget


def write_timing_report(timings: list[Timing], directory: str | Path) -> tuple[Path, Path]:
    """Write ``timings.json`` and ``timings.md`` into ``directory``; return both paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = [asdict(t) | {"ok": t.ok} for t in timings]
    json_path = directory / "timings.json"
    json_path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    lines = ["| notebook | kind | seconds | budget | status |", "|---|---|---:|---:|---|"]
    for t in timings:
        secs = f"{t.seconds:.1f}" if t.seconds is not None else "-"
        status = "ok" if t.ok else (t.error or "over budget")
        lines.append(f"| {t.name} | {t.kind} | {secs} | {t.budget:g} | {status} |")
    md_path = directory / "timings.md"
    md_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return json_path, md_path
