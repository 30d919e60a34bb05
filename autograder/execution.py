"""Run notebooks in a fresh kernel (nbclient): timing, and the fast grading path.

* :func:`execute_notebook` runs a lecture or solved assignment top to bottom
  and returns the wall-clock seconds (it raises on the first error).
* :func:`grade_notebook` is the *fast path*: it executes a notebook that is
  already in grading form (hidden tests present) and scores every grade cell
  with nbgrader's own :func:`nbgrader.utils.determine_grade`, i.e. with the
  same rules as ``nbgrader autograde``: an error output or *any* stderr
  stream gives 0, an ``execute_result`` that parses as a number is partial
  credit, anything else full points. No gradebook, no HTML, one kernel.
* :func:`grading_form` turns a prepared submission into that form, doing what
  nbgrader's ``OverwriteCells`` does: locked cells get the master's source
  (hence the hidden tests) and all nbgrader cells the release's metadata.
"""

from __future__ import annotations

import copy
import shutil
import tempfile
import time
from pathlib import Path

import nbclient
from nbclient.exceptions import CellExecutionError
from nbformat import NotebookNode
from nbgrader.utils import determine_grade
from traitlets.config import Config

from autograder import notebooks as nbs

#: Default per-cell timeout of the fast path (same as autograding).
FAST_CELL_TIMEOUT = 120

#: CurveZMQ between client and kernel when the kernelspec supports it (as in
#: :func:`autograder.nbgrader_config.course_config`).
_KERNEL_CONFIG = Config({"KernelManager": {"transport_encryption": "auto"}})


class NotebookExecutionError(RuntimeError):
    """A notebook raised while executing; the message names the cell."""


def run_notebook(
    nb: NotebookNode,
    *,
    timeout: float = 60,
    cwd: str | Path | None = None,
    allow_errors: bool = False,
) -> tuple[NotebookNode, float]:
    """Execute a copy of ``nb`` in a fresh ``python3`` kernel.

    Args:
        nb: the notebook (not modified).
        timeout: per-cell timeout in seconds.
        cwd: working directory of the kernel (default: a temporary folder).
        allow_errors: keep going after a failing cell (as autograding does).

    Returns:
        ``(executed_notebook, seconds)``.

    Raises:
        NotebookExecutionError: a cell failed (only when ``allow_errors`` is false).
    """
    nb = nbs.strip_outputs(nb)
    with tempfile.TemporaryDirectory(prefix="course-kit-run-") as tmp:
        workdir = str(cwd or tmp)
        client = nbclient.NotebookClient(
            nb,
            timeout=int(timeout),
            kernel_name="python3",
            allow_errors=allow_errors,
            interrupt_on_timeout=True,
            resources={"metadata": {"path": workdir}},
            config=_KERNEL_CONFIG,
        )
        start = time.perf_counter()
        try:
            client.execute()
        except CellExecutionError as exc:
            failed = _failed_cell(nb)
            raise NotebookExecutionError(f"{failed}: {_first_line(str(exc))}") from exc
        except TimeoutError as exc:  # nbclient raises CellTimeoutError (a TimeoutError)
            raise NotebookExecutionError(
                f"{_failed_cell(nb)}: timed out after {timeout} s"
            ) from exc
        return nb, time.perf_counter() - start


def _failed_cell(nb: NotebookNode) -> str:
    for index, cell in enumerate(nb.cells):
        if cell.cell_type == "code" and any(o.output_type == "error" for o in cell.outputs):
            return f"cell {index} ({nbs.grade_id(cell) or cell.get('id', '?')})"
    executed = [i for i, c in enumerate(nb.cells) if c.get("execution_count")]
    last = executed[-1] + 1 if executed else 0
    return f"cell {last}"


def _first_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else text


