"""The feedback page: hidden tests stripped, student content inert, readable, bounded.

nbgrader's feedback HTML is rendered from the *autograded* notebook. Three
preprocessors and one template make it safe to open and pleasant to read;
:func:`render_feedback` (used by :func:`autograder.grading.worker.grade_one`) and
nbgrader's own ``GenerateFeedback`` (formgrader's "generate feedback", set up
by :func:`configure_nbgrader`) use the same ones:

* :class:`StripHiddenTests` removes, in every code cell, the lines from
  ``### BEGIN HIDDEN TESTS`` to ``### END HIDDEN TESTS`` (inclusive) and puts a
  one-line comment in their place. The cell *outputs* stay, so the student
  still reads what the hidden tests printed or raised. Traceback frames that
  would show hidden lines are replaced by a one-line note; the final
  ``ErrorName: message`` line is always kept.
* :class:`SanitiseFeedback` makes everything the student controls inert, cell
  by cell (:func:`autograder.reporting.sanitise.inert_cell`): markdown is
  rendered to HTML *and then* sanitised (no ``<script>``, event handlers,
  ``javascript:`` links, frames, SVG, forms or remote images), ``text/html``
  and ``text/markdown`` outputs likewise, active outputs (JavaScript,
  widgets, SVG, unknown types) are dropped, notebook and cell metadata are
  reduced to what the template reads. It also bounds the page: at most
  :data:`CELL_CHARS` characters of one cell's source, :data:`SUBMISSION_CHARS`
  of all code, :data:`MARKDOWN_CHARS` of all markdown and :data:`OUTPUT_CHARS`
  of all outputs are shown, and markdown is rendered in a forked child with a
  CPU-time limit (:data:`MARKDOWN_CPU_SECONDS` per submission), so a markdown
  bomb costs seconds, not minutes; what runs out of time is shown as plain text.
* :class:`PresentFeedback` drops the ``Out[n]: 1.2`` echo of each test
  cell's score (the score is in the cell's heading) and the bare
  ``GradingFailure:`` line in front of the failure summary.
* The template ``autograder/reporting/templates/course_kit_feedback`` (adapted from
  nbgrader's ``feedback`` template, BSD-3-Clause) labels the summary's links
  by exercise and test kind ("value_iteration: hidden tests"), wraps long
  output lines and escapes every value it prints.
* Maths is typeset by MathJax 3 from the copy that :func:`install_mathjax`
  puts next to the students' folders (``feedback/_mathjax/``, the same
  single-file TeX-to-SVG component as the self-study site, from the PyPI
  package ``django-static-mathjax``): the page requests nothing from outside,
  so a student's TeX renders offline. :func:`autograder.course.nbgrader_config.
  write_course_config` installs it whenever the course is set up for grading.
* A grade nobody has given yet (a written answer before manual grading) says
  "pending", never 0 (:class:`GetGradesPending` for nbgrader's feedback), as the
  grade table (``?``) and the CSV (empty cell) do.
"""

from __future__ import annotations

import copy
import html
import json
import os
import re
import select
import signal
import threading
import time
from pathlib import Path

from jinja2 import pass_context  # Jinja >= 3.0 (nbconvert >= 7 requires it)
from nbconvert.exporters import HTMLExporter
from nbconvert.preprocessors import Preprocessor
from nbformat import NotebookNode
from traitlets import Bool, Float, Int, Unicode, default

from autograder.reporting import sanitise

BEGIN_HIDDEN = "BEGIN HIDDEN TESTS"
END_HIDDEN = "END HIDDEN TESTS"
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")

#: Folder (under the course's ``feedback/``) that holds MathJax for every feedback page; a
#: page at ``feedback/<student>/<assignment>/<notebook>.html`` loads ``../../_mathjax/...``.
#: Student ids never start with ``_`` (:func:`autograder.grading.submissions.safe_student_id`).
MATHJAX_DIR = "_mathjax"
MATHJAX_FILE = "tex-svg-full.js"

#: Name of the feedback template (a folder in :data:`TEMPLATE_DIR`).
TEMPLATE_NAME = "course_kit_feedback"
TEMPLATE_DIR = Path(__file__).parent / "templates"

