"""A course server: JupyterHub on this machine with nbgrader's exchange and the kit's grading.

``course-kit server --demo`` (:func:`start_hub`) starts a real JupyterHub on 127.0.0.1 for one
course: one instructor and three students, as local Unix users when run as root (created here
and removed again by ``course-kit server --stop``, :func:`stop_hub`), otherwise hub users of
JupyterHub's ``DummyAuthenticator`` whose servers all run as the calling user (then the
exchange's permissions protect nothing: a try-out only). Everything lives in the hub folder
(``build/hub/<course>``, :class:`HubPaths`) except the proxy, which the kit installs from the
npm registry into ``build/hub/node`` when ``configurable-http-proxy`` is not on ``PATH``.

What the hub is made of:

* users and groups: the JupyterHub groups ``instructors`` and ``students``; a shared demo
  password (``DummyAuthenticator.password``, printed once, kept in the state folder) and
  ``allowed_users``, so nobody else logs in;
* students' servers: ``jupyterhub-singleuser`` with the profile of ``course-kit
  student-setup`` (:mod:`autograder.services.student_setup`) plus nbgrader's Assignment List
  (which works here: there is an exchange) and an ``nbgrader_config.py`` naming the course and
  the exchange;
* formgrader: a hub service (``/services/formgrader/``) started by the hub, a Jupyter server in
  the course folder ``build/course`` run as the instructor's Unix user (root mode; the course
  folder is then owned by the graders' Unix group), reachable only by the ``instructors``
  group (a JupyterHub role with ``access:services!service=formgrader``);
* the kit's own service token (scopes to start servers and make tokens), used by the
  command line and the end-to-end test to drive the hub's REST API;
* the exchange (:mod:`autograder.services.exchange`): nbgrader's layout and permissions, a
  little tighter (see there).

Students of a course on this machine must not read the course's masters and gradebook: in root
mode :func:`lock_course_files` takes the "other" permissions off ``solutions/``, ``.git/``,
``build/course`` and ``build/solutions`` of the checkout (owner and group keep theirs).
"""

from __future__ import annotations

import contextlib
import grp
import json
import os
import pwd
import secrets
import shutil
import signal
import socket
import stat
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from autograder.paths import Layout
from autograder.services.hub_state import HubError, HubInfo, HubPaths

#: The proxy's npm package and version installed by the kit when none is on PATH.
PROXY_PACKAGE = "configurable-http-proxy@5.3.0"
DEFAULT_COURSE = "course-kit"
DEFAULT_PORT = 8765
DEMO_INSTRUCTOR = "ckinstructor"
DEMO_STUDENTS = ("ckstudent1", "ckstudent2", "ckstudent3")
#: Names of the hub's groups (JupyterHub groups; in root mode the graders' Unix group is
#: ``<course>-graders``).
INSTRUCTORS, STUDENTS = "instructors", "students"
SERVICE = "course-kit"
FORMGRADER = "formgrader"
START_TIMEOUT = 90.0


def default_hub_dir(root: str | Path, course_id: str = DEFAULT_COURSE) -> Path:
    return Layout(root).build / "hub" / course_id


# --------------------------------------------------------------------------- #
# the proxy (npm)
# --------------------------------------------------------------------------- #
def node_prefix(root: str | Path) -> Path:
    return Layout(root).build / "hub" / "node"


def find_proxy(root: str | Path) -> Path | None:
    """``configurable-http-proxy`` on PATH or in the kit's npm folder, else ``None``."""
    local = node_prefix(root) / "node_modules" / ".bin" / "configurable-http-proxy"
    if local.exists():
        return local
    found = shutil.which("configurable-http-proxy")
    return Path(found) if found else None


def ensure_proxy(root: str | Path, say=print) -> Path:
    """The proxy's path; installs :data:`PROXY_PACKAGE` with npm into ``build/hub/node`` first
    when it is missing.

    Raises:
        HubError: no npm, or the install failed (its output's end in the message).
    """
    found = find_proxy(root)
    if found is not None:
        return found
    npm = shutil.which("npm")
    if npm is None:
        raise HubError(
            "configurable-http-proxy is missing and npm is not installed to fetch it "
            "(install Node.js >= 20 with npm, e.g. `apt-get install npm`)"
        )
    prefix = node_prefix(root)
    prefix.mkdir(parents=True, exist_ok=True)
    say(f"installing {PROXY_PACKAGE} from the npm registry into {prefix}")
    proc = subprocess.run(
        [npm, "install", "--prefix", str(prefix), "--no-audit", "--no-fund", PROXY_PACKAGE],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    found = find_proxy(root)
    if proc.returncode != 0 or found is None:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-8:])
        raise HubError(f"npm install {PROXY_PACKAGE} failed (exit {proc.returncode}):\n{tail}")
    return found


