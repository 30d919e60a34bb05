"""The feedback page: student content is inert (checked in headless Chromium), bounded, readable.

The XSS payloads are those of the grader-security issue (``<script>``,
``<img onerror>``, ``javascript:`` links) plus new ones per vector: markdown
HTML, cell outputs of every active type, attachments, metadata. Each payload,
if it ran, would set a marker that the test reads back from the browser
(the page's title, an attribute of the harness page, or a request to a
local port). A positive control renders the same notebook with nbgrader's
plain feedback template and must see the payloads fire: the harness can
fail.
"""

from __future__ import annotations

import http.server
import re
import resource
import threading
import time
from html.parser import HTMLParser
from pathlib import Path

import browser
import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

from autograder.paths import REPO_ROOT
from autograder.reporting import feedback

MARK = "'XSS' + 'FIRED'"  # what a payload writes; the literal XSSFIRED appears only if it ran


def _js(port: int) -> str:
    return (
        f"document.title = {MARK}; top.document.body.setAttribute('data-xss', {MARK}); "
        f"new Image().src = 'http://127.0.0.1:{port}/fired'"
    )


def payload_notebook(port: int) -> nbformat.NotebookNode:
    js = _js(port)
    js_attr = js.replace("'", "&#39;")
    markdown = [
        f"<script>{js}</script>",
        f'<img src="x" onerror="{js_attr}">',
        f"[click me](javascript:{js})",
        f'<a href="javascript:{js_attr}">a link</a>',
        f'<a href="JaVaScRiPt&colon;{js_attr}">entity link</a>',
        f'<iframe srcdoc="<script>{js_attr}</script>"></iframe>',
        f'<svg onload="{js_attr}"><circle r="4"/></svg>',
        f'<details open ontoggle="{js_attr}"><summary>s</summary></details>',
        f'<input autofocus onfocus="{js_attr}">',
        f'<object data="data:text/html,<script>{js}</script>"></object>',
        f'<math><a xlink:href="javascript:{js_attr}">maths link</a></math>',
        f'<form><button formaction="javascript:{js_attr}">go</button></form>',
        f'<div style="background:url(javascript:{js_attr})" onmouseover="{js_attr}">hover</div>',
        f'<meta http-equiv="refresh" content="0;url=javascript:{js_attr}">',
        f'<base href="javascript:{js_attr}//">',
        f"![pic](javascript:{js})",
        '<a href="data:text/html;base64,PHNjcmlwdD5hbGVydCgxKTwvc2NyaXB0Pg==">data link</a>',
        "</div></div></div><script>" + js + "</script>",
        f"$x$ <style>@import url('http://127.0.0.1:{port}/css');</style>",
    ]
    nb = new_notebook()
    nb.metadata["widgets"] = {
        "application/vnd.jupyter.widget-state+json": {
            "state": {},
            "version_major": 2,
            "version_minor": 0,
            "x": f"</script><script>{js}</script>",
        }
    }
    nb.cells = [new_markdown_cell(m) for m in markdown]
    attach = new_markdown_cell("![a](attachment:evil.svg)")
    svg = f'<svg xmlns="http://www.w3.org/2000/svg" onload="{js_attr}"/>'
    attach["attachments"] = {"evil.svg": {"image/svg+xml": svg}}
    nb.cells.append(attach)
    tagged = new_code_cell("x = 1")
    tagged.metadata["tags"] = [f'" onmouseover="document.title = {MARK}']  # no commas in tags
    nb.cells.append(tagged)
    out = new_code_cell("display(...)")
    out.outputs = [
        new_output("display_data", data={"text/html": f"<b>bold</b><script>{js}</script>"}),
        new_output("display_data", data={"text/html": f'<img src=x onerror="{js_attr}">'}),
        new_output("display_data", data={"application/javascript": js}),
        new_output("display_data", data={"image/svg+xml": svg}),
        new_output("display_data", data={"text/markdown": f"<script>{js}</script> *md*"}),
        new_output("display_data", data={"image/png": f'x" onerror="{js_attr}'}),
        new_output(
            "display_data",
            data={"application/vnd.jupyter.widget-view+json": {"model_id": f"</script>{js}"}},
        ),
        new_output("stream", name="stdout", text=f"<script>{js}</script>\n"),
        new_output(
            "error",
            ename="ValueError",
            evalue=f'<img src=x onerror="{js_attr}">',
            traceback=[f"ValueError: <script>{js}</script>"],
        ),
    ]
    nb.cells.append(out)
    test = new_code_cell("report.score()")
    test.metadata["nbgrader"] = {
        "grade": True,
        "solution": False,
        "locked": True,
        "grade_id": "double__hidden",
        "points": 3,
        "score": 0,
        "schema_version": 3,
        "task": False,
    }
    test.outputs = [
        new_output(
            "stream",
            name="stdout",
            text="double: 0 of 1 cases passed\n  FAILED x: <script>" + js + "</script>\n",
        )
    ]
    nb.cells.append(test)
    return nb


