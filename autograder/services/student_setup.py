"""JupyterLab for students: only what works, locked cells marked, a short Validate report.

nbgrader's JupyterLab extension offers everyone Formgrader, Create Assignment,
Course List and Assignment List in its *Nbgrader* menu. In this course only
*Validate* works for students (there is no nbgrader exchange: submissions go
through the LMS), and the others fail with "Error fetching courses!" or show
instructor tools. ``course-kit student-setup`` (:func:`write_student_config`)
writes into the student's Jupyter config folder (``~/.jupyter``, or
``--prefix DIR``, which Jupyter reads when ``JUPYTER_CONFIG_DIR=DIR`` is set):

* ``labconfig/page_config.json``: nbgrader's plugins Formgrader, Create
  Assignment, Course List, Assignment List and its menu disabled (what
  ``jupyter labextension disable @jupyter/nbgrader:<plugin>`` writes); the
  Validate toolbar button stays; JupyterLab's news pop-up ("get notified about official
  Jupyter news?") is off too (:data:`JUPYTERLAB_PLUGINS_OFF`);
* ``labextensions/course-kit-student/``: a small JupyterLab extension (plain
  JavaScript, :data:`LAB_EXTENSION_JS`, no build step) with one command,
  *Validate*, that presses the current notebook's Validate button, and
  ``lab/user-settings/@jupyterlab/mainmenu-extension/plugin.jupyterlab-settings``
  puts it in an *Nbgrader* menu: *Nbgrader -> Validate* is the menu's only entry;
* ``jupyter_server_config.json``: the matching nbgrader server extensions
  off, this module's server extension on (short Validate report), JupyterLab's
  ``custom_css`` on and the extension's folder on ``LabApp.extra_labextensions_path``;
* ``custom/custom.css``: locked cells (read-only in the release: nbgrader sets
  ``editable: false``) get an amber background and border, and "locked /
  read-only" in the prompt column left of the cell, where the active cell's
  toolbar (top right) never covers it (plain text: an emoji needs a font that
  not every machine has); the Validate report wraps long lines.

The server extension (:func:`_load_jupyter_server_extension`) makes the
Validate dialog short: a failing cell is named by its first line, not its
whole source, and its error is the end of the traceback (the failure
message), capped at :data:`ERROR_CHARS`; a hidden-test cell that fails only
because its exercise is not written yet is left out when the exercise's
visible tests fail too (they say the same, with the visible test's message).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

NBGRADER_LAB_PLUGINS_OFF = (
    "@jupyter/nbgrader:formgrader",
    "@jupyter/nbgrader:create-assignment",
    "@jupyter/nbgrader:course-list",
    "@jupyter/nbgrader:assignment-list",
    "@jupyter/nbgrader:menu",  # its entries are the four above: the kit's menu replaces it
)
#: JupyterLab's news plugin asks every new user "Would you like to get notified about official
#: Jupyter news?" in a pop-up over the notebook; switching it off is what JupyterLab's own
#: documentation gives for turning the news feed off (no question, no request)
JUPYTERLAB_PLUGINS_OFF = ("@jupyterlab/apputils-extension:announcements",)
LAB_PLUGINS_OFF = NBGRADER_LAB_PLUGINS_OFF + JUPYTERLAB_PLUGINS_OFF
LAB_EXTENSION = "course-kit-student"
VALIDATE_COMMAND = "course-kit:validate"
MENU_ID = "jp-mainmenu-nbgrader"
#: the JupyterLab main menu's user settings (what Settings -> Main Menu edits)
MENU_SETTINGS = Path("lab", "user-settings", "@jupyterlab", "mainmenu-extension")

#: A federated JupyterLab extension written by hand (the container interface that
#: JupyterLab's loader calls: ``init`` and ``get``; no shared modules are needed): one
#: command that clicks the current notebook's Validate button (nbgrader's
#: ``validate-assignment`` plugin registers no command of its own).
LAB_EXTENSION_JS = """\
// course-kit student-setup: "Nbgrader -> Validate" runs nbgrader's Validate of the notebook.
(function () {
  var plugin = {
    id: "course-kit-student:validate",
    autoStart: true,
    activate: function (app) {
      function button() {
        var panel = app.shell.currentWidget;
        var node = (panel && panel.node) ||
          document.querySelector(".jp-NotebookPanel:not(.lm-mod-hidden)");
        // nbgrader's ToolbarButton: <jp-button class="validate-button"> (JupyterLab 4)
        return node ? node.querySelector(".jp-Toolbar .validate-button") : null;
      }
      app.commands.addCommand("course-kit:validate", {
        label: "Validate",
        caption: "Run the notebook in a fresh kernel and list the visible tests that fail",
        isEnabled: function () { return !!button(); },
        execute: function () { var b = button(); if (b) { b.click(); } }
      });
    }
  };
  window._JUPYTERLAB = window._JUPYTERLAB || {};
  window._JUPYTERLAB["course-kit-student"] = {
    init: function () { return Promise.resolve(); },
    get: function (module) {
      if (module !== "./extension") {
        return Promise.reject(new Error("course-kit-student has no module " + module));
      }
      return Promise.resolve(function () { return {__esModule: true, "default": [plugin]}; });
    }
  };
})();
"""
LAB_EXTENSION_PACKAGE = {
    "name": LAB_EXTENSION,
    "version": "1.0.0",
    "description": "Nbgrader -> Validate for students (written by course-kit student-setup)",
    "jupyterlab": {"_build": {"load": "remoteEntry.js", "extension": "./extension"}},
}
MENU = {
    "id": MENU_ID,
    "label": "Nbgrader",
    "rank": 1000,
    "items": [{"command": VALIDATE_COMMAND, "rank": 0}],
}
SERVER_EXTENSIONS = {
    "nbgrader.server_extensions.formgrader": False,
    "nbgrader.server_extensions.assignment_list": False,
    "nbgrader.server_extensions.course_list": False,
    "nbgrader.server_extensions.validate_assignment": True,
    "autograder.services.student_setup": True,
}
#: the user's main server config (what `jupyter server extension disable --user` edits): it
#: outranks the environment's jupyter_server_config.d/nbgrader.json, a .d file does not
SERVER_CONFIG_NAME = "jupyter_server_config.json"
ERROR_LINES = 6
ERROR_CHARS = 800
SOURCE_CHARS = 120

CUSTOM_CSS = """\
/* Course kit (course-kit student-setup): locked cells are read-only; say so. */
.jp-Cell:has(.jp-InputArea-editor.jp-mod-readOnly) .jp-InputArea-editor,
.jp-Cell:has(.jp-InputArea-editor .jp-mod-readOnly) .jp-InputArea-editor {
  background: #fbefd5;
  border-left: 4px solid #d4a72c;
}
.jp-Cell:has(.jp-InputArea-editor.jp-mod-readOnly) .jp-InputPrompt::after,
.jp-Cell:has(.jp-InputArea-editor .jp-mod-readOnly) .jp-InputPrompt::after {
  content: "locked\\A read-only";
  white-space: pre;
  display: block;
  margin-top: 2px;
  text-align: right;
  font: 10px/1.3 var(--jp-ui-font-family);
  color: #7a5c00;
  pointer-events: none;
}
/* the Validate report wraps long lines */
#validation-message pre { white-space: pre-wrap; overflow-wrap: anywhere; }
"""

_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def _read_json(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text(encoding="utf-8") or "{}")
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc}); fix or remove it first") from exc


def _merge_menu(path: Path) -> Path:
    """Put :data:`MENU` into the main menu's user settings (other menus kept)."""
    data = _read_json(path)
    menus = [m for m in data.get("menus", []) if m.get("id") != MENU_ID]
    data["menus"] = [*menus, MENU]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def _merge_json(path: Path, update: dict) -> Path:
    data = _read_json(path)
    for key, value in update.items():
        if isinstance(value, dict):
            data.setdefault(key, {})
            for k, v in value.items():
                if isinstance(v, dict):
                    data[key].setdefault(k, {}).update(v)
                else:
                    data[key][k] = v
        else:
            data[key] = value
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def write_student_config(prefix: str | Path | None = None) -> list[Path]:
    """Write the student JupyterLab configuration into ``prefix`` (default ``~/.jupyter``).

    Existing settings in those files are kept (merged). Returns the files written.
    Jupyter reads a ``prefix`` other than its config folder only when started with
    ``JUPYTER_CONFIG_DIR=<prefix>``.
    """
    if prefix is None:
        from jupyter_core.paths import jupyter_config_dir

        prefix = jupyter_config_dir()
    prefix = Path(prefix).resolve()
    ext_root = prefix / "labextensions"
    ext = ext_root / LAB_EXTENSION
    ext.mkdir(parents=True, exist_ok=True)
    (ext / "package.json").write_text(
        json.dumps(LAB_EXTENSION_PACKAGE, indent=2) + "\n", encoding="utf-8"
    )
    (ext / "remoteEntry.js").write_text(LAB_EXTENSION_JS, encoding="utf-8")
    server = prefix / SERVER_CONFIG_NAME
    extra = _read_json(server).get("LabApp", {}).get("extra_labextensions_path", [])
    extra = [*[e for e in extra if e != str(ext_root)], str(ext_root)]
    written = [
        _merge_json(
            prefix / "labconfig" / "page_config.json",
            {"disabledExtensions": {name: True for name in LAB_PLUGINS_OFF}},
        ),
        _merge_json(
            server,
            {
                "ServerApp": {"jpserver_extensions": dict(SERVER_EXTENSIONS)},
                "LabApp": {"custom_css": True, "extra_labextensions_path": extra},
            },
        ),
        ext / "package.json",
        _merge_menu(prefix / MENU_SETTINGS / "plugin.jupyterlab-settings"),
    ]
    css = prefix / "custom" / "custom.css"
    css.parent.mkdir(parents=True, exist_ok=True)
    old = css.read_text(encoding="utf-8") if css.is_file() else ""
    if CUSTOM_CSS not in old:
        css.write_text(
            old + ("\n" if old and not old.endswith("\n") else "") + CUSTOM_CSS, encoding="utf-8"
        )
    written.append(css)
    return written


