"""An exercise declared once: the table at the top of a master copy, and what is written from it.

A master copy declares its exercises in one table, in its jupytext header (the
header's ``course_kit`` metadata; :func:`autograder.notebook.notebooks.read_source`
drops it, so no notebook carries it)::

    # ---
    # jupyter:
    #   kernelspec: {display_name: Python 3, language: python, name: python3}
    #   jupytext: {formats: "py:percent"}
    #   course_kit:
    #     exercises: |
    #       exercise        | title            | lecture  | stars | minutes | points | part
    #       bt_probability  | Bradley-Terry... | (M2-3.1) | ★     | 10      | 1 + 4  |
    #       q_iia           | which model when?| (M2-3.3) | ★     | 5       | 2      |
    #       trex_loss       | the T-REX loss   | (M3x-1.2)| ★★    | 15      | 1 + 5  | advanced
    # ---

One row per exercise, in the order of the intro table. ``points`` is ``visible +
hidden`` for a graded function (it has a ``__solution`` cell), the hidden cell's
points for a multiple-choice question (``__answer``) and the written cell's points
for a written answer (``__written``). ``part`` is empty or ``advanced``.

From it :func:`render_master` writes, in the master copy, every line that restates
it: the intro table of ``assignment__intro``; each exercise's header line
(``## Exercise 3 — ties: `davidson_probabilities` ★★ (about 20 min, 9 points)``,
numbered per kind in the table's order); ``points=N`` on the visible, hidden and
written markers; the ``points=`` (and a question's ``title="Question N ...``) of the
test cell's ``grading.Report("<exercise>", ...)`` or ``grading.multiple_choice(...)``;
the ``**Rubric** (N points)`` line of a written answer. A new exercise may be written
without any of them (an intro cell without header line, ``# %% f__visible``,
``grading.Report("f")``): the build adds them. :func:`render_notes` writes
the points sentence of ``docs/instructor/<module>.md`` (``(100 points: 89
autograded, ...)``) and the points of every ``` `name` (N points``` mention there.

:func:`sync_declaration` (called by ``course-kit build`` before the release is
built) writes both files; with ``check=True`` it only compares and raises
:class:`~autograder.course.errors.SyncError` naming the first lines that differ.
What cannot be regenerated (points that do not add up to 100, a declared exercise
without its cells, a graded cell nobody declared, numbers out of the notebook's
order, rubric items that do not add up) raises
:class:`~autograder.course.errors.ReleaseError`, in both modes.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, replace
from pathlib import Path

from autograder.course.errors import ReleaseError, SyncError
from autograder.paths import REPO_ROOT, Layout

#: Points of every assignment.
TOTAL_POINTS = 100
#: Columns of the declaration (``part`` may be left out).
COLUMNS = ("exercise", "title", "lecture", "stars", "minutes", "points", "part")
#: The cells each kind of exercise has (the kind is read from them).
CELLS = {
    "function": ("intro", "solution", "visible", "hidden"),
    "question": ("intro", "answer", "hidden"),
    "written": ("intro", "written"),
}
#: The graded cells of each kind, in the order of the ``points`` column.
GRADED = {"function": ("visible", "hidden"), "question": ("hidden",), "written": ("written",)}
ADVANCED_NOTE = " (advanced, optional in the session)"
TABLE_HEAD = (
    "# | # | function | lecture | difficulty | time | points |",
    "# |---|---|---|---|---|---|",
)

_MARKER = re.compile(
    r"^# %%(?P<md> \[markdown\])? (?P<ex>[a-z][a-z0-9_]*?)__(?P<kind>[a-z][a-z0-9_]*)(?P<opts>.*)$"
)
_HEADER = re.compile(r"^# ## (Exercise|Question|Written answer)\b")
_RUBRIC = re.compile(r"^(# \*\*Rubric\*\* \()(\d+(?:\.\d+)?)( points?\))")
_RUBRIC_ITEM = re.compile(r"^# \* (\d+(?:\.\d+)?) points?:")
_SCORING = re.compile(
    r'grading\.(?P<fn>Report|multiple_choice)\(\s*"(?P<ex>\w+)"(?P<args>(?:[^()]|\([^()]*\))*)\)'
)


@dataclass(frozen=True)
class Exercise:
    """One row of the declaration, with the kind and number the master gives it."""

    name: str
    title: str
    lecture: str
    stars: int
    minutes: int
    points: tuple[float, ...]
    advanced: bool
    line: int  # of its row in the master (1-based), for messages
    kind: str = ""  # "function", "question" or "written" (from the master's cells)
    number: int = 0  # within its kind, in the order of the declaration

    @property
    def total(self) -> float:
        return sum(self.points)

    @property
    def label(self) -> str:
        """The intro table's ``#`` column: ``7``, ``Q1``, ``W2``."""
        return {"function": "", "question": "Q", "written": "W"}[self.kind] + str(self.number)

    def header(self) -> str:
        """The exercise's header line in its ``__intro`` cell."""
        tail = f"{'★' * self.stars} (about {self.minutes} min, {_points(self.total)})"
        if self.kind == "function":
            return f"# ## Exercise {self.number} — {self.title}: `{self.name}` {tail}"
        word = {"question": "Question", "written": "Written answer"}[self.kind]
        return f"# ## {word} {self.number} — {self.title} {tail}"

    def table_row(self) -> str:
        """The exercise's row of the intro table."""
        what = {
            "function": f"`{self.name}`",
            "question": self.title,
            "written": f"{self.title} (written)",
        }
        what_cell = what[self.kind] + (ADVANCED_NOTE if self.advanced else "")
        stars = "★" * self.stars
        return (
            f"# | {self.label} | {what_cell} | {self.lecture} | {stars} | "
            f"{self.minutes} min | {_num(self.total)} |"
        )