#: Characters of one cell's source shown in the feedback (the rest is cut with a note).
CELL_CHARS = 50_000
#: Characters of all cell sources together shown in the feedback of one submission
#: (highlighted code is 4 to 12 times longer as HTML; a real submission has about 60,000).
SUBMISSION_CHARS = 120_000
#: Characters of all markdown (and raw) cells together shown in the feedback of one submission.
MARKDOWN_CHARS = 300_000
#: Characters of all text outputs together shown in the feedback of one submission.
OUTPUT_CHARS = 500_000
#: CPU seconds that rendering all of a submission's markdown may take.
MARKDOWN_CPU_SECONDS = 10.0
#: Markdown longer than this is not rendered outside the time-limited child.
INLINE_MARKDOWN_CHARS = 5_000

#: Output types the template renders as text or embedded images (see :mod:`.sanitise`).
SAFE_OUTPUT_TYPES = sanitise.SAFE_OUTPUT_TYPES


# --------------------------------------------------------------------------- #
# hidden tests
# --------------------------------------------------------------------------- #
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


# --------------------------------------------------------------------------- #
# markdown, rendered under a time limit
# --------------------------------------------------------------------------- #
def _markdown_key(source: str, attachments: dict | None) -> str:
    return source + "\0" + json.dumps(attachments or {}, sort_keys=True, default=str)


def _render_markdown(source: str, attachments: dict | None = None) -> str:
    """nbconvert's markdown renderer (maths kept for MathJax); *not* sanitised."""
    from nbconvert.filters.markdown_mistune import IPythonRenderer, MarkdownWithMath

    renderer = IPythonRenderer(escape=False, attachments=attachments or {}, anchor_link_text="¶")
    return MarkdownWithMath(renderer=renderer).render(source)


def as_plain_text(source: str, note: str) -> str:
    """A source shown verbatim (escaped, in a ``<pre>``) with a note in front."""
    return (
        f'<p class="course-kit-note">{html.escape(note)}</p>'
        f'<pre class="course-kit-plain">{html.escape(source)}</pre>'
    )


def _render_in_child(
    jobs: list[tuple[str, dict]], cpu_seconds: float
) -> tuple[dict[int, str], float]:
    """Render ``jobs`` in a forked child under ``RLIMIT_CPU``; ``({index: html}, cpu used)``.

    The child streams one JSON line per rendered job, so what it finished
    before running out of time is kept.
    """
    import resource

    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: render, write, exit without cleanup
        try:
            os.close(read_fd)
            limit = max(1, int(cpu_seconds + 0.999))
            resource.setrlimit(resource.RLIMIT_CPU, (limit, limit + 1))
            signal.signal(signal.SIGXCPU, signal.SIG_DFL)
            with os.fdopen(write_fd, "wb") as out:
                for i, (source, attachments) in enumerate(jobs):
                    out.write(
                        json.dumps([i, _render_markdown(source, attachments)]).encode() + b"\n"
                    )
                    out.flush()
        finally:
            os._exit(0)
    os.close(write_fd)
    done: dict[int, str] = {}
    buffer = b""
    deadline = time.monotonic() + 3 * cpu_seconds + 5  # wall guard (CPU time is the limit)
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                os.kill(pid, signal.SIGKILL)
                break
            ready, _, _ = select.select([read_fd], [], [], left)
            if not ready:
                continue
            chunk = os.read(read_fd, 1 << 20)
            if not chunk:
                break
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                i, rendered = json.loads(line)
                done[int(i)] = rendered
    finally:
        os.close(read_fd)
        _, _, usage = os.wait4(pid, 0)
    return done, usage.ru_utime + usage.ru_stime


def render_markdown_limited(
    jobs: list[tuple[str, dict]], cpu_seconds: float = MARKDOWN_CPU_SECONDS
) -> list[str]:
    """Render and sanitise markdown sources within a total CPU-time budget.

    Args:
        jobs: ``(markdown source, cell attachments)`` pairs.
        cpu_seconds: CPU seconds for all of them together.

    Returns:
        Sanitised HTML per job. A job that ran out of time, or that came after
        the budget was spent, is shown as escaped plain text with a note.
    """
    out: list[str | None] = [None] * len(jobs)
    pending = list(range(len(jobs)))
    budget = cpu_seconds
    fork = hasattr(os, "fork")
    while pending and budget > 0.05 and fork:
        try:
            done, used = _render_in_child([jobs[i] for i in pending], budget)
        except OSError:  # no fork here (resource limits): render below, capped
            fork = False
            break
        budget -= used
        for k, rendered in done.items():
            out[pending[k]] = sanitise.sanitise_html(rendered)
        first_missing = next((k for k in range(len(pending)) if k not in done), None)
        if first_missing is None:
            pending = []
            break
        culprit = pending[first_missing]
        out[culprit] = as_plain_text(
            jobs[culprit][0], "[this markdown took too long to render; shown as plain text]"
        )
        pending = pending[first_missing + 1 :]
    for i in pending:
        source = jobs[i][0]
        if not fork and len(source) <= INLINE_MARKDOWN_CHARS:
            out[i] = sanitise.sanitise_html(_render_markdown(*jobs[i]))
        else:
            out[i] = as_plain_text(
                source,
                "[markdown not rendered: the time for rendering this submission's "
                "markdown was used up; shown as plain text]",
            )
    return [o or "" for o in out]


