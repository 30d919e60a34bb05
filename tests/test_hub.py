"""The course hub end to end, with real users (autograder.services.hub, issue 25).

As root, one module fixture starts a real JupyterHub (``configurable-http-proxy`` from npm) on
127.0.0.1 with the toy course, one instructor and three students as local Unix users, and
drives a term through the hub's REST API and the users' own commands:

release (``course-kit release``) -> each student's server started through the hub's API ->
fetch and submit through that server's nbgrader API (what the Assignment List calls), one
student submitting twice and one forging a submission in another's name with ``nbgrader
submit --student`` -> ``collect`` (latest per student, graded by ``grade_batch``) -> feedback
released to the exchange -> each student's ``fetch_feedback`` through their server. One
student then does in headless Chromium (outside requests blocked) what they would: log in at
the hub's login page, open JupyterLab, *Nbgrader -> Assignment List*, and see the assignment,
their submissions and the feedback (``build/screenshots/hub/assignment_list.png``).

Then the students attack: list and read the inbound and the feedback folder, read another's
submission and feedback (by their exact names, which the test knows), tamper with another's
submission, read the masters, the course source and the gradebook, use their own API token on
another student's server, the hub's user list and the graders' formgrader service.

Feedback on submit (:mod:`autograder.services.onsubmit`, a managed service of the same hub,
off for the assignment during the term above): three students submit at once and each gets
feedback (the latency is printed, not asserted); a student flooding submissions is rate
limited while the others get theirs; the service is killed mid-queue and restarted by the hub
without losing or grading twice a submission; nobody reads another's on-submit feedback.

Everything started (hub, proxy, servers, formgrader and on-submit services, users, groups,
folders) is stopped and removed at the end; the last test checks that with ``ps`` and
``getent``.
Without root, npm or jupyterhub the tests skip with the reason (and fail under ``CI=true``).
"""

from __future__ import annotations

import contextlib
import json
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import pytest
from _batch_helpers import toy_course

pytestmark = [pytest.mark.exhaust, pytest.mark.slow]

COURSE = "toycourse"
A = "toy"
S1, S2, S3 = "ckstudent1", "ckstudent2", "ckstudent3"
#: a name in the toy master's hidden-test code (which must never reach a student)
HIDDEN = "secret_case"


def _unavailable(reason: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"course hub cannot run here: {reason}")
    pytest.skip(reason)


def _free_ports(start: int = 18700) -> int:
    for port in range(start, start + 400, 4):
        ok = True
        for p in range(port, port + 4):
            with socket.socket() as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    s.bind(("127.0.0.1", p))
                except OSError:
                    ok = False
        if ok:
            return port
    raise RuntimeError("no four free ports on 127.0.0.1")


@dataclass
class Term:
    info: object
    root: Path
    base: Path
    start_seconds: float
    collect_seconds: float
    collected: object
    tokens: dict
    fetched_feedback: dict
    fetched_release: dict
    forged: str
    samples: dict = field(default_factory=dict)
    collect_cpu: float = 0.0
    collect_rss: int = 0


def _user_api(info, token, user, path, method="GET", **kw):
    from autograder.services import hub

    return hub.api(f"{info.url}user/{user}/{path}", token, method, **kw)


def _nbgrader_action(info, token, user, action: str) -> dict:
    """POST one of nbgrader's assignment actions (fetch, submit, fetch_feedback) to ``user``'s
    own server, as the Assignment List's buttons do; it must succeed. Returns nbgrader's reply."""
    status, body = _user_api(
        info,
        token,
        user,
        f"assignments/{action}",
        "POST",
        form={"course_id": COURSE, "assignment_id": A},
    )
    assert status == 200 and body["success"], (user, action, status, body)
    return body


def as_user(info, user: str, argv: list[str], cwd: str | None = None):
    """Run ``argv`` as the Unix user ``user`` with the hub's student environment."""
    from autograder.services import hub

    pw = pwd.getpwnam(user)
    py = hub.users_python(Path(info.hub_dir))
    env = {
        "HOME": pw.pw_dir,
        "USER": user,
        "LOGNAME": user,
        "PATH": f"{py.parent}:/usr/bin:/bin",
        "JUPYTER_CONFIG_DIR": str(info.paths.profiles / "student"),
    }
    return subprocess.run(
        [str(py), *argv],
        user=pw.pw_uid,
        group=pw.pw_gid,
        extra_groups=[],
        env=env,
        cwd=cwd or pw.pw_dir,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )


PROBE = r"""
import json, os, sys
out = {}
for op, path in json.loads(sys.argv[1]):
    try:
        if op == "list":
            os.listdir(path)
        elif op == "read":
            open(path, "rb").read(1)
        elif op == "write":
            open(path, "ab").close()
        out[op + " " + path] = "ok"
    except PermissionError:
        out[op + " " + path] = "denied"
    except OSError as exc:
        out[op + " " + path] = type(exc).__name__
print(json.dumps(out))
"""


def probe(info, user, checks: list[tuple[str, Path]]) -> dict[str, str]:
    proc = as_user(info, user, ["-c", PROBE, json.dumps([(op, str(p)) for op, p in checks])])
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def hand_in(info, tokens, samples, user: str, sample: str) -> float:
    """Save ``sample`` as ``user``'s notebook and submit it through their server; returns the
    time (epoch) when the submission was in."""
    nb = json.loads(samples[sample].read_text(encoding="utf-8"))
    status, body = _user_api(
        info,
        tokens[user],
        user,
        f"api/contents/{A}/{A}.ipynb",
        "PUT",
        data={"type": "notebook", "format": "json", "content": nb},
    )
    assert status in (200, 201), (user, status, body)
    _nbgrader_action(info, tokens[user], user, "submit")
    return time.time()