@dataclass
class _Cell:
    start: int  # index of the marker line
    end: int  # index after the cell's last line
    exercise: str
    kind: str


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _points(x: float) -> str:
    return f"{_num(x)} point{'' if x == 1 else 's'}"


# --------------------------------------------------------------------------- #
# reading the declaration
# --------------------------------------------------------------------------- #
def _declaration_lines(lines: list[str]) -> list[tuple[int, str]] | None:
    """``[(line index, row text)]`` of the ``exercises: |`` block of the header, or ``None``."""
    if not lines or lines[0] != "# ---":
        return None
    for i in range(1, len(lines)):
        if lines[i] == "# ---":
            return None
        key = re.match(r"^#( +)exercises: \|$", lines[i])
        if key:
            break
    else:
        return None
    indent = len(key.group(1))
    rows = []
    for j in range(i + 1, len(lines)):
        line = lines[j]
        body = line[1:]
        if line == "# ---" or not line.startswith("#"):
            break
        if body.strip() and len(body) - len(body.lstrip(" ")) <= indent:
            break
        if body.strip() and not body.strip().startswith("#"):
            rows.append((j, body.strip()))
    return rows


def read_declaration(text: str, shown: str = "master copy") -> list[Exercise] | None:
    """The exercises declared at the top of a master copy (``None``: it declares none).

    Raises:
        ReleaseError: a malformed row (the message names its line).
    """
    rows = _declaration_lines(text.splitlines())
    if rows is None:
        return None
    if not rows:
        raise ReleaseError(f"{shown}: the exercises table of the header is empty")
    (head_at, head), *rows = rows
    names = [c.strip() for c in head.strip("|").split("|")]
    if tuple(names) not in (COLUMNS, COLUMNS[:-1]):
        raise ReleaseError(
            f"{shown}, line {head_at + 1}: the exercises table starts with the columns "
            f"{' | '.join(COLUMNS)} (part may be left out), not {' | '.join(names)}"
        )
    exercises, seen = [], set()
    for at, row in rows:
        if set(row) <= set("|-: "):
            continue  # a separator row
        where = f"{shown}, line {at + 1}"
        values = [c.strip() for c in row.strip("|").split("|")]
        if len(values) > len(COLUMNS) or len(values) < len(COLUMNS) - 1:
            raise ReleaseError(f"{where}: {len(values)} columns, expected {len(names)}")
        ex = _exercise(dict(zip(COLUMNS, values + [""], strict=False)), at + 1, where)
        if ex.name in seen:
            raise ReleaseError(f"{where}: exercise {ex.name!r} declared twice")
        seen.add(ex.name)
        exercises.append(ex)
    return exercises


