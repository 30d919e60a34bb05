"""The student's first hour in JupyterLab, in headless Chromium with outside requests blocked.

A fresh Jupyter profile (``JUPYTER_CONFIG_DIR`` = an empty folder), then
``course-kit student-setup --prefix`` that folder, as ``docs/student_setup.md``
says; JupyterLab is started on the M3 student copy and the browser checks what
the student sees:

* the *Nbgrader* menu has one entry, *Validate* (no Assignment List, Course
  List, Formgrader or Create Assignment); the toolbar's Validate button stays;
* a locked cell looks different (computed style: its editor's background is
  not the code cell's grey, 245,245,245) and says "locked / read-only" in its
  prompt column, which the active cell's toolbar does not cover;
* *Nbgrader -> Validate* on the blank notebook lists failing visible tests by
  their first line, wraps long lines (no ``<pre>`` wider than its box), does
  not repeat an exercise's hidden-test cell, shows no frame of ``grading.py``;
* after the student writes one exercise (typed into the cell's model, as the
  editor does) Validate no longer lists it.

Screenshots of each step go to ``build/screenshots/student/``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import browser
import pytest

from autograder.notebook import notebooks as nbs
from autograder.paths import REPO_ROOT

pytestmark = pytest.mark.slow
SHOTS = REPO_ROOT / "build" / "screenshots" / "student"
NEWS_PLUGIN = "@jupyterlab/apputils-extension:announcements"
ASSIGNMENT = "m3_rlhf"
FIXED = "dpo_implicit_reward"  # the exercise the student writes
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _solution_source(exercise: str) -> str:
    """The master's answer to ``exercise``, markers removed (what a student would write)."""
    master = nbs.read_source(REPO_ROOT / "solutions" / ASSIGNMENT / f"{ASSIGNMENT}.py")
    cell = next(
        c
        for c in master.cells
        if c.metadata.get("nbgrader", {}).get("grade_id") == f"{exercise}__solution"
    )
    return "\n".join(
        ln
        for ln in cell.source.splitlines()
        if "## BEGIN SOLUTION" not in ln and "## END SOLUTION" not in ln
    )


class _Lab:
    """``jupyter lab`` on ``work`` with the Jupyter config folder ``profile`` (127.0.0.1)."""

    def __init__(self, work: Path, profile: Path):
        self.port, self.token = _free_port(), "kit-" + os.urandom(8).hex()
        env = {
            **os.environ,
            "JUPYTER_CONFIG_DIR": str(profile),
            "JUPYTER_DATA_DIR": str(profile / "data"),
            "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}",
        }
        cmd = [
            str(BIN / "jupyter"),
            "lab",
            "--no-browser",
            f"--port={self.port}",
            "--ip=127.0.0.1",
            f"--ServerApp.token={self.token}",
            "--ServerApp.password=",
            "--LabApp.expose_app_in_browser=True",
            f"--ServerApp.root_dir={work}",
        ]
        if os.geteuid() == 0:
            cmd.append("--allow-root")
        self.log = tempfile.NamedTemporaryFile(prefix="student-lab-", suffix=".log", delete=False)
        self.proc = subprocess.Popen(
            cmd, cwd=work, env=env, stdout=self.log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                urllib.request.urlopen(
                    f"http://127.0.0.1:{self.port}/api/status?token={self.token}", timeout=5
                )
                return
            except OSError:
                if self.proc.poll() is not None:
                    break
                time.sleep(0.5)
        self.stop()
        raise RuntimeError(f"jupyter lab did not start:\n{Path(self.log.name).read_text()[-3000:]}")

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}/{path}?token={self.token}"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