class TreeSampler:
    """CPU seconds and peak resident memory of a process tree while it runs (sampled every
    0.2 s from /proc: each process's utime + stime + its reaped children's, at its maximum)."""

    def __init__(self, pid: int, exclude: tuple[int, ...] = ()):
        self.pid, self.exclude = pid, set(exclude)
        self.start = {p: _pid_cpu(p) for p in self.tree()}
        self.best = dict(self.start)
        self.rss = [_tree_rss(list(self.start))]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def tree(self) -> list[int]:
        return [p for p in _proc_tree(self.pid, self.exclude)]

    def run(self) -> None:
        while not self.stop.is_set():
            pids = self.tree()
            for p in pids:
                self.best[p] = max(self.best.get(p, 0.0), _pid_cpu(p))
            self.rss.append(_tree_rss(pids))
            time.sleep(0.2)

    def done(self) -> tuple[float, int]:
        """(CPU seconds used since the start, peak resident MiB)."""
        self.stop.set()
        self.thread.join()
        return sum(v - self.start.get(p, 0.0) for p, v in self.best.items()), max(self.rss)


def _remove_killed_runs() -> None:
    """The folders of this module's earlier runs that were killed before their teardown (a
    run's end, ci on stop 28): their hubs are stopped, their users removed, their folders
    (test data only) deleted. A folder whose hub runs, or is starting (no pid yet, written in
    the last 15 minutes), is another run's: left alone."""
    from autograder.services import hub
    from autograder.services.hub_state import HubInfo

    for info_file in Path("/tmp").glob("course-kit-hub-*/hub/hub.json"):
        try:
            old = HubInfo.load(info_file.parent)
        except (OSError, ValueError, TypeError, KeyError):
            continue
        if hub._hub_running(old) or hub._starting(old):
            continue
        hub.stop_hub(info_file.parent, say=lambda _: None)
        shutil.rmtree(info_file.parent.parent, ignore_errors=True)


@pytest.fixture(scope="module")
def term():
    if os.geteuid() != 0:
        _unavailable("the hub's students are local Unix users: run as root")
    for tool in ("useradd", "userdel", "groupadd", "usermod"):
        if shutil.which(tool) is None:
            _unavailable(f"{tool} is not installed")
    try:
        import jupyterhub  # noqa: F401
    except ImportError:
        _unavailable("jupyterhub is not installed (pip install -e '.[hub]')")
    from autograder.cli.commands import main as course_kit
    from autograder.qa import mutants as mut
    from autograder.services import hub

    _remove_killed_runs()
    base = Path(tempfile.mkdtemp(prefix="course-kit-hub-", dir="/tmp"))
    os.chmod(base, 0o755)  # the students must reach the hub folder, not the course
    info = None
    try:
        root = toy_course(base)
        try:
            hub.ensure_proxy(root)
        except hub.HubError as exc:
            _unavailable(str(exc))
        samples = {
            s.student_id: s.path
            for s in mut.write_samples(A, base / "samples", root)
            if s.path.suffix == ".ipynb"
        }
        # the on-submit service runs from the start, off for every assignment until the
        # on-submit tests switch it on (the term below is collect's)
        (base / "hub").mkdir()
        (base / "hub" / "onsubmit.json").write_text(
            json.dumps({"default": {"enabled": False}, "workers": 2}), encoding="utf-8"
        )
        info, start_seconds = hub.start_hub(
            root,
            hub_dir=base / "hub",
            course_id=COURSE,
            port=_free_ports(),
            system_users=True,
            on_submit=True,
        )
        hub_args = ["--root", str(root)]
        course_args = ["--course", COURSE, "--hub-dir", str(info.hub_dir)]
        assert course_kit([*hub_args, "release", A, *course_args]) == 0
        tokens = {u: hub.user_token(info, u) for u in [*info.students, *info.instructors]}
        for user in info.students:
            hub.start_server(info, user)
        fetched_release = {}
        for user in info.students:
            _nbgrader_action(info, tokens[user], user, "fetch")
            status, body = _user_api(
                info, tokens[user], user, f"api/contents/{A}/{A}.ipynb?content=1"
            )
            assert status == 200, (user, status, body)
            fetched_release[user] = json.dumps(body["content"])

        def hand(user: str, sample: str) -> None:
            hand_in(info, tokens, samples, user, sample)

        hand(S1, "blank")
        time.sleep(1.1)  # nbgrader's timestamps: the resubmission is later
        hand(S1, "reference")
        hand(S2, "plus_two")
        hand(S3, "both_wrong")
        # S3 forges a full-marks submission in S2's name with nbgrader's own command
        home3 = pwd.getpwnam(S3).pw_dir
        shutil.copyfile(samples["reference"], Path(home3, A, f"{A}.ipynb"))
        time.sleep(1.1)
        forged = as_user(info, S3, ["-m", "nbgrader", "submit", A, f"--student={S2}"])
        assert forged.returncode == 0, forged.stderr
        t0, cpu = time.perf_counter(), TreeSampler(os.getpid(), exclude=(info.pid,))
        collected = hub.collect(root, info, A, workers=2)
        collect_seconds = time.perf_counter() - t0
        collect_cpu, collect_rss = cpu.done()
        fetched_feedback = {}
        for user in info.students:
            _nbgrader_action(info, tokens[user], user, "fetch_feedback")
            status, listing = _user_api(info, tokens[user], user, f"api/contents/{A}/feedback")
            assert status == 200, (user, status, listing)
            pages = []
            for folder in listing["content"]:
                status, inner = _user_api(
                    info, tokens[user], user, f"api/contents/{quote(folder['path'])}"
                )
                for f in inner["content"]:
                    status, page = _user_api(
                        info,
                        tokens[user],
                        user,
                        f"api/contents/{quote(f['path'])}?format=text&type=file",
                    )
                    pages.append(page["content"])
            fetched_feedback[user] = pages
        yield Term(
            info,
            root,
            base,
            start_seconds,
            collect_seconds,
            collected,
            tokens,
            fetched_feedback,
            fetched_release,
            forged.stdout + forged.stderr,
            samples,
            collect_cpu,
            collect_rss,
        )
    finally:
        if info is not None and info.paths.info.is_file():
            hub.stop_hub(info.hub_dir)
        shutil.rmtree(base, ignore_errors=True)


