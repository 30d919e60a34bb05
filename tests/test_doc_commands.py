"""Every shell command in the code blocks of the user docs runs as the docs write it.

``README.md``, ``docs/student_setup.md`` and ``docs/ta_guide.md``: each line of a
```` ```bash ```` block (comments and blank lines aside) is one command. The
commands run in a temporary copy of the checkout (its tracked files; ``course-kit``
and ``.venv/bin/course-kit`` there run this kit's code on the copy, so ``build``
writes the copy, not this checkout) with a fresh ``JUPYTER_CONFIG_DIR`` and
``HOME``, so nothing here or in ``~/.jupyter`` changes. A trailing
``# [doc-test: ...]`` in the doc says how a command that cannot simply run in a
test is checked (the test reads it; a reader sees it):

* ``server``: started as written, then stopped once it prints its URL. A plain
  ``jupyter lab`` run as root must refuse and name ``--allow-root`` (what the
  docs say); the line marked ``server, as root`` is started only as root.
* ``heavy``: too long or needs the network (``kit.sh main``/``test``/``qa``/``setup``,
  creating a venv, ``pip install``): only checked to exist (the script and its
  sub-command, the interpreter, ``pip``).
* ``arguments checked``: needs files from the LMS or a graded class, or has
  placeholders: ``course-kit``'s own parser must know the sub-command and every
  ``--option`` of the line.

Every other command runs for real (``course-kit build`` builds all releases in
the copy: the one expensive step) and must exit with 0.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from autograder.cli.commands import _parser
from autograder.paths import REPO_ROOT

pytestmark = pytest.mark.slow
DOCS = ("README.md", "docs/student_setup.md", "docs/ta_guide.md")
BIN = Path(sys.executable).parent
_FENCE = re.compile(r"^(\s*)```bash\s*\n(.*?)^\s*```", re.M | re.S)
_NOTE = re.compile(r"#\s*\[doc-test:\s*([^\]]+)\]")


def doc_commands() -> list[tuple[str, str, str]]:
    """``(doc, command line, annotation)`` for every command of the docs' bash blocks."""
    found = []
    for doc in DOCS:
        for _, block in _FENCE.findall((REPO_ROOT / doc).read_text(encoding="utf-8")):
            for line in block.splitlines():
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                note = _NOTE.search(line)
                found.append((doc, line, note.group(1).strip() if note else ""))
    return found


COMMANDS = doc_commands()


def _words(line: str) -> list[str]:
    return shlex.split(line, comments=True)


def _course_kit_args(line: str) -> list[str] | None:
    words = _words(line)
    while words and "=" in words[0] and not words[0].startswith("-"):
        words = words[1:]  # VAR=value prefixes
    if words and words[0] in ("course-kit", ".venv/bin/course-kit"):
        return words[1:]
    return None


def _check_arguments(line: str) -> None:
    """``course-kit``'s parser knows the line's sub-command and each of its ``--options``."""
    args = _course_kit_args(line)
    assert args is not None, f"not a course-kit command: {line}"
    parser = _parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    words = [w for w in args if not w.startswith("[")]
    command = next(w for w in words if not w.startswith("-"))
    assert command in sub.choices, f"course-kit has no sub-command '{command}': {line}"
    if command == "roster":
        nested = next(a for a in sub.choices[command]._actions if a.choices)
        action = words[words.index(command) + 1]
        assert action in nested.choices, line
        known = set(nested.choices[action]._option_string_actions)
    else:
        known = set(sub.choices[command]._option_string_actions)
    for w in words:
        if w.startswith("--"):
            assert w.split("=")[0] in known, f"course-kit {command} has no option {w}: {line}"