def _exercise(row: dict[str, str], line: int, where: str) -> Exercise:
    """One declaration row as an :class:`Exercise` (kind and number still unknown)."""
    name = row["exercise"]
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name) or "__" in name:
        raise ReleaseError(f"{where}: {name!r} is not an exercise name (a grade id's prefix)")
    stars = row["stars"]
    if stars not in ("★", "★★", "★★★"):
        raise ReleaseError(f"{where} ({name}): stars is ★, ★★ or ★★★, not {stars!r}")
    if not row["minutes"].isdigit() or int(row["minutes"]) == 0:
        raise ReleaseError(f"{where} ({name}): minutes is a whole number, not {row['minutes']!r}")
    try:
        points = tuple(float(p) for p in row["points"].split("+"))
    except ValueError:
        points = (-1.0,)
    if any(p < 0 for p in points) or len(points) > 2:
        raise ReleaseError(
            f"{where} ({name}): points is 'visible + hidden' (e.g. 2 + 7) or one number, "
            f"not {row['points']!r}"
        )
    if row["part"] not in ("", "advanced"):
        raise ReleaseError(f"{where} ({name}): part is empty or 'advanced', not {row['part']!r}")
    if not row["title"]:
        raise ReleaseError(f"{where} ({name}): the title is empty")
    return Exercise(
        name=name,
        title=row["title"],
        lecture=row["lecture"] or "—",
        stars=len(stars),
        minutes=int(row["minutes"]),
        points=points,
        advanced=row["part"] == "advanced",
        line=line,
    )


# --------------------------------------------------------------------------- #
# the master's cells
# --------------------------------------------------------------------------- #
def _cells(lines: list[str]) -> list[_Cell]:
    """The cells with a short ``<exercise>__<kind>`` marker, in order."""
    starts = [i for i, line in enumerate(lines) if line.startswith("# %%")] + [len(lines)]
    cells = []
    for start, end in zip(starts, starts[1:], strict=False):
        m = _MARKER.match(lines[start])
        if m:
            cells.append(_Cell(start, end, m.group("ex"), m.group("kind")))
    return cells


def _resolve(exercises: list[Exercise], cells: list[_Cell], shown: str) -> list[Exercise]:
    """Give each exercise its kind (from its cells) and number; check the cells match.

    Raises:
        ReleaseError: every problem at once (missing or undeclared cells, wrong points,
            numbers out of the notebook's order, a total other than 100).
    """
    problems = []
    by_ex: dict[str, list[str]] = {}
    first: dict[str, int] = {}
    for cell in cells:
        by_ex.setdefault(cell.exercise, []).append(cell.kind)
        first.setdefault(cell.exercise, cell.start)
    declared = {e.name for e in exercises}
    for ex, kinds in by_ex.items():
        graded = [k for k in kinds if k in ("visible", "hidden", "written")]
        if graded and ex not in declared:
            problems.append(
                f"the graded cell(s) {', '.join(f'{ex}__{k}' for k in graded)} belong to no "
                f"declared exercise: add a row for {ex!r} to the exercises table"
            )
    resolved, counts = [], {"function": 0, "question": 0, "written": 0}
    for e in exercises:
        kinds = by_ex.get(e.name, [])
        kind = (
            "function"
            if "solution" in kinds
            else "question"
            if "answer" in kinds
            else "written"
            if "written" in kinds
            else None
        )
        if kind is None:
            problems.append(
                f"line {e.line}: {e.name!r} has no __solution, __answer or __written cell"
            )
            continue
        missing = [k for k in CELLS[kind] if k not in kinds]
        twice = sorted({k for k in kinds if k in GRADED[kind] and kinds.count(k) > 1})
        if missing or twice:
            problems.append(
                f"{e.name} ({kind}) needs the cells {', '.join(CELLS[kind])}"
                + (f"; missing: {', '.join(missing)}" if missing else "")
                + (f"; more than one: {', '.join(twice)}" if twice else "")
            )
        if len(e.points) != len(GRADED[kind]):
            form = "visible + hidden, e.g. 2 + 7" if kind == "function" else "one number"
            problems.append(f"line {e.line}: the points of {e.name} ({kind}) are {form}")
        counts[kind] += 1
        resolved.append(replace(e, kind=kind, number=counts[kind]))
    for kind in counts:
        declared_order = [e.name for e in resolved if e.kind == kind]
        notebook_order = sorted(declared_order, key=lambda n: first[n])
        if declared_order != notebook_order:
            problems.append(
                f"the {kind} exercises are numbered in the table's order "
                f"({', '.join(declared_order)}) but the notebook has them in the order "
                f"{', '.join(notebook_order)}: reorder the rows"
            )
    total = sum(e.total for e in exercises)
    if total != TOTAL_POINTS:
        problems.append(
            f"the declared points add up to {_num(total)}, not {TOTAL_POINTS}: "
            + ", ".join(f"{e.name} {_num(e.total)}" for e in exercises)
        )
    if problems:
        raise ReleaseError(f"{shown}: " + "; ".join(problems))
    return resolved


