"""Lecture widgets work after Restart & Run All: every callback, moved in the same kernel.

Executing a lecture top to bottom does not exercise its widgets: the first draw
happens with the default values before later cells run. A reader moves a slider
*after* Run All, when later cells may have reassigned the globals a callback
reads (M4a's ``d``, M4b's ``world``), and the figure is redrawn only if the
callback shows it (ipywidgets 8 flushes figures only for a backend it
recognises; M1's callback never called ``plt.show()``).

For each lecture, :func:`tests._lecture_kernel.run_lecture` executes it in a
fresh kernel and then moves every control of every ``ipywidgets.interactive``
to up to three other values of its range (generic: new lectures are covered
without listing their widgets). Each move must raise nothing and publish a
figure. A synthetic lecture with the three broken patterns checks that the
probe catches them.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from _lecture_kernel import lecture_params, run_lecture, run_lecture_once

LECTURES = Path(__file__).resolve().parents[1] / "lectures"
SOURCES = sorted(LECTURES.glob("*.py"))

HEADER = """\
# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---
"""


def _problems(run) -> list[str]:
    """Every widget move that raised or drew no figure, as readable lines."""
    bad = []
    for move in run.moves:
        where = f"{move['callback']}: {move['control']} = {move['value']}"
        if move["errors"]:
            bad.append(f"{where} raised:\n{move['errors'][0].strip()}")
        elif move["images"] < 1:
            bad.append(
                f"{where} drew no figure (end the callback with plt.show(): ipywidgets 8 "
                "redraws only figures that are shown)"
            )
    return bad


@pytest.mark.slow
@pytest.mark.parametrize("source", lecture_params(SOURCES, None))
def test_every_widget_redraws_after_run_all(source):
    """After Run All, moving any control of any widget redraws its figure without error."""
    run = run_lecture_once(source)
    assert run.error is None, f"{source.name} raised while executing:\n{run.error}"
    assert run.n_widgets >= 1, f"{source.name} created no ipywidgets.interactive widget"
    moved = {m["widget"] for m in run.moves}
    assert moved == set(range(run.n_widgets)), (
        f"{source.name}: widgets {sorted(set(range(run.n_widgets)) - moved)} have no control "
        "with a range to move (sliders, dropdowns, toggles are supported)"
    )
    problems = _problems(run)
    assert not problems, (
        f"{source.name}: {len(problems)} of {len(run.moves)} widget moves failed after "
        "Restart & Run All (bind what a callback needs in a factory function or as default "
        "arguments, never read globals that later cells reassign):\n" + "\n".join(problems)
    )


@pytest.mark.slow
def test_probe_catches_the_broken_patterns(tmp_path):
    """A callback reading a reassigned global, one without plt.show(), and a good one."""
    body = textwrap.dedent("""
        # %%
        import ipywidgets as widgets
        import matplotlib.pyplot as plt
        import numpy as np

        scale = np.array([1.0])


        def reads_global(k=1.0):
            fig, ax = plt.subplots()
            ax.plot([0, 1], [0, k * float(scale)])  # fails once scale has 2 entries
            plt.show()


        def never_shows(k=1.0):
            fig, ax = plt.subplots()
            ax.plot([0, 1], [0, k])


        def make_good(scale):
            def good(k=1.0, kind="a"):
                fig, ax = plt.subplots()
                ax.plot([0, 1], [0, k * float(scale[0])])
                plt.show()
            return good


        w1 = widgets.interactive(reads_global, k=widgets.FloatSlider(1.0, min=0, max=2))
        w2 = widgets.interactive(never_shows, k=widgets.FloatSlider(1.0, min=0, max=2))
        w3 = widgets.interactive(make_good(scale), k=widgets.FloatSlider(1.0, min=0, max=2),
                                 kind=widgets.Dropdown(options=["a", "b", "c"]))
        w1

        # %%
        scale = np.array([1.0, 2.0])  # a later cell reassigns the global
        """)
    source = tmp_path / "synthetic_lecture.py"
    source.write_text(HEADER + body, encoding="utf-8")
    run = run_lecture(source)
    assert run.error is None, run.error
    assert run.n_widgets == 3
    by_callback: dict[str, list[dict]] = {}
    for move in run.moves:
        by_callback.setdefault(move["callback"].split(".")[0], []).append(move)
    assert all(m["errors"] for m in by_callback["reads_global"]), by_callback["reads_global"]
    assert all(m["images"] == 0 and not m["errors"] for m in by_callback["never_shows"])
    good = by_callback["make_good"]
    assert len(good) == 2 + 2, good  # two slider values, two other dropdown options
    assert all(m["images"] >= 1 and not m["errors"] for m in good), good
    problems = _problems(run)
    assert len(problems) == len(by_callback["reads_global"]) + len(by_callback["never_shows"])
    assert any("plt.show()" in p for p in problems)