def _check_heavy(line: str) -> None:
    words = _words(line.split("&&")[0])
    if words[:2] == ["bash", "scripts/kit.sh"]:
        script = (REPO_ROOT / "scripts" / "kit.sh").read_text(encoding="utf-8")
        assert re.search(rf"^\s*{re.escape(words[2])}\)", script, re.M), line
    elif words[0].startswith("python3"):
        assert shutil.which(words[0]) or shutil.which("python3"), line
        assert words[1:3] == ["-m", "venv"], line
    elif words[0] == "pip":
        assert (REPO_ROOT / "pyproject.toml").is_file()
        subprocess.run([sys.executable, "-m", "pip", "--version"], check=True, capture_output=True)
    else:
        raise AssertionError(f"no check for the heavy command: {line}")


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    """A copy of the checkout, ``course-kit`` running this kit's code on it, a fresh HOME."""
    root = tmp_path_factory.mktemp("docs") / "kit"
    files = (
        subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=REPO_ROOT,
            capture_output=True,
            check=True,
        )
        .stdout.decode()
        .split("\0")
    )
    for name in filter(None, files):
        src = REPO_ROOT / name
        if src.is_file():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, root / name)
    shims = root / ".venv" / "bin"
    shims.mkdir(parents=True)
    shim = f'#!/bin/sh\nPYTHONPATH="{root}" exec "{sys.executable}" -m autograder "$@"\n'
    for folder in (shims, root.parent / "bin"):
        folder.mkdir(exist_ok=True)
        (folder / "course-kit").write_text(shim)
        (folder / "course-kit").chmod(0o755)
    for name in ("jupyter", "python", "pip"):
        if (BIN / name).exists():
            (shims / name).symlink_to(BIN / name)
    home = root.parent / "home"
    home.mkdir()
    env = {
        **os.environ,
        "HOME": str(home),
        "JUPYTER_CONFIG_DIR": str(home / ".jupyter"),
        "JUPYTER_DATA_DIR": str(home / ".local" / "share" / "jupyter"),
        "PATH": f"{root.parent / 'bin'}{os.pathsep}{BIN}{os.pathsep}{os.environ['PATH']}",
        "BROWSER": "true",
    }
    env.pop("VIRTUAL_ENV", None)
    return root, env


def _run(line: str, root: Path, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", "-c", line], cwd=root, env=env, capture_output=True, text=True, timeout=1800
    )


def _serve(line: str, root: Path, env: dict, timeout: float = 180) -> str:
    """Start ``line``, wait for its URL, stop it; what it printed."""
    log = tempfile.NamedTemporaryFile(prefix="doc-server-", suffix=".log", delete=False)
    proc = subprocess.Popen(
        ["bash", "-c", line],
        cwd=root,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    deadline = time.monotonic() + timeout
    text = ""
    try:
        while time.monotonic() < deadline:
            text = Path(log.name).read_text(errors="replace")
            if re.search(r"http://(127\.0\.0\.1|localhost):\d+/", text) or proc.poll() is not None:
                break
            time.sleep(0.5)
    finally:
        if proc.poll() is None:
            # killed, not asked to stop: what it printed is all the test reads, its files are in
            # the throw-away copy and HOME, and a graceful jupyter server shutdown took 3-4 s
            # per server (measured at load 4) for nothing the test checks
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    return Path(log.name).read_text(errors="replace")


def test_the_docs_have_commands_and_every_note_is_known():
    """The three docs hold bash blocks; each annotation is one this test understands."""
    assert {doc for doc, _, _ in COMMANDS} == set(DOCS)
    for doc, line, note in COMMANDS:
        if note:
            assert (
                note.split(",")[0]
                in (
                    "server",
                    "heavy",
                    "needs the LMS's zip",
                    "needs the LMS's roster",
                    "needs the LMS's file",
                    "needs graded submissions",
                    "placeholders",
                )
                or "arguments checked" in note
            ), (doc, line, note)


def test_every_doc_command_runs_as_written(sandbox):
    """Each command of the docs, in the order of the docs, checked as its note says."""
    root, env = sandbox
    as_root = os.geteuid() == 0
    done = []
    for doc, line, note in COMMANDS:
        where = f"{doc}: {line}"
        if note.startswith("server"):
            if "as root" in note and not as_root:
                continue
            out = _serve(line, root, env)
            if (
                as_root
                and "as root" not in note
                and "jupyter lab" in line
                and "course-kit" not in line
            ):
                assert "--allow-root" in out, (
                    f"{where}: as root it should ask for --allow-root:\n{out[-1500:]}"
                )
            else:
                assert re.search(r"http://(127\.0\.0\.1|localhost):\d+/", out), (
                    f"{where}:\n{out[-2000:]}"
                )
        elif "arguments checked" in note:
            _check_arguments(line)
        elif note.startswith("heavy"):
            _check_heavy(line)
        else:
            run = _run(line, root, env)
            assert run.returncode == 0, (
                f"{where} exited {run.returncode}:\n{(run.stdout + run.stderr)[-3000:]}"
            )
        done.append(where)
    assert len(done) >= 20, done
    # what the commands wrote went into the copy and the fresh profile, not here
    assert (root / "build" / "samples").is_dir() and (root / "build" / "course").is_dir()
    assert (Path(env["JUPYTER_CONFIG_DIR"]) / "custom" / "custom.css").is_file()
    assert (root / "build" / "jupyter-student" / "labconfig" / "page_config.json").is_file()