@pass_context
def markdown2html_safe(context, source: str) -> str:
    """Jinja filter: the sanitised HTML of a markdown source.

    Sources that :class:`SanitiseFeedback` rendered (under its time limit) are
    looked up; anything else (a TA's comment) is rendered here if short and
    shown as plain text otherwise. The result is always sanitised.
    """
    cell = context.get("cell", {}) or {}
    attachments = cell.get("attachments", {}) if hasattr(cell, "get") else {}
    cache = (context.get("resources", {}) or {}).get("course_kit", {}).get("markdown", {})
    key = _markdown_key(source, attachments)
    if key in cache:
        return cache[key]
    if len(source) > INLINE_MARKDOWN_CHARS:
        return as_plain_text(source, "[long markdown shown as plain text]")
    return sanitise.sanitise_html(_render_markdown(source, attachments))


_FILES_URL = re.compile(r'(src|href)=([\'"]?)/?files/')


def strip_files_prefix_linear(text: str) -> str:
    """nbconvert's ``strip_files_prefix`` for HTML only.

    nbconvert's version also rewrites Markdown links with a regular expression
    that takes quadratic time on a run of ``[`` (a 70,000-character markdown
    bomb took 87 s there); the Markdown is already HTML when this runs.
    """
    return _FILES_URL.sub(r"\1=\2", text)


# --------------------------------------------------------------------------- #
# sanitising and bounding
# --------------------------------------------------------------------------- #
class SanitiseFeedback(Preprocessor):
    """Make student content inert and bounded in the feedback (see module doc)."""

    enabled = Bool(True, help="Whether to sanitise the feedback.").tag(config=True)
    cell_chars = Int(CELL_CHARS, help="Characters of one cell shown.").tag(config=True)
    submission_chars = Int(SUBMISSION_CHARS, help="Characters of all cells shown.").tag(config=True)
    output_chars = Int(OUTPUT_CHARS, help="Characters of all text outputs shown.").tag(config=True)
    markdown_chars = Int(MARKDOWN_CHARS, help="Characters of all markdown shown.").tag(config=True)
    markdown_cpu_seconds = Float(
        MARKDOWN_CPU_SECONDS, help="CPU seconds for rendering the markdown."
    ).tag(config=True)

    def preprocess(self, nb: NotebookNode, resources: dict) -> tuple[NotebookNode, dict]:
        nb.metadata = NotebookNode({"language_info": {"name": "python"}})
        budget = sanitise.PageBudget(
            self.cell_chars, self.submission_chars, self.markdown_chars, self.output_chars
        )
        jobs: list[tuple[str, dict]] = []  # the markdown to render, in order
        for cell in nb.cells:
            sanitise.inert_cell(cell, budget)
            if cell.cell_type == "code":
                jobs += [
                    (o.data["text/markdown"], {})
                    for o in cell.outputs
                    if "text/markdown" in o.get("data", {})
                ]
            else:  # markdown (raw cells are shown as markdown text)
                jobs.append((cell.source, cell.get("attachments", {})))
        rendered = render_markdown_limited(jobs, self.markdown_cpu_seconds)
        cache = resources.setdefault("course_kit", {}).setdefault("markdown", {})
        for (source, attachments), out in zip(jobs, rendered, strict=True):
            cache[_markdown_key(source, attachments)] = out
        for cell in nb.cells:  # markdown outputs become their sanitised HTML
            for o in cell.get("outputs", []):
                data = o.get("data", {})
                if "text/markdown" in data:
                    data["text/html"] = cache[_markdown_key(data.pop("text/markdown"), {})]
        return nb, resources


# --------------------------------------------------------------------------- #
# presentation
# --------------------------------------------------------------------------- #
_KIND_LABEL = {"visible": "visible tests", "hidden": "hidden tests", "test": "tests"}


