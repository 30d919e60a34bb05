"""The students' JupyterLab: only Validate, locked cells marked, a short Validate report."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from autograder.paths import REPO_ROOT, discover_assignments
from autograder.services import student_setup


def test_config_files_switch_off_what_students_cannot_use(tmp_path):
    (tmp_path / "labconfig").mkdir()
    (tmp_path / "labconfig" / "page_config.json").write_text('{"keep": 1}')
    written = student_setup.write_student_config(tmp_path)
    page = json.loads((tmp_path / "labconfig" / "page_config.json").read_text())
    assert page["keep"] == 1  # existing settings kept
    assert set(page["disabledExtensions"]) == set(student_setup.LAB_PLUGINS_OFF)
    assert "@jupyterlab/apputils-extension:announcements" in page["disabledExtensions"]
    assert "@jupyter/nbgrader:validate-assignment" not in page["disabledExtensions"]
    server = json.loads(written[1].read_text())
    ext = server["ServerApp"]["jpserver_extensions"]
    assert ext["nbgrader.server_extensions.formgrader"] is False
    assert ext["nbgrader.server_extensions.validate_assignment"] is True
    assert server["LabApp"]["custom_css"] is True
    css = (tmp_path / "custom" / "custom.css").read_text()
    assert "locked" in css and "jp-mod-readOnly" in css
    assert "@jupyter/nbgrader:menu" in page["disabledExtensions"]  # the kit's menu replaces it
    ext_root = tmp_path.resolve() / "labextensions"
    assert server["LabApp"]["extra_labextensions_path"] == [str(ext_root)]
    package = json.loads((ext_root / "course-kit-student" / "package.json").read_text())
    assert package["jupyterlab"]["_build"]["load"] == "remoteEntry.js"
    assert (
        student_setup.VALIDATE_COMMAND
        in (ext_root / "course-kit-student" / "remoteEntry.js").read_text()
    )
    menu_file = tmp_path / student_setup.MENU_SETTINGS / "plugin.jupyterlab-settings"
    menu_file.write_text(json.dumps({"menus": [{"id": "my-menu", "items": []}]}))
    student_setup.write_student_config(tmp_path)  # idempotent, keeps the user's menus
    assert (tmp_path / "custom" / "custom.css").read_text().count("locked cells are read-only") == 1
    menus = json.loads(menu_file.read_text())["menus"]
    assert [m["id"] for m in menus] == ["my-menu", student_setup.MENU_ID]
    assert menus[1]["items"] == [{"command": student_setup.VALIDATE_COMMAND, "rank": 0}]
    server = json.loads(written[1].read_text())
    assert server["LabApp"]["extra_labextensions_path"] == [str(ext_root)]  # not twice


@pytest.mark.slow
def test_jupyter_sees_the_student_config(tmp_path):
    """`jupyter server extension list` and `jupyter labextension list` report the result."""
    student_setup.write_student_config(tmp_path)
    env = {**os.environ, "JUPYTER_CONFIG_DIR": str(tmp_path)}
    jupyter = str(Path(sys.executable).with_name("jupyter"))
    server = subprocess.run(
        [jupyter, "server", "extension", "list"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    text = re.sub(r"\x1b\[[0-9;]*m", "", server.stdout + server.stderr)
    ours = text.split(f"Config dir: {tmp_path}", 1)[-1].split("Config dir:", 1)[0]
    assert "nbgrader.server_extensions.formgrader disabled" in ours, text[-3000:]
    assert "nbgrader.server_extensions.course_list disabled" in ours
    assert "nbgrader.server_extensions.validate_assignment enabled" in ours
    assert "autograder.services.student_setup enabled" in ours
    lab = subprocess.run(
        [jupyter, "labextension", "list"], env=env, capture_output=True, text=True, timeout=120
    )
    text = re.sub(r"\x1b\[[0-9;]*m", "", lab.stdout + lab.stderr)
    for plugin in student_setup.LAB_PLUGINS_OFF:
        assert plugin in text, f"{plugin} not reported disabled:\n{text[-2000:]}"


@pytest.mark.parametrize("assignment", discover_assignments(REPO_ROOT))
def test_locked_cells_of_the_release_are_read_only(assignment):
    """Every locked cell of the student copy is read-only and undeletable in JupyterLab."""
    release = REPO_ROOT / "assignments" / assignment / f"{assignment}.ipynb"
    if not release.is_file():
        pytest.fail(f"no student copy {release} (run course-kit build)")
    nb = nbformat.read(release, as_version=4)
    locked = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("locked")]
    assert locked
    bad = [
        c.get("id")
        for c in locked
        if c.metadata.get("editable") is not False or c.metadata.get("deletable") is not False
    ]
    assert not bad, f"locked cells that JupyterLab would let students edit: {bad[:5]}"


def test_validate_report_is_short():
    source = "# checks the thing\nreport = grading.Report('x', points=2)\n" + "x = 1\n" * 200
    error = "\x1b[31mTraceback\x1b[0m\n" + "  frame\n" * 300 + "GradingFailure: x is wrong: 3 != 4"
    out = student_setup.shorten(
        {"failed": [{"source": source, "raw_error": error, "error": "html"}]}
    )
    cell = out["failed"][0]
    assert cell["source"] == "report = grading.Report('x', points=2)"
    assert cell["raw_error"].endswith("GradingFailure: x is wrong: 3 != 4")
    assert len(cell["raw_error"]) <= student_setup.ERROR_CHARS + 1
    assert "\x1b" not in cell["raw_error"]


def test_validate_leaves_out_a_hidden_cell_that_repeats_its_visible_failure():
    """A blank exercise fails twice (visible, hidden); the report keeps the visible test."""

    def cell(grade_id):
        return nbformat.v4.new_code_cell(metadata={"nbgrader": {"grade_id": grade_id}})

    failed = [cell("a__visible"), cell("a__hidden"), cell("b__hidden"), cell("q__answer")]
    kept = student_setup.without_repeated_hidden(failed)
    assert [c.metadata.nbgrader.grade_id for c in kept] == ["a__visible", "b__hidden", "q__answer"]