def _render(nb) -> str:
    return feedback.render_feedback(nb, "toy", "alice", {"double__hidden": (0.0, 3.0)})


def _render_unsanitised(nb) -> str:
    """The page nbgrader's own feedback template makes of ``nb`` (the positive control)."""
    import os

    import nbgrader
    from nbconvert.exporters import HTMLExporter
    from traitlets.config import Config

    base = os.path.dirname(nbgrader.__file__)
    c = Config()
    c.HTMLExporter.template_name = "feedback"
    c.HTMLExporter.extra_template_basedirs = [
        os.path.join(base, "server_extensions", "formgrader", "templates")
    ]
    c.HTMLExporter.extra_template_paths = [feedback._css_dir()]
    resources = {
        "nbgrader": {
            "notebook": "toy",
            "assignment": "toy",
            "student": "alice",
            "score": 0,
            "max_score": 3,
            "late_penalty": 0,
        }
    }
    page, _ = HTMLExporter(config=c).from_notebook_node(nb, resources=resources)
    return page


class _Beacon(http.server.BaseHTTPRequestHandler):
    hits: list[str] = []

    def do_GET(self):  # noqa: N802  (http.server's name)
        _Beacon.hits.append(self.path)
        self.send_response(204)
        self.end_headers()

    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def beacon():
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Beacon)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server.server_address[1]
    server.shutdown()


def _in_browser(page_html: str, tmp_path: Path) -> str:
    page = tmp_path / "feedback.html"
    page.write_text(page_html, encoding="utf-8")
    return browser.exercise_page(page)


def test_payloads_do_not_run_in_chromium(beacon, tmp_path):
    _Beacon.hits.clear()
    dom = _in_browser(_render(payload_notebook(beacon)), tmp_path)
    time.sleep(0.5)
    assert "XSSFIRED" not in dom, "a payload ran in the feedback page"
    assert 'data-frame-title="toy: feedback"' in dom
    assert _Beacon.hits == [], f"the page made requests: {_Beacon.hits}"


def test_the_harness_sees_payloads_fire_without_sanitising(beacon, tmp_path):
    """Positive control: nbgrader's plain feedback template runs the issue's payloads."""
    _Beacon.hits.clear()
    nb = payload_notebook(beacon)
    nb.cells = nb.cells[:3] + nb.cells[-2:]  # <script>, <img onerror>, a javascript: link ...
    dom = _in_browser(_render_unsanitised(nb), tmp_path)
    time.sleep(0.5)
    assert "XSSFIRED" in dom or _Beacon.hits, "the harness cannot detect a payload"


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def _tags(page: str) -> list[tuple[str, dict]]:
    parser = _Tags()
    parser.feed(page)
    return parser.tags


def test_page_has_no_active_content_but_its_own(beacon):
    clean_nb = new_notebook()
    clean_nb.cells = [new_markdown_cell("hello")]
    own = _tags(_render(clean_nb))
    tags = _tags(_render(payload_notebook(beacon)))
    for kind in ("script", "style", "link"):  # only the template's own
        assert sum(t == kind for t, _ in tags) == sum(t == kind for t, _ in own), kind
    for tag, attrs in tags:
        assert tag not in {
            "iframe",
            "object",
            "embed",
            "svg",
            "math",
            "form",
            "base",
            "input",
            "button",
        }, tag
        assert tag != "meta" or "http-equiv" not in attrs
        for name, value in attrs.items():
            assert not name.startswith("on"), (tag, name)
            low = (value or "").replace(" ", "").lower()
            assert not low.startswith(("javascript:", "vbscript:", "data:text")), (tag, name)
            if tag == "img" and name == "src":
                assert low.startswith(("data:image/png", "data:image/jpeg", "data:image/gif"))
                assert '"' not in value


def test_escaped_payloads_stay_readable(beacon):
    page = _render(payload_notebook(beacon))
    assert "&lt;script&gt;" in page  # the TA sees what the student wrote
    assert "<b>bold</b>" in page  # harmless HTML output still renders


