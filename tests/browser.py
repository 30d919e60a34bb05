"""Headless Chromium for tests: find it (or install Debian's package) and look at pages.

:func:`chromium` returns the browser's path. When none is installed and the
tests run as root on Debian, it installs the ``chromium`` package with
``apt-get`` (retrying while another apt holds the lock), as the PostgreSQL
tests install their server. Otherwise it raises: a browser test must fail
loudly where no browser can be had, never skip.

:func:`run_page` loads a page with outside requests blocked (every host name
resolves to nothing; 127.0.0.1 stays reachable for beacons) and returns the
DOM after scripts ran; :func:`screenshot` writes a PNG.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-dev-shm-usage",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
)


def _find() -> str | None:
    for name in NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _install() -> None:
    """``apt-get install chromium`` as root, retrying while the apt lock is held."""
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for step in (["apt-get", "update"], ["apt-get", "install", "-y", "chromium"]):
        for attempt in range(20):
            run = subprocess.run(step, capture_output=True, text=True, env=env, timeout=900)
            if run.returncode == 0:
                break
            if "lock" not in (run.stderr + run.stdout).lower() or attempt == 19:
                raise RuntimeError(f"{' '.join(step)} failed:\n{run.stderr[-2000:]}")
            time.sleep(15)


def chromium() -> str:
    """The path of a headless-capable Chromium, installed from Debian if need be.

    Raises:
        RuntimeError: none is installed and it cannot be installed here.
    """
    path = _find()
    if path:
        return path
    if os.geteuid() == 0 and shutil.which("apt-get"):
        _install()
        path = _find()
        if path:
            return path
    raise RuntimeError(
        "headless Chromium is needed for the browser tests: install Debian's 'chromium' "
        "package (apt-get install -y chromium) or put chromium on PATH"
    )


def _run(args: list[str], timeout: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="course-kit-chromium-") as profile:
        cmd = [chromium(), *FLAGS, f"--user-data-dir={profile}", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def run_page(
    page: str | Path, *, budget_ms: int = 4000, timeout: float = 90, file_access: bool = False
) -> str:
    """Load ``page`` (a path or URL), let its scripts and timers run, return the final DOM.

    Args:
        page: an HTML file or a URL.
        budget_ms: virtual time given to the page (timers, ``onerror`` of images, ...).
        timeout: seconds before the browser is given up on.
        file_access: let a ``file://`` page read other files (a harness page that
            inspects a framed page needs it).
    """
    url = page if isinstance(page, str) and "://" in page else Path(page).resolve().as_uri()
    extra = ["--allow-file-access-from-files"] if file_access else []
    run = _run([*extra, f"--virtual-time-budget={budget_ms}", "--dump-dom", url], timeout)
    if run.returncode != 0 or not run.stdout.strip():
        raise RuntimeError(
            f"chromium failed on {url} (exit {run.returncode}):\n{run.stderr[-2000:]}"
        )
    return run.stdout


def screenshot(
    page: str | Path, png: str | Path, *, width: int = 1200, height: int = 1600, timeout: float = 90
) -> Path:
    """A PNG of ``page`` at ``width`` x ``height`` pixels."""
    url = page if isinstance(page, str) and "://" in page else Path(page).resolve().as_uri()
    png = Path(png).resolve()
    run = _run(
        [f"--window-size={width},{height}", "--hide-scrollbars", f"--screenshot={png}", url],
        timeout,
    )
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot of {url}:\n{run.stderr[-2000:]}")
    return png


#: A page that frames another, pokes every element of it (mouse and focus events,
#: clicks on links that are not http(s) or #fragments: what a reader could do) and
#: reports on ``<body>``: the framed page's title, how many output ``<pre>`` are wider
#: than their box, and ``data-done``.
HARNESS = """<!DOCTYPE html><html><head><title>harness</title></head><body>
<iframe id="f" src="{page}" width="1200" height="4000"></iframe>
<script>
const f = document.getElementById('f');
f.addEventListener('load', () => {{
  const d = f.contentDocument;
  for (const el of d.querySelectorAll('*')) {{
    for (const ev of ['mouseover', 'mouseenter', 'focus', 'toggle', 'load', 'error']) {{
      try {{ el.dispatchEvent(new Event(ev)); }} catch (e) {{}}
    }}
  }}
  for (const a of d.querySelectorAll('a[href], button')) {{
    const href = (a.getAttribute('href') || '').trim().toLowerCase();
    if (href.startsWith('http') || href.startsWith('#')) continue;
    try {{ a.click(); }} catch (e) {{}}
  }}
  let wide = 0;
  for (const pre of d.querySelectorAll('div.output_area pre')) {{
    if (pre.scrollWidth > pre.clientWidth + 1) wide += 1;
  }}
  setTimeout(() => {{
    let title = '';
    try {{ title = f.contentDocument.title; }} catch (e) {{ title = 'navigated away'; }}
    document.body.setAttribute('data-frame-title', title);
    document.body.setAttribute('data-wide-pre', String(wide));
    document.body.setAttribute('data-done', '1');
  }}, 1500);
}});
</script></body></html>
"""


def exercise_page(page: str | Path, budget_ms: int = 6000) -> str:
    """Load ``page`` in a frame, act as a reader on it (:data:`HARNESS`); return the DOM.

    Payloads that run set markers a test can look for: the framed page's
    title (``data-frame-title``), an attribute of the harness's ``<body>``.
    """
    page = Path(page).resolve()
    harness = page.with_name(page.stem + "-harness.html")
    harness.write_text(HARNESS.format(page=page.name), encoding="utf-8")
    dom = run_page(harness, budget_ms=budget_ms, file_access=True)
    if 'data-done="1"' not in dom:
        raise RuntimeError("the harness did not finish: " + dom[-500:])
    return dom