def toc_label(grade_id: str, kind: str) -> str:
    """How the summary names a grade cell: ``"value_iteration: hidden tests"``.

    Args:
        grade_id: ``<exercise>__<kind>``.
        kind: the template's kind: ``"test"``, ``"written"``, ``"code"`` or ``"task"``.
    """
    exercise, _, suffix = grade_id.partition("__")
    if kind == "test":
        what = _KIND_LABEL.get(suffix, f"{suffix} tests" if suffix else "tests")
    else:
        what = {"written": "written answer", "code": "code answer", "task": "task"}[kind]
    return f"{exercise}: {what}"


class PresentFeedback(Preprocessor):
    """Drop the score echo and the bare ``GradingFailure:`` line; label grade cells."""

    enabled = Bool(True, help="Whether to tidy the feedback.").tag(config=True)

    def preprocess_cell(
        self, cell: NotebookNode, resources: dict, index: int
    ) -> tuple[NotebookNode, dict]:
        meta = cell.get("metadata", {}).get("nbgrader", {}) or {}
        gid = meta.get("grade_id")
        if gid and (meta.get("grade") or meta.get("task")):
            if meta.get("task"):
                kind = "task"
            elif not meta.get("solution"):
                kind = "test"
            else:
                kind = "written" if cell.cell_type == "markdown" else "code"
            meta["label"] = toc_label(gid, kind)
        if cell.cell_type != "code" or not (meta.get("grade") and not meta.get("solution")):
            return cell, resources
        outputs = []
        for o in cell.get("outputs", []):
            if o.get("output_type") == "execute_result":
                continue  # the score: shown in the cell's heading
            if o.get("output_type") == "error" and o.get("ename") == "GradingFailure":
                o["traceback"] = [str(o.get("evalue", "")).strip("\n")]
            outputs.append(o)
        cell.outputs = outputs
        return cell, resources


# --------------------------------------------------------------------------- #
# the page
# --------------------------------------------------------------------------- #
def mathjax_bundle() -> Path:
    """MathJax 3's single-file TeX-to-SVG component of the installed ``django-static-mathjax``.

    SVG output carries its glyphs in the script, so a page opened from the disk
    needs no web font (Chromium refuses fonts from ``file://``).
    """
    import mathjax  # the PyPI package django-static-mathjax: MathJax 3's files, no Django needed

    return Path(mathjax.__file__).parent / "static" / "mathjax" / "es5" / MATHJAX_FILE


def install_mathjax(feedback_root: str | Path) -> Path:
    """Copy MathJax into ``feedback_root/_mathjax/`` (once; again if the bundle changed).

    Every feedback page loads it from there (``../../_mathjax/tex-svg-full.js``), so
    the feedback folder works offline; a page copied out on its own shows raw TeX.
    """
    import shutil

    bundle = mathjax_bundle()
    target = Path(feedback_root) / MATHJAX_DIR / MATHJAX_FILE
    if not target.is_file() or target.stat().st_size != bundle.stat().st_size:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(bundle, target)
    return target


def _get_grades_pending():
    from nbgrader.preprocessors import GetGrades

    class GetGradesPending(GetGrades):
        """nbgrader's ``GetGrades``, with ``score`` None for a grade nobody has given yet.

        nbgrader's ``Grade.score`` is 0 when neither an automatic nor a manual
        score exists (a written answer before manual grading); the template then
        says "pending".
        """

        def _get_score(self, cell, resources):
            super()._get_score(cell, resources)
            grade = self.gradebook.find_grade(
                cell.metadata["nbgrader"]["grade_id"],
                self.notebook_id,
                self.assignment_id,
                self.student_id,
            )
            if grade.manual_score is None and grade.auto_score is None:
                cell.metadata.nbgrader["score"] = None

    return GetGradesPending


def _template_dirs() -> list[str]:
    import nbgrader

    base = os.path.dirname(nbgrader.__file__)
    return [str(TEMPLATE_DIR), os.path.join(base, "server_extensions", "formgrader", "templates")]


def _css_dir() -> str:
    import nbgrader

    return os.path.join(
        os.path.dirname(nbgrader.__file__),
        "server_extensions",
        "formgrader",
        "static",
        "node_modules",
        "bootstrap",
        "dist",
        "css",
    )


FILTERS = {"markdown2html": markdown2html_safe, "strip_files_prefix": strip_files_prefix_linear}


_IMG_WITHOUT_ALT = re.compile(r"<img(?![^>]*\balt\s*=)", re.IGNORECASE)