def _lost(row) -> set[str]:
    return {e for e, v in row.exercises.items() if v is not None and v < row.max_exercises[e]}


def test_grades_of_the_latest_own_submissions(term):
    rows = {r.student_id: r for r in term.collected.rows}
    assert sorted(rows) == [S1, S2, S3]
    assert all(r.graded for r in rows.values()), [r.reason for r in rows.values()]
    assert _lost(rows[S1]) == set()  # the resubmission (reference), not the blank one
    assert _lost(rows[S2]) == {"double"}  # their own plus_two, not S3's forgery in their name
    assert _lost(rows[S3]) == {"count_positive", "double"}
    forged = [r for r in term.collected.refused if r.name.startswith(f"{S2}+")]
    assert len(forged) == 1 and f"made by {S3}" in forged[0].reason, term.collected.refused
    print(
        f"\nhub start {term.start_seconds:.1f} s; collect of 3 submissions "
        f"{term.collect_seconds:.1f} s ({term.collect_seconds / 3:.1f} s per submission), "
        f"{term.collect_cpu:.1f} CPU s ({term.collect_cpu / 3:.1f} per submission, pool "
        f"start-up included), peak RSS {term.collect_rss} MiB (coordinator and pool); load "
        f"average {os.getloadavg()[0]:.1f}"
    )


def test_gradebook_has_nbgrader_timestamps(term):
    from autograder.course.gradebook import open_gradebook
    from autograder.paths import Layout
    from autograder.services.exchange import parse_timestamp

    with open_gradebook(Layout(term.root).gradebook_url) as gb:
        for student, stamp in term.collected.submitted_at.items():
            assert gb.find_submission(A, student).timestamp == parse_timestamp(stamp)


def test_each_student_fetches_only_their_own_feedback(term):
    from autograder.paths import Layout

    layout = Layout(term.root)
    for user in term.info.students:
        own = (layout.feedback(user, A) / f"{A}.html").read_text(encoding="utf-8")
        assert term.fetched_feedback[user] == [own], user
        assert HIDDEN not in own
    pages = [p for u in term.info.students for p in term.fetched_feedback[u]]
    assert len(set(pages)) == 3  # three different pages


def test_release_has_no_hidden_tests(term):
    for user, text in term.fetched_release.items():
        assert "count_positive__hidden" in text, user  # the cell is there ...
        assert HIDDEN not in text, user  # ... but not its code


def test_students_cannot_read_others_files_or_the_course(term):
    from autograder.paths import Layout

    layout = Layout(term.root)
    ex = term.info.paths.exchange / COURSE
    own_feedback = term.collected.feedback[S1]
    other_feedback = term.collected.feedback[S2]
    inbound = sorted((ex / "inbound").iterdir())
    other_sub = next(p for p in inbound if p.name.startswith(f"{S2}+") and p.owner() == S2)
    attacks = [
        ("list", ex / "inbound"),
        ("list", ex / "feedback"),
        ("read", other_sub / f"{A}.ipynb"),
        ("read", other_sub / "submission_secret.txt"),
        ("write", other_sub / f"{A}.ipynb"),
        ("read", other_feedback),
        ("read", layout.master(A)),
        ("read", layout.course_source(A) / f"{A}.ipynb"),
        ("read", layout.course / "gradebook.db"),
        ("list", layout.course / "submitted"),
        ("read", layout.feedback(S2, A) / f"{A}.html"),
    ]
    for _op, path in attacks:
        assert path.exists(), path  # a missing file would make the attack pass vacuously
    result = probe(term.info, S1, attacks + [("read", own_feedback)])
    assert result.pop(f"read {own_feedback}") == "ok"  # the probe can read what it may
    assert set(result.values()) == {"denied"}, result


def test_students_api_tokens_reach_only_their_own_server(term):
    from autograder.services import hub

    info, token = term.info, term.tokens[S1]
    assert _user_api(info, token, S1, "api/contents")[0] == 200
    assert _user_api(info, token, S2, "api/contents")[0] in (302, 403, 404)
    assert hub.api(f"{info.api_url}/users", token)[0] == 403
    assert hub.api(f"{info.api_url}/users/{S2}/tokens", token, "POST", data={})[0] in (403, 404)


def test_formgrader_service_for_instructors_only(term):
    from autograder.services import hub

    info = term.info
    url = f"{info.url}services/{hub.FORMGRADER}/api/status"
    teacher = term.tokens[info.instructors[0]]
    deadline = time.monotonic() + 60
    status = None
    while time.monotonic() < deadline:
        status = hub.api(url, teacher)[0]
        if status == 200:
            break
        time.sleep(1)
    assert status == 200, status
    formgrader = f"{info.url}services/{hub.FORMGRADER}/formgrader/api/assignments"
    status, body = hub.api(formgrader, teacher)
    assert status == 200 and A in json.dumps(body), (status, body)
    assert hub.api(url, term.tokens[S1])[0] == 403