MENU = (
    "[...document.querySelectorAll('.lm-MenuBar-item')]"
    ".find(e => e.textContent.trim() === 'Nbgrader')"
)
MENU_ITEMS = (
    "[...document.querySelectorAll('.lm-Menu:not(.lm-MenuBar) .lm-Menu-item:not(.lm-mod-hidden)"
    " .lm-Menu-itemLabel')].map(e => e.textContent.trim())"
)
VALIDATE_ITEM = (
    "[...document.querySelectorAll('.lm-Menu .lm-Menu-item')]"
    ".find(e => e.textContent.trim() === 'Validate')"
)
CODE_CELLS = "[...document.querySelectorAll('.jp-Notebook .jp-CodeCell')]"
IS_LOCKED = "(c => !!c.querySelector('.jp-InputArea-editor .jp-mod-readOnly'))"
BOTH_CELLS = f"{CODE_CELLS}.some({IS_LOCKED}) && {CODE_CELLS}.some(c => !{IS_LOCKED}(c))"
SCROLL_DOWN = (
    "document.querySelector('.jp-NotebookPanel .jp-WindowedPanel-outer').scrollBy(0, 500); true"
)
LOCKED_EDITOR = f"{CODE_CELLS}.find({IS_LOCKED}).querySelector('.jp-InputArea-editor')"
#: the editor backgrounds of a locked and an unlocked code cell, the lock label's text
LOCK_STYLE = f"""(() => {{
  const cells = {CODE_CELLS};
  const locked = cells.find({IS_LOCKED}), open = cells.find(c => !{IS_LOCKED}(c));
  if (!locked || !open) return null;
  const bg = c => getComputedStyle(c.querySelector('.jp-InputArea-editor')).backgroundColor;
  const prompt = locked.querySelector('.jp-InputPrompt');
  return {{locked: bg(locked), open: bg(open),
           label: getComputedStyle(prompt, '::after').content}};
}})()"""
#: does the active (locked) cell's toolbar overlap the prompt column that holds the lock label?
TOOLBAR_OVER_LABEL = """(() => {
  const cell = document.querySelector('.jp-Notebook .jp-Cell.jp-mod-active');
  if (!cell || !cell.querySelector('.jp-InputArea-editor .jp-mod-readOnly')) return 'not locked';
  // JupyterLab hides the toolbar while it would cover the first line of code
  // (jp-toolbar-overlap); measure where it is drawn when it shows
  cell.classList.remove('jp-toolbar-overlap');
  const bar = cell.querySelector('.jp-cell-toolbar');
  if (!bar || !bar.getBoundingClientRect().width) return 'no toolbar';
  const a = bar.getBoundingClientRect();
  const b = cell.querySelector('.jp-InputPrompt').getBoundingClientRect();
  return !(a.right <= b.left || b.right <= a.left || a.bottom <= b.top || b.bottom <= a.top);
})()"""
#: the student writes an exercise: the source goes into the cell's model, as typing does
WRITE_CELL = """(() => {
  const nb = window.jupyterapp.shell.currentWidget.content;
  const cell = nb.widgets.find(
    w => (w.model.getMetadata('nbgrader') || {}).grade_id === GRADE_ID);
  cell.model.sharedModel.setSource(SOURCE);
  return true;
})()"""
REPORT = """(() => {
  const m = document.querySelector('#validation-message');
  if (!m) return null;
  const pres = [...m.querySelectorAll('pre')];
  return {text: m.innerText, pres: pres.length,
          wide: pres.filter(p => p.scrollWidth > p.clientWidth + 1).length,
          wrap: pres.map(p => getComputedStyle(p).whiteSpace)};
})()"""


def _validate(s: browser.Session, png: Path) -> dict:
    """*Nbgrader -> Validate* (clicked), the report once it is shown, a screenshot of it."""
    s.eval("document.querySelectorAll('.jp-Dialog').forEach(d => d.remove()); true")
    s.click(MENU)
    s.wait(f"{MENU_ITEMS}.length > 0", 20, "the Nbgrader menu to open")
    s.click(VALIDATE_ITEM)
    report = s.wait(REPORT, 300, "the Validate report")
    time.sleep(0.5)
    s.screenshot(png)
    return report


