"""The static site for self-study readers: executed lectures as HTML, with an index.

The main job executes every lecture anyway (to time it); :func:`write_page`
keeps that executed notebook as ``build/site/<lecture>.html`` and
:func:`write_index` links the pages. Widgets appear as the static figure the
lecture draws beside them.
"""

from __future__ import annotations

import html
from pathlib import Path

from nbconvert import HTMLExporter
from nbformat import NotebookNode


def _title(nb: NotebookNode, fallback: str) -> str:
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return fallback


def write_page(executed: NotebookNode, name: str, site_dir: Path) -> Path:
    """Write the executed notebook ``executed`` as ``site_dir/<name>.html``."""
    site_dir.mkdir(parents=True, exist_ok=True)
    exporter = HTMLExporter(template_name="lab")
    body, _ = exporter.from_notebook_node(executed, resources={"metadata": {"name": name}})
    path = site_dir / f"{name}.html"
    path.write_text(body, encoding="utf-8")
    (site_dir / f"{name}.title").write_text(_title(executed, name), encoding="utf-8")
    return path


def write_index(site_dir: Path, course_title: str) -> Path:
    """``site_dir/index.html`` listing every page written by :func:`write_page`."""
    items = []
    for title_file in sorted(site_dir.glob("*.title")):
        name = title_file.stem
        title = html.escape(title_file.read_text(encoding="utf-8"))
        items.append(f'<li><a href="{name}.html">{title}</a> <code>{name}</code></li>')
    page = (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>{html.escape(course_title)}</title>"
        "<style>body{font-family:sans-serif;max-width:46em;margin:3em auto;line-height:1.5}"
        "</style></head><body>"
        f"<h1>{html.escape(course_title)}</h1><p>Lecture notebooks, executed.</p>"
        f"<ul>{''.join(items)}</ul></body></html>"
    )
    path = site_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