# --------------------------------------------------------------------------- #
# Unix users (root mode)
# --------------------------------------------------------------------------- #
def _exists(lookup: Callable[[str], object], name: str) -> bool:
    """Whether ``lookup`` (``pwd.getpwnam`` or ``grp.getgrnam``) knows ``name``."""
    try:
        lookup(name)
    except KeyError:
        return False
    return True


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise HubError(f"{' '.join(cmd)} failed: {proc.stderr.strip() or proc.stdout.strip()}")


def create_users(info: HubInfo) -> None:
    """Create the graders' Unix group and the hub's users (homes in the hub folder).

    Users and groups that exist already are used, not created (and not removed later).
    """
    homes = info.paths.homes
    homes.mkdir(parents=True, exist_ok=True)
    os.chmod(homes, 0o755)
    graders = f"{info.course_id}-graders"
    if not _exists(grp.getgrnam, graders):
        _run(["groupadd", "--system", graders])
        info.created_groups.append(graders)
    for name in [*info.instructors, *info.students]:
        if not _exists(pwd.getpwnam, name):
            _run(
                [
                    "useradd",
                    "--create-home",
                    "--home-dir",
                    str(homes / name),
                    "--shell",
                    "/usr/sbin/nologin",
                    "--user-group",
                    name,
                ]
            )
            info.created_users.append(name)
        home = Path(pwd.getpwnam(name).pw_dir)
        home.mkdir(parents=True, exist_ok=True)
        uid, gid = pwd.getpwnam(name).pw_uid, pwd.getpwnam(name).pw_gid
        os.chown(home, uid, gid)
        os.chmod(home, 0o700)
    for name in info.instructors:
        _run(["usermod", "--append", "--groups", graders, name])
    info.save()


def _owning_hub(user: str) -> Path | None:
    """The hub folder that created ``user``, if its home says so: ``<hub>/home/<user>`` with
    ``<hub>/hub.json`` listing the user among ``created_users``."""
    try:
        home = Path(pwd.getpwnam(user).pw_dir)
    except KeyError:
        return None
    hub_dir = home.parent.parent
    if home.parent.name != "home" or not HubPaths(hub_dir).info.is_file():
        return None
    try:
        created = HubInfo.load(hub_dir).created_users
    except (OSError, ValueError, TypeError, KeyError):
        return None
    return hub_dir if user in created else None


def clean_up_stopped_hubs(info: HubInfo, say=print) -> None:
    """Remove the users of stopped hubs (left by a killed run) that created one of ``info``'s
    users; their folders (homes, exchange) stay where they are.

    Without this the users stay with their old homes (and nbgrader's cache of the old
    term's submissions in them, ci on stop 28), are used as they are and never removed.

    Raises:
        HubError: one of them belongs to a hub that still runs.
    """
    here = Path(info.hub_dir).resolve()
    for name in [*info.instructors, *info.students]:
        other = _owning_hub(name)
        if other is None or other.resolve() == here:
            continue
        old = HubInfo.load(other)
        if _hub_running(old):
            raise HubError(f"user {name} belongs to the hub of {other}, running (pid {old.pid})")
        if _starting(old):
            raise HubError(f"user {name} belongs to the hub of {other}, starting up")
        say(f"user {name} was left by the stopped hub of {other}: removing its users first")
        stop_hub(other, keep_files=True, say=say)  # its folder (homes, exchange) stays


def _end_processes_of(user: str, timeout: float = 20.0) -> None:
    """SIGKILL every process of ``user`` and wait until none is left (a kill is asynchronous:
    ``userdel`` right after ``pkill`` found a process still exiting, ci9)."""
    deadline = time.monotonic() + timeout
    while True:
        subprocess.run(["pkill", "-KILL", "-u", user], capture_output=True, check=False)
        left = subprocess.run(["pgrep", "-u", user], capture_output=True, check=False)
        if left.returncode != 0 or time.monotonic() > deadline:
            return
        time.sleep(0.1)


def remove_users(info: HubInfo) -> list[str]:
    """Remove the users and groups :func:`create_users` created; returns their names."""
    removed = []
    for name in info.created_users:
        if _exists(pwd.getpwnam, name):
            _end_processes_of(name)  # a leftover one (a pool worker exiting) blocks userdel
            _run(["userdel", name])
            removed.append(name)
    for name in info.created_groups:
        if _exists(grp.getgrnam, name):
            _run(["groupdel", name])
            removed.append(name)
    info.created_users, info.created_groups = [], []
    return removed


