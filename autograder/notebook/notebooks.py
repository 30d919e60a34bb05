"""Notebooks as reviewable text: jupytext percent sources <-> ``.ipynb``.

A master copy or lecture is a jupytext *percent* script; nbgrader metadata sits
on the cell marker line as JSON::

    # %% nbgrader={"grade": false, "grade_id": "double__solution", "locked": false,
    #              "schema_version": 3, "solution": true, "task": false}
    # %% [markdown] nbgrader={"grade": false, "grade_id": "double__intro", ...}

(one line each in the file), or in the shorter form that the masters use,
where the flags follow from the grade id's kind and the cell type::

    # %% [markdown] value_iteration__intro
    # %% value_iteration__solution allow=[mdp.bellman_backup, grading.random_mdp]
    # %% value_iteration__visible points=2
    # %% [markdown] explain_plot__written points=5

(:func:`expand_marker` gives the table of kinds). :func:`read_source` turns such a script into a
notebook that is *deterministic*: cell ids come from the ``grade_id`` (or are
``cell-<index>``), jupytext-only cell metadata is dropped, notebook metadata is
fixed to the ``python3`` kernelspec, and there are no outputs. Writing the same
source twice therefore gives byte-identical ``.ipynb`` files, which is what the
sync checks of ``assignments/`` and ``lectures/`` compare.

Grade ids follow ``<exercise>__<kind>`` (double underscore); the exercise of a
grade cell is the part before ``__`` (:func:`exercise_of`).
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import jupytext
import nbformat
from nbformat import NotebookNode

# the rules of nbgrader's cell metadata belong to the one cell model (re-exported here)
from autograder.notebook.nbview import cell_kind, exercise_of, grade_id, nbgrader_meta

__all__ = [
    "KIND_FLAGS",
    "KIT_KEY",
    "NOTEBOOK_METADATA",
    "allow_lists",
    "allowed",
    "assign_ids",
    "cell_kind",
    "dumps",
    "exercise_of",
    "expand_marker",
    "first_difference",
    "grade_id",
    "nbgrader_meta",
    "normalize",
    "notebook_to_source",
    "qualify",
    "read_notebook",
    "read_source",
    "source_to_notebook",
    "strip_outputs",
    "write_notebook",
]

#: Notebook metadata of every generated notebook (nothing else is kept).
NOTEBOOK_METADATA = {
    "kernelspec": {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"},
    "language_info": {"name": "python"},
}

#: Cell metadata that only jupytext uses to lay out the text file.
JUPYTEXT_CELL_KEYS = frozenset(
    {"lines_to_next_cell", "lines_to_end_of_cell_marker", "cell_marker", "skipline", "noskipline"}
)

#: Cell metadata that Jupyter front ends add while editing (noise in a diff).
VOLATILE_CELL_KEYS = frozenset({"collapsed", "scrolled", "trusted", "execution", "ExecuteTime"})

_VALID_ID = re.compile(r"^[a-zA-Z0-9_-]{1,64}$")
_SEPARATOR = "__"  # (grade ids: <exercise>__<kind>, see nbview.exercise_of)


# --------------------------------------------------------------------------- #
# conversion
# --------------------------------------------------------------------------- #
def source_to_notebook(text: str) -> NotebookNode:
    """Parse a jupytext percent script into a clean, deterministic notebook.

    Args:
        text: the content of a ``# %%`` percent-format Python script.

    Returns:
        An nbformat 4.5 notebook without outputs, with deterministic cell ids,
        nbgrader cell metadata preserved and notebook metadata fixed to
        :data:`NOTEBOOK_METADATA`.
    """
    nb = jupytext.reads(text, fmt="py:percent")
    for index, cell in enumerate(nb.cells):
        try:
            expand_marker(cell)
        except ValueError as exc:
            raise ValueError(f"cell {index + 1}: {exc}") from None
    return normalize(nb)


# --------------------------------------------------------------------------- #
# the short cell markers of master copies
# --------------------------------------------------------------------------- #
#: nbgrader flags of each grade-id kind (``<exercise>__<kind>``); any other kind
#: (``intro``, ``setup``, ...) is a locked cell that is not graded.
KIND_FLAGS = {
    "solution": {"grade": False, "locked": False, "solution": True},
    "answer": {"grade": False, "locked": False, "solution": True},
    "visible": {"grade": True, "locked": True, "solution": False},
    "hidden": {"grade": True, "locked": True, "solution": False},
    "written": {"grade": True, "locked": False, "solution": True},
}
_LOCKED = {"grade": False, "locked": True, "solution": False}
_SHORT_ID = re.compile(r"^[a-z][a-z0-9_]*__[a-z][a-z0-9_]*$")
_OPTION = re.compile(r"\s*([a-z_]+)=(\[[^\]]*\]|\S+)")
#: Cell metadata a short marker may sit beside (everything else on the line is an option).
_KEPT_KEYS = (
    JUPYTEXT_CELL_KEYS | VOLATILE_CELL_KEYS | {"tags", "title", "incorrectly_encoded_metadata"}
)
#: Where the allow-list of an exercise is kept in the expanded cell metadata.
KIT_KEY = "course_kit"


def _parse_options(text: str) -> dict[str, str]:
    """``points=2 allow=[a, b]`` -> ``{"points": "2", "allow": "[a, b]"}`` (exact syntax)."""
    options, pos = {}, 0
    text = text.strip()
    while pos < len(text):
        match = _OPTION.match(text, pos)
        if not match:
            raise ValueError(
                f"cannot read the cell marker options {text!r} from {text[pos:]!r} on "
                "(expected key=value pairs such as points=2 allow=[mdp.value_iteration])"
            )
        key, value = match.groups()
        if key in options:
            raise ValueError(f"option {key!r} given twice in {text!r}")
        options[key] = value
        pos = match.end()
    return options


def qualify(name: str) -> str:
    """``mdp.bellman_backup`` -> ``course_lib.mdp.bellman_backup`` (qualified names unchanged)."""
    name = name.strip()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*(\.\*)?", name):
        raise ValueError(f"{name!r} in allow=[...] is not a dotted name such as mdp.bellman_backup")
    return name if name.startswith("course_lib.") else f"course_lib.{name}"


def expand_marker(cell: NotebookNode) -> NotebookNode:
    """Turn a short marker (``# %% <exercise>__<kind> [points=N] [allow=[...]]``) into metadata.

    jupytext leaves the grade id of a short marker in ``metadata["title"]`` and the
    options in ``metadata`` (or, for ``allow=[...]``, in
    ``incorrectly_encoded_metadata``). This sets nbgrader's metadata from the kind
    (:data:`KIND_FLAGS`; ``points`` is required exactly for graded kinds) and keeps
    the allow-list, fully qualified, in ``metadata["course_kit"]["allow"]``. Cells
    with JSON ``nbgrader=`` metadata, and cells without a title of the form
    ``<exercise>__<kind>`` (lecture cells), are left as they are. In place; returned.
    """
    meta = cell.metadata
    title = meta.get("title")
    if not isinstance(title, str) or not _SHORT_ID.match(title):
        return cell
    if "nbgrader" in meta:
        raise ValueError(f"cell {title!r} has both a short marker and nbgrader={{...}} metadata")
    options = _parse_options(meta.pop("incorrectly_encoded_metadata", ""))
    for key in [k for k in meta if k not in _KEPT_KEYS]:
        if key in options:
            raise ValueError(f"option {key!r} given twice on the marker of {title!r}")
        options[key] = str(meta.pop(key))
    meta.pop("title")
    unknown = set(options) - {"points", "allow"}
    if unknown:
        raise ValueError(
            f"cell {title!r}: unknown marker option(s) {sorted(unknown)} "
            "(only points= and allow= exist)"
        )
    kind = title.split(_SEPARATOR, 1)[1]
    flags: dict[str, bool | float] = dict(KIND_FLAGS.get(kind, _LOCKED))
    if kind == "written" and cell.cell_type != "markdown":
        raise ValueError(
            f"cell {title!r}: a written answer is a markdown cell ('# %% [markdown] ...')"
        )
    if flags["grade"]:
        if "points" not in options:
            raise ValueError(
                f"cell {title!r} is graded: give its points, e.g. '# %% {title} points=2'"
            )
        try:
            points = float(options["points"])
        except ValueError:
            raise ValueError(
                f"cell {title!r}: points={options['points']!r} is not a number"
            ) from None
        if points < 0:
            raise ValueError(f"cell {title!r}: points must be >= 0, got {points:g}")
        flags["points"] = int(points) if points == int(points) else points
    elif "points" in options:
        raise ValueError(f"cell {title!r} is not graded (kind {kind!r}): it takes no points=")
    if "allow" in options:
        if kind != "solution":
            raise ValueError(f"cell {title!r}: allow=[...] belongs on the exercise's solution cell")
        body = options["allow"].strip()
        if not (body.startswith("[") and body.endswith("]")):
            raise ValueError(f"cell {title!r}: write allow=[name, name, ...], got {body!r}")
        names = [n for n in body[1:-1].split(",") if n.strip()]
        meta[KIT_KEY] = {"allow": sorted({qualify(n) for n in names})}
    meta["nbgrader"] = {"grade_id": title, "schema_version": 3, "task": False, **flags}
    return cell


def allowed(cell: NotebookNode) -> list[str]:
    """The allow-list of a solution cell (fully qualified names; empty when none declared)."""
    return list(cell.get("metadata", {}).get(KIT_KEY, {}).get("allow", []))


def allow_lists(nb: NotebookNode) -> dict[str, list[str]]:
    """``{exercise: allow-list}`` of every exercise with a solution cell (``[]``: none declared)."""
    lists: dict[str, list[str]] = {}
    for cell in nb.cells:
        gid = grade_id(cell)
        if gid and nbgrader_meta(cell).get("solution"):
            names = lists.setdefault(exercise_of(gid), [])
            names += [n for n in allowed(cell) if n not in names]
    return {e: sorted(names) for e, names in sorted(lists.items())}


def read_source(path: str | Path) -> NotebookNode:
    """Read a jupytext percent script from ``path`` (see :func:`source_to_notebook`)."""
    path = Path(path)
    try:
        return source_to_notebook(path.read_text(encoding="utf-8"))
    except Exception as exc:  # jupytext errors rarely name the file
        raise ValueError(f"cannot convert {path} from jupytext percent format: {exc}") from exc


def notebook_to_source(nb: NotebookNode) -> str:
    """Write a notebook as a jupytext percent script (no YAML header).

    Round trip: ``normalize(source_to_notebook(notebook_to_source(nb)))`` equals
    ``normalize(nb)``; nbgrader metadata stays on the ``# %%`` lines.
    """
    nb = normalize(nb)
    nb.metadata["jupytext"] = {"notebook_metadata_filter": "-all"}
    return jupytext.writes(nb, fmt="py:percent")


def normalize(nb: NotebookNode) -> NotebookNode:
    """Return a copy of ``nb`` in the canonical committed form.

    Fixed notebook metadata, no outputs or execution counts, no jupytext or
    front-end cell metadata, nbformat 4.5 and deterministic cell ids.
    """
    nb = copy.deepcopy(nb)
    nb.nbformat, nb.nbformat_minor = 4, 5
    nb.metadata = nbformat.from_dict(copy.deepcopy(NOTEBOOK_METADATA))
    for cell in nb.cells:
        for key in JUPYTEXT_CELL_KEYS | VOLATILE_CELL_KEYS:
            cell.metadata.pop(key, None)
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
        else:
            cell.pop("outputs", None)
            cell.pop("execution_count", None)
    assign_ids(nb)
    return nb


def assign_ids(nb: NotebookNode) -> NotebookNode:
    """Give every cell a deterministic, unique id (in place; also returned).

    The id of an nbgrader cell is its ``grade_id`` (when that is a valid cell
    id), of any other cell ``cell-<index>``; clashes get a ``-<k>`` suffix.
    """
    used: set[str] = set()
    for index, cell in enumerate(nb.cells):
        gid = grade_id(cell)
        base = gid if gid and _VALID_ID.match(gid) else f"cell-{index}"
        new, k = base, 1
        while new in used:
            k += 1
            new = f"{base[:60]}-{k}"
        used.add(new)
        cell["id"] = new
    return nb


def dumps(nb: NotebookNode) -> str:
    """Serialise a notebook exactly as it is committed (nbformat JSON + newline)."""
    text = nbformat.writes(nb, version=4)
    return text if text.endswith("\n") else text + "\n"


def write_notebook(nb: NotebookNode, path: str | Path) -> Path:
    """Write ``nb`` to ``path`` with :func:`dumps` (creating parent folders)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(nb), encoding="utf-8")
    return path


def read_notebook(path: str | Path) -> NotebookNode:
    """Read an ``.ipynb`` file as nbformat v4."""
    return nbformat.read(str(path), as_version=4)


def strip_outputs(nb: NotebookNode) -> NotebookNode:
    """Return a copy of ``nb`` without outputs and execution counts."""
    nb = copy.deepcopy(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    return nb


def first_difference(expected: NotebookNode, actual: NotebookNode) -> str:
    """Describe where two notebooks first differ (for sync-check messages)."""
    if len(expected.cells) != len(actual.cells):
        head = f"{len(expected.cells)} cells expected, {len(actual.cells)} found; "
    else:
        head = ""
    for index, (a, b) in enumerate(zip(expected.cells, actual.cells, strict=False)):
        if a != b:
            name = grade_id(a) or a.get("id", "?")
            fields = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            return f"{head}first difference in cell {index} ({name}): field(s) {', '.join(fields)}"
    if head:
        return head.rstrip("; ")
    if expected.metadata != actual.metadata:
        return "notebook metadata differs"
    return "notebooks differ only in formatting (nbformat version or JSON layout)"