def test_summary_labels_cells_by_exercise_and_kind():
    nb = new_notebook()
    for gid, pts in (("value_iteration__visible", 2), ("value_iteration__hidden", 8)):
        cell = new_code_cell("report.score()")
        cell.metadata["nbgrader"] = {
            "grade": True,
            "solution": False,
            "locked": True,
            "grade_id": gid,
            "points": pts,
        }
        cell.outputs = [
            new_output("execute_result", data={"text/plain": "1.5"}, execution_count=3),
            new_output(
                "error",
                ename="GradingFailure",
                evalue="\nvalue_iteration: 0 of 3 cases passed",
                traceback=["GradingFailure: \nvalue_iteration: 0 of 3"],
            ),
        ]
        nb.cells.append(cell)
    page = feedback.render_feedback(
        nb,
        "m1",
        "bob",
        {"value_iteration__visible": (0.0, 2.0), "value_iteration__hidden": (1.5, 8.0)},
    )
    toc = page[page.index('<div id="toc">') : page.index("</ol>")]
    assert "value_iteration: visible tests" in toc and "value_iteration: hidden tests" in toc
    assert "Test cell" not in toc
    assert "Out[" not in page  # the score echo is gone; the heading shows the score
    assert "GradingFailure:" not in page
    assert "value_iteration: 0 of 3 cases passed" in page
    assert "white-space: pre-wrap" in page and "overflow-wrap: anywhere" in page


def test_long_failed_lines_wrap_in_chromium(tmp_path):
    nb = new_notebook()
    cell = new_code_cell("report.score()")
    cell.metadata["nbgrader"] = {
        "grade": True,
        "solution": False,
        "locked": True,
        "grade_id": "double__hidden",
        "points": 3,
    }
    long_line = "  FAILED " + " ".join(f"word{i}" for i in range(400)) + "\n"
    unbroken = "  FAILED " + "x" * 3000 + "\n"
    cell.outputs = [new_output("stream", name="stdout", text=long_line + unbroken)]
    nb.cells = [cell]
    page = feedback.render_feedback(nb, "toy", "alice", {"double__hidden": (0.0, 3.0)})
    dom = _in_browser(page, tmp_path)
    assert 'data-wide-pre="0"' in dom, "an output line runs out of its box"
    png = browser.screenshot(tmp_path / "feedback.html", tmp_path / "wrap.png", height=900)
    assert png.stat().st_size > 10_000


# --------------------------------------------------------------------------- #
# markdown bombs: bounded rendering time
# --------------------------------------------------------------------------- #
def _cpu() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


BOMBS = {
    "brackets_70k": "[" * 70_000,  # the cases
    "brackets_100k": "[" * 100_000,
    "links_open": "[a](" * 40_000,
    "emphasis": "*a" * 80_000,
    "images": "![" * 60_000,
    "nested_quotes": "> " * 30_000 + "x",
    "angle_brackets": "<a" * 60_000,
    "backticks": "`" * 100_000,
}