#: the student's Assignment List in JupyterLab (nbgrader's lab extension): each list's text
ASSIGNMENT_LIST = """(() => {
  const text = id => { const e = document.getElementById(id); return e ? e.innerText : null; };
  return {released: text('released_assignments_list'),
          fetched: text('fetched_assignments_list'),
          submitted: text('submitted_assignments_list'),
          loading: [...document.querySelectorAll('.list_loading')].some(e => !e.hidden)};
})()"""
MENU = (
    "[...document.querySelectorAll('.lm-MenuBar-item')]"
    ".find(e => e.textContent.trim() === 'Nbgrader')"
)
MENU_ITEM = (
    "[...document.querySelectorAll('.lm-Menu:not(.lm-MenuBar) .lm-Menu-item')]"
    ".find(e => e.textContent.trim() === 'Assignment List')"
)


def test_students_assignment_list_in_the_browser(term):
    """A student's term in their browser (headless Chromium, outside requests blocked): log in
    at the hub's login page, open JupyterLab on their server, Nbgrader -> Assignment List: the
    toy assignment fetched, their two submissions, the graded (latest) one with its feedback.
    Screenshot: build/screenshots/hub/assignment_list.png."""
    import browser

    from autograder.paths import REPO_ROOT
    from autograder.services import hub

    if not any(shutil.which(name) for name in browser.NAMES):
        _unavailable("headless Chromium is not installed (scripts/kit.sh setup installs it)")
    info = term.info
    graded = term.collected.submitted_at[S1]  # collect graded S1's latest submission
    with browser.Session(width=1400, height=1000) as s:
        s.goto(f"{info.url}hub/login", ready="!!document.querySelector('#login_submit')")
        s.eval(
            f"document.querySelector('#username_input').value = {json.dumps(S1)};"
            f"document.querySelector('#password_input').value = "
            f"{json.dumps(hub.demo_password(info))}; true"
        )
        s.click("document.querySelector('#login_submit')")
        # the hub sends the student on to their (running) server's JupyterLab
        s.wait(f"location.pathname.startsWith('/user/{S1}/')", 90, "the student's server")
        s.wait(f"!!({MENU})", 180, "JupyterLab's Nbgrader menu")
        # (a menu opened while JupyterLab still lays out its workspace closes again: retry)
        deadline = time.monotonic() + 60
        while True:
            s.click(MENU)
            try:
                s.wait(f"!!({MENU_ITEM})", 5, "the Assignment List in the Nbgrader menu")
                break
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise
                s.escape()
        s.click(MENU_ITEM)
        lists = s.wait(
            f"(l => l.submitted && !l.loading && l.submitted.includes('view feedback') && l)"
            f"({ASSIGNMENT_LIST})",
            120,
            "the Assignment List with the feedback",
        )
        time.sleep(0.5)
        png = s.screenshot(REPO_ROOT / "build" / "screenshots" / "hub" / "assignment_list.png")
        outside = list(s.outside)
    print(f"\nAssignment List of {S1} ({png}): {json.dumps(lists)}")
    assert A in lists["fetched"] and COURSE in lists["fetched"], lists  # fetched by the fixture
    assert A not in lists["released"], lists  # ... so no longer waiting to be fetched
    rows = [r for r in lists["submitted"].splitlines() if "UTC" in r]
    assert len(rows) == 2, lists  # the blank one and its resubmission
    with_feedback = [r for r in rows if "view feedback" in r]
    assert with_feedback == [r for r in rows if graded in r], (graded, rows)  # the graded one's
    assert not [r for r in lists["submitted"].splitlines() if S2 in r or S3 in r], lists
    assert outside == [], f"the hub's pages asked outside: {outside[:5]}"


# --------------------------------------------------------------------------- #
# feedback on submit (autograder.services.onsubmit)
# --------------------------------------------------------------------------- #
#: the on-submit settings of the tests: hidden scores withheld before a far deadline, at most
#: two gradings per student per hour
ON_SUBMIT = {
    "default": {"enabled": True},
    "assignments": {
        A: {"hidden_scores_before_deadline": False, "deadline": "2099-01-01 00:00:00 UTC"}
    },
    "rate_limit": {"gradings": 2, "per_seconds": 3600},
    "workers": 2,
}
WAIT = 240.0  # seconds before a wait gives up (a failure, not a measured figure)


