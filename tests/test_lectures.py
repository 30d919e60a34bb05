"""Lecture notebooks: each source executes in a fresh kernel within the runtime budget.

The hand-edited source of every lecture is a jupytext percent script
``lectures/<name>.py``; the ``.ipynb`` next to it (if committed) is generated
from it and must not carry outputs. The checks:

* every ``lectures/*.py`` executes top to bottom in a fresh kernel (jupytext ->
  nbclient, through ``tests/_lecture_kernel.py``, shared with ``test_widgets.py``)
  within ``CPU_BUDGET_S`` seconds of kernel CPU time (SYLLABUS.md's 60 s per
  lecture; the wall time is not asserted: it depends on the machine's load) and
  displays at least one ipywidgets widget (slow);
* every source is a jupytext percent script with a kernelspec header, imports
  ipywidgets, and has markdown as well as code cells (fast);
* every committed ``lectures/*.ipynb`` has a ``.py`` source and no outputs or
  execution counts (fast).
"""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbformat
import pytest
from _lecture_kernel import lecture_params, run_lecture_once

LECTURES = Path(__file__).resolve().parents[1] / "lectures"
SOURCES = sorted(LECTURES.glob("*.py"))
NOTEBOOKS = sorted(LECTURES.glob("*.ipynb"))
#: CPU seconds of the kernel per lecture: SYLLABUS.md's budget of 60 s. The goal is 30 s on an
#: idle 2-core machine (the lectures run single-threaded, so wall and CPU time agree there),
#: but on this project's shared VMs the kernel's CPU time itself grows with the load (the
#: same M3 lecture: 14.8 s CPU at load ~4, 34.7 s at load ~10), so the test enforces the
#: hard budget and the 30 s goal is measured, idle, by `course-kit main` (build/reports/).
CPU_BUDGET_S = 60.0
WIDGET_MIME = "application/vnd.jupyter.widget-view+json"


def _ids(paths):
    return [p.name for p in paths]


def _widget_outputs(nb) -> int:
    """Number of outputs that display an ipywidgets widget."""
    return sum(
        WIDGET_MIME in out.get("data", {})
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
    )


def test_there_are_lectures():
    """The lectures folder holds at least one jupytext source."""
    assert SOURCES, f"no lecture sources (*.py) found in {LECTURES}"


@pytest.mark.parametrize("source", SOURCES, ids=_ids(SOURCES))
def test_lecture_source_is_a_percent_script(source):
    """The source is a jupytext percent script with a kernelspec, markdown, code and a widget."""
    text = source.read_text(encoding="utf-8")
    assert text.startswith("# ---\n# jupyter:"), (
        f"{source.name} must start with the jupytext header '# ---' / '# jupyter:' "
        "(kernelspec and formats: py:percent)"
    )
    nb = jupytext.reads(text, fmt="py:percent")
    kernel = nb.metadata.get("kernelspec", {}).get("name")
    assert kernel == "python3", f"{source.name}: kernelspec name is {kernel!r}, expected 'python3'"
    kinds = {cell.cell_type for cell in nb.cells}
    assert {"markdown", "code"} <= kinds, (
        f"{source.name} has cell types {sorted(kinds)}; a lecture needs both markdown and code "
        "cells (mark them with '# %% [markdown]' and '# %%')"
    )
    assert "ipywidgets" in text, (
        f"{source.name} does not import ipywidgets; every lecture has at least one widget"
    )


@pytest.mark.slow
@pytest.mark.parametrize("source", lecture_params(SOURCES, _ids(SOURCES)))
def test_lecture_executes_within_budget(source):
    """The lecture runs top to bottom in a fresh kernel within its CPU budget and shows a widget.

    The budget is on the kernel's CPU time (user + system, children included),
    which a loaded machine inflates less than wall time (not not at all: see CPU_BUDGET_S); the
    wall time is reported in the message only.
    """
    run = run_lecture_once(source)
    assert run.error is None, f"{source.name} raised an error while executing:\n{run.error}"
    assert run.cpu_s <= CPU_BUDGET_S, (
        f"{source.name} used {run.cpu_s:.1f} s of CPU time in a fresh kernel "
        f"(wall {run.wall_s:.1f} s); the budget is {CPU_BUDGET_S:.0f} s per lecture "
        "(SYLLABUS.md; the goal is 30 s on an idle 2-core machine). The cells that used the "
        "most CPU:\n" + run.slowest()
    )
    assert _widget_outputs(run.notebook) >= 1, (
        f"{source.name} executed but displayed no ipywidgets widget; every lecture needs at "
        "least one (e.g. ipywidgets.interactive as the last expression of a cell)"
    )


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_committed_notebook_has_source_and_no_outputs(notebook):
    """A committed lecture .ipynb is generated from its .py source and carries no outputs."""
    source = notebook.with_suffix(".py")
    assert source.exists(), (
        f"{notebook.name} has no jupytext source {source.name}; the .py is the hand-edited "
        "copy and the .ipynb is generated from it"
    )
    nb = nbformat.read(notebook, as_version=4)
    dirty = [
        i
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code" and (cell.get("outputs") or cell.get("execution_count"))
    ]
    assert not dirty, (
        f"{notebook.name} has outputs or execution counts in cells {dirty}; commit notebooks "
        f"without outputs (regenerate with: jupytext --to ipynb {source.name})"
    )
    assert "widgets" not in nb.metadata, (
        f"{notebook.name} stores ipywidgets state in its metadata; commit it without outputs"
    )