def test_the_students_first_hour(tmp_path):
    """Fresh profile, student-setup, open M3, Validate blank, write one exercise, Validate."""
    profile, work = tmp_path / "jupyter", tmp_path / "work"
    profile.mkdir()
    shutil.copytree(REPO_ROOT / "assignments" / ASSIGNMENT, work)
    setup = subprocess.run(
        [str(BIN / "course-kit"), "student-setup", "--prefix", str(profile)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert setup.returncode == 0, setup.stderr
    SHOTS.mkdir(parents=True, exist_ok=True)
    lab = _Lab(work, profile)
    try:
        with browser.Session(width=1400, height=1000) as s:
            s.goto(
                lab.url(f"lab/tree/{ASSIGNMENT}.ipynb"),
                ready="!!window.jupyterapp && !!document.querySelector('.jp-Notebook .jp-Cell')",
                timeout=180,
            )
            s.wait(
                "!!document.querySelector('.jp-NotebookPanel .validate-button')",
                60,
                "the Validate button",
            )
            # locked cells: the setup cell vs the first answer cell (cells render when in view)
            for _ in range(30):
                if s.eval(BOTH_CELLS):
                    break
                s.eval(SCROLL_DOWN)
                time.sleep(0.4)
            style = s.eval(LOCK_STYLE)
            assert style, "no locked and unlocked code cell rendered"
            rgb = [int(v) for v in re.findall(r"\d+", style["locked"])[:3]]
            assert max(abs(v - 245) for v in rgb) >= 20, (
                f"a locked cell's background {style['locked']} looks like a code cell's"
                f" ({style['open']})"
            )
            assert "locked" in style["label"] and "read-only" in style["label"], style
            s.click(LOCKED_EDITOR)
            time.sleep(0.8)
            overlap = s.eval(TOOLBAR_OVER_LABEL)
            assert overlap is False, f"the active cell's toolbar covers the lock label ({overlap})"
            s.screenshot(SHOTS / "1_opened_m3.png")
            # the Nbgrader menu
            s.click(MENU)
            items = s.wait(f"{MENU_ITEMS}.length > 0 && {MENU_ITEMS}", 20, "the Nbgrader menu")
            s.screenshot(SHOTS / "2_nbgrader_menu.png")
            assert items == ["Validate"], f"the Nbgrader menu offers {items}"
            s.escape()
            # Validate on the blank notebook
            blank = _validate(s, SHOTS / "3_validate_blank.png")
            text = blank["text"]
            assert "The following cell failed" in text, text[:2000]
            assert "grading.py" not in text, "the report shows frames of grading.py"
            assert blank["wide"] == 0 and set(blank["wrap"]) == {"pre-wrap"}, blank
            assert f"require_attempted({FIXED})" not in text, (
                "an exercise's hidden-test cell repeats its visible failure"
            )
            assert f'grading.Report("{FIXED}"' in text
            # the student writes one exercise, then Validate again
            s.escape()
            write = WRITE_CELL.replace("GRADE_ID", json.dumps(f"{FIXED}__solution"))
            assert s.eval(write.replace("SOURCE", json.dumps(_solution_source(FIXED))))
            fixed = _validate(s, SHOTS / "4_validate_after_one_exercise.png")
            assert f'grading.Report("{FIXED}"' not in fixed["text"], "the written exercise fails"
            before = text.count("The following cell failed")
            assert 0 < fixed["text"].count("The following cell failed") < before
            assert s.outside == [], f"JupyterLab asked outside: {s.outside[:5]}"
            # JupyterLab's news question is switched off: its plugin is not even registered,
            # and no pop-up asks about news after all this time in the lab
            assert s.eval(f"window.jupyterapp.hasPlugin({json.dumps(NEWS_PLUGIN)})") is False
            assert "Jupyter news" not in s.eval("document.body.innerText")
    finally:
        lab.stop()