# --------------------------------------------------------------------------- #
# the short Validate report (a Jupyter server extension)
# --------------------------------------------------------------------------- #
def short_error(text: str) -> str:
    """The end of a traceback (ANSI codes removed): the failure message, capped."""
    lines = [ln for ln in _ANSI.sub("", text or "").splitlines() if ln.strip()]
    tail = "\n".join(lines[-ERROR_LINES:])
    return tail if len(tail) <= ERROR_CHARS else "…" + tail[-ERROR_CHARS:]


def short_source(source: str) -> str:
    """The first meaningful line of a cell (not its whole source)."""
    for line in (source or "").splitlines():
        if line.strip() and not line.strip().startswith("#"):
            line = line.strip()
            return line if len(line) <= SOURCE_CHARS else line[:SOURCE_CHARS] + "…"
    return ""


def shorten(results: dict) -> dict:
    """Validate results with each cell's source cut to one line and errors to their end."""
    from nbconvert.filters import ansi2html

    for key in ("failed", "passed", "changed", "type_changed"):
        for cell in results.get(key, []) or []:
            if "source" in cell:
                cell["source"] = short_source(cell["source"])
            if "raw_error" in cell:
                cell["raw_error"] = short_error(cell["raw_error"])
                cell["error"] = ansi2html(cell["raw_error"])
    return results


