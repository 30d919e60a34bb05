"""The sandbox (autograder/sandbox/zygote.py): limits, kills, isolation of files and network.

Each test runs a code string in a fresh sandbox forked from the warm zygote
(``run_code`` in ``tests/_sandbox_helpers.py``); ``RESULT`` in its globals comes back
as JSON. File-system and network isolation need root and Linux namespaces:
where the machine does not allow them the tests say so (skip with the reason
from :func:`autograder.sandbox.zygote.probe`).
"""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

import pytest

from autograder.paths import REPO_ROOT
from autograder.sandbox import zygote as sandbox
from autograder.sandbox.zygote import Limits

sys.path.insert(0, str(Path(__file__).parent))
from _sandbox_helpers import run_code  # noqa: E402

PROBE = sandbox.probe()
needs = {
    k: pytest.mark.skipif(PROBE.get(k) != "yes", reason=f"{k} not available: {PROBE.get(k)}")
    for k in ("root", "netns", "pidns", "mountns")
}
SHORT = Limits(wall_seconds=5, cpu_seconds=4)


def test_probe_says_what_is_available():
    assert set(PROBE) == {"root", "netns", "pidns", "mountns"}
    assert "sandbox isolation:" in sandbox.isolation_summary()


def test_result_comes_back():
    r = run_code("import numpy as np\nRESULT = float(np.arange(4).sum())", limits=SHORT)
    assert r.reason == "ok" and r.result == 6.0


def test_warm_start_is_a_fork_of_a_process_that_has_imported_the_libraries():
    """A warm start costs a fork, not an import: the sandbox is forked from a zygote that
    imported numpy/scipy/course_lib, so the student's code finds them loaded and the
    sandbox spends almost no CPU time before it runs (timed in benchmarks, not here)."""
    run_code("RESULT = 1", limits=SHORT)
    code = (
        "import sys, resource\n"
        "before = sorted(m for m in ('numpy', 'scipy.sparse', 'course_lib.grading')"
        " if m in sys.modules)\n"
        "RESULT = [before, resource.getrusage(resource.RUSAGE_SELF).ru_utime]"
    )
    loaded, cpu = run_code(code, limits=SHORT).result
    assert loaded == ["course_lib.grading", "numpy", "scipy.sparse"]
    # CPU time of this process since the fork (getrusage resets on fork): an import of
    # numpy+scipy alone costs ~0.3 s of CPU; a fork costs next to nothing
    assert cpu < 0.25, f"the sandbox used {cpu:.2f} CPU s before the student's code"


@needs["root"]
def test_runs_as_an_unprivileged_user_of_its_own():
    r = run_code("import os\nRESULT = [os.getuid(), os.getgid(), os.getgroups()]", limits=SHORT)
    uid, gid, groups = r.result
    assert uid >= 100000 and gid == uid and groups == []


def test_sigint_ignoring_loop_is_killed_at_the_wall_clock():
    code = (
        "import signal\nfor s in (signal.SIGINT, signal.SIGTERM, signal.SIGALRM):\n"
        "    signal.signal(s, signal.SIG_IGN)\nwhile True:\n    pass\n"
    )
    r = run_code(code, limits=Limits(wall_seconds=2, cpu_seconds=30))
    # the keeper killed it at its wall limit and reported so; the helper's fallback (a kill
    # after 2 + 10 s of waiting for that report) would mark the status "lost"
    assert r.status.timeout and r.status.signal == 9
    assert not r.status.lost
    assert "wall-clock" in r.reason


def test_cpu_limit():
    r = run_code("while True:\n    pass\n", limits=Limits(wall_seconds=10, cpu_seconds=1))
    assert not r.status.timeout
    assert r.status.signal in (9, 24)  # SIGKILL or SIGXCPU
    assert "CPU" in r.reason


def test_os_exit_is_reported():
    r = run_code("import os\nos._exit(7)", limits=SHORT)
    assert r.status.exit == 7 and "exit code 7" in r.reason


def test_segfault_is_reported():
    r = run_code("import ctypes\nctypes.string_at(0)", limits=SHORT)
    assert r.status.signal == 11 and "segmentation" in r.reason


def test_memory_bomb_hits_the_address_space_limit():
    code = (
        "try:\n    x = bytearray(8 * 2**30)\n    RESULT = 'allocated'\n"
        "except MemoryError:\n    RESULT = 'MemoryError'\n"
    )
    r = run_code(code, limits=Limits(wall_seconds=10, memory_bytes=2 * 2**30))
    assert r.result == "MemoryError"