# --------------------------------------------------------------------------- #
# writing the master
# --------------------------------------------------------------------------- #
def render_master(text: str, shown: str = "master copy") -> str:
    """``text`` with every line that restates the declaration written from it.

    A master without a declaration is returned unchanged.

    Raises:
        ReleaseError: the declaration and the cells cannot be reconciled.
    """
    rendered = _render(text, shown)
    return text if rendered is None else rendered[0]


def _render(text: str, shown: str) -> tuple[str, list[Exercise]] | None:
    """:func:`render_master` and the resolved exercises (``None``: no declaration)."""
    exercises = read_declaration(text, shown)
    if exercises is None:
        return None
    lines = text.splitlines()
    cells = _cells(lines)
    exercises = _resolve(exercises, cells, shown)
    problems: list[str] = []
    _write_table(lines, cells, exercises, problems)
    by_name = {e.name: e for e in exercises}
    found: list[str] = []
    for cell in reversed(cells):  # from the bottom: a line added to a cell moves no cell above
        e = by_name.get(cell.exercise)
        if e is not None:
            _write_cell(lines, cell, e, found)
    problems += found[::-1]
    if problems:
        raise ReleaseError(f"{shown}: " + "; ".join(problems))
    return "\n".join(lines) + ("\n" if text.endswith("\n") else ""), exercises


def _write_table(lines: list[str], cells: list[_Cell], exercises, problems: list[str]) -> None:
    """Replace the intro table of ``assignment__intro`` (in place)."""
    intro = next((c for c in cells if (c.exercise, c.kind) == ("assignment", "intro")), None)
    at = None
    if intro is not None:
        at = next((i for i in range(intro.start, intro.end) if lines[i] == TABLE_HEAD[0]), None)
    if at is None:
        problems.append(
            f"assignment__intro has no exercise table: add the line {TABLE_HEAD[0]!r} "
            "(the build writes the rows)"
        )
        return
    end = at + 1
    while end < len(lines) and lines[end].startswith("# |"):
        end += 1
    lines[at:end] = [*TABLE_HEAD, *(e.table_row() for e in exercises)]
    delta = len(exercises) + 2 - (end - at)
    for cell in cells:  # the cells after the table move with it
        if cell.start > at:
            cell.start, cell.end = cell.start + delta, cell.end + delta
    if intro is not None:
        intro.end += delta


def _write_cell(lines: list[str], cell: _Cell, e: Exercise, problems: list[str]) -> None:
    """Write the header, the marker's points and the scoring call of one cell (in place)."""
    if cell.kind == "intro":
        at = next((i for i in range(cell.start, cell.end) if _HEADER.match(lines[i])), None)
        if at is None:  # a new exercise: its header opens the cell
            lines[cell.start + 1 : cell.start + 1] = [e.header(), "#"]
        else:
            lines[at] = e.header()
        return
    graded = GRADED.get(e.kind, ())
    if cell.kind not in graded:
        return
    points = e.points[graded.index(cell.kind)] if len(e.points) == len(graded) else e.total
    m = _MARKER.match(lines[cell.start])
    assert m is not None  # _cells keeps only such markers
    opts = re.sub(r"\s*\bpoints=\S+", "", m.group("opts"))
    md = m.group("md") or ""
    lines[cell.start] = f"# %%{md} {e.name}__{cell.kind} points={_num(points)}{opts}"
    if cell.kind == "written":
        _write_rubric(lines, cell, e, points, problems)
    else:
        _write_scoring(lines, cell, e, points, problems)