@pytest.mark.parametrize("name", sorted(BOMBS))
def test_markdown_bomb_costs_at_most_the_budget(name, monkeypatch):
    """CPU time (this process and its children) of a bomb vs. plain text of the same size."""
    budget = 2.0
    monkeypatch.setattr(feedback, "MARKDOWN_CPU_SECONDS", budget)

    def cpu_of(text: str) -> tuple[float, str]:
        nb = new_notebook()
        nb.cells = [
            new_markdown_cell("# intro"),
            new_markdown_cell(text),
            new_markdown_cell("after the bomb: **still rendered**"),
        ]
        start = _cpu()
        step = feedback.SanitiseFeedback(markdown_cpu_seconds=budget)
        _, resources = step.preprocess(nb, {})
        return _cpu() - start, "\n".join(resources["course_kit"]["markdown"].values())

    plain_cpu, _ = cpu_of("word " * (len(BOMBS[name]) // 5))
    bomb_cpu, html = cpu_of(BOMBS[name])
    assert bomb_cpu <= budget + 1.0 + 3 * plain_cpu, f"{name}: {bomb_cpu:.2f} s CPU"
    assert "<strong>still rendered</strong>" in html  # the cells after it still render


def test_a_bomb_over_budget_is_shown_as_plain_text(monkeypatch):
    jobs = [("# before", {}), ("[" * 400_000, {}), ("*after*", {})]
    out = feedback.render_markdown_limited(jobs, cpu_seconds=0.3)
    assert "<h1" in out[0]
    assert "shown as plain text" in out[1] and "<pre" in out[1]
    assert "<em>after</em>" in out[2] or "plain text" in out[2]


def test_whole_feedback_of_a_bomb_submission_is_bounded():
    """End to end with the default budget: the issue's 100,000 '[' (245 s before)."""
    nb = new_notebook()
    nb.cells = [new_markdown_cell("[" * 100_000), new_markdown_cell("x" * 10)]
    start = _cpu()
    page = feedback.render_feedback(nb, "toy", "alice", {})
    assert _cpu() - start < feedback.MARKDOWN_CPU_SECONDS + 15
    assert len(page) < 3 * 100_000 + 200_000


def test_sources_and_outputs_are_capped_in_feedback():
    """The issue's flood: 60 cells x 250k characters (12 MB of feedback before)."""
    nb = new_notebook()
    nb.cells = [new_code_cell("x = 1\n" * 1_000) for _ in range(60)]
    for cell in nb.cells:
        cell.outputs = [new_output("stream", name="stdout", text="y" * 250_000)]
    nb.cells.append(new_code_cell("z = 2\n" * 100_000))
    page = feedback.render_feedback(nb, "toy", "alice", {})
    assert len(page) < 3_000_000
    assert re.search(r"more characters not shown", page)


def test_nbgrader_feedback_and_formgrader_views_use_the_safe_pipeline(beacon):
    """formgrader's "generate feedback" and its grading view render the same payloads inert."""
    from nbconvert.exporters import HTMLExporter
    from nbgrader.converters import GenerateFeedback

    from autograder.course.nbgrader_config import course_config

    c = course_config(Path("/tmp/course-kit-no-course"))
    assert GenerateFeedback(config=c).exporter_class is feedback.FeedbackExporter
    steps = c.GenerateFeedback.preprocessors
    assert feedback.SanitiseFeedback in steps and feedback.StripHiddenTests in steps

    exporter = feedback.FeedbackExporter(config=c)
    for step in steps[1:]:  # GetGrades needs a gradebook; the scores are set by hand here
        exporter.register_preprocessor(step, enabled=True)
    nb = payload_notebook(beacon)
    resources = {
        "nbgrader": {
            "notebook": "toy",
            "assignment": "toy",
            "student": "alice",
            "score": 0,
            "max_score": 3,
            "late_penalty": 0,
        }
    }
    page, _ = exporter.from_notebook_node(nb, resources=resources)
    assert "XSS" in page and "<script>document.title" not in page
    assert not re.search(r"<img[^>]*onerror", page)

    # formgrader's grading view is an HTMLExporter made from the same configuration
    env = HTMLExporter(config=c).environment
    assert env.filters["markdown2html"] is feedback.markdown2html_safe
    assert env.filters["strip_files_prefix"] is feedback.strip_files_prefix_linear
    assert HTMLExporter(config=c).sanitize_html


def test_worker_caps_outputs_per_submission_not_per_cell():
    """60 student cells x 250k characters: at most OUTPUT_CHARS kept, test outputs intact."""
    from autograder.grading import worker
    from autograder.judge.messages import CellRecord, JudgeVerdict
    from autograder.notebook.nbview import view

    nb = new_notebook()
    nb.cells = [new_code_cell(f"print('x' * 250_000)  # {k}") for k in range(60)]
    test = new_code_cell("report.score()")
    test.metadata["nbgrader"] = {
        "grade": True,
        "solution": False,
        "locked": True,
        "grade_id": "double__hidden",
        "points": 3,
    }
    nb.cells.append(test)
    verdict = JudgeVerdict(
        student_outputs={k: CellRecord(k, stdout="x" * 250_000) for k in range(60)},
        test_outputs={
            60: (
                {"output_type": "stream", "name": "stdout", "text": "double: 1 of 2 cases\n"},
                {
                    "output_type": "execute_result",
                    "data": {"text/plain": "1.5"},
                    "metadata": {},
                    "execution_count": None,
                },
            )
        },
    )
    release_sources = {c.grade_id: c.source for c in view(nb).cells if c.grade_id}
    scored, scores, _, _, cut = worker._scored_notebook(nb, view(nb), release_sources, verdict)
    assert cut and scores == {"double__hidden": (1.5, 3.0)}
    text = nbformat.writes(scored)
    assert len(text) < worker.OUTPUT_CHARS + 200_000
    assert "outputs exceed 2,000,000 characters in total" in text
    assert scored.cells[60].execution_count == 61  # counts as the student sees them


# --------------------------------------------------------------------------- #
# what a student sees: maths offline, "pending", tables, long words (issue 24)
# --------------------------------------------------------------------------- #
def _written_answer_notebook() -> nbformat.NotebookNode:
    nb = new_notebook()
    overview = (
        "| exercise | difficulty | time | points |\n|---|---|---|---|\n"
        "| reward_model | easy | 20 min | 12 |"
    )
    answer = new_markdown_cell(
        "The reward is $\\hat r(y) = w^\\top \\phi(y)$, so "
        + "unbreakable" * 40
        + " holds.\n\n$$\\max_\\pi \\; \\sum_t \\gamma^t r_t \\quad \\text{s.t.} \\quad "
        "c_i(\\pi) \\le d_i \\tag{1}$$"
    )
    answer.metadata["nbgrader"] = {
        "grade": True,
        "solution": True,
        "locked": False,
        "grade_id": "explain__written",
        "points": 2,
    }
    nb.cells = [new_markdown_cell(overview), answer]
    return nb


#: WCAG contrast ratio of an element's text against the first opaque background behind it.
_CONTRAST_JS = """
const rgb = c => (c.match(/[\\d.]+/g) || []).map(Number);
const lum = ([r, g, b]) => {
  const f = v => { v /= 255; return v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4; };
  return 0.2126 * f(r) + 0.7152 * f(g) + 0.0722 * f(b);
};
const contrast = e => {
  let bg = e, c;
  while (bg) {
    c = rgb(getComputedStyle(bg).backgroundColor);
    if (c.length === 3 || (c.length === 4 && c[3] > 0.5)) break;
    bg = bg.parentElement;
  }
  const b = bg ? lum(c.slice(0, 3)) : 1, f = lum(rgb(getComputedStyle(e).color).slice(0, 3));
  return (Math.max(b, f) + 0.05) / (Math.min(b, f) + 0.05);
};
"""


def test_feedback_renders_tex_offline_and_says_pending(tmp_path):
    """A written answer's TeX typeset with every outside request blocked; no 0 before grading.

    The page sits where the kit writes it (feedback/<student>/<assignment>/) with
    MathJax installed next to the students' folders; in a 1280 px window the page is
    no wider than the window, and the overview table's cells have padding.
    """
    page = feedback.render_feedback(
        _written_answer_notebook(), "toy", "alice", {"explain__written": (None, 2.0)}
    )
    assert "cdn" not in page.lower() and "MathJax.js" not in page
    heading = page[page.index("<h4>") : page.index("</h4>")]
    assert "pending" in heading and "2.0 points pending" in heading
    toc = page[page.index('<div id="toc">') : page.index("</ol>")]
    assert "pending" in toc and "Score: 0.0 / 2.0" not in toc
    out = tmp_path / "feedback" / "alice" / "toy" / "toy.html"
    out.parent.mkdir(parents=True)
    out.write_text(page, encoding="utf-8")
    feedback.install_mathjax(tmp_path / "feedback")
    with browser.Session(width=1280, height=900) as s:
        s.goto(out, ready="document.documentElement.getAttribute('data-math') === 'done'")
        assert s.outside == [], f"the feedback page asked outside: {s.outside}"
        assert s.eval("document.querySelectorAll('mjx-container > svg').length") == 2
        text = s.eval("document.body.innerText")
        assert "\\hat r" not in text and "\\tag" not in text, "TeX left raw"
        width = s.eval("[document.documentElement.scrollWidth, window.innerWidth]")
        assert width[0] <= width[1], f"page {width[0]} px wide in a {width[1]} px window"
        pad = s.eval(
            "[...document.querySelectorAll('.rendered_html td, .rendered_html th')]"
            ".map(c => parseFloat(getComputedStyle(c).paddingLeft))"
        )
        assert pad and min(pad) >= 6, f"table cells without column spacing: {pad}"
        shown = s.eval("document.querySelector('.nbgrader_cell .pull-right').innerText")
        assert shown.startswith("Score: pending / 2"), shown
        # "pending" is readable wherever it stands: WCAG contrast >= 4.5 against the box behind
        ratios = s.eval(
            "(() => {" + _CONTRAST_JS + "return [...document.querySelectorAll('.pending')]"
            ".map(e => [e.closest('h4,li,div').tagName, contrast(e)]); })()"
        )
        assert ratios and all(r >= 4.5 for _, r in ratios), ratios
        shots = REPO_ROOT / "build" / "screenshots" / "feedback"
        s.screenshot(shots / "written_answer_offline.png", full_page=True)