def execute_notebook(path: str | Path, timeout: float = 60, cwd: str | Path | None = None) -> float:
    """Run an ``.ipynb`` or jupytext ``.py`` top to bottom; return the seconds taken.

    The kernel's working directory is ``cwd`` or the file's folder, so that
    relative data paths work as they do for a reader.

    Raises:
        NotebookExecutionError: a cell raised or exceeded ``timeout`` seconds.
    """
    path = Path(path)
    nb = nbs.read_source(path) if path.suffix == ".py" else nbs.read_notebook(path)
    _, seconds = run_notebook(nb, timeout=timeout, cwd=cwd or path.parent)
    return seconds


def grading_form(nb: NotebookNode, release: NotebookNode, master: NotebookNode) -> NotebookNode:
    """What nbgrader's sanitising step makes of a prepared submission.

    Args:
        nb: a prepared submission (see :func:`autograder.submissions.prepare`).
        release: the student release (source of nbgrader metadata and checksums).
        master: the source notebook with solutions and hidden tests.

    Returns:
        A copy in which every locked cell has the master's source and every
        nbgrader cell the release's nbgrader metadata; outputs are cleared.
    """
    nb = nbs.strip_outputs(nb)
    meta = {nbs.grade_id(c): c for c in release.cells if nbs.grade_id(c)}
    source = {nbs.grade_id(c): c for c in master.cells if nbs.grade_id(c)}
    for cell in nb.cells:
        gid = nbs.grade_id(cell)
        if gid not in meta:
            if gid is not None:  # unknown grade ids lose their metadata in nbgrader too
                del cell.metadata["nbgrader"]
            continue
        cell.metadata["nbgrader"] = copy.deepcopy(meta[gid].metadata["nbgrader"])
        if cell.metadata["nbgrader"].get("locked") and gid in source:
            cell.source = source[gid].source
            if cell.cell_type != source[gid].cell_type:
                cell.cell_type = source[gid].cell_type
                if cell.cell_type == "code":
                    cell.outputs, cell.execution_count = [], None
                else:
                    cell.pop("outputs", None)
                    cell.pop("execution_count", None)
    return nb


def score_cells(executed: NotebookNode) -> dict[str, tuple[float | None, float]]:
    """``{grade_id: (score, max_points)}`` of an executed notebook (nbgrader's rules)."""
    scores = {}
    for cell in executed.cells:
        meta = nbs.nbgrader_meta(cell)
        if meta.get("grade"):
            score, max_points = determine_grade(cell)
            scores[meta["grade_id"]] = (score, max_points)
    return scores


def grade_notebook(
    nb: NotebookNode, timeout: float = FAST_CELL_TIMEOUT, cwd: str | Path | None = None
) -> dict[str, tuple[float | None, float]]:
    """Fast path: execute ``nb`` (already in grading form) and score its grade cells.

    Args:
        nb: a notebook with hidden tests in place (see :func:`grading_form`).
        timeout: per-cell timeout in seconds; a timeout is an error output (0 points).
        cwd: working directory of the kernel (files the notebook reads).

    Returns:
        ``{grade_id: (score, max_points)}``; ``score`` is ``None`` for cells
        that need manual grading, exactly as in nbgrader.
    """
    executed, _ = run_notebook(nb, timeout=timeout, cwd=cwd, allow_errors=True)
    return score_cells(executed)


def grade_in_folder(
    nb: NotebookNode, files_from: Path, timeout: float = FAST_CELL_TIMEOUT
) -> dict[str, tuple[float | None, float]]:
    """:func:`grade_notebook` in a scratch copy of the assignment's other files.

    ``files_from`` is a release folder; every file but notebooks is copied,
    so student code cannot alter the originals.
    """
    with tempfile.TemporaryDirectory(prefix="course-kit-fast-") as tmp:
        for item in Path(files_from).iterdir():
            if item.suffix == ".ipynb":
                continue
            if item.is_dir():
                shutil.copytree(item, Path(tmp) / item.name)
            else:
                shutil.copy2(item, tmp)
        return grade_notebook(nb, timeout=timeout, cwd=tmp)