def _write_scoring(lines, cell: _Cell, e: Exercise, points: float, problems: list[str]) -> None:
    """The ``points=`` of the cell's one ``grading.Report``/``multiple_choice`` call."""
    body = "\n".join(lines[cell.start + 1 : cell.end])
    calls = list(_SCORING.finditer(body))
    gid = f"{e.name}__{cell.kind}"
    if len(calls) != 1 or calls[0].group("ex") != e.name:
        found = ", ".join(f'{m.group("fn")}("{m.group("ex")}", ...)' for m in calls) or "none"
        problems.append(
            f'{gid} needs exactly one grading.Report("{e.name}", points=...) or '
            f'grading.multiple_choice("{e.name}", ..., points=...); found {found}'
        )
        return
    m = calls[0]
    fn = "multiple_choice" if e.kind == "question" else "Report"
    if m.group("fn") != fn:
        problems.append(f"{gid}: a {e.kind} is scored by grading.{fn}(...), not {m.group('fn')}")
        return
    args = m.group("args")
    if re.search(r"\bpoints=[0-9.]+", args):
        args = re.sub(r"\bpoints=[0-9.]+", f"points={_num(points)}", args, count=1)
    elif fn == "Report":  # Report("<exercise>"): the points go right after the name
        args = f", points={_num(points)}{args}"
    else:  # after the positional arguments of multiple_choice
        body_args, tail = args.rstrip(), args[len(args.rstrip()) :]
        comma = "" if body_args.endswith(",") else ","
        args = f"{body_args}{comma} points={_num(points)}{tail}"
    if e.kind == "question":
        args = re.sub(r'\btitle="Question \d+', f'title="Question {e.number}', args, count=1)
    body = body[: m.start("args")] + args + body[m.end("args") :]
    lines[cell.start + 1 : cell.end] = body.split("\n")


def _write_rubric(lines, cell: _Cell, e: Exercise, points: float, problems: list[str]) -> None:
    """The ``**Rubric** (N points)`` line of a written answer; its items must add up to N."""
    items = 0.0
    for i in range(cell.start + 1, cell.end):
        m = _RUBRIC.match(lines[i])
        if m:
            lines[i] = _RUBRIC.sub(lambda g: f"{g.group(1)}{_num(points)}{g.group(3)}", lines[i])
        item = _RUBRIC_ITEM.match(lines[i])
        if item:
            items += float(item.group(1))
    if items and items != points:
        problems.append(
            f"the rubric items of {e.name}__written add up to {_num(items)}, not {_num(points)}"
        )


# --------------------------------------------------------------------------- #
# the instructor notes
# --------------------------------------------------------------------------- #
_NOTES_POINTS = re.compile(r"\(\d+ points(?::|, all)[^)]*\)")
_MENTION = re.compile(
    r"`(?P<name>[a-z]\w*?)(?:__written)?`(?P<sep>, | \()(?P<pts>\d+(?:\.\d+)?)(?= points?\b)"
)
_EXERCISE_NO = re.compile(r"\b(?P<word>[Ee]xercise) (?P<n>\d+) \(`(?P<name>[a-z]\w*)`")
_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five"}


def points_sentence(exercises: list[Exercise]) -> str:
    """The instructor notes' points sentence, e.g. ``(100 points: 92 autograded, 8 for ...)``."""
    written = [e for e in exercises if e.kind == "written"]
    auto = sum(e.total for e in exercises if e.kind != "written")
    total = _num(auto + sum(e.total for e in written))
    if not written:
        text = f"({total} points, all autograded"
    else:
        n = _WORDS.get(len(written), str(len(written)))
        answers = "answer" if len(written) == 1 else "answers"
        text = (
            f"({total} points: {_num(auto)} autograded, {_num(sum(e.total for e in written))} "
            f"for {n} written {answers} graded by hand"
        )
    advanced = [e for e in exercises if e.advanced and e.kind != "written"]
    if advanced:
        numbers = " and ".join(str(e.number) for e in advanced)
        names = " and ".join(f"`{e.name}`" for e in advanced)
        s = "s" if len(advanced) > 1 else ""
        text += (
            f"; {_num(sum(e.total for e in advanced))} of the {_num(auto)} are the advanced "
            f"exercise{s} {numbers}, {names}, which students may finish after the session"
        )
    return text + ")"