def _exercise(cell) -> tuple[str, str]:
    grade_id = (cell.get("metadata", {}).get("nbgrader", {}) or {}).get("grade_id") or ""
    exercise, _, kind = grade_id.partition("__")
    return exercise, kind


def without_repeated_hidden(failed: list) -> list:
    """Failed cells less each hidden-test cell whose exercise's visible tests failed too.

    On a blank notebook every exercise fails twice: its visible tests (with their
    message) and its hidden-test cell (``grading.require_attempted``: "not
    implemented yet"). The second says nothing new, so the report keeps the first.
    """
    visible = {ex for ex, kind in map(_exercise, failed) if kind == "visible"}
    return [c for c in failed if not (_exercise(c)[1] == "hidden" and _exercise(c)[0] in visible)]


def _jupyter_server_extension_points():
    return [{"module": "autograder.services.student_setup"}]


def _load_jupyter_server_extension(serverapp) -> None:
    """Swap nbgrader's Validator in the Validate handler for one with a short report."""
    from nbgrader.server_extensions.validate_assignment import handlers
    from nbgrader.validator import Validator

    class ShortValidator(Validator):
        def _get_failed_cells(self, nb):
            return without_repeated_hidden(super()._get_failed_cells(nb))

        def validate(self, filename):
            return shorten(super().validate(filename))

    handlers.Validator = ShortValidator
    serverapp.log.info("course kit: short Validate reports")