def lock_course_files(root: str | Path, graders_group: str | None = None) -> list[Path]:
    """Take the "other" permissions off the course's secrets in the checkout (root mode).

    ``solutions/`` (masters with hidden tests), ``.git`` (their history), ``build/solutions``
    and ``build/course`` (source with hidden tests, gradebook, everyone's submissions and
    feedback). ``build/course`` gets ``graders_group`` with read and write (formgrader runs as
    an instructor). Returns the folders changed.
    """
    layout = Layout(root)
    changed = []
    layout.course.mkdir(parents=True, exist_ok=True)
    for folder in [
        layout.solutions,
        layout.root / ".git",
        layout.build / "solutions",
        layout.course,
    ]:
        if folder.exists():
            os.chmod(folder, os.stat(folder).st_mode & ~0o007)
            changed.append(folder)
    if graders_group is not None:
        gid = grp.getgrnam(graders_group).gr_gid
        for dirpath, dirnames, filenames in os.walk(layout.course):
            for path in [dirpath, *(os.path.join(dirpath, n) for n in dirnames + filenames)]:
                with contextlib.suppress(FileNotFoundError):
                    if os.path.islink(path):
                        continue
                    os.chown(path, -1, gid)
                    mode = os.stat(path).st_mode
                    extra = 0o2070 if os.path.isdir(path) else 0o060
                    os.chmod(path, stat.S_IMODE(mode | extra) & ~0o007)
    return changed


def _world_executable(path: Path) -> bool:
    """Every folder above ``path`` can be entered, and ``path`` run, by any user."""
    path = Path(os.path.realpath(path))
    for folder in path.parents:
        if not os.stat(folder).st_mode & stat.S_IXOTH:
            return False
    return bool(os.stat(path).st_mode & stat.S_IXOTH)


def users_python(hub_dir: Path) -> Path:
    """A Python that the hub's users may run, with the kit's packages: this one if it can be
    run by all, else a small virtual environment in the hub folder made from the system's
    Python of the same version (``/usr/bin/python3.X``) whose ``.pth`` file adds this
    environment's site-packages (e.g. a pyenv Python under ``/root``, which others cannot
    enter).

    Raises:
        HubError: no such Python on the machine.
    """
    here = Path(sys.executable)
    if _world_executable(here):
        return here
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    base = next(
        (
            p
            for p in (Path("/usr/bin", version), Path("/usr/local/bin", version))
            if p.exists() and _world_executable(p)
        ),
        None,
    )
    if base is None:
        raise HubError(
            f"the kit's Python {os.path.realpath(here)} cannot be run by other users and "
            f"there is no system {version}: install one, or put the kit's Python where all "
            "users can run it"
        )
    venv = hub_dir / "python"
    if not (venv / "bin" / "python").exists():
        _run([str(base), "-m", "venv", "--without-pip", str(venv)])
    import sysconfig

    site_here = sysconfig.get_paths()["purelib"]
    site_there = venv / "lib" / version / "site-packages"
    (site_there / "course_kit_bridge.pth").write_text(
        f"import site; site.addsitedir({site_here!r})\n", encoding="utf-8"
    )
    for name in ("jupyterhub-singleuser",):
        script = venv / "bin" / name
        script.write_text(
            f"#!{venv / 'bin' / 'python'}\nfrom jupyterhub.singleuser import main\nmain()\n",
            encoding="utf-8",
        )
        os.chmod(script, 0o755)
    for dirpath, _dirs, _files in os.walk(venv):
        os.chmod(dirpath, 0o755)
    return venv / "bin" / "python"


# --------------------------------------------------------------------------- #
# profiles and configuration
# --------------------------------------------------------------------------- #
def _nbgrader_user_config(info: HubInfo) -> str:
    return (
        "# nbgrader on the course hub (written by course-kit server)\n"
        "c = get_config()  # noqa: F821\n"
        f"c.CourseDirectory.course_id = {info.course_id!r}\n"
        f"c.Exchange.root = {str(info.paths.exchange)!r}\n"
        "c.Exchange.path_includes_course = False\n"
    )