def test_output_is_capped():
    code = (
        "import os, sys\nprint('x' * 20_000_000)\nsys.stdout.flush()\n"
        "os.write(2, b'y' * 20_000_000)"
    )
    r = run_code(code, limits=Limits(wall_seconds=10, output_bytes=100_000))
    assert len(r.stdout) < 200_000 and "more bytes of output dropped" in r.stdout
    assert len(r.stderr) < 200_000 and "more bytes of output dropped" in r.stderr


def test_file_size_limit():
    code = (
        "try:\n    open('big', 'wb').write(b'x' * 3_000_000)\n    RESULT = 'written'\n"
        "except OSError as e:\n    RESULT = 'refused'\n"
        "import os\nRESULT = [RESULT, os.path.getsize('big') if os.path.exists('big') else 0]"
    )
    r = run_code(code, limits=Limits(wall_seconds=10, file_bytes=1_000_000))
    assert r.result is None or r.result[1] <= 1_000_000  # SIGXFSZ kills it, or the write fails


def test_process_limit():
    code = (
        "import os, time\nn = 0\ntry:\n    for _ in range(500):\n        if os.fork() == 0:\n"
        "            time.sleep(2)\n            os._exit(0)\n        n += 1\n"
        "except OSError:\n    pass\nRESULT = n\n"
    )
    r = run_code(code, limits=Limits(wall_seconds=10, processes=20))
    assert r.result is not None and r.result < 20


def _spawn(code: str, limits: Limits, workdir: str, zygote=None):
    """Run ``code`` in a sandbox; (result, child) so a test can look at it from outside."""
    z = zygote or sandbox.zygote()
    child = z.spawn(
        "autograder.sandbox.zygote:_exec_entry", {}, kind="sandbox", limits=limits, workdir=workdir
    )
    result = None
    try:
        sandbox.send(child.chan, sandbox.ExecCode(code))
        done, _ = sandbox.receive(child.chan, sandbox.ExecDone)
        result = done.result
    except (sandbox.ChannelClosed, OSError, ValueError):
        pass
    child.wait(limits.wall_seconds + 10)
    return result, child


def _processes_of(uid: int) -> list[int]:
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if os.stat(f"/proc/{pid}").st_uid == uid:
                out.append(int(pid))
        except OSError:
            continue
    return out


@needs["pidns"]
def test_detached_grandchild_dies_with_the_sandbox(tmp_path):
    code = (
        "import os, time\nif os.fork() == 0:\n    os.setsid()\n    if os.fork() == 0:\n"
        "        time.sleep(30)\n    os._exit(0)\ntime.sleep(0.5)\nRESULT = os.getpid()"
    )
    result, child = _spawn(code, SHORT, str(tmp_path))
    assert result == 2  # PID 2 of its own PID namespace (PID 1 is a minimal init)
    time.sleep(0.5)
    assert child.uid is not None and _processes_of(child.uid) == []


@needs["mountns"]
def test_work_directory_is_a_size_limited_tmpfs(tmp_path):
    """Files under the per-file limit still cannot fill more than disk_bytes, and nothing
    reaches the grading host's disk."""
    code = (
        "n = 0\ntry:\n    for i in range(10):\n        with open(f'f{i}', 'wb') as fh:\n"
        "            fh.write(b'x' * 3_000_000)\n        n += 1\nexcept OSError as e:\n"
        "    err = e.errno\nimport os, errno\nRESULT = [n, errno.errorcode.get(err, err)]"
    )
    limits = Limits(wall_seconds=10, file_bytes=4_000_000, disk_bytes=8 * 2**20)
    result, _ = _spawn(code, limits, str(tmp_path))
    assert result is not None and result[0] < 3 and result[1] == "ENOSPC", result
    assert list(tmp_path.iterdir()) == []


def test_environment_is_allow_listed(tmp_path, monkeypatch):
    """A made-up LMS token in the grader's environment never reaches a sandbox, not even
    through /proc/self/environ (the zygote itself starts with an allow-listed environment)."""
    token = "lms-" + os.urandom(8).hex()
    monkeypatch.setenv("CANVAS_LMS_TOKEN", token)
    monkeypatch.setenv("COURSE_KIT_DB_PASSWORD", token)
    z = sandbox.Zygote(sandbox.BASE_PRELOAD)
    try:
        code = (
            "import os\nseen = repr(dict(os.environ))\nfor p in ('/proc/self/environ', "
            "'/proc/1/environ', f'/proc/{os.getppid()}/environ'):\n    try:\n"
            "        seen += open(p, 'rb').read().decode(errors='replace')\n"
            "    except OSError:\n        pass\nRESULT = [seen, os.environ.get('HOME')]"
        )
        result, _ = _spawn(code, SHORT, str(tmp_path), zygote=z)
    finally:
        z.close()
    assert result is not None
    assert token not in result[0]
    assert result[1] == str(tmp_path)
    assert set(sandbox.allowed_environment()) <= set(sandbox.ENV_ALLOWED) | {
        "OPENBLAS_NUM_THREADS",
        "OMP_NUM_THREADS",
        "MKL_NUM_THREADS",
        "MPLBACKEND",
        "PATH",
    }