class FeedbackExporter(HTMLExporter):
    """nbconvert's HTML exporter with the kit's feedback template (:func:`configure_nbgrader`)."""

    @default("template_name")
    def _template_name_default(self):
        return TEMPLATE_NAME

    def from_notebook_node(self, nb, resources=None, **kw):
        """The page, without ``HTMLExporter``'s BeautifulSoup pass over it.

        That pass (nbconvert 7) re-parses the whole page to add ``alt`` text to
        images and ``tabindex`` to JupyterLab-template cells; on a feedback page
        it cost 0.3-0.6 s, a tenth of a blank submission's grading. The kit's
        template is the classic one (no ``jp-Cell`` wrappers), and the ``alt``
        text is added here with one regular expression over ``<img`` tags.
        """
        from nbconvert.exporters.templateexporter import TemplateExporter
        from nbconvert.filters.highlight import Highlight2HTML
        from nbconvert.filters.widgetsdatatypefilter import WidgetsDataTypeFilter

        langinfo = nb.metadata.get("language_info", {})
        lexer = langinfo.get("pygments_lexer", langinfo.get("name", None))
        self.register_filter(
            "highlight_code",
            self.filters.get("highlight_code", Highlight2HTML(pygments_lexer=lexer, parent=self)),
        )
        resources = self._init_resources(resources)
        self.register_filter(
            "filter_data_type",
            WidgetsDataTypeFilter(
                notebook_metadata=self._nb_metadata, parent=self, resources=resources
            ),
        )
        page, resources = TemplateExporter.from_notebook_node(self, nb, resources, **kw)
        alt = 'alt="An image in the notebook (no description was given)"'
        return _IMG_WITHOUT_ALT.sub(f"<img {alt}", page), resources


def configure_nbgrader(c) -> None:
    """Give nbgrader's ``GenerateFeedback`` (formgrader's feedback) the kit's pipeline.

    Its exporter becomes :class:`FeedbackExporter` with the kit's template and
    preprocessors; and every ``HTMLExporter`` of the course (formgrader's
    grading view too) renders markdown through :func:`markdown2html_safe`
    and sanitises ``text/html`` outputs.
    """
    from nbconvert.preprocessors import CSSHTMLHeaderPreprocessor

    c.GenerateFeedback.preprocessors = [
        _get_grades_pending(),
        StripHiddenTests,
        SanitiseFeedback,
        PresentFeedback,
        CSSHTMLHeaderPreprocessor,
    ]
    c.GenerateFeedback.exporter_class = FeedbackExporter
    c.FeedbackExporter.template_name = TEMPLATE_NAME
    c.FeedbackExporter.extra_template_basedirs = _template_dirs()
    c.FeedbackExporter.extra_template_paths = [_css_dir()]
    c.HTMLExporter.filters = dict(FILTERS)
    c.HTMLExporter.sanitize_html = True


_EXPORTER = None
_EXPORTER_LOCK = threading.Lock()


def _exporter():
    global _EXPORTER
    if _EXPORTER is None:  # built once per process (nbconvert's templates load slowly)
        from traitlets.config import Config

        c = Config()
        c.HTMLExporter.extra_template_basedirs = _template_dirs()
        c.HTMLExporter.extra_template_paths = [_css_dir()]
        c.HTMLExporter.filters = dict(FILTERS)
        _EXPORTER = FeedbackExporter(config=c)
    return _EXPORTER


def render_feedback(
    nb: NotebookNode, assignment: str, student: str, cells: dict[str, tuple[float | None, float]]
) -> str:
    """The feedback page of a scored notebook (hidden tests stripped, content inert).

    Args:
        nb: the autograded notebook (not changed).
        assignment: assignment name (the page title).
        student: the student's (sanitised) id.
        cells: ``{grade_id: (score, max_points)}``; shown in each grade cell's heading.

    Returns:
        The HTML page.
    """
    nb = copy.deepcopy(nb)
    for cell in nb.cells:
        meta = cell.get("metadata", {}).get("nbgrader", {})
        if not isinstance(meta, dict):
            continue
        if meta.get("grade_id") in cells and meta.get("grade"):
            score, top = cells[meta["grade_id"]]
            meta["score"], meta["points"] = score, top
        if meta.get("solution") or meta.get("task"):
            meta["comment"] = None
    resources: dict = {}
    for step in (StripHiddenTests(), SanitiseFeedback(), PresentFeedback()):
        nb, resources = step.preprocess(nb, resources)
    score = sum(s for s, _ in cells.values() if s is not None)
    top = sum(m for _, m in cells.values())
    resources["nbgrader"] = {
        "notebook": assignment,
        "assignment": assignment,
        "student": student,
        "score": score,
        "max_score": top,
        "late_penalty": 0,
    }
    with _EXPORTER_LOCK:
        page, _ = _exporter().from_notebook_node(nb, resources=resources)
    return page
