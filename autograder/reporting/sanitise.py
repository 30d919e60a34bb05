"""Student text on its way to a person: terminals, CSV files, Markdown reports and HTML.

Everything a student controls (cell outputs, markdown, exception messages,
file names inside a zip, grade ids of cells they edited) ends up in front of
an instructor or TA: in the grade table printed to a terminal, in the CSV
opened in a spreadsheet, in the cohort report, in logs and in the feedback
HTML. Each of these has its own way of being abused, and each has one
function here:

============================  ===============================================
where the text goes           function
============================  ===============================================
a terminal, a log, any text   :func:`clean_text`: ANSI sequences removed, other
                              control characters (``\\r``, ``\\n``, ``\\x1b``,
                              C1, bidi overrides, zero-width marks) shown as
                              escapes such as ``\\n``; length capped
a CSV cell                    :func:`csv_cell`: :func:`clean_text`, then a
                              leading ``= + - @`` (a spreadsheet formula) is
                              neutralised with a ``'``
Markdown text / code spans    :func:`md_text`, :func:`md_code`
an HTML fragment              :func:`sanitise_html`: an allow-list of tags and
                              attributes (no scripts, event handlers, frames,
                              forms, SVG, styles, ``javascript:`` or remote
                              image URLs)
a notebook cell for a page    :func:`inert_cell`: known nbgrader metadata only,
                              safe output types, HTML sanitised, everything
                              cut to a :class:`PageBudget` (the feedback)
============================  ===============================================

So a grade id ``"x\\n| bob | graded | 100"`` prints as one line
``x\\n| bob | graded | 100`` and can never forge a row of the table, the
CSV or the report.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass

from nbformat import NotebookNode
from turbohtml.clean import OnDisallowed, Policy, sanitize

#: ANSI/VT escape sequences: CSI (colours, cursor moves), OSC (titles, hyperlinks), 2-byte ESC.
_ANSI = re.compile(
    r"\x1b\[[0-?]*[ -/]*[@-~]"  # CSI ... final byte
    r"|\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)?"  # OSC ... BEL or ST
    r"|\x1b[@-Z\\-_]"  # two-byte sequences
    r"|\x9b[0-?]*[ -/]*[@-~]"  # 8-bit CSI
)

#: Characters that move the cursor, end lines, reorder text or hide themselves.
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u200b-\u200f\u2028-\u202e\u2060-\u2069\ufeff]")

_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}

#: First characters that make a spreadsheet read a cell as a formula (OWASP), incl. full-width.
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r", "\uff1d", "\uff0b", "\uff0d", "\uff20")

#: Longest text a table or log line shows of one student-controlled value.
DEFAULT_LIMIT = 2000


def _escape_control(match: re.Match) -> str:
    char = match.group()
    if char in _NAMED:
        return _NAMED[char]
    code = ord(char)
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def clean_text(text: object, limit: int | None = DEFAULT_LIMIT) -> str:
    """Student text made safe for a terminal, a log line or a table cell.

    Args:
        text: any value (``str()`` is taken; ``None`` gives ``""``).
        limit: at most this many characters (an ellipsis marks a cut); ``None``: no cap.

    Returns:
        One line: ANSI escape sequences removed, every other control, bidi or
        zero-width character written as an escape (``\\n``, ``\\x1b``, ``\\u202e``).
    """
    if text is None:
        return ""
    out = _CONTROL.sub(_escape_control, _ANSI.sub("", str(text)))
    if limit is not None and len(out) > limit:
        out = out[: max(limit - 1, 0)] + "…"
    return out


def csv_cell(value: object, limit: int | None = None) -> object:
    """A CSV cell: numbers pass; text is cleaned and formula starts are neutralised.

    A cell starting with ``=``, ``+``, ``-``, ``@`` (after white space) gets a
    leading ``'``, which spreadsheets show but never evaluate
    (``=HYPERLINK(...)`` and ``=cmd|' /C calc'!A0`` stay text).
    """
    if value is None:
        return ""
    if isinstance(value, bool | int | float):
        return value
    text = clean_text(value, limit)
    if text.lstrip(" ").startswith(_FORMULA_START):
        text = "'" + text
    return text


_MD_SPECIAL = re.compile(r"([\\`*_{}\[\]()#+!|~>-])")


def md_text(text: object, limit: int | None = 300) -> str:
    """Student text as inert Markdown (a table cell or list item): cleaned, HTML and
    Markdown punctuation escaped, ``|`` cannot end a table cell."""
    text = clean_text(text, limit)
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _MD_SPECIAL.sub(r"\\\1", text)


def md_code(text: object, limit: int | None = 300) -> str:
    """Student text as one Markdown code span that nothing in the text can close.

    The fence is one backtick longer than the longest run of backticks in
    the text; ``|`` is escaped so that the span can sit in a table cell.
    """
    text = clean_text(text, limit).replace("|", "\\|")
    longest = max((len(m) for m in re.findall(r"`+", text)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if text.startswith("`") or text.endswith("`") or not text.strip() else ""
    return f"{fence}{pad}{text}{pad}{fence}"


# --------------------------------------------------------------------------- #
# HTML
# --------------------------------------------------------------------------- #
#: Tags that rendered Markdown and plain HTML tables need; everything else is escaped.
HTML_TAGS = frozenset(
    "a abbr b blockquote br caption code col colgroup dd del details div dl dt em figcaption "
    "figure h1 h2 h3 h4 h5 h6 hr i img kbd li mark ol p pre q s samp small span strong sub "
    "summary sup table tbody td tfoot th thead tr u ul var".split()
)

HTML_ATTRIBUTES = {
    "a": frozenset({"href", "title"}),
    "img": frozenset({"src", "alt", "title", "width", "height"}),
    "th": frozenset({"align", "colspan", "rowspan", "style"}),
    "td": frozenset({"align", "colspan", "rowspan", "style"}),
    "span": frozenset({"class"}),
    "div": frozenset({"class"}),
    "code": frozenset({"class"}),
    "pre": frozenset({"class"}),
    "abbr": frozenset({"title"}),
    "details": frozenset({"open"}),  # the masters' watch-out lists are shown unfolded
    "ol": frozenset({"start"}),
    "h1": frozenset({"id"}),
    "h2": frozenset({"id"}),
    "h3": frozenset({"id"}),
    "h4": frozenset({"id"}),
    "h5": frozenset({"id"}),
    "h6": frozenset({"id"}),
}

#: Classes kept: Pygments' short token classes and the code-block wrapper. Longer
#: names (Bootstrap's ``panel``, ``alert``, ``pull-right`` ...) would let a
#: student dress their text up as the grader's own score panels.
_CLASS_TOKEN = re.compile(
    r"^(?:[a-z]{1,3}[0-9]?|highlight|anchor-link|language-[a-z0-9+#-]{1,20})$"
)

#: Embedded images only (no request leaves the page when a TA opens it), raster formats.
_DATA_IMAGE = re.compile(r"^data:image/(?:png|jpeg|jpg|gif|webp);base64,[A-Za-z0-9+/=\s]*$", re.I)


def _attribute_filter(tag: str, name: str, value: str) -> str | None:
    if name == "class":
        kept = [c for c in value.split() if _CLASS_TOKEN.match(c)]
        return " ".join(kept) or None
    if tag == "img" and name == "src":
        return value if _DATA_IMAGE.match(value.strip()) else None
    if name == "href" and value.strip().lower().startswith("data:"):
        return None
    if name in {"width", "height"}:
        return value if re.fullmatch(r"\d{1,5}(?:px|%)?", value.strip()) else None
    return value


POLICY = Policy(
    tags=HTML_TAGS,
    attributes=HTML_ATTRIBUTES,
    url_schemes=frozenset({"http", "https", "mailto", "data"}),
    allow_relative_urls=True,
    allow_fragment_urls=True,
    on_disallowed_tag=OnDisallowed.ESCAPE,
    strip_comments=True,
    add_link_rel=frozenset({"noopener", "noreferrer", "nofollow"}),
    attribute_filter=_attribute_filter,
    remove_with_content=frozenset(),
    css_properties=frozenset({"text-align"}),
    isolate_named_props=True,
    allow_svg=False,
    allow_mathml=False,
)


def sanitise_html(fragment: str) -> str:
    """An HTML fragment (rendered Markdown, a ``text/html`` output) made inert.

    Tags outside :data:`HTML_TAGS` (``script``, ``iframe``, ``svg``, ``form``,
    ``style``, ``object``, ``base``, ``meta`` ...) are *escaped*, so the reader
    sees what the student wrote; event handlers (``onerror=``), ``style``
    (except ``text-align`` in tables), ``javascript:``/``data:`` links and
    images that are not embedded PNG/JPEG/GIF/WebP are dropped; ids get a
    ``user-content-`` prefix (no clobbering of the page's own names).
    """
    return sanitize(fragment, POLICY)


# --------------------------------------------------------------------------- #
# a notebook cell on its way to an HTML page (the feedback)
# --------------------------------------------------------------------------- #
#: Output types a page renders as text or embedded images; everything else is dropped.
SAFE_OUTPUT_TYPES = frozenset(
    {"text/plain", "text/latex", "image/png", "image/jpeg", "image/gif", "application/json"}
)
_IMAGE_TYPES = ("image/png", "image/jpeg", "image/gif")
_BASE64 = re.compile(r"^[A-Za-z0-9+/=\s]*$")
_SAFE_META_KEYS = (
    "grade",
    "solution",
    "locked",
    "task",
    "grade_id",
    "points",
    "score",
    "comment",
    "schema_version",
)


@dataclass
class PageBudget:
    """Characters a page shows: of one cell, and what is left of code, text and outputs.

    Attributes:
        cell: characters of one cell's source.
        code: characters of all code cells' sources (left).
        text: characters of all markdown and raw cells' sources (left).
        outputs: characters of all text outputs (left).
    """

    cell: int
    code: int
    text: int
    outputs: int

    def __post_init__(self) -> None:
        self.totals = {"code": self.code, "text": self.text}


def inert_cell(cell: NotebookNode, budget: PageBudget) -> NotebookNode:
    """Make one cell inert and bounded for a page (in place; also returned).

    nbgrader metadata is reduced to known keys of the right type (everything
    else goes); the source is cut to :attr:`PageBudget.cell` and what is left
    of its kind; outputs keep only :data:`SAFE_OUTPUT_TYPES` (HTML through
    :func:`sanitise_html`, images only as base64) and are cut to what is left
    of :attr:`PageBudget.outputs`; markdown attachments keep only base64
    images; a raw cell becomes a markdown code block. Markdown itself is
    rendered (and that HTML sanitised) by the caller.
    """
    meta = cell.get("metadata", {}) or {}
    nbgrader = _clean_nbgrader_meta(meta.get("nbgrader"))
    cell.metadata = NotebookNode({"nbgrader": nbgrader} if nbgrader else {})
    source = _text(cell.get("source", ""))
    kind = "code" if cell.cell_type == "code" else "text"
    left = getattr(budget, kind)
    cell.source = _cut(
        source,
        min(budget.cell, max(left, 0)),
        f"a cell shows at most {budget.cell:,} characters and a "
        f"submission {budget.totals[kind]:,} of {kind}",
    )
    setattr(budget, kind, left - len(source))
    if cell.cell_type == "code":
        cell.outputs = [
            _bounded(o, budget)
            for o in (_inert_output(o) for o in cell.get("outputs", []))
            if o is not None
        ]
    elif cell.cell_type == "markdown":
        attachments = cell.get("attachments", {})
        attachments = attachments if isinstance(attachments, dict) else {}
        cell.attachments = {
            name: {
                m: v
                for m, v in (b.items() if isinstance(b, dict) else ())
                if m in _IMAGE_TYPES and isinstance(v, str) and _BASE64.match(v)
            }
            for name, b in attachments.items()
            if isinstance(name, str)
        }
    else:  # raw cells: shown as text
        cell.cell_type = "markdown"
        cell.pop("attachments", None)
        cell.source = "```\n" + cell.source.replace("```", "` ` `") + "\n```"
    return cell


def _text(value) -> str:
    return "".join(value) if isinstance(value, list) else str(value)


def _clean_nbgrader_meta(meta) -> dict | None:
    """nbgrader metadata reduced to known keys with values of the right type."""
    if not isinstance(meta, dict):
        return None
    out: dict[str, object] = {}
    for key in _SAFE_META_KEYS:
        if key not in meta:
            continue
        value = meta[key]
        if key in ("grade", "solution", "locked", "task"):
            out[key] = bool(value)
        elif key == "grade_id":
            if not isinstance(value, str) or not value:
                continue
            out[key] = clean_text(value, 200)
        elif key in ("points", "score"):
            try:
                out[key] = None if value is None else float(value)
            except (TypeError, ValueError):
                out[key] = 0.0
        elif key == "comment":
            out[key] = None if value is None else str(value)
        else:
            out[key] = value
    if out.get("grade") or out.get("solution") or out.get("task"):
        if "grade_id" not in out:
            return None
    return out


def _inert_output(output: NotebookNode) -> NotebookNode | None:
    """An output made inert; ``None`` if nothing of it can be shown."""
    kind = output.get("output_type")
    if kind == "stream":
        output["name"] = "stderr" if output.get("name") == "stderr" else "stdout"
        output["text"] = _text(output.get("text", ""))
        return output
    if kind == "error":
        output["ename"] = clean_text(output.get("ename", "Error"), 200)
        output["evalue"] = _text(output.get("evalue", ""))
        output["traceback"] = [_text(t) for t in output.get("traceback", []) or []]
        return output
    if kind not in ("display_data", "execute_result"):
        return None
    data = dict(output.get("data", {}) or {})
    clean: dict[str, str | dict] = {}
    for mime, value in data.items():
        value = _text(value) if not isinstance(value, dict) else value
        if mime == "text/html":
            if isinstance(value, str):  # a JSON object (not valid nbformat) is not shown
                clean["text/html"] = sanitise_html(value)
        elif mime == "text/markdown":
            clean.setdefault("text/markdown", value)
        elif mime in _IMAGE_TYPES:
            if isinstance(value, str) and _BASE64.match(value):
                clean[mime] = value
        elif mime in SAFE_OUTPUT_TYPES:
            clean[mime] = value
    if not clean:
        return None
    output["data"] = clean
    output["metadata"] = {}  # width/height/alt/isolated: nothing a student needs here
    return output


def _bounded(output: NotebookNode, budget: PageBudget) -> NotebookNode:
    """Cut an output's text to what is left of the page's :attr:`PageBudget.outputs`."""
    why = "this submission's outputs are shown up to a total size"
    if output.output_type == "stream":
        output.text = _cut(output.text, max(budget.outputs, 0), why)
        budget.outputs -= len(output.text)
    elif output.output_type == "error":
        output.evalue = _cut(output.evalue, max(budget.outputs, 0), why)
        output.traceback = [_cut(t, max(budget.outputs, 0), why) for t in output.traceback]
        budget.outputs -= len(output.evalue) + sum(len(t) for t in output.traceback)
    else:
        for mime in ("text/plain", "text/html", "text/latex", "application/json"):
            value = output.data.get(mime)
            if isinstance(value, str):
                if len(value) > max(budget.outputs, 0):
                    output.data[mime] = (
                        html.escape(_cut(value, max(budget.outputs, 0), why))
                        if mime == "text/html"
                        else _cut(value, max(budget.outputs, 0), why)
                    )
                budget.outputs -= len(value)
    return output


def _cut(source: str, limit: int, why: str) -> str:
    if len(source) <= limit:
        return source
    return source[:limit] + f"\n\n[... {len(source) - limit:,} more characters not shown: {why}]"