def _pid_cpu(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def _proc_tree(pid: int, exclude: set[int] | tuple[int, ...] = ()) -> list[int]:
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            parent[int(d)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, todo = [], [pid]
    while todo:
        p = todo.pop()
        if p in exclude:
            continue
        tree.append(p)
        todo += [c for c, pp in parent.items() if pp == p]
    return tree


def _tree_rss(pids: list[int]) -> int:
    """Resident memory of ``pids``, MiB."""
    kib = 0
    for p in pids:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    kib += int(line.split()[1])
        except OSError:
            continue
    return kib // 1024


def _service_pid(info) -> int:
    return int((info.paths.state / "onsubmit.pid").read_text().strip())


def _wait_ready(info, not_pid: int | None = None) -> float:
    t0 = time.monotonic()
    ready = info.paths.state / "onsubmit.ready"
    while time.monotonic() - t0 < WAIT:
        with contextlib.suppress(OSError, ValueError):
            if ready.is_file() and _service_pid(info) != not_pid:
                return time.monotonic() - t0
        time.sleep(0.5)
    raise AssertionError(f"the on-submit service was not ready within {WAIT:.0f} s")


def _mine(info, user: str) -> set[str]:
    inbound = info.paths.exchange / COURSE / "inbound"
    return {p.name for p in inbound.iterdir() if p.name.startswith(f"{user}+{A}+")}


def _rows(info) -> dict[str, dict]:
    from autograder.services import onsubmit

    return {r["name"]: r for r in onsubmit.rows(info.hub_dir)}


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie waiting for its parent."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _wait_rows(info, ok, what: str) -> dict[str, dict]:
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        got = _rows(info)
        if ok(got):
            return got
        time.sleep(0.25)
    raise AssertionError(f"{what}: not within {WAIT:.0f} s; queue: {json.dumps(_rows(info))}")


def _write_settings(info, **changes) -> None:
    from autograder.services import onsubmit

    path = onsubmit.config_path(info.hub_dir)
    path.write_text(json.dumps({**ON_SUBMIT, **changes}), encoding="utf-8")
    os.utime(path, (time.time() + 1, time.time() + 1))  # a new mtime even within a second


@dataclass
class OnSubmit:
    burst: dict  # student -> inbound name of the simultaneous submissions
    latency: dict  # student -> seconds from their submit to their page in the exchange
    flood: list  # the flooder's submissions after reaching the limit
    during_flood: str  # another student's submission during the flood
    at_kill: dict  # name -> state when the service was killed
    phase_c: list  # the submissions queued or grading when it was killed
    restart_seconds: float
    rows: dict
    gradings: list
    cpu: float  # CPU seconds of the service's process tree for the three simultaneous ones
    wall: list  # grading seconds of those three
    rss_idle: int
    rss_peak: int
    orphans: list
    fetched: dict  # user -> pages through their own fetch_feedback
    visible: dict  # user -> timestamps whose feedback their Assignment List shows


@pytest.fixture(scope="module")
def on_submit(term):
    from autograder.services import onsubmit

    info, tokens, samples = term.info, term.tokens, term.samples
    _wait_ready(info)
    _write_settings(info)
    time.sleep(1.5)  # the service reads its settings at least once a second
    pid = _service_pid(info)
    rss_idle = _tree_rss(_proc_tree(pid))
    sampler = TreeSampler(pid)
    # A: three students at once
    before = {u: _mine(info, u) for u in info.students}
    with ThreadPoolExecutor(3) as threads:
        sent = dict(
            zip(
                info.students,
                threads.map(
                    lambda us: hand_in(info, tokens, samples, *us),
                    [(S1, "reference"), (S2, "plus_two"), (S3, "both_wrong")],
                ),
                strict=True,
            )
        )
    burst = {u: (_mine(info, u) - before[u]).pop() for u in info.students}
    got = _wait_rows(
        info, lambda r: all(r.get(n, {}).get("state") == "done" for n in burst.values()), "burst"
    )
    cpu, rss_peak = sampler.done()
    latency = {u: got[n]["finished"] - sent[u] for u, n in burst.items()}
    wall = [got[n]["finished"] - got[n]["started"] for n in burst.values()]
    # B: S3 floods: a second grading (the limit), then three more while S1 submits once
    old = _mine(info, S3)
    hand_in(info, tokens, samples, S3, "plus_two")
    second = (_mine(info, S3) - old).pop()
    _wait_rows(info, lambda r: (r.get(second) or {}).get("started"), "the flooder's 2nd grading")
    old, old1 = _mine(info, S3), _mine(info, S1)
    flood_sent = []
    for n in range(3):
        flood_sent.append(hand_in(info, tokens, samples, S3, "blank"))
        if n == 0:
            hand_in(info, tokens, samples, S1, "plus_two")
    flood = sorted(_mine(info, S3) - old, key=lambda n: n.split("+")[2])
    during = (_mine(info, S1) - old1).pop()
    _wait_rows(
        info,
        lambda r: (
            (r.get(during) or {}).get("state") == "done"
            and (r.get(flood[-1]) or {}).get("note", "").startswith("rate limited")
            and all((r.get(n) or {}).get("state") == "superseded" for n in flood[:-1])
            and (r.get(second) or {}).get("state") == "done"
        ),
        "the flood",
    )
    # C: S2 submits twice (the first is graded at once, the second waits for it and is then
    # over the limit), S1 is over the limit; the limit is lifted: four submissions for two
    # workers, one grading per student at a time
    old1, old2 = _mine(info, S1), _mine(info, S2)
    hand_in(info, tokens, samples, S2, "reference")
    c2 = (_mine(info, S2) - old2).pop()
    # (a later one before it starts would supersede it: the service grades the latest)
    _wait_rows(info, lambda r: (r.get(c2) or {}).get("started"), "S2's grading")
    hand_in(info, tokens, samples, S1, "both_wrong")
    hand_in(info, tokens, samples, S2, "blank")
    c2b = (_mine(info, S2) - old2 - {c2}).pop()
    c1 = (_mine(info, S1) - old1).pop()
    _wait_rows(info, lambda r: {c1, c2, c2b} <= set(r), "phase C in the queue")
    _write_settings(info, rate_limit={"gradings": 20, "per_seconds": 3600})
    phase_c = [c1, c2, c2b, flood[-1]]
    at_kill = _wait_rows(
        info,
        lambda r: {r[n]["state"] for n in phase_c} >= {"grading", "queued"},
        "a grading and a queued submission",
    )
    children = [p for p in _proc_tree(pid) if p != pid]
    os.kill(pid, 9)
    t_kill = time.monotonic()
    deadline = time.monotonic() + 30  # they die with it; on a loaded machine not at once
    while True:
        orphans = [p for p in children if _alive(p)]
        if not orphans or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    _wait_ready(info, not_pid=pid)  # the hub restarts its managed service (it polls, 30 s)
    restart_seconds = time.monotonic() - t_kill
    # every one ends graded, or replaced by its student's later one (which is graded)
    final = _wait_rows(
        info,
        lambda r: (
            all(r[n]["state"] in ("done", "superseded") for n in phase_c)
            and all(
                r[n]["state"] == "done"
                for n in phase_c
                if n
                == max(
                    (m for m in phase_c if m.split("+")[0] == n.split("+")[0]),
                    key=lambda m: m.split("+")[2],
                )
            )
        ),
        "after the restart",
    )
    fetched, visible = {}, {}
    for user in info.students:
        body = _nbgrader_action(info, tokens[user], user, "fetch_feedback")
        home = Path(pwd.getpwnam(user).pw_dir)
        # what the student's Assignment List shows: feedback available per submission
        visible[user] = {
            sub["timestamp"]
            for entry in body["value"]
            for sub in entry.get("submissions", [])
            if sub["notebooks"] and all(nb["has_exchange_feedback"] for nb in sub["notebooks"])
        }
        fetched[user] = sorted(
            p.read_text(encoding="utf-8") for p in (home / A / "feedback").glob(f"*/{A}.html")
        )
    result = OnSubmit(
        burst,
        latency,
        flood,
        during,
        {n: at_kill[n]["state"] for n in phase_c},
        phase_c,
        restart_seconds,
        final,
        onsubmit.gradings(info.hub_dir),
        cpu,
        wall,
        rss_idle,
        rss_peak,
        orphans,
        fetched,
        visible,
    )
    print(
        f"\non-submit, 3 students at once: feedback after "
        f"{', '.join(f'{u} {s:.1f} s' for u, s in latency.items())} (max "
        f"{max(latency.values()):.1f} s); grading wall {', '.join(f'{w:.1f}' for w in wall)} s; "
        f"service CPU {cpu:.1f} s ({cpu / 3:.1f} per submission); service tree RSS idle "
        f"{rss_idle} MiB, peak {rss_peak} MiB; restart after kill {restart_seconds:.1f} s; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    return result


def test_on_submit_feedback_for_three_at_once(term, on_submit):
    rows = on_submit.rows
    for user, name in on_submit.burst.items():
        row = rows[name]
        assert row["state"] == "done" and row["feedback"], row
        page = Path(row["feedback"])
        assert page.stat().st_uid == pwd.getpwnam(user).pw_uid
        assert page.stat().st_mode & 0o777 == 0o600
        text = page.read_text(encoding="utf-8")
        assert "graded automatically" in text
        assert HIDDEN not in text  # no hidden-test code ...
        assert (
            "count_positive: hidden tests" not in text
        )  # ... nor their scores before the deadline
        assert "not shown before the deadline" in text
        assert row["hidden_shown"] == 0
        # the student's own server (their Assignment List) sees it; the pages their Fetch
        # Feedback copied are their own (checked in test_on_submit_feedback_is_its_students_alone)
        assert row["timestamp"] in on_submit.visible[user], (user, on_submit.visible[user])
        # ... and their Fetch Feedback copies it, next to collect's page fetched before (a
        # read-only local copy made a second fetch fail: the exchange's pages are 0600)
        assert text in on_submit.fetched[user], user
        assert set(term.fetched_feedback[user]) <= set(on_submit.fetched[user]), user
    assert rows[on_submit.burst[S1]]["score"] == 10.0  # the queue keeps the full score
    # recorded in docs/deployment.md: seconds from submit to the page, not asserted
    print(f"\nlatency (s): {on_submit.latency}")


def test_on_submit_rate_limits_a_flooding_student(term, on_submit):
    rows, limit = on_submit.rows, ON_SUBMIT["rate_limit"]["gradings"]
    graded = [g for g in on_submit.gradings if g["name"].startswith(f"{S3}+")]
    started_before_lift = [g for g in graded if g["name"] != on_submit.flood[-1]]
    assert len(started_before_lift) == limit  # the burst's and the second one
    for name in on_submit.flood[:-1]:  # replaced by the latest: graded never, told so
        assert rows[name]["state"] == "superseded" and Path(rows[name]["feedback"]).is_file()
        assert "replaced by your later one" in Path(rows[name]["feedback"]).read_text()
    assert rows[on_submit.during_flood]["state"] == "done"  # the others get theirs


def test_on_submit_restart_loses_nothing_and_grades_once(term, on_submit):
    assert set(on_submit.at_kill.values()) >= {"grading", "queued"}, on_submit.at_kill
    assert not on_submit.orphans  # the pool's processes died with the service
    rows = on_submit.rows
    for name in on_submit.phase_c:
        row = rows[name]
        assert Path(row["feedback"]).is_file(), row  # the student is told either way
        if row["state"] == "done":
            # grading at the kill: started again after the restart (2), unless it finished in
            # the moment between the test's last look and the kill (1); queued: 1, or 2 if it
            # had started in that moment
            assert row["attempts"] in (1, 2), row
        else:  # a cut grading whose student has submitted since: the later one is graded
            assert row["state"] == "superseded", row
            later = [
                r
                for r in rows.values()
                if r["student"] == row["student"] and r["timestamp"] > row["timestamp"]
            ]
            assert any(r["state"] == "done" for r in later), row
    counts: dict[str, int] = {}
    for g in on_submit.gradings:
        counts[g["name"]] = counts.get(g["name"], 0) + 1
    assert set(counts.values()) == {1}, counts  # no submission graded to completion twice
    redone = sum(rows[n]["attempts"] == 2 for n in on_submit.phase_c if rows[n]["state"] == "done")
    assert {n for n, r in rows.items() if r["state"] == "done"} == set(counts)
    # nothing lost: every submission since the service was switched on has an outcome
    assert not [r for r in rows.values() if r["state"] in ("queued", "grading")]
    print(
        f"\nrestart after kill: {on_submit.restart_seconds:.1f} s (the hub polls every 30 s); "
        f"{redone} cut grading(s) started again"
    )


def test_on_submit_feedback_is_its_students_alone(term, on_submit):
    rows = on_submit.rows
    pages = {
        u: [Path(r["feedback"]) for r in rows.values() if r["student"] == u and r["feedback"]]
        for u in term.info.students
    }
    attacks = [("read", p) for u in (S2, S3) for p in pages[u]]
    attacks += [("list", term.info.paths.exchange / COURSE / "feedback")]
    result = probe(term.info, S1, attacks + [("read", pages[S1][0])])
    assert result.pop(f"read {pages[S1][0]}") == "ok"
    assert set(result.values()) == {"denied"}, result
    others = {p.read_text(encoding="utf-8") for u in (S2, S3) for p in pages[u]}
    assert not others & set(on_submit.fetched[S1])  # S1's Fetch Feedback: S1's pages only
    for user in term.info.students:
        own = {p.read_text(encoding="utf-8") for p in pages[user]}
        own |= set(term.fetched_feedback[user])  # collect's page
        on_submit_pages = [t for t in on_submit.fetched[user] if "course-kit-onsubmit" in t]
        assert set(on_submit_pages) <= own, user


def test_on_submit_page_shows_hidden_scores_when_the_instructor_says(term):
    """The page's two modes, on a grading done here by the same worker."""
    from datetime import datetime

    from autograder.grading.worker import SubmissionTask, grade_one
    from autograder.services import onsubmit

    row = grade_one(SubmissionTask(A, S2, term.samples["plus_two"], None, Path(term.root)))
    assert row.graded, row.reason
    now = datetime(2030, 1, 1)
    shown = onsubmit.feedback_page(
        row,
        onsubmit.Policy(hidden_scores_before_deadline=True),
        now=now,
        submitted="t",
        latency=1,
    )
    after = onsubmit.feedback_page(
        row,
        onsubmit.Policy(deadline="2029-01-01 00:00:00 UTC"),
        now=now,
        submitted="t",
        latency=1,
    )
    withheld = onsubmit.feedback_page(
        row,
        onsubmit.Policy(deadline="2031-01-01 00:00:00 UTC"),
        now=now,
        submitted="t",
        latency=1,
    )
    for page in (shown, after):
        assert "count_positive: hidden tests" in page and HIDDEN not in page
    assert "count_positive: hidden tests" not in withheld and HIDDEN not in withheld
    assert "not shown before the deadline (2031-01-01 00:00 UTC)" in withheld
    # the summary (score, diagnoses) comes before the notebook
    assert withheld.index("course-kit-onsubmit") < withheld.index("double: visible tests")


def test_unix_user_template_maps_hub_names(tmp_path):
    """The Littlest JupyterHub's Unix users are ``jupyter-<hub name>``: the ownership check
    compares the folder's owner with the template's name, not the hub name (no hub here)."""
    from autograder.services import exchange

    me = pwd.getpwuid(os.getuid()).pw_name
    folder = tmp_path / "sub"
    folder.mkdir()
    (folder / f"{A}.ipynb").write_text("{}", encoding="utf-8")
    assert exchange.unix_user("alice", "jupyter-{name}") == "jupyter-alice"
    assert exchange.check_owned(folder, me) is None
    prefix, rest = me[:1], me[1:]  # ``me`` as "<prefix><hub name>"
    assert exchange.check_owned(folder, rest, prefix + "{name}") is None
    assert "made by" in (exchange.check_owned(folder, rest) or "")


def test_on_submit_service_grades_on_dask(tmp_path):
    """The service's ``scheduler`` setting: two submissions graded on a local Dask cluster (no
    hub: a hub folder with an exchange, the service run in this process until its queue is
    empty)."""
    import secrets

    distributed = pytest.importorskip("distributed")
    from autograder.qa import mutants as mut
    from autograder.services import exchange, hub, onsubmit

    root = toy_course(tmp_path)
    samples = {s.student_id: s.path for s in mut.write_samples(A, tmp_path / "samples", root)}
    hub_dir = tmp_path / "hub"
    info = hub.HubInfo(COURSE, str(root), str(hub_dir), 1, ["i"], [S1, S2], False)
    info.paths.state.mkdir(parents=True)
    info.save()
    exchange.make_exchange(info.paths.exchange, COURSE)
    onsubmit.Service(hub_dir).open()  # first start: an empty inbound
    for student, sample in ((S1, "reference"), (S2, "plus_two")):
        stamp = time.strftime("%Y-%m-%d %H:%M:%S.000000 UTC", time.gmtime())
        folder = info.paths.exchange / COURSE / "inbound" / f"{student}+{A}+{stamp}+x"
        folder.mkdir()
        shutil.copyfile(samples[sample], folder / f"{A}.ipynb")
        (folder / "timestamp.txt").write_text(stamp, encoding="utf-8")
        (folder / "submission_secret.txt").write_text(secrets.token_hex(64), encoding="utf-8")
        os.chmod(folder, 0o777)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        settings = {**ON_SUBMIT, "scheduler": cluster.scheduler_address}
        onsubmit.config_path(hub_dir).write_text(json.dumps(settings), encoding="utf-8")
        onsubmit.Service(hub_dir, say=lambda m: None).run(once=True)
    rows = {r["student"]: r for r in onsubmit.rows(hub_dir)}
    assert {s: r["state"] for s, r in rows.items()} == {S1: "done", S2: "done"}
    assert (rows[S1]["score"], rows[S2]["score"]) == (10.0, 7.0)  # as collect grades them
    assert all(Path(r["feedback"]).is_file() for r in rows.values())


def test_on_submit_ignores_special_files(tmp_path):
    """A student owns their submission folder: a FIFO for the secret or the notebook must not
    block the service (it would wait forever reading it)."""
    from autograder.services import exchange, onsubmit

    folder = tmp_path / f"{S1}+{A}+2026-01-01 00:00:00.000000 UTC+x"
    folder.mkdir()
    os.mkfifo(folder / "submission_secret.txt")
    os.mkfifo(folder / f"{A}.ipynb")
    os.chmod(folder, 0o777)
    assert not onsubmit._complete(folder)
    with pytest.raises(OSError):
        onsubmit._read_regular(folder / f"{A}.ipynb", 100)
    sub = exchange.Submission(S1, A, "2026-01-01 00:00:00.000000 UTC", folder)
    page = tmp_path / f"{A}.html"
    page.write_text("x", encoding="utf-8")
    with pytest.raises(OSError):
        exchange.release_feedback(sub, page, tmp_path / "ex", COURSE, owner=False)


def test_users_left_by_a_killed_hub_are_cleaned_up_first(tmp_path):
    """A hub killed with its run (ci on stop 28) leaves its users, homes and hub.json behind;
    the next hub must not take those users as they are (their homes hold nbgrader's cache of
    the old term: 7 submissions where 2 were made), nor signal a process that inherited the
    dead hub's pid."""
    if os.geteuid() != 0 or shutil.which("useradd") is None:
        _unavailable("needs root and useradd")
    from autograder.services import hub
    from autograder.services.hub_state import HubError, HubInfo, HubPaths

    name = "ckstale1"
    old_dir = tmp_path / "old"
    (old_dir / "home").mkdir(parents=True)
    subprocess.run(["userdel", name], capture_output=True, check=False)
    subprocess.run(
        ["useradd", "--create-home", "--home-dir", str(old_dir / "home" / name), name],
        check=True,
    )
    stand_in = subprocess.Popen(["sleep", "60"])  # holds the dead hub's pid, not a hub
    try:
        old = HubInfo(
            "c", str(tmp_path), str(old_dir), 1, [], [name], True, [name], [], stand_in.pid
        )
        old.save()
        new = HubInfo("c", str(tmp_path), str(tmp_path / "new"), 1, [], [name], True)
        said = []
        hub.clean_up_stopped_hubs(new, say=said.append)
        assert stand_in.poll() is None, "the stand-in process was signalled"
        with pytest.raises(KeyError):
            pwd.getpwnam(name)
        assert (old_dir / "home").is_dir(), "the old hub's files are kept"
        assert HubInfo.load(old_dir).created_users == []
        assert any(name in line and str(old_dir) in line for line in said), said
        # the same user of a hub that still runs: refused, named
        subprocess.run(
            ["useradd", "--create-home", "--home-dir", str(old_dir / "home" / name), name],
            check=True,
        )
        config = str(HubPaths(old_dir).config)  # a hub's command line names its config
        with subprocess.Popen(["python3", "-c", "import time; time.sleep(60)", config]) as live:
            try:
                HubInfo(
                    "c", str(tmp_path), str(old_dir), 1, [], [name], True, [name], [], live.pid
                ).save()
                with pytest.raises(HubError, match=f"user {name} belongs to the hub of .*running"):
                    hub.clean_up_stopped_hubs(new)
            finally:
                live.kill()
        # a hub between its hub.json and its start (no pid yet) is starting, not stopped
        HubInfo("c", str(tmp_path), str(old_dir), 1, [], [name], True, [name], []).save()
        with pytest.raises(HubError, match="starting up"):
            hub.clean_up_stopped_hubs(new)
        # a stale proxy pid file naming a process that is no proxy: that process lives on
        old = HubInfo("c", str(tmp_path), str(old_dir), 1, [], [name], True, [name], [], None)
        old.save()
        os.utime(old.paths.info, (time.time() - 2 * hub.STARTING_SECONDS,) * 2)
        old.paths.state.mkdir(exist_ok=True)
        (old.paths.state / "jupyterhub-proxy.pid").write_text(str(stand_in.pid))
        hub.clean_up_stopped_hubs(new, say=said.append)
        assert stand_in.poll() is None, "a process that only holds a stale pid was signalled"
        with pytest.raises(KeyError):
            pwd.getpwnam(name)
    finally:
        stand_in.kill()
        stand_in.wait()
        subprocess.run(["userdel", name], capture_output=True, check=False)


def test_stop_leaves_nothing_behind(term):
    """Run last (module order): stop here and check processes, users, folders."""
    from autograder.services import hub

    hub.stop_hub(term.info.hub_dir)
    ps = subprocess.run(["ps", "-eo", "user:32,args"], capture_output=True, text=True).stdout
    assert str(term.base) not in ps, ps
    users = subprocess.run(["getent", "passwd"], capture_output=True, text=True).stdout
    names = {line.split(":")[0] for line in users.splitlines()}
    assert not names & {S1, S2, S3, *term.info.instructors}
    groups = subprocess.run(["getent", "group"], capture_output=True, text=True).stdout
    assert f"{COURSE}-graders:" not in groups
    assert not Path(term.info.hub_dir).exists()