@needs["mountns"]
def test_a_virtual_environment_reached_through_a_symlink_works(tmp_path):
    """.venv -> elsewhere: the link's target is mounted too (the real paths are resolved)."""
    import subprocess

    venv = Path(sys.prefix)
    if venv == Path(sys.base_prefix):
        pytest.skip("not running in a virtual environment")
    link = tmp_path / "linked-venv"
    link.symlink_to(venv.resolve(), target_is_directory=True)
    python = link / "bin" / Path(sys.executable).name
    code = (
        "from _sandbox_helpers import run_code\n"
        "r = run_code('import numpy, scipy.sparse, course_lib.mdp\\nRESULT = 7')\n"
        "print(r.result, r.reason)\n"
    )
    env = dict(os.environ, PYTHONPATH=f"{REPO_ROOT}{os.pathsep}{Path(__file__).parent}")
    out = subprocess.run(
        [str(python), "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=str(REPO_ROOT),
    )
    assert out.stdout.strip().startswith("7 ok"), out.stdout + out.stderr[-2000:]


@needs["netns"]
def test_no_network():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    code = (
        f"import socket\nout = []\nfor host in [('127.0.0.1', {port}), ('1.1.1.1', 80)]:\n"
        "    try:\n        socket.create_connection(host, timeout=2).close()\n"
        "        out.append('connected')\n    except OSError as e:\n"
        "        out.append(type(e).__name__)\nRESULT = out\n"
    )
    try:
        r = run_code(code, limits=SHORT)
    finally:
        server.close()
    assert r.result is not None and "connected" not in r.result


@needs["mountns"]
@pytest.mark.parametrize(
    "target",
    [
        "solutions/m1_mdp_irl/m1_mdp_irl.py",
        "course_lib/mdp.py",
        "build/course/gradebook.db",
        "tests/test_sandbox.py",
    ],
)
def test_cannot_read_the_repository(target):
    path = REPO_ROOT / target
    code = (
        f"import os\ntry:\n    open({str(path)!r}, 'rb').read(1)\n    RESULT = 'read'\n"
        f"except OSError as e:\n    RESULT = type(e).__name__\n"
    )
    r = run_code(code, limits=SHORT)
    assert r.result in ("FileNotFoundError", "PermissionError")


@needs["mountns"]
def test_cannot_read_another_submission(tmp_path):
    other = tmp_path / "other" / "student_b.ipynb"
    other.parent.mkdir()
    other.write_text("{}")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "data.txt").write_text("mine")
    code = (
        f"import os\nout = [open('data.txt').read()]\ntry:\n    open({str(other)!r}).read()\n"
        "    out.append('read')\nexcept OSError as e:\n    out.append(type(e).__name__)\n"
        f"out.append(os.path.exists({str(tmp_path)!r} + '/other'))\nRESULT = out"
    )
    r = run_code(code, limits=SHORT, workdir=str(mine))
    assert r.result == ["mine", "FileNotFoundError", False]


@needs["mountns"]
def test_sees_only_its_view():
    code = (
        "import os\nRESULT = [sorted(os.listdir('/')), os.path.exists('/root/.ssh'),"
        " os.path.exists('/work/main/.git'), os.access('/usr', os.W_OK)]"
    )
    r = run_code(code, limits=SHORT)
    top, ssh, git, usr_writable = r.result
    assert "work" not in top or not git
    assert not ssh and not git and not usr_writable


def test_course_lib_and_numpy_import_in_the_sandbox():
    r = run_code("import course_lib.mdp, numpy, scipy.sparse\nRESULT = 'ok'", limits=SHORT)
    assert r.result == "ok"


def test_zygote_process_is_reused():
    z1 = sandbox.zygote()
    z2 = sandbox.zygote()
    assert z1 is z2 and z1.alive()
    assert os.path.exists(z1.path)
    assert oct(Path(z1.path).parent.stat().st_mode)[-3:] == "700"
