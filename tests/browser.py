"""Headless Chromium for tests: find it and look at pages, with outside requests blocked.

:func:`chromium` returns the browser's path. ``scripts/kit.sh setup`` installs
Debian's ``chromium`` package; where no browser is installed, a browser test
is skipped with that reason (and only then).

:func:`run_page` loads a page with outside requests blocked (every host name
resolves to nothing; 127.0.0.1 stays reachable for beacons) and returns the
DOM after scripts ran; :func:`screenshot` writes a PNG. :class:`Session`
drives one browser over the DevTools protocol (``websocket-client``): open a
page, run JavaScript in it (measure, click, type), wait for a condition, take
screenshots, and list the requests it tried to send outside.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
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


def chromium() -> str:
    """The path of a headless-capable Chromium; skips the calling test if there is none.

    ``scripts/kit.sh setup`` installs Debian's ``chromium`` package.
    """
    path = _find()
    if path:
        return path
    import pytest

    pytest.skip(
        "headless Chromium is not installed here (scripts/kit.sh setup installs Debian's "
        "'chromium' package; or put chromium on PATH)"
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


# --------------------------------------------------------------------------- #
# one browser driven over the DevTools protocol
# --------------------------------------------------------------------------- #
_LOCAL = (
    "file:",
    "data:",
    "blob:",
    "about:",
    "chrome",
    "devtools:",
    "http://127.0.0.1",
    "ws://127.0.0.1",
)


class Session:
    """One headless Chromium (outside requests blocked) driven over the DevTools protocol.

    ``with Session(width=1280) as s: s.goto(url); s.eval("1 + 1")``. Every request
    the pages try to send to anything but ``file:``, ``data:`` and 127.0.0.1 is
    listed in :attr:`outside` (and fails: host names resolve to nothing).
    """

    def __init__(self, width: int = 1280, height: int = 900, timeout: float = 120):
        import websocket  # websocket-client

        self.timeout = timeout
        self.outside: list[str] = []
        self.errors: list[str] = []
        self._profile = tempfile.mkdtemp(prefix="course-kit-chromium-")
        self._proc = subprocess.Popen(
            [
                chromium(),
                *FLAGS,
                f"--user-data-dir={self._profile}",
                "--remote-debugging-port=0",
                "--allow-file-access-from-files",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while not (port_file.is_file() and port_file.read_text().strip()):
            if time.monotonic() > deadline or self._proc.poll() is not None:
                self.close()
                raise RuntimeError("chromium did not open its DevTools port")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as r:
            page = next(t for t in json.loads(r.read()) if t.get("type") == "page")
        self._ws = websocket.create_connection(
            page["webSocketDebuggerUrl"], timeout=timeout, suppress_origin=True
        )
        self._id = 0
        for domain in ("Page", "Runtime", "Network"):
            self.send(f"{domain}.enable")
        self.send(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _event(self, message: dict) -> None:
        method, params = message.get("method"), message.get("params", {})
        if method == "Network.requestWillBeSent":
            url = params.get("request", {}).get("url", "")
            if not url.startswith(_LOCAL):
                self.outside.append(url)
        elif method == "Runtime.exceptionThrown":
            self.errors.append(json.dumps(params.get("exceptionDetails", {}))[:500])

    def send(self, method: str, **params) -> dict:
        """A DevTools command; its result (events that arrive meanwhile are recorded)."""
        self._id += 1
        self._ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            message = json.loads(self._ws.recv())
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self._event(message)

    def eval(self, js: str):
        """The value of the JavaScript expression ``js`` (promises awaited)."""
        result = self.send("Runtime.evaluate", expression=js, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{js[:200]}: {json.dumps(result['exceptionDetails'])[:800]}")
        return result.get("result", {}).get("value")

    def wait(self, js: str, timeout: float = 60, what: str = "") -> object:
        """Poll ``js`` until it is truthy; its value. Raises after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                value = self.eval(js)
            except RuntimeError:
                value = None
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"waited {timeout:g} s for {what or js[:200]}")
            time.sleep(0.25)

    def click(self, js_element: str) -> None:
        """A real mouse click in the middle of the element ``js_element`` evaluates to
        (scrolled into view first)."""
        box = self.eval(
            f"(() => {{ const e = ({js_element}); e.scrollIntoView({{block: 'center'}});"
            " const r = e.getBoundingClientRect();"
            " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
        )
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            self.send(
                "Input.dispatchMouseEvent",
                type=kind,
                x=box[0],
                y=box[1],
                button="left",
                clickCount=1,
            )

    def escape(self) -> None:
        """Press and release the Escape key (closes a menu or a dialog)."""
        for kind in ("keyDown", "keyUp"):
            self.send(
                "Input.dispatchKeyEvent",
                type=kind,
                key="Escape",
                code="Escape",
                windowsVirtualKeyCode=27,
            )

    def goto(
        self,
        url: str | Path,
        ready: str = "document.readyState === 'complete'",
        timeout: float = 90,
    ) -> None:
        """Open ``url`` (a path or URL) and wait until ``ready`` is true."""
        url = url if isinstance(url, str) and "://" in url else Path(url).resolve().as_uri()
        self.send("Page.navigate", url=url)
        time.sleep(0.2)
        self.wait(ready, timeout, f"{url} to be ready ({ready})")

    def screenshot(self, png: str | Path, full_page: bool = False) -> Path:
        """A PNG of the viewport (or of the whole page)."""
        import base64

        params: dict = {"format": "png"}
        if full_page:
            size = self.eval(
                "[document.documentElement.scrollWidth, document.documentElement.scrollHeight]"
            )
            params.update(
                captureBeyondViewport=True,
                clip={"x": 0, "y": 0, "width": size[0], "height": min(size[1], 12000), "scale": 1},
            )
        data = self.send("Page.captureScreenshot", **params)["data"]
        png = Path(png)
        png.parent.mkdir(parents=True, exist_ok=True)
        png.write_bytes(base64.b64decode(data))
        return png

    def close(self) -> None:
        try:
            if getattr(self, "_ws", None) is not None:
                self._ws.close()
        finally:
            if self._proc.poll() is None:
                self._proc.terminate()
                try:
                    self._proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait(timeout=20)
            shutil.rmtree(self._profile, ignore_errors=True)
