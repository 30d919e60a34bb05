"""Feedback without hidden-test code: a preprocessor for ``GenerateFeedback``.

nbgrader's feedback HTML is rendered from the *autograded* notebook, whose
test cells contain the hidden tests (nbgrader puts them back while grading).
:class:`StripHiddenTests` removes, in every code cell, the lines from
``### BEGIN HIDDEN TESTS`` to ``### END HIDDEN TESTS`` (inclusive) and puts a
one-line comment in their place. The cell *outputs* stay, so the student still
reads what the hidden tests printed or raised. Traceback frames that would
show hidden lines are replaced by a one-line note; the final
``ErrorName: message`` line is always kept.

It is registered in :func:`autograder.nbgrader_config.course_config`.
"""

from __future__ import annotations

import re

from nbconvert.preprocessors import Preprocessor
from nbformat import NotebookNode
from traitlets import Bool, Unicode

BEGIN_HIDDEN = "BEGIN HIDDEN TESTS"
END_HIDDEN = "END HIDDEN TESTS"
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def split_hidden(source: str) -> tuple[str, list[str]]:
    """Remove hidden-test regions from a cell source.

    Args:
        source: cell source, possibly with ``### BEGIN/END HIDDEN TESTS`` regions.

    Returns:
        ``(visible_source, hidden_lines)``: each region replaced by one comment
        line (same indentation as its BEGIN marker), and the removed lines.

    Raises:
        ValueError: on nested or unterminated regions.
    """
    out: list[str] = []
    hidden: list[str] = []
    inside = False
    for line in source.split("\n"):
        if BEGIN_HIDDEN in line:
            if inside:
                raise ValueError("nested 'BEGIN HIDDEN TESTS' markers")
            inside = True
            indent = line[: len(line) - len(line.lstrip())]
            out.append(
                f"{indent}# (hidden tests: code not shown in feedback; their output is below)"
            )
        elif END_HIDDEN in line:
            if not inside:
                raise ValueError("'END HIDDEN TESTS' without 'BEGIN HIDDEN TESTS'")
            inside = False
        elif inside:
            hidden.append(line)
        else:
            out.append(line)
    if inside:
        raise ValueError("'BEGIN HIDDEN TESTS' without 'END HIDDEN TESTS'")
    return "\n".join(out), hidden


def _reveals(frame: str, hidden: list[str]) -> bool:
    """Whether a traceback frame shows one of the hidden source lines."""
    text = _ANSI.sub("", frame)
    return any(line.strip() and line.strip() in text for line in hidden)


class StripHiddenTests(Preprocessor):
    """Replace hidden-test code by a comment; keep the outputs (see module doc)."""

    enabled = Bool(True, help="Whether to strip hidden tests from feedback.").tag(config=True)

    frame_note = Unicode(
        "  [traceback frame inside the hidden tests omitted]",
        help="Text that replaces a traceback frame showing hidden-test code.",
    ).tag(config=True)

    def preprocess_cell(
        self, cell: NotebookNode, resources: dict, index: int
    ) -> tuple[NotebookNode, dict]:
        if cell.cell_type != "code" or BEGIN_HIDDEN not in cell.source:
            return cell, resources
        cell.source, hidden = split_hidden(cell.source)
        for output in cell.get("outputs", []):
            if output.get("output_type") == "error":
                frames = list(output.get("traceback", []))
                last = frames[-1:] if frames else []
                kept = [self.frame_note if _reveals(f, hidden) else f for f in frames[:-1]]
                output["traceback"] = kept + last
        return cell, resources