def write_profiles(info: HubInfo) -> dict[str, Path]:
    """The Jupyter config folders of the hub's students and instructors."""
    from autograder.services import student_setup

    profiles = info.paths.profiles
    student = profiles / "student"
    student_setup.write_student_config(student)
    # on the hub the Assignment List works (there is an exchange): switch it back on
    page = student / "labconfig" / "page_config.json"
    data = json.loads(page.read_text(encoding="utf-8"))
    data.get("disabledExtensions", {}).pop("@jupyter/nbgrader:assignment-list", None)
    page.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    server = student / student_setup.SERVER_CONFIG_NAME
    data = json.loads(server.read_text(encoding="utf-8"))
    data["ServerApp"]["jpserver_extensions"]["nbgrader.server_extensions.assignment_list"] = True
    server.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    menu = student / student_setup.MENU_SETTINGS / "plugin.jupyterlab-settings"
    data = json.loads(menu.read_text(encoding="utf-8"))
    for m in data["menus"]:
        if m["id"] == student_setup.MENU_ID:
            m["items"] = [*m["items"], {"command": "nbgrader:open-assignment-list", "rank": 1}]
    menu.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    instructor = profiles / "instructor"
    instructor.mkdir(parents=True, exist_ok=True)
    for folder in (student, instructor):
        (folder / "nbgrader_config.py").write_text(_nbgrader_user_config(info), encoding="utf-8")
        # jupyter_core writes this marker on a user's first command unless it exists; the
        # profile is read-only for the users, so it is written here
        (folder / "migrated").write_text("", encoding="utf-8")
    for dirpath, _dirs, files in os.walk(profiles):
        os.chmod(dirpath, 0o755)
        for f in files:
            os.chmod(os.path.join(dirpath, f), 0o644)
    return {"student": student, "instructor": instructor}


