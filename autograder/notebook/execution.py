"""Run notebooks in a fresh kernel (nbclient), with wall and CPU time; the grading form.

* :func:`run_notebook` executes a notebook top to bottom and returns the
  executed copy with a :class:`RunTime`: wall-clock seconds *and* the CPU
  seconds the kernel spent on the notebook (user + system, waited-for child
  processes included), measured inside the kernel with
  ``resource.getrusage`` before the first and after the last cell. CPU time
  hardly depends on how loaded the machine is, so budgets are checked on it
  (the lectures' 30 s, the solved assignments'); wall time is what a reader
  waits and is reported next to it.
* :func:`execute_notebook` does the same for a file (``.ipynb`` or jupytext ``.py``).
* :func:`grading_form` turns a prepared submission into what nbgrader's
  sanitising step makes of it: locked cells get the master's source (hence
  the hidden tests) and all nbgrader cells the release's metadata. The
  sandboxed worker (:mod:`autograder.grading.worker`) grades that form; this module
  does not grade anything itself.
"""

from __future__ import annotations

import copy
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import nbclient
from nbclient.exceptions import CellExecutionError
from nbformat import NotebookNode
from traitlets.config import Config

from autograder.notebook import notebooks as nbs

#: CurveZMQ between client and kernel when the kernelspec supports it (as in
#: :func:`autograder.course.nbgrader_config.course_config`).
_KERNEL_CONFIG = Config({"KernelManager": {"transport_encryption": "auto"}})

#: Evaluated in the kernel (a user expression): CPU seconds of the kernel and its children.
_CPU_EXPRESSION = (
    "(lambda r: (lambda s, c: s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime)"
    "(r.getrusage(r.RUSAGE_SELF), r.getrusage(r.RUSAGE_CHILDREN)))(__import__('resource'))"
)


#: Seconds of one wait for a kernel message (see :func:`slice_kernel_waits`).
WAIT_SLICE = 0.5


def slice_kernel_waits(kc) -> None:
    """Make the client's shell and IOPub waits re-check for a message every ``WAIT_SLICE`` s.

    nbclient waits for a cell's reply with one ``get_msg(timeout=cell timeout)``.
    That wait can miss its wake-up (pyzmq's asyncio sockets are woken by an
    edge-triggered descriptor): seen here in lectures with widgets, 1 run in 3
    of M3 at one point, the kernel idle with its reply sent and nbclient asleep
    until the 300 s timeout, after which it interrupted the idle kernel and went
    on as if nothing had happened (jupyter/nbclient#312 reports the same). A
    new wait checks the socket for a pending message first, so waiting in
    slices bounds a missed wake-up to one slice; the overall timeout is kept.
    """
    from queue import Empty

    for channel in (kc.shell_channel, kc.iopub_channel):

        async def sliced(timeout=None, _get=channel.get_msg):
            deadline = None if timeout is None else time.monotonic() + timeout
            while True:
                left = WAIT_SLICE if deadline is None else deadline - time.monotonic()
                try:
                    return await _get(timeout=max(0.0, min(WAIT_SLICE, left)))
                except Empty:
                    if deadline is not None and time.monotonic() >= deadline:
                        raise

        channel.get_msg = sliced


class NotebookExecutionError(RuntimeError):
    """A notebook raised while executing; the message names the cell."""


@dataclass(frozen=True)
class RunTime:
    """How long a notebook took.

    Attributes:
        wall_seconds: wall-clock time from the first to the last cell.
        cpu_seconds: CPU time of the kernel process over the same cells (user +
            system, waited-for children included; kernel start-up excluded).
        slowest_cell: index of the cell that took the longest wall time (-1: none).
        slowest_seconds: that cell's wall-clock seconds.
    """

    wall_seconds: float
    cpu_seconds: float
    slowest_cell: int = -1
    slowest_seconds: float = 0.0

    def __str__(self) -> str:
        return f"{self.cpu_seconds:.1f} s CPU, {self.wall_seconds:.1f} s wall"


def _kernel_cpu(client: nbclient.NotebookClient) -> float:
    """CPU seconds the running kernel has used so far (see :data:`_CPU_EXPRESSION`)."""
    assert client.kc is not None, "the kernel is running"  # (for the type checker)
    msg_id = client.kc.execute(
        "pass", silent=False, store_history=False, user_expressions={"cpu": _CPU_EXPRESSION}
    )
    reply = client.wait_for_reply(msg_id)
    try:
        if reply is None:
            raise TypeError("no reply from the kernel")
        return float(reply["content"]["user_expressions"]["cpu"]["data"]["text/plain"])
    except (KeyError, TypeError, ValueError) as exc:
        raise NotebookExecutionError(f"could not read the kernel's CPU time: {reply}") from exc


