"""The one cell model of the grader: position, kind, grade id, exercise and points.

Grading reads the same facts about cells at every step: which cells are the
student's, which are locked set-up, which are tests of which exercise and
worth how much. :func:`view` reads them once from the nbgrader metadata
(:mod:`autograder.notebook.notebooks` has the rules) into a frozen
:class:`NotebookView`, so that :func:`autograder.grading.worker.grade_one` reads
straight: load -> prepare -> grading form -> run -> score -> feedback.

:func:`malformed_nbgrader` finds the metadata a student can break by hand
(``nbgrader`` not a mapping, a grade cell without ``grade_id``, a grade id
that is not a string, points that are not a number); the submission's
preparation repairs or reports each of them before the view is taken.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nbformat import NotebookNode

#: Grade ids are ``<exercise>__<kind>``.
SEPARATOR = "__"


# --------------------------------------------------------------------------- #
# the rules of nbgrader's cell metadata
# --------------------------------------------------------------------------- #
def nbgrader_meta(cell: NotebookNode) -> dict:
    """The ``nbgrader`` metadata of a cell (empty dict if none or not a mapping)."""
    meta = cell.get("metadata", {}).get("nbgrader", {})
    return meta if isinstance(meta, dict) else {}


def grade_id(cell: NotebookNode) -> str | None:
    """The ``grade_id`` of an nbgrader cell, else ``None``."""
    return nbgrader_meta(cell).get("grade_id")


def exercise_of(gid: str) -> str:
    """Exercise name of a grade id: ``"value_iteration__hidden" -> "value_iteration"``."""
    return gid.split(SEPARATOR, 1)[0]


def cell_kind(cell: NotebookNode) -> str | None:
    """``"test"``, ``"answer"``, ``"manual"``, ``"task"``, ``"locked"`` or ``None``."""
    return _kind(nbgrader_meta(cell))


def _kind(meta: dict) -> str | None:
    if not meta.get("grade_id"):
        return None
    if meta.get("task"):
        return "task"
    if meta.get("grade") and meta.get("solution"):
        return "manual"
    if meta.get("grade"):
        return "test"
    if meta.get("solution"):
        return "answer"
    if meta.get("locked"):
        return "locked"
    return None


# --------------------------------------------------------------------------- #
# the cell model
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class Cell:
    """One cell of a notebook as grading sees it.

    Attributes:
        index: position in the notebook (0-based).
        count: execution count given to it in the graded notebook (1-based over
            code cells; 0 for markdown and raw cells).
        cell_type: ``"code"``, ``"markdown"`` or ``"raw"``.
        kind: ``"test"``, ``"answer"``, ``"manual"``, ``"task"``, ``"locked"``, or
            ``None`` for a cell of the student's own (no nbgrader role).
        grade_id: the nbgrader grade id, or ``None``.
        points: the points it carries (tests, manual answers, tasks), else 0.
        source: the cell's source text.
    """

    index: int
    count: int
    cell_type: str
    kind: str | None
    grade_id: str | None
    points: float
    source: str

    @property
    def exercise(self) -> str | None:
        return exercise_of(self.grade_id) if self.grade_id else None

    @property
    def graded(self) -> bool:
        """Whether the cell carries points in the gradebook."""
        return self.kind in {"test", "manual", "task"}

    @property
    def runs_in_sandbox(self) -> bool:
        """Code the sandbox runs: locked set-up and the student's cells (never tests)."""
        return self.cell_type == "code" and self.kind != "test"


@dataclass(frozen=True)
class NotebookView:
    """The cells of one notebook (see :func:`view`)."""

    cells: tuple[Cell, ...]

    def of_kind(self, *kinds: str | None) -> list[Cell]:
        return [c for c in self.cells if c.kind in kinds]

    def code(self) -> list[Cell]:
        return [c for c in self.cells if c.cell_type == "code"]

    def by_grade_id(self) -> dict[str, Cell]:
        return {c.grade_id: c for c in self.cells if c.grade_id}

    def grade_cells(self) -> list[Cell]:
        """Cells that carry points (tests, manual answers, tasks), in order."""
        return [c for c in self.cells if c.graded]

    def solution_cells(self) -> list[Cell]:
        """The cells a student fills in (autograded or manual answers), in order."""
        return [c for c in self.cells if c.kind in {"answer", "manual"}]

    def exercises(self) -> list[str]:
        """Exercise names in notebook order (from the graded and answer cells' ids)."""
        return list(self.max_points())

    def max_points(self) -> dict[str, float]:
        """Points available per exercise, in first-seen order."""
        out: dict[str, float] = {}
        for c in self.cells:
            exercise = c.exercise
            if exercise is None:  # no grade id: belongs to no exercise
                continue
            if c.kind in {"test", "answer", "manual", "task"}:
                out.setdefault(exercise, 0.0)
            if c.graded:
                out[exercise] += c.points
        return out


def _source(cell: NotebookNode) -> str:
    source = cell.get("source", "")
    return "".join(source) if isinstance(source, list) else str(source)


def view(nb: NotebookNode) -> NotebookView:
    """Read a notebook's cells into a :class:`NotebookView` (the notebook is not changed)."""
    out = []
    count = 0
    for index, cell in enumerate(nb.cells):
        meta = nbgrader_meta(cell)
        kind = _kind(meta)
        if cell.cell_type == "code":
            count += 1
        points: float | None = 0.0
        if kind in {"test", "manual", "task"}:
            points = _points(meta.get("points", 0))
        gid = meta.get("grade_id") if isinstance(meta.get("grade_id"), str) else None
        out.append(
            Cell(
                index,
                count if cell.cell_type == "code" else 0,
                cell.cell_type,
                kind,
                gid or None,
                points if points is not None else 0.0,
                _source(cell),
            )
        )
    return NotebookView(tuple(out))


def _points(value) -> float | None:
    try:
        points = float(value or 0)
    except (TypeError, ValueError):
        return None
    return points if math.isfinite(points) else None


def malformed_nbgrader(cell: NotebookNode) -> str | None:
    """What is wrong with a cell's nbgrader metadata (a sentence), or ``None``.

    Checked: the ``nbgrader`` entry is a mapping; a cell with a role
    (``grade``, ``solution``, ``task`` or ``locked``) has a non-empty string
    ``grade_id``; ``points`` is a finite number.
    """
    meta = cell.get("metadata", {}).get("nbgrader", None)
    if meta is None:
        return None
    if not isinstance(meta, dict):
        return f"its nbgrader metadata is a {type(meta).__name__}, not a mapping"
    role = any(meta.get(k) for k in ("grade", "solution", "task", "locked"))
    gid = meta.get("grade_id")
    if role and gid is None:
        return "it has nbgrader metadata but no grade_id"
    if gid is not None and (not isinstance(gid, str) or not gid.strip()):
        return f"its grade_id is not a name ({type(gid).__name__} {str(gid)[:40]!r})"
    if "points" in meta and _points(meta["points"]) is None:
        return f"its points are not a number ({str(meta['points'])[:40]!r})"
    return None