def _free_port(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT is free
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def write_hub_config(info: HubInfo, proxy: Path, demo_password: str) -> Path:
    """``jupyterhub_config.py`` of the course hub (in the root-only state folder)."""
    paths = info.paths
    bin_dir = users_python(paths.hub_dir).parent
    singleuser = str(bin_dir / "jupyterhub-singleuser")
    profiles = paths.profiles
    course_dir = str(Layout(info.root).course)
    env_path = f"{bin_dir}{os.pathsep}/usr/local/bin:/usr/bin:/bin"
    # the kit environment's Jupyter data and config (JupyterLab's app, nbgrader's extensions),
    # which a bridge Python (users_python) does not have under its own prefix
    kit = Path(sys.prefix)
    jupyter_env = {
        "JUPYTER_PATH": str(kit / "share" / "jupyter"),
        "JUPYTER_CONFIG_PATH": str(kit / "etc" / "jupyter"),
        "JUPYTERLAB_DIR": str(kit / "share" / "jupyter" / "lab"),
        "PATH": env_path,
    }
    service_user = info.instructors[0] if info.system_users else None
    formgrader = {
        "name": FORMGRADER,
        "url": f"http://127.0.0.1:{info.port + 2}",
        "command": [
            singleuser,
            f"--ServerApp.root_dir={course_dir}",
            "--ServerApp.terminals_enabled=False",
        ],
        "cwd": course_dir,
        "oauth_no_confirm": True,
        "environment": {
            "JUPYTER_CONFIG_DIR": str(profiles / "instructor"),
            "JUPYTERHUB_DEFAULT_URL": "/lab",
            **jupyter_env,
        },
    }
    if service_user:
        formgrader["user"] = service_user
    extra_services = []
    if info.on_submit:
        from autograder.services import onsubmit

        extra_services.append(onsubmit.service_entry(info))
    config = {
        "ip": "127.0.0.1",
        "port": info.port,
        "hub_ip": "127.0.0.1",
        "hub_port": info.port + 1,
        "proxy_cmd": [str(proxy)],
        "db_url": f"sqlite:///{paths.state / 'jupyterhub.sqlite'}",
        "cookie_secret_file": str(paths.state / "jupyterhub_cookie_secret"),
        "services": [{"name": SERVICE, "api_token": info.token()}, formgrader, *extra_services],
        "load_groups": {
            INSTRUCTORS: {"users": info.instructors},
            STUDENTS: {"users": info.students},
        },
        "load_roles": [
            {
                "name": SERVICE,
                "scopes": [
                    "admin:users",
                    "admin:servers",
                    "access:servers",
                    "tokens",
                    "admin:groups",
                    "access:services",
                ],
                "services": [SERVICE],
            },
            {
                "name": "formgrader-access",
                "scopes": [f"access:services!service={FORMGRADER}"],
                "groups": [INSTRUCTORS],
            },
        ],
        "allowed_users": sorted([*info.instructors, *info.students]),
        "admin_users": [],
        "password": demo_password,
        "spawner_env": jupyter_env,
        "student_profile": str(profiles / "student"),
        "instructor_profile": str(profiles / "instructor"),
        "instructors": info.instructors,
        "singleuser": singleuser,
        "system_users": info.system_users,
        "homes": str(paths.homes),
    }
    text = f'''\
"""JupyterHub of the course {info.course_id!r} (written by `course-kit server`; do not edit)."""

import json

K = json.loads({json.dumps(json.dumps(config))})
c = get_config()  # noqa: F821
c.JupyterHub.ip = K["ip"]
c.JupyterHub.port = K["port"]
c.JupyterHub.hub_ip = K["hub_ip"]
c.JupyterHub.hub_port = K["hub_port"]
c.ConfigurableHTTPProxy.command = K["proxy_cmd"]
c.ConfigurableHTTPProxy.api_url = "http://127.0.0.1:%d" % (K["port"] + 3)
c.JupyterHub.db_url = K["db_url"]
c.JupyterHub.cookie_secret_file = K["cookie_secret_file"]
c.JupyterHub.services = K["services"]
c.JupyterHub.load_groups = K["load_groups"]
c.JupyterHub.load_roles = K["load_roles"]
c.JupyterHub.authenticator_class = "dummy"
c.DummyAuthenticator.password = K["password"]
c.Authenticator.allowed_users = set(K["allowed_users"])
c.Authenticator.admin_users = set(K["admin_users"])
c.JupyterHub.cleanup_servers = True
c.JupyterHub.cleanup_proxy = True
c.Spawner.cmd = [K["singleuser"]]
c.Spawner.default_url = "/lab"
c.Spawner.http_timeout = 60
c.Spawner.start_timeout = 90
c.Spawner.args = ["--ServerApp.terminals_enabled=False"]
if K["system_users"]:
    c.JupyterHub.spawner_class = "localprocess"
else:
    c.JupyterHub.spawner_class = "simple"
    c.SimpleLocalProcessSpawner.home_dir_template = K["homes"] + "/{{username}}"


def _profile(spawner):
    """Students get the course's student profile, instructors theirs."""
    name = spawner.user.name
    key = "instructor_profile" if name in K["instructors"] else "student_profile"
    spawner.environment.update(K["spawner_env"], JUPYTER_CONFIG_DIR=K[key])


c.Spawner.pre_spawn_hook = _profile
'''
    paths.state.mkdir(parents=True, exist_ok=True)
    paths.config.write_text(text, encoding="utf-8")
    os.chmod(paths.config, 0o600)
    return paths.config


# --------------------------------------------------------------------------- #
# the REST API
# --------------------------------------------------------------------------- #
def api(
    url: str,
    token: str,
    method: str = "GET",
    data: dict | None = None,
    form: dict | None = None,
    timeout: float = 60.0,
) -> tuple[int, object]:
    """One request with ``Authorization: token``; returns ``(status, JSON body or text)``."""
    body, headers = None, {"Authorization": f"token {token}"}
    if data is not None:
        body, headers["Content-Type"] = json.dumps(data).encode(), "application/json"
    elif form is not None:
        from urllib.parse import urlencode

        body = urlencode(form).encode()
        headers["Content-Type"] = "application/x-www-form-urlencoded"
    request = urllib.request.Request(url, data=body, method=method, headers=headers)
    opener = urllib.request.build_opener(_NoRedirect)
    try:
        with opener.open(request, timeout=timeout) as response:
            status, raw = response.status, response.read()
    except urllib.error.HTTPError as exc:
        status, raw = exc.code, exc.read()
    text = raw.decode("utf-8", "replace")
    try:
        return status, json.loads(text) if text else None
    except json.JSONDecodeError:
        return status, text


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    """A redirect (e.g. to the login page) is an answer, not something to follow."""

    def redirect_request(self, *args, **kwargs):
        return None


def _wait_for_hub(info: HubInfo, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            lines = info.paths.log.read_text(errors="replace").splitlines()
            errors = [ln for ln in lines if ln.startswith("[E ") or "Error" in ln[:40]]
            tail = "\n".join([*errors[:10], "...", *lines[-10:]])
            raise HubError(f"jupyterhub exited with {proc.returncode}; its log ends:\n{tail}")
        with contextlib.suppress(OSError):
            status, _ = api(info.api_url + "/", info.token(), timeout=5)
            if status == 200:
                return
        time.sleep(0.5)
    raise HubError(f"jupyterhub did not answer on {info.url} within {timeout:.0f} s")


# --------------------------------------------------------------------------- #
# start and stop
# --------------------------------------------------------------------------- #
def start_hub(
    root: str | Path,
    *,
    hub_dir: str | Path | None = None,
    course_id: str = DEFAULT_COURSE,
    port: int = DEFAULT_PORT,
    instructors: tuple[str, ...] = (DEMO_INSTRUCTOR,),
    students: tuple[str, ...] = DEMO_STUDENTS,
    system_users: bool | None = None,
    on_submit: bool = False,
    say=print,
) -> tuple[HubInfo, float]:
    """Set up and start the course's hub in the background; returns it and its start-up time.

    ``system_users`` (default: when running as root) makes them local Unix users;
    ``on_submit`` adds the on-submit feedback service (:mod:`autograder.services.onsubmit`;
    its settings: ``<hub_dir>/onsubmit.json``, written with the defaults unless it exists).

    Raises:
        HubError: a hub of this folder is running, a port is taken, the proxy cannot be
            installed, or the hub does not come up.
    """
    from autograder.services import exchange

    root = Path(root).resolve()
    t0 = time.perf_counter()
    hub_dir = Path(hub_dir or default_hub_dir(root, course_id)).resolve()
    if HubPaths(hub_dir).info.is_file():
        old = HubInfo.load(hub_dir)
        if _hub_running(old):
            raise HubError(f"a hub of {hub_dir} runs already (pid {old.pid}): {old.url}")
        say(f"cleaning up the stopped hub of {hub_dir} first")
        stop_hub(hub_dir, say=say)
    system_users = os.geteuid() == 0 if system_users is None else system_users
    if system_users and os.geteuid() != 0:
        raise HubError("local Unix users need root: run as root or without system users")
    for p in (port, port + 1, port + 2, port + 3):
        if not _free_port(p):
            raise HubError(f"port {p} on 127.0.0.1 is taken (the hub uses {port}..{port + 3})")
    proxy = ensure_proxy(root, say=say)
    hub_dir.mkdir(parents=True, exist_ok=True)
    os.chmod(hub_dir, 0o755)
    paths = HubPaths(hub_dir)
    paths.state.mkdir(exist_ok=True)
    os.chmod(paths.state, 0o700)
    (paths.state / "api_token").write_text(secrets.token_hex(32), encoding="utf-8")
    os.chmod(paths.state / "api_token", 0o600)
    password = secrets.token_urlsafe(12)
    (paths.state / "demo_password").write_text(password, encoding="utf-8")
    os.chmod(paths.state / "demo_password", 0o600)
    info = HubInfo(
        course_id=course_id,
        root=str(root),
        hub_dir=str(hub_dir),
        port=port,
        instructors=list(instructors),
        students=list(students),
        system_users=system_users,
        url=f"http://127.0.0.1:{port}/",
        on_submit=on_submit,
    )
    info.save()
    if on_submit:
        from autograder.services import onsubmit

        onsubmit.write_default_config(hub_dir)
    from autograder.course.nbgrader_config import write_course_config

    write_course_config(Layout(root).course)  # formgrader's course folder
    if system_users:
        clean_up_stopped_hubs(info, say=say)
        create_users(info)
        lock_course_files(root, f"{course_id}-graders")
    else:
        Layout(root).course.mkdir(parents=True, exist_ok=True)
    exchange.make_exchange(paths.exchange, course_id)
    write_profiles(info)
    write_hub_config(info, proxy, password)
    log = open(paths.log, "ab")  # noqa: SIM115  (the hub's, kept open by it)
    env = dict(os.environ)
    env["PATH"] = f"{proxy.parent}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}" + env.get(
        "PATH", ""
    )
    proc = subprocess.Popen(
        [str(Path(sys.executable).parent / "jupyterhub"), "-f", str(paths.config)],
        cwd=paths.state,
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    log.close()
    info.pid = proc.pid
    info.save()
    try:
        _wait_for_hub(info, proc, START_TIMEOUT)
    except BaseException:
        with contextlib.suppress(OSError):  # keep the log of a failed start
            shutil.copyfile(paths.log, hub_dir.with_name(hub_dir.name + "-failed.log"))
        stop_hub(hub_dir, say=say)
        raise
    seconds = time.perf_counter() - t0
    say(f"hub of {course_id!r} up on {info.url} in {seconds:.1f} s (pid {proc.pid})")
    return info, seconds


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _runs(pid: int | None, needle: str) -> bool:
    """Whether ``pid`` is alive and its command line contains ``needle``: the pid of a process
    killed long ago may belong to another process by now, which must not be taken for it,
    let alone signalled."""
    if not pid or not _alive(pid):
        return False
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return True  # no /proc: trust the pid
    return needle.encode() in cmdline


def _hub_running(info: HubInfo) -> bool:
    """Whether the hub of ``info`` runs: its pid is a process started with its config file."""
    return _runs(info.pid, str(info.paths.config))


#: how long a hub folder without a pid counts as starting up (between its hub.json and the
#: hub's start), not as stopped
STARTING_SECONDS = 900.0


def _starting(info: HubInfo) -> bool:
    try:
        age = time.time() - info.paths.info.stat().st_mtime
    except OSError:
        return False
    return info.pid is None and age < STARTING_SECONDS


def stop_hub(hub_dir: str | Path, *, keep_files: bool = False, say=print) -> None:
    """Stop the hub (and its proxy, users' servers, services), remove the users and groups it
    created and, unless ``keep_files``, the hub folder (exchange, homes, state)."""
    info = HubInfo.load(hub_dir)
    if info.pid and _hub_running(info):
        os.kill(info.pid, signal.SIGTERM)  # the hub stops its servers, services and proxy
        deadline = time.monotonic() + 30
        while _alive(info.pid) and time.monotonic() < deadline:
            with contextlib.suppress(ChildProcessError):
                if os.waitpid(info.pid, os.WNOHANG)[0]:
                    break
            time.sleep(0.2)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(info.pid, signal.SIGKILL)  # anything of its session left behind
        with contextlib.suppress(ChildProcessError):
            os.waitpid(info.pid, 0)
    # the proxy and the on-submit service run in sessions of their own (the hub stops the
    # service on SIGTERM; this is for a hub that did not get to)
    for name, needle in (
        ("jupyterhub-proxy.pid", "configurable-http-proxy"),
        ("onsubmit.pid", "onsubmit"),
    ):
        pid_file = info.paths.state / name
        if pid_file.is_file():
            with contextlib.suppress(ValueError, ProcessLookupError, PermissionError, OSError):
                pid = int(pid_file.read_text().strip())
                if _runs(pid, needle):  # not a process that got the pid later
                    os.kill(pid, signal.SIGTERM)
    info.pid = None
    removed = remove_users(info) if info.system_users else []
    info.save()
    if removed:
        say(f"removed users and groups: {', '.join(removed)}")
    if not keep_files:
        shutil.rmtree(info.hub_dir, ignore_errors=True)
        say(f"removed {info.hub_dir}")


def demo_password(info: HubInfo) -> str:
    return (info.paths.state / "demo_password").read_text(encoding="utf-8").strip()


def user_token(info: HubInfo, user: str, note: str = "course-kit") -> str:
    """A new API token of ``user`` (made with the kit's service token)."""
    status, body = api(
        f"{info.api_url}/users/{user}/tokens", info.token(), "POST", data={"note": note}
    )
    if status not in (200, 201) or not isinstance(body, dict):
        raise HubError(f"cannot make a token for {user}: {status} {body}")
    return body["token"]


def start_server(info: HubInfo, user: str, timeout: float = 120.0) -> None:
    """Start ``user``'s server through the REST API and wait until it is ready."""
    status, body = api(f"{info.api_url}/users/{user}/server", info.token(), "POST", data={})
    if status not in (201, 202, 400):  # 400: already running
        raise HubError(f"cannot start {user}'s server: {status} {body}")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status, body = api(f"{info.api_url}/users/{user}", info.token())
        server = (body or {}).get("servers", {}).get("", {}) if isinstance(body, dict) else {}
        if server.get("ready"):
            return
        time.sleep(0.5)
    raise HubError(f"{user}'s server was not ready within {timeout:.0f} s")


def server_cli(args, root: Path) -> int:
    """``course-kit server [--demo] [--stop] ...``."""
    hub_dir = args.hub_dir or default_hub_dir(root, args.course)
    if args.stop:
        try:
            stop_hub(hub_dir)
        except HubError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        return 0
    if not args.demo:
        print(
            "error: only the demonstration hub exists so far: `course-kit server --demo` "
            "(see docs/deployment.md for a real course)",
            file=sys.stderr,
        )
        return 2
    try:
        info, seconds = start_hub(
            root,
            hub_dir=hub_dir,
            course_id=args.course,
            port=args.port,
            on_submit=getattr(args, "on_submit", False),
        )
    except HubError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    kind = "local Unix users" if info.system_users else "hub users (DummyAuthenticator)"
    print(f"open {info.url} and log in as one of ({kind}):")
    print(f"  instructor: {', '.join(info.instructors)}   students: {', '.join(info.students)}")
    print(f"  password:   {demo_password(info)}")
    print(f"formgrader (instructors): {info.url}services/{FORMGRADER}/")
    if info.on_submit:
        from autograder.services import onsubmit

        print(
            f"on-submit feedback: on (settings {onsubmit.config_path(info.hub_dir)}, "
            f"log {info.paths.log})"
        )
    print(f"release: course-kit release ASSIGNMENT --course {info.course_id}")
    print(f"collect: course-kit collect ASSIGNMENT --course {info.course_id}")
    print(f"stop:    course-kit server --stop --course {info.course_id}")
    return 0


# --------------------------------------------------------------------------- #
# the term: release, collect, feedback
# --------------------------------------------------------------------------- #
def release(root: str | Path, info: HubInfo, assignment: str, *, rebuild: bool = True) -> Path:
    """``course-kit release``: build the student release and copy it to the exchange."""
    from autograder.course.release import build_source, generate_release
    from autograder.services import exchange

    layout = Layout(root)
    if rebuild or not layout.course_release(assignment).is_dir():
        build_source(assignment, root)
        generate_release(assignment, root)
    dest = exchange.release_assignment(
        layout.course_release(assignment), info.paths.exchange, info.course_id
    )
    if info.system_users:
        lock_course_files(root, f"{info.course_id}-graders")
    return dest


@dataclass
class Collected:
    """What :func:`collect` did: the grade rows, the feedback released, the folders refused."""

    rows: list
    feedback: dict[str, Path]
    refused: list
    submitted_at: dict[str, str]


def collect(
    root: str | Path,
    info: HubInfo,
    assignment: str,
    *,
    workers: int | None = None,
    scheduler=None,
    say=print,
) -> Collected:
    """``course-kit collect``: the latest submission per student, graded on the sandboxed path
    (:func:`autograder.batch.executor.grade_batch`) into the gradebook, each student's feedback
    released to the exchange for that student alone, nbgrader's timestamps in the gradebook."""
    import tempfile

    from autograder.batch.executor import grade_batch
    from autograder.course import gradebook
    from autograder.services import exchange

    layout = Layout(root)
    latest, refused = exchange.latest_submissions(
        info.paths.exchange,
        info.course_id,
        assignment,
        check_owner=info.system_users,
        students=info.students,
        unix_users=info.unix_users,
    )
    for r in refused:
        say(f"  refused {r.name}: {r.reason}")
    if not latest:
        return Collected([], {}, refused, {})
    with tempfile.TemporaryDirectory(prefix="course-kit-collect-") as tmp:
        for student, latest_sub in sorted(latest.items()):
            folder = Path(tmp) / student
            folder.mkdir()
            for nb in latest_sub.path.glob("*.ipynb"):
                shutil.copyfile(nb, folder / nb.name)
        rows = grade_batch(
            assignment,
            Path(tmp),
            root=root,
            workers=workers,
            scheduler=scheduler,
            progress=False,
            say=say,
        )
    url = gradebook.normalise_url(layout.gradebook_url)
    with gradebook.open_gradebook(url) as gb:
        for row in rows:
            sub = latest.get(row.student_id)
            if sub is None or not row.graded:
                continue
            stored = gb.find_submission(assignment, row.student_id)
            stored.timestamp = sub.when
            gb.db.commit()
    released: dict[str, Path] = {}
    for row in rows:
        sub = latest.get(row.student_id)
        html = layout.feedback(row.student_id, assignment) / f"{assignment}.html"
        if sub is None:
            continue
        if row.graded and html.is_file():
            released[row.student_id] = exchange.release_feedback(
                sub,
                html,
                info.paths.exchange,
                info.course_id,
                owner=info.system_users,
                unix_users=info.unix_users,
            )
        (layout.submitted(row.student_id, assignment)).mkdir(parents=True, exist_ok=True)
        (layout.submitted(row.student_id, assignment) / "timestamp.txt").write_text(
            sub.timestamp, encoding="utf-8"
        )
        if info.system_users:
            exchange.close_submission(sub)
    if info.system_users:
        lock_course_files(root, f"{info.course_id}-graders")
    return Collected(rows, released, refused, {s: v.timestamp for s, v in latest.items()})


def release_cli(args, root: Path) -> int:
    hub_dir = args.hub_dir or default_hub_dir(root, args.course)
    try:
        info = HubInfo.load(hub_dir)
    except HubError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    dest = release(root, info, args.assignment)
    print(f"{args.assignment}: released to {dest} (students: Assignment List -> Fetch)")
    return 0


def collect_cli(args, root: Path) -> int:
    from autograder.reporting.report import export_csv, format_table

    hub_dir = args.hub_dir or default_hub_dir(root, args.course)
    try:
        info = HubInfo.load(hub_dir)
    except HubError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    done = collect(root, info, args.assignment, workers=args.workers, scheduler=args.scheduler)
    if not done.rows:
        print(f"no submissions of {args.assignment} in the exchange of {info.course_id}")
        return 1
    print(format_table(done.rows))
    if args.csv:
        print(f"wrote {export_csv(done.rows, args.csv)}")
    from autograder.reporting.cohort import write_cohort_report

    md, csv_path = write_cohort_report(args.assignment, done.rows, Layout(root).reports)
    print(f"wrote {md} and {csv_path}")
    print(
        f"{len(done.rows)} submission(s) collected and graded; feedback released to "
        f"{len(done.feedback)} student(s); {len(done.refused)} folder(s) refused"
    )
    return 0