def render_notes(text: str, exercises: list[Exercise], shown: str = "instructor notes") -> str:
    """``docs/instructor/<m>.md`` with its points sentence and points mentions written.

    The points sentence (the first ``(N points: ...)``) is replaced unless it already says
    the same up to line breaks; a ``` `name` (N points``` or ``` `name`, N points``` of a
    declared exercise gets its points, ``Exercise N (`name``` its number.

    Raises:
        ReleaseError: the notes have no points sentence.
    """
    want = points_sentence(exercises)
    m = _NOTES_POINTS.search(text)
    if m is None:
        raise ReleaseError(f"{shown} has no points sentence: put {want!r} in its first paragraph")
    if " ".join(m.group(0).split()) != want:
        text = text[: m.start()] + _keep_breaks(m.group(0), want) + text[m.end() :]
    by_name = {e.name: e for e in exercises}

    def points(g: re.Match) -> str:
        e = by_name.get(g.group("name"))
        return g.group(0) if e is None else g.group(0)[: -len(g.group("pts"))] + _num(e.total)

    def number(g: re.Match) -> str:
        e = by_name.get(g.group("name"))
        if e is None or e.kind != "function":
            return g.group(0)
        return f"{g.group('word')} {e.number} (`{e.name}`"

    return _EXERCISE_NO.sub(number, _MENTION.sub(points, text))


def _keep_breaks(old: str, new: str) -> str:
    """``new`` with the line breaks of ``old`` after the same word counts (wrapping kept)."""
    counts, total = set(), 0
    for part in old.split("\n")[:-1]:
        total += len(part.split())
        counts.add(total)
    words = new.split()
    return "".join(
        w + ("\n" if i + 1 in counts else " " if i + 1 < len(words) else "")
        for i, w in enumerate(words)
    )


def notes_path(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    """``docs/instructor/<module>.md`` of an assignment (``m2_reward_learning`` -> ``m2.md``)."""
    return Layout(root).root / "docs" / "instructor" / f"{assignment.split('_')[0]}.md"


# --------------------------------------------------------------------------- #
# the build's entry point
# --------------------------------------------------------------------------- #
def sync_declaration(
    assignment: str, check: bool = False, root: str | Path = REPO_ROOT
) -> list[Path]:
    """Write (or, with ``check``, compare) what the master's declaration gives.

    The master copy and, when it exists, ``docs/instructor/<module>.md``. A master
    without a declaration is left alone.

    Returns:
        The files written (nothing with ``check``).

    Raises:
        ReleaseError: the declaration and the cells cannot be reconciled.
        SyncError: (``check=True``) a generated line differs from the declaration.
    """
    layout = Layout(root)
    master = layout.master(assignment)
    if not master.is_file():
        return []
    shown = master.relative_to(layout.root).as_posix()
    text = master.read_text(encoding="utf-8")
    rendered = _render(text, shown)
    if rendered is None:
        return []
    fresh, exercises = rendered
    outputs = [(master, text, fresh)]
    notes = notes_path(assignment, root)
    if notes.is_file():
        old = notes.read_text(encoding="utf-8")
        shown_notes = notes.relative_to(layout.root).as_posix()
        outputs.append((notes, old, render_notes(old, exercises, shown_notes)))
    changed = [(p, old, new) for p, old, new in outputs if old != new]
    if check:
        if changed:
            raise SyncError(
                "; ".join(
                    _describe(p.relative_to(layout.root), old, new) for p, old, new in changed
                )
                + " (these lines are written from the exercises table at the top of "
                f"{shown}: edit the table, not the lines, and run `course-kit build`)"
            )
        return []
    for path, _, new in changed:
        path.write_text(new, encoding="utf-8")
    return [p for p, _, _ in changed]


def _describe(path: Path, old: str, new: str, limit: int = 3) -> str:
    """``path line N: 'old' should be 'new'`` for the first differing lines."""
    a, b = old.splitlines(), new.splitlines()
    shown: list[str] = []
    n_changed = 0
    for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes():
        if tag == "equal":
            continue
        n_changed += max(i2 - i1, j2 - j1)
        for k in range(max(i2 - i1, j2 - j1)):
            if len(shown) < limit:
                was = a[i1 + k] if i1 + k < i2 else "(nothing)"
                want = b[j1 + k] if j1 + k < j2 else "(nothing)"
                shown.append(f"line {i1 + k + 1}: {was.strip()!r} should be {want.strip()!r}")
    more = f"; {n_changed - len(shown)} more line(s)" if n_changed > len(shown) else ""
    return f"{path} is out of sync with its exercises table: " + "; ".join(shown) + more