def run_notebook(
    nb: NotebookNode,
    *,
    timeout: float = 60,
    cwd: str | Path | None = None,
    allow_errors: bool = False,
) -> tuple[NotebookNode, RunTime]:
    """Execute a copy of ``nb`` in a fresh ``python3`` kernel.

    Args:
        nb: the notebook (not modified).
        timeout: per-cell timeout in seconds (wall clock).
        cwd: working directory of the kernel (default: a temporary folder).
        allow_errors: keep going after a failing cell.

    Returns:
        ``(executed_notebook, RunTime)``.

    Raises:
        NotebookExecutionError: a cell failed (only when ``allow_errors`` is false)
            or timed out.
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
            # jupyter_client interrupts every kernel before it shuts it down, and a kernel
            # that is handling a message then logs "KeyboardInterrupt caught in kernel." (six
            # lines in a main job): the kernel app's own log says nothing a run needs (a
            # failed cell or a dead kernel comes back through the messages)
            extra_arguments=["--IPKernelApp.log_level=CRITICAL"],
        )
        client.reset_execution_trackers()
        try:
            # the kernel draws as in JupyterLab (inline backend): a shell's MPLBACKEND=Agg
            # would make plt.show() draw nothing, and the site would have no figures
            env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
            with client.setup_kernel(env=env):
                assert client.kc is not None, "setup_kernel started it"  # (for the checker)
                slice_kernel_waits(client.kc)
                info = client.wait_for_reply(client.kc.kernel_info())
                if info is not None and "language_info" in info["content"]:
                    nb.metadata["language_info"] = info["content"]["language_info"]
                cpu0, start = _kernel_cpu(client), time.perf_counter()
                slowest = (-1, 0.0)
                for index, cell in enumerate(nb.cells):
                    t_cell = time.perf_counter()
                    client.execute_cell(cell, index, execution_count=client.code_cells_executed + 1)
                    took_cell = time.perf_counter() - t_cell
                    if took_cell >= timeout:
                        # nbclient interrupted the kernel (interrupt_on_timeout) and the cell
                        # then ended without an error: a hang that an interrupt released
                        raise NotebookExecutionError(
                            f"cell {index}: no reply within {timeout:g} s; the kernel was "
                            "interrupted (a hang?)"
                        )
                    slowest = max(slowest, (index, took_cell), key=lambda pair: pair[1])
                wall = time.perf_counter() - start
                cpu = _kernel_cpu(client) - cpu0
                client.set_widgets_metadata()
        except CellExecutionError as exc:
            raise NotebookExecutionError(f"{_failed_cell(nb)}: {_first_line(str(exc))}") from exc
        except TimeoutError as exc:  # nbclient raises CellTimeoutError (a TimeoutError)
            raise NotebookExecutionError(
                f"{_failed_cell(nb)}: timed out after {timeout} s"
            ) from exc
        return nb, RunTime(round(wall, 3), round(cpu, 3), slowest[0], round(slowest[1], 3))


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


def execute_notebook(
    path: str | Path, timeout: float = 60, cwd: str | Path | None = None
) -> RunTime:
    """Run an ``.ipynb`` or jupytext ``.py`` top to bottom in a fresh kernel.

    The kernel's working directory is ``cwd`` or the file's folder, so that
    relative data paths work as they do for a reader.

    Returns:
        The :class:`RunTime` (``.cpu_seconds`` for budgets, ``.wall_seconds``).

    Raises:
        NotebookExecutionError: a cell raised or exceeded ``timeout`` seconds.
    """
    path = Path(path)
    nb = nbs.read_source(path) if path.suffix == ".py" else nbs.read_notebook(path)
    _, took = run_notebook(nb, timeout=timeout, cwd=cwd or path.parent)
    return took


def grading_form(nb: NotebookNode, release: NotebookNode, master: NotebookNode) -> NotebookNode:
    """What nbgrader's sanitising step makes of a prepared submission.

    Args:
        nb: a prepared submission (see :func:`autograder.grading.submissions.prepare`).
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
