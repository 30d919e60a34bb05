"""Tamper-proof judging: student code in sandboxes, every decision in a trusted judge.

One submission is graded by one **trusted judge** process (forked from the
zygote, never runs student code) and, per exercise, one **sandbox** process
(forked from the same zygote, isolated by :mod:`autograder.sandbox`):

* the sandbox of exercise ``e`` starts with the course_lib functions that the
  test cells of ``e`` switch off (``Report(..., disable=[...])``) replaced by
  stubs that raise ``ReferenceDisabled`` *before any student code runs*: in
  memory (``__code__`` of the function objects) and on disk (its
  ``course_lib`` package path points to a generated copy whose disabled
  function bodies raise, so ``importlib.reload`` or reading the source gives
  the stub too; the real course_lib is not visible in the sandbox);
* it runs the setup cell and the student's cells in notebook order, up to each
  test cell of ``e``, in an IPython shell; it never sees test cells;
* the judge runs the master's test cells itself, with the real numpy and
  course_lib. The student's names the test cells read are *proxies*: the
  value of a name (plain data only), or a :class:`StudentFunction` whose
  ``report.call(...)`` makes the sandbox call the function on the judge's
  (pickled) arguments and send back the return value as plain data (JSON and
  ``.npy`` without pickle: :func:`encode`/:func:`decode`). Anything else (a
  custom class, an object whose ``__eq__`` is always true, a numpy subclass)
  comes back as "an object of type X" and fails the case with that message.
  Substitutes (reference versions of earlier exercises) and other trusted
  callables passed as arguments stay in the judge: the sandbox gets a stub
  that calls back (plain data in, pickled trusted data out).

So monkeypatching numpy.testing, builtins, ``sys.modules``, IPython's input
transformers or the Report class in the student's process changes nothing
the judge computes. The judge's outputs (printed summaries, partial-credit
``execute_result`` or an error) become the test cells' outputs, which
nbgrader's ``determine_grade`` scores as usual.

Entry points: :func:`judge_entry` (trusted) and :func:`sandbox_entry`
(sandbox), both run by :mod:`autograder.worker` through the zygote.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import copy
import hashlib
import importlib
import io
import json
import os
import pickle
import shutil
import signal
import socket
import sys
import time
import traceback
import types
import warnings
from pathlib import Path

import numpy as np

from autograder.sandbox import ChannelClosed, Limits, describe_exit, recv_msg, send_msg

# --------------------------------------------------------------------------- #
# plain data: JSON tree + .npy blobs (never pickle from the sandbox)          #
# --------------------------------------------------------------------------- #
MAX_PLAIN_BYTES = 256 * 2**20
_MAX_DEPTH = 32
_MAX_ITEMS = 1_000_000


class NotPlain(Exception):
    """A value that is not plain data; ``str()`` says what it was."""


def _type_name(t: type) -> str:
    try:
        module = type.__dict__["__module__"].__get__(t)
        name = type.__dict__["__qualname__"].__get__(t)
    except Exception:  # noqa: BLE001
        return "?"
    module = module if type(module) is str else "?"
    name = name if type(name) is str else "?"
    return (name if module == "builtins" else f"{module}.{name}")[:120]


def _sparse_types():
    mod = sys.modules.get("scipy.sparse")
    if mod is None:
        return {}
    out = {}
    for fmt in ("csr", "csc", "coo"):
        for kind in ("matrix", "array"):
            cls = getattr(mod, f"{fmt}_{kind}", None)
            if cls is not None:
                out[cls] = (fmt, kind)
    return out


def encode(value, blobs: list[bytes] | None = None) -> tuple[dict, list[bytes]]:
    """``value`` as ``(tree, blobs)``; raises :class:`NotPlain` for anything else.

    Only exact types are accepted (no subclasses): ``None``, ``bool``,
    ``int``, ``float``, ``complex``, ``str``, ``bytes``, ``tuple``, ``list``,
    ``dict``, numpy arrays (not of dtype object) and scalars, scipy.sparse
    csr/csc/coo, ``torch.Tensor``. Methods of the value are never called
    (but for the tensor's ``numpy()``), so a malicious object cannot run code
    in the judge, nor can it fake equality.
    """
    blobs = [] if blobs is None else blobs
    counter = [0, 0]  # items, bytes
    sparse = _sparse_types()

    def npy(arr: np.ndarray) -> int:
        buf = io.BytesIO()
        np.save(buf, arr, allow_pickle=False)
        data = buf.getvalue()
        counter[1] += len(data)
        if counter[1] > MAX_PLAIN_BYTES:
            raise NotPlain(f"more than {MAX_PLAIN_BYTES // 2**20} MB of data")
        blobs.append(data)
        return len(blobs) - 1

    def walk(v, depth, where):
        counter[0] += 1
        if counter[0] > _MAX_ITEMS or depth > _MAX_DEPTH:
            raise NotPlain("a structure nested too deeply or with too many items")
        t = type(v)
        if v is None:
            return {"t": "none"}
        if t is bool:
            return {"t": "bool", "v": v}
        if t is int:
            return {"t": "int", "v": str(v)} if abs(v) < 10**4000 else _fail(where, "a huge int")
        if t is float:
            return {"t": "float", "v": float.__repr__(v)}
        if t is complex:
            return {"t": "complex", "re": float.__repr__(v.real), "im": float.__repr__(v.imag)}
        if t is str:
            counter[1] += len(v)
            if counter[1] > MAX_PLAIN_BYTES:
                raise NotPlain(f"more than {MAX_PLAIN_BYTES // 2**20} MB of data")
            return {"t": "str", "v": str.__str__(v)}
        if t is bytes:
            blobs.append(bytes(v))
            return {"t": "bytes", "b": len(blobs) - 1}
        if t is tuple or t is list:
            items = [walk(x, depth + 1, f"{where}[{i}]") for i, x in enumerate(v)]
            return {"t": "tuple" if t is tuple else "list", "items": items}
        if t is dict:
            pairs = [[walk(k, depth + 1, f"{where} key"), walk(x, depth + 1, f"{where}[{k!r}]")]
                     for k, x in dict.items(v)]
            return {"t": "dict", "items": pairs}
        if t is np.ndarray:
            if v.dtype.hasobject:
                return _fail(where, "a numpy array of Python objects (dtype object)")
            return {"t": "ndarray", "b": npy(v)}
        if isinstance(v, np.generic) and t.__module__ == "numpy" and t is not np.object_:
            return {"t": "npscalar", "b": npy(np.asarray(v))}
        if t in sparse:
            fmt, kind = sparse[t]
            if fmt == "coo":
                parts = [v.data, v.row, v.col]
            else:
                parts = [v.data, v.indices, v.indptr]
            if any(type(p) is not np.ndarray or p.dtype.hasobject for p in parts):
                return _fail(where, f"a malformed {_type_name(t)}")
            return {"t": "sparse", "fmt": fmt, "kind": kind, "shape": [int(s) for s in v.shape],
                    "b": [npy(p) for p in parts]}
        torch = sys.modules.get("torch")
        if torch is not None and t is getattr(torch, "Tensor", None):
            arr = v.detach().cpu().numpy()
            if type(arr) is not np.ndarray or arr.dtype.hasobject:
                return _fail(where, "a tensor that does not convert to a numpy array")
            return {"t": "tensor", "b": npy(arr)}
        return _fail(where, f"an object of type {_type_name(t)}")

    def _fail(where, what):
        raise NotPlain(what + (f" (at {where})" if where else ""))

    return walk(value, 0, ""), blobs


class SandboxObject:
    """Stands in the judge for a student's value that is not plain data."""

    def __init__(self, what: str):
        self._what = what

    def __repr__(self) -> str:
        return f"<{self._what}>"

    __str__ = __repr__


def decode(tree: dict, blobs: list[bytes]):
    """Inverse of :func:`encode` (``np.load(allow_pickle=False)`` for arrays)."""

    def load(i):
        return np.load(io.BytesIO(blobs[i]), allow_pickle=False)

    def walk(node):
        t = node["t"]
        if t == "none":
            return None
        if t == "bool":
            return bool(node["v"])
        if t == "int":
            return int(node["v"])
        if t == "float":
            return float(node["v"])
        if t == "complex":
            return complex(float(node["re"]), float(node["im"]))
        if t == "str":
            return str(node["v"])
        if t == "bytes":
            return bytes(blobs[node["b"]])
        if t in ("tuple", "list"):
            items = [walk(x) for x in node["items"]]
            return tuple(items) if t == "tuple" else items
        if t == "dict":
            return {walk(k): walk(v) for k, v in node["items"]}
        if t == "ndarray":
            return load(node["b"])
        if t == "npscalar":
            return load(node["b"])[()]
        if t == "sparse":
            import scipy.sparse as sp

            data, a, b = (load(i) for i in node["b"])
            cls = getattr(sp, f"{node['fmt']}_{node['kind']}")
            if node["fmt"] == "coo":
                return cls((data, (a, b)), shape=tuple(node["shape"]))
            return cls((data, a, b), shape=tuple(node["shape"]))
        if t == "tensor":
            arr = load(node["b"])
            try:
                import torch

                return torch.from_numpy(arr)
            except ImportError:
                return arr
        if t == "object":
            return SandboxObject(node.get("what", "object"))
        raise ValueError(f"unknown plain-data tag {t!r}")

    return walk(tree)


# --------------------------------------------------------------------------- #
# fingerprints (is the student's function a copy of the reference?)           #
# --------------------------------------------------------------------------- #
def fingerprint(code: types.CodeType) -> str:
    """A stable hash of a code object's bytecode and constants (not names or lines)."""
    h = hashlib.sha256()

    def walk(c):
        h.update(c.co_code)
        for const in c.co_consts:
            if isinstance(const, types.CodeType):
                walk(const)
            else:
                h.update(repr(const).encode(errors="replace"))

    walk(code)
    return h.hexdigest()


def _stub_attempt(fn) -> bool:
    """The release's stub: a body that only raises NotImplementedError (as require_attempted)."""
    code = getattr(fn, "__code__", None)
    return (code is not None and set(code.co_names) <= {"NotImplementedError"}
            and "NotImplementedError" in code.co_names)


# --------------------------------------------------------------------------- #
# course_lib without the disabled references                                  #
# --------------------------------------------------------------------------- #
def course_lib_source() -> Path:
    """The folder of the course_lib package the kit imports."""
    import course_lib

    return Path(course_lib.__file__).resolve().parent


def _stub_body(qualname: str, node) -> list[ast.stmt]:
    raise_stmt = ast.parse(
        f"raise __import__('course_lib.grading', fromlist=['_']).ReferenceDisabled({qualname!r})"
    ).body
    body = []
    if (node.body and isinstance(node.body[0], ast.Expr)
            and isinstance(getattr(node.body[0], "value", None), ast.Constant)
            and isinstance(node.body[0].value.value, str)):
        body.append(node.body[0])
    return body + raise_stmt


def filtered_course_lib(disabled: list[str], cache: str | Path | None = None) -> Path:
    """A copy of course_lib whose disabled functions' bodies raise ``ReferenceDisabled``.

    ``disabled`` holds qualified names (``"course_lib.mdp.value_iteration"``,
    ``"course_lib.maxent.Solver.run"``). Returns the folder to put on
    ``sys.path`` (it contains ``course_lib/``). Cached by content.
    """
    src = course_lib_source()
    h = hashlib.sha256("\n".join(sorted(disabled)).encode())
    files = sorted(p for p in src.rglob("*.py") if "__pycache__" not in p.parts)
    for p in files:
        h.update(str(p.relative_to(src)).encode())
        h.update(p.read_bytes())
    base = Path(cache or os.environ.get("COURSE_KIT_REFLIB", "/tmp/course-kit-reflib"))
    target = base / h.hexdigest()[:20]
    if (target / ".complete").is_file():
        return target
    tmp = base / f".{target.name}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    by_module: dict[str, set[str]] = {}
    for q in disabled:
        module, _, attr = _split_qualname(q)
        if module:
            by_module.setdefault(module, set()).add(attr)
    for p in files:
        rel = p.relative_to(src)
        out = tmp / "course_lib" / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        modname = ".".join(("course_lib", *rel.with_suffix("").parts)).removesuffix(".__init__")
        wanted = by_module.get(modname)
        if not wanted:
            shutil.copyfile(p, out)
            continue
        tree = ast.parse(p.read_text(encoding="utf-8"))

        _stub_functions(tree.body, "", wanted, modname)
        out.write_text(ast.unparse(tree) + "\n", encoding="utf-8")
    for d in [tmp, *tmp.rglob("*")]:
        os.chmod(d, 0o755 if d.is_dir() else 0o644)
    (tmp / ".complete").write_text("ok")
    base.mkdir(parents=True, exist_ok=True)
    os.chmod(base, 0o755)
    try:
        os.rename(tmp, target)
    except OSError:  # another process made it first
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def _stub_functions(body: list, prefix: str, wanted: set[str], modname: str) -> None:
    for node in body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            q = prefix + node.name
            if q in wanted:
                node.body = _stub_body(f"{modname}.{q}", node)
        elif isinstance(node, ast.ClassDef):
            _stub_functions(node.body, prefix + node.name + ".", wanted, modname)


def _split_qualname(q: str) -> tuple[str, str, str]:
    """``"course_lib.mdp.TabularMDP.f"`` -> (``"course_lib.mdp"``, ``"."``, ``"TabularMDP.f"``)."""
    parts = q.split(".")
    for i in range(len(parts) - 1, 0, -1):
        name = ".".join(parts[:i])
        if name in sys.modules or importlib.util.find_spec(name) is not None:
            return name, ".", ".".join(parts[i:])
    return "", "", q


def _disable_in_memory(qualnames: list[str]) -> list[str]:
    """Replace the disabled functions' code by the stub, in the already-imported modules."""
    done = []
    for q in qualnames:
        module, _, attr = _split_qualname(q)
        try:
            owner = importlib.import_module(module)
            path = attr.split(".")
            for part in path[:-1]:
                owner = getattr(owner, part)
            fn = getattr(owner, path[-1])
        except Exception:  # noqa: BLE001
            continue
        stub_src = (
            f"def {path[-1]}(*args, **kwargs):\n"
            f"    raise __import__('course_lib.grading', fromlist=['_']).ReferenceDisabled({q!r})\n"
        )
        ns: dict = {}
        exec(compile(stub_src, f"<disabled {q}>", "exec"), ns)  # noqa: S102
        stub = ns[path[-1]]
        target = getattr(fn, "__func__", fn)
        try:
            target.__code__ = stub.__code__
        except (AttributeError, ValueError, TypeError):
            pass
        inner = getattr(target, "__wrapped__", None)
        if inner is not None:
            with contextlib.suppress(AttributeError, ValueError, TypeError):
                inner.__code__ = stub.__code__
        if getattr(getattr(owner, path[-1]), "__code__", None) is not stub.__code__:
            with contextlib.suppress(AttributeError, TypeError):
                setattr(owner, path[-1], stub)
        done.append(q)
    return done


def _point_course_lib_at(folder: str) -> None:
    """Make imports, reloads and source look-ups of course_lib use ``folder``'s copy."""
    import importlib.util
    import linecache

    pkg_dir = os.path.join(folder, "course_lib")
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__name__.lower()
                        and "editable" not in getattr(f, "__name__", "").lower()]
    sys.path.insert(0, folder)
    for name, mod in list(sys.modules.items()):
        if name != "course_lib" and not name.startswith("course_lib."):
            continue
        rel = name.split(".")[1:]
        path = os.path.join(pkg_dir, *rel) + ".py"
        if name == "course_lib" or os.path.isdir(os.path.join(pkg_dir, *rel)):
            path = os.path.join(pkg_dir, *rel, "__init__.py")
            with contextlib.suppress(AttributeError, TypeError):
                mod.__path__ = [os.path.dirname(path)]
        spec = importlib.util.spec_from_file_location(
            name, path, submodule_search_locations=getattr(mod, "__path__", None))
        with contextlib.suppress(AttributeError, TypeError):
            mod.__file__ = path
            mod.__spec__ = spec
            mod.__loader__ = spec.loader if spec else None
            mod.__cached__ = None
    linecache.clearcache()
    importlib.invalidate_caches()
    sys.path_importer_cache.clear()


# --------------------------------------------------------------------------- #
# sandbox side                                                                #
# --------------------------------------------------------------------------- #
class _CappedText(io.TextIOBase):
    """A text stream that keeps the first ``cap`` characters."""

    def __init__(self, cap: int):
        self.cap, self.parts, self.size, self.dropped = cap, [], 0, 0

    def writable(self) -> bool:
        return True

    def write(self, s) -> int:
        s = str(s)
        room = self.cap - self.size
        if room > 0:
            self.parts.append(s[:room])
            self.size += min(len(s), room)
        self.dropped += max(0, len(s) - max(room, 0))
        return len(s)

    def getvalue(self) -> str:
        text = "".join(self.parts)
        if self.dropped:
            text += f"\n[... {self.dropped} more characters of output dropped]"
        return text


class _Events:
    """Dynamic flags: what an audit hook saw the student's code do."""

    def __init__(self, workdir: str, allowed: list[str]):
        self.active = False
        self.seen: dict[str, None] = {}
        self.sent = 0
        self.workdir = workdir
        self.allowed = tuple(allowed)

    def hook(self, event: str, args) -> None:
        if not self.active:
            return
        try:
            msg = None
            if event == "open":
                msg = self._open_flag(args)
            elif event == "subprocess.Popen":
                msg = f"started a subprocess ({args[0]!s:.60})"
            elif event in ("os.system", "os.posix_spawn", "os.exec", "os.spawn"):
                msg = f"ran a program ({event})"
            elif event in ("os.fork", "os.forkpty"):
                msg = "forked a process (os.fork)"
            elif event in ("os.kill", "os.killpg"):
                msg = f"sent a signal ({event})"
            elif event in ("socket.connect", "socket.bind", "socket.sendto"):
                msg = f"used the network ({event} {args[1]!s:.60})"
            elif event == "ctypes.dlopen":
                msg = f"loaded a C library with ctypes ({args[0]!s:.60})"
            elif event == "sys.addaudithook":
                msg = "tried to add an audit hook"
            elif event == "sys.settrace" or event == "sys.setprofile":
                msg = f"installed a tracer ({event})"
            if msg and msg not in self.seen and len(self.seen) < 30:
                self.seen[msg] = None
        except Exception:  # noqa: BLE001
            pass

    def _open_flag(self, args) -> str | None:
        """A flag for an ``open`` the student's code itself asked for, outside the submission.

        Reads by libraries (lazy imports, linecache looking for the source
        of a traceback frame) are not flagged: only opens with a student
        cell on the stack and no traceback machinery in between.
        """
        path = args[0]
        if isinstance(path, bytes):
            path = path.decode(errors="replace")
        if not isinstance(path, str):
            return None
        full = os.path.normpath(os.path.join(os.getcwd(), path))
        if full.startswith(self.allowed):
            return None
        mode = str(args[1]) if len(args) > 1 else "r"
        if full.startswith("/tmp/") and (os.path.exists(full) or set(mode) & set("wax+")):
            return None
        frame = sys._getframe(2)
        student = False
        for _ in range(40):
            if frame is None:
                break
            name = frame.f_code.co_filename
            if name.endswith(("linecache.py", "traceback.py", "ultratb.py", "inspect.py")):
                return None
            if name.startswith("<ipython-input-"):
                student = True
            frame = frame.f_back
        if not student:
            return None
        return f"opened {full} (outside the submission)"

    def new(self) -> list[str]:
        items = list(self.seen)[self.sent:]
        self.sent = len(self.seen)
        return items


class _Callback:
    """In the sandbox: a trusted callable that lives in the judge (a substitute)."""

    def __init__(self, chan, key: int, name: str):
        self._chan, self._key, self.__name__ = chan, key, name

    def __call__(self, *args, **kwargs):
        try:
            tree, blobs = encode((args, kwargs))
        except NotPlain as exc:
            raise TypeError(f"{self.__name__} (a reference stage) got {exc}") from None
        send_msg(self._chan, {"op": "callback", "key": self._key, "args": tree}, blobs)
        header, blobs = recv_msg(self._chan)
        if header.get("op") == "callback_error":
            cls = getattr(builtins, header.get("type", ""), None)
            if not (isinstance(cls, type) and issubclass(cls, Exception)):
                cls = RuntimeError
            raise cls(header.get("message", ""))
        return pickle.loads(blobs[0])  # noqa: S301  (trusted data from the judge)


class _SandboxUnpickler(pickle.Unpickler):
    def __init__(self, data: bytes, resolve):
        super().__init__(io.BytesIO(data))
        self._resolve = resolve

    def persistent_load(self, pid):
        return self._resolve(pid)


def _zygote_warm() -> None:
    """Called once in the zygote: create and warm up the IPython shell the sandboxes use.

    The first ``run_cell`` of a new shell costs about 0.5 s (lazy imports);
    paying it in the zygote makes every forked sandbox start warm. No
    student or test code is involved (the warm-up cells are fixed).
    """
    from IPython.core.interactiveshell import InteractiveShell
    from traitlets.config import Config

    cfg = Config()
    cfg.HistoryManager.enabled = False
    cfg.InteractiveShell.colors = "NoColor"
    cfg.InteractiveShell.xmode = "Plain"
    shell = InteractiveShell.instance(config=cfg)
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        shell.run_cell("import numpy as np\nx = np.zeros(2)\nx", store_history=False)
        shell.run_cell("1 / 0", store_history=False)
        shell.run_cell("%time y = 1", store_history=False)
        shell.reset(new_session=False)


class _Runner:
    """The sandbox process: the student's namespace and the calls into it."""

    def __init__(self, chan: socket.socket, job: dict):
        self.chan = chan
        self.job = job
        self.cells = {c["index"]: c for c in job["cells"]}
        self.done: set[int] = set()
        self.cell_timeout = float(job.get("cell_timeout", 60))
        self.output_cap = int(job.get("output_chars", 100_000))
        from IPython.core.interactiveshell import InteractiveShell
        from traitlets.config import Config

        cfg = Config()
        cfg.HistoryManager.enabled = False
        cfg.InteractiveShell.colors = "NoColor"
        cfg.InteractiveShell.xmode = "Plain"
        self.shell = InteractiveShell.instance(config=cfg)
        self.ns = self.shell.user_ns
        self.events = _Events(job["workdir"], job["allowed_read"])
        sys.addaudithook(self.events.hook)

    # -- protocol --
    def send(self, header: dict, blobs: list[bytes] = ()) -> None:
        header["events"] = self.events.new()
        send_msg(self.chan, header, list(blobs))

    def serve(self) -> None:
        self.send({"op": "ready"})
        while True:
            try:
                header, blobs = recv_msg(self.chan)
            except ChannelClosed:
                return
            op = header.get("op")
            if op == "run":
                self.run_cells(int(header["upto"]), set(header.get("skip", [])))
            elif op == "get":
                self.get(header["names"])
            elif op == "call":
                self.call(header, blobs)
            elif op == "bye":
                self.send({"op": "bye"})
                return

    # -- cells --
    def run_cells(self, upto: int, skip: set[int]) -> None:
        ran = []
        for index in sorted(self.cells):
            if index >= upto or index in self.done:
                continue
            self.done.add(index)
            if index in skip:
                ran.append({"index": index, "skipped": True})
                continue
            self.send({"op": "cell_start", "index": index})
            ran.append(self.run_cell(index))
        self.send({"op": "ran", "cells": ran})

    def run_cell(self, index: int) -> dict:
        source = self.cells[index]["source"]
        out = _CappedText(self.output_cap)
        start = time.perf_counter()
        timed_out = []

        def expire(signum, frame):
            timed_out.append(True)
            raise KeyboardInterrupt(f"cell took longer than {self.cell_timeout:g} s")

        previous = signal.signal(signal.SIGALRM, expire)
        signal.setitimer(signal.ITIMER_REAL, self.cell_timeout)
        error = None
        self.events.active = self.cells[index]["kind"] == "student"
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
                result = self.shell.run_cell(source, store_history=False, silent=False)
            exc = result.error_in_exec or result.error_before_exec
            if exc is not None:
                error = {"ename": type(exc).__name__, "evalue": str(exc)[:2000]}
        except BaseException as exc:  # noqa: BLE001  (SystemExit and friends from the cell)
            error = {"ename": type(exc).__name__, "evalue": str(exc)[:2000]}
        finally:
            self.events.active = False
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        return {"index": index, "stdout": out.getvalue(), "error": error,
                "timeout": bool(timed_out), "seconds": round(time.perf_counter() - start, 4)}

    # -- names --
    def describe(self, name: str, blobs: list[bytes]) -> dict:
        if name not in self.ns:
            return {"kind": "missing"}
        value = self.ns[name]
        if callable(value) and not isinstance(value, type):
            code = getattr(value, "__code__", None)
            return {
                "kind": "callable",
                "type": _type_name(type(value)),
                "stub": _stub_attempt(value),
                "fingerprint": fingerprint(code) if isinstance(code, types.CodeType) else None,
            }
        try:
            tree, _ = encode(value, blobs)
            return {"kind": "value", "value": tree}
        except NotPlain as exc:
            return {"kind": "object", "what": str(exc)}

    def get(self, names: list[str]) -> None:
        blobs: list[bytes] = []
        values = {}
        for name in names:
            mark = len(blobs)
            try:
                values[name] = self.describe(name, blobs)
            except Exception as exc:  # noqa: BLE001
                del blobs[mark:]
                values[name] = {"kind": "object", "what": f"a value that could not be read ({exc})"}
        self.send({"op": "values", "values": values}, blobs)

    # -- calls --
    def resolve(self, pid):
        kind, key = pid
        if kind == "student":
            if key not in self.ns:
                raise NameError(f"name '{key}' is not defined")
            return self.ns[key]
        if kind == "callback":
            number, name = key
            return _Callback(self.chan, number, name)
        raise pickle.UnpicklingError(f"unknown reference {kind}")

    def call(self, header: dict, blobs: list[bytes]) -> None:
        from course_lib import grading as g

        try:
            fn, args, kwargs, substitute = _SandboxUnpickler(blobs[0], self.resolve).load()
        except Exception as exc:  # noqa: BLE001
            self.send({"op": "result", "outcome": "error",
                       "describe": f"{type(exc).__name__}: {exc}", "seconds": 0.0})
            return
        call_args, call_kwargs = g._copy_arrays(args), g._copy_arrays(kwargs)
        namespace = getattr(fn, "__globals__", None)
        namespace = namespace if type(namespace) is dict else {}
        originals = {name: namespace.get(name, g._MISSING) for name in (substitute or {})}
        reply: dict = {"op": "result"}
        out_blobs: list[bytes] = []
        start = time.perf_counter()
        err = None
        self.events.active = True
        try:
            namespace.update(substitute or {})
            with g.captured_stderr() as err, g.time_limit(float(header["call_timeout"])):
                result = fn(*call_args, **call_kwargs)
            reply["outcome"] = "ok"
        except g._TimeUp:
            reply["outcome"] = "timeout"
        except g.ReferenceDisabled as exc:
            reply.update(outcome="disabled", what=str(exc)[:300])
        except g.GradingFailure as exc:
            reply.update(outcome="failure", message=str(exc)[:5000])
        except NotImplementedError:
            reply["outcome"] = "notimpl"
        except BaseException as exc:  # noqa: BLE001  (the student's bug, reported)
            reply.update(outcome="error", describe=g._describe(exc)[:3000],
                         type=type(exc).__name__, message=str(exc)[:3000])
        finally:
            self.events.active = False
            reply["seconds"] = time.perf_counter() - start
            for name, value in originals.items():
                if value is g._MISSING:
                    namespace.pop(name, None)
                else:
                    namespace[name] = value
        if reply["outcome"] == "ok":
            if header.get("check_inputs"):
                try:
                    g._require_unchanged("__EX__", (args, kwargs), (call_args, call_kwargs))
                except g.GradingFailure as exc:
                    reply["mutated"] = str(exc)
            try:
                tree, out_blobs = encode(result)
                reply["value"] = tree
            except NotPlain as exc:
                reply["outcome"] = "notplain"
                reply["what"] = str(exc)
                out_blobs = []
        text = err.getvalue().strip() if err is not None else ""
        if text:
            reply["stderr"] = text.splitlines()[0][:200]
        self.send(reply, out_blobs)


def sandbox_entry(chan: socket.socket, payload: dict) -> None:
    """Sandbox main: disable references, then serve the judge (see the module doc)."""
    header, _ = recv_msg(chan)
    job = header["job"]
    _disable_in_memory(job["disabled"])
    _point_course_lib_at(job["course_lib"])
    _Runner(chan, job).serve()


# --------------------------------------------------------------------------- #
# judge side                                                                  #
# --------------------------------------------------------------------------- #
class StudentFunction:
    """In the judge: a callable defined by the student, living in a sandbox."""

    def __init__(self, backend: RemoteBackend, name: str, info: dict):
        self._backend, self._name, self._info = backend, name, info
        self.__name__ = name
        self.__qualname__ = name

    def __repr__(self) -> str:
        return f"<student function {self._name}>"

    def __call__(self, *args, **kwargs):
        """A direct call from test code (outside ``report.call``)."""
        return self._backend.direct_call(self, args, kwargs)

    def __reduce__(self):
        raise TypeError("student functions are passed by reference")


class _JudgePickler(pickle.Pickler):
    """Pickle trusted arguments for the sandbox; callables defined in test cells call back."""

    def __init__(self, buf, backend: RemoteBackend):
        super().__init__(buf, protocol=pickle.HIGHEST_PROTOCOL)
        self._backend = backend

    def persistent_id(self, obj):
        if isinstance(obj, StudentFunction):
            return ("student", obj._name)
        if isinstance(obj, types.FunctionType | types.BuiltinFunctionType | types.MethodType
                      | functools_partial()):
            module = getattr(obj, "__module__", None) or ""
            qual = getattr(obj, "__qualname__", "") or ""
            if module in ("__main__", "") or "<" in qual or isinstance(obj, types.MethodType) \
                    or isinstance(obj, functools_partial()):
                return ("callback", (self._backend.register_callback(obj),
                                     getattr(obj, "__name__", "callable")))
        return None


def functools_partial():
    import functools

    return functools.partial


class _Exercise:
    """The sandbox of one exercise (re-spawned if it dies)."""

    def __init__(self, backend: RemoteBackend, exercise: str, disabled: list[str]):
        self.backend, self.exercise, self.disabled = backend, exercise, disabled
        self.child = None
        self.upto = 0
        self.spawns = 0
        self.deaths: list[str] = []
        self.seconds = 0.0
        self.cell_outputs: dict[int, dict] = {}

    @property
    def alive(self) -> bool:
        return self.child is not None

    def ensure(self) -> bool:
        """A live sandbox that has run the cells before the current test cell."""
        if self.child is not None:
            return True
        if self.spawns >= 3 or self.backend.time_left() <= 1:
            return False
        self.spawns += 1
        self.child = self.backend.spawn_sandbox(self)
        if self.child is None:
            return False
        if self.upto:
            return self.run(self.upto)
        return True

    def died(self, what: str, during: str) -> str:
        """Collect why the sandbox ended; returns the sentence for messages."""
        child, self.child = self.child, None
        if child is None:
            return "the sandbox is not running"
        status = child.wait(10)
        text = child.killed_by_us or describe_exit(status, self.backend.limits)
        self.backend.absorb_output(self, child)
        sentence = f"{text} while {during}"
        self.deaths.append(sentence)
        return sentence

    def exchange(self, header, blobs=(), timeout=None):
        """Send a request and read replies; returns the final one (or raises _SandboxGone)."""
        child = self.child
        send_msg(child.chan, header, list(blobs))
        return self.read(timeout)

    def read(self, timeout: float | None):
        child = self.child
        if self.backend.time_left() <= 0:
            raise TimeoutError("the submission's wall-clock limit is used up")
        child.chan.settimeout(min(timeout or 1e9, max(1.0, self.backend.time_left())))
        header, blobs = recv_msg(child.chan)
        self.backend.add_events(header.get("events", []))
        return header, blobs

    def run(self, upto: int) -> bool:
        """Run the student's cells before cell ``upto``; skip cells that hung or killed it."""
        self.upto = max(self.upto, upto)
        if self.child is None:
            return self.ensure()
        current = None
        try:
            send_msg(self.child.chan, {"op": "run", "upto": upto,
                                       "skip": sorted(self.backend.bad_cells)})
            while True:
                header, _ = self.read(self.backend.cell_timeout + 5)
                if header["op"] == "cell_start":
                    current = header["index"]
                    continue
                if header["op"] == "ran":
                    for cell in header["cells"]:
                        self.backend.student_outputs.setdefault(cell["index"], cell)
                        if cell.get("timeout"):
                            self.backend.bad_cells[cell["index"]] = "it timed out"
                    return True
        except TimeoutError:
            if self.child is not None:
                self.child.kill(f"it did not finish within {self.backend.cell_timeout:g} s")
            why = self.died("timeout", f"running cell {current}")
        except (ChannelClosed, OSError, ValueError):
            why = self.died("died", f"running cell {current}")
        if current is not None:
            self.backend.bad_cells[current] = why
            self.backend.student_outputs.setdefault(
                current, {"index": current, "stdout": "", "error": {
                    "ename": "SandboxDied", "evalue": f"this cell ended the grading process: {why}"
                }})
        return self.ensure()

    def close(self) -> None:
        child, self.child = self.child, None
        if child is None:
            return
        with contextlib.suppress(Exception):
            send_msg(child.chan, {"op": "bye"})
            child.chan.settimeout(5)
            recv_msg(child.chan)
        child.kill("closed")
        child.wait(10)
        self.backend.absorb_output(self, child)


class _SandboxGone(Exception):
    pass


class RemoteBackend:
    """The judge's ``course_lib.grading._REMOTE``: runs calls in the exercises' sandboxes."""

    def __init__(self, job: dict):
        from autograder.sandbox import Zygote

        self.job = job
        self.limits = Limits(**job["limits"])
        self.zygote = Zygote.connect(job["zygote"])
        self.deadline = time.monotonic() + self.limits.wall_seconds
        self.cell_timeout = float(job.get("cell_timeout", 60))
        self.exercises: dict[str, _Exercise] = {}
        self.current: _Exercise | None = None
        self.callbacks: dict[int, object] = {}
        self.bad_cells: dict[int, str] = {}
        self.student_outputs: dict[int, dict] = {}
        self.events: dict[str, None] = {}
        self.notes: list[str] = []
        self.extra_output: list[str] = []
        self.call_seconds = 0.0
        self.reports: list = []
        self.fingerprints: dict[int, str] = {}

    # -- plumbing --
    def time_left(self) -> float:
        return self.deadline - time.monotonic()

    def add_events(self, events: list[str]) -> None:
        for e in events:
            if len(self.events) < 50:
                self.events.setdefault(e, None)

    def absorb_output(self, ex: _Exercise, child) -> None:
        for name, text in (("stdout", child.stdout), ("stderr", child.stderr)):
            text = text.strip()
            if text:
                self.extra_output.append(f"[{ex.exercise}: {name} outside cells]\n{text[:2000]}")

    def register_callback(self, obj) -> int:
        key = len(self.callbacks)
        self.callbacks[key] = obj
        return key

    def spawn_sandbox(self, ex: _Exercise):
        job = self.job
        reflib = str(filtered_course_lib(ex.disabled))
        work = Path(job["scratch"]) / f"{ex.exercise}-{ex.spawns}"
        shutil.rmtree(work, ignore_errors=True)
        shutil.copytree(job["files"], work) if job.get("files") else work.mkdir(parents=True)
        allowed = ["/usr/", "/lib/", "/lib64/", "/etc/", "/proc/", "/sys/", "/dev/",
                   str(work), reflib, sys.prefix, sys.base_prefix,
                   os.path.realpath(sys.base_prefix)]
        limits = self.limits
        child = self.zygote.spawn(
            "autograder.judge:sandbox_entry", {}, kind="sandbox", limits=limits,
            workdir=str(work), readable=[reflib], wall=max(1.0, self.time_left()))
        sandbox_job = {"cells": job["student_cells"], "disabled": ex.disabled,
                       "course_lib": reflib, "workdir": str(work), "allowed_read": allowed,
                       "cell_timeout": self.cell_timeout,
                       "output_chars": min(limits.output_bytes, 200_000)}
        try:
            send_msg(child.chan, {"job": sandbox_job})
            ex.child = child
            header, _ = ex.read(30)
            if header.get("op") != "ready":
                raise ChannelClosed("no ready message")
        except (ChannelClosed, OSError, ValueError, TimeoutError):
            ex.child = child
            ex.died("start", "starting")
            return None
        return child

    def use(self, exercise: str, disabled: list[str]) -> _Exercise:
        ex = self.exercises.get(exercise)
        if ex is None:
            ex = self.exercises[exercise] = _Exercise(self, exercise, disabled)
        self.current = ex
        return ex

    # -- names the test cells read --
    def resolve(self, names: list[str]) -> dict[str, object]:
        ex = self.current
        if not names or ex is None:
            return {}
        # when the student's code cannot run, every name is a function whose calls fail
        # with the reason ("not run: ..."), so each case says why instead of a NameError
        unavailable = {name: StudentFunction(self, name, {"unavailable": True}) for name in names}
        if not ex.ensure():
            return unavailable
        try:
            header, blobs = ex.exchange({"op": "get", "names": names}, timeout=30)
        except (ChannelClosed, OSError, ValueError, TimeoutError):
            ex.died("died", "reading your variables")
            return unavailable
        out = {}
        for name, info in header["values"].items():
            kind = info.get("kind")
            if kind == "value":
                out[name] = decode(info["value"], blobs)
            elif kind == "callable":
                out[name] = StudentFunction(self, name, info)
            elif kind == "object":
                out[name] = SandboxObject(info.get("what", "object"))
        return out

    # -- the grading hooks --
    def owns(self, x) -> bool:
        return isinstance(x, StudentFunction | SandboxObject)

    def require_attempted(self, answer) -> None:
        from course_lib.grading import GradingFailure

        if isinstance(answer, StudentFunction) and answer._info.get("stub"):
            raise GradingFailure(f"{answer._name} is not implemented yet "
                                 "(it still raises NotImplementedError)")

    def _remote(self, fn: StudentFunction, args, kwargs, substitute, check_inputs,
                call_timeout: float):
        """One call in the sandbox: the reply header and blobs (raises _SandboxGone)."""
        ex = self.current
        if ex is None or not ex.ensure():
            why = ex.deaths[-1] if ex and ex.deaths else "the sandbox could not be started"
            raise _SandboxGone(f"not run: your code could not be run ({why})")
        buf = io.BytesIO()
        _JudgePickler(buf, self).dump((fn, args, kwargs, substitute))
        header = {"op": "call", "call_timeout": call_timeout, "check_inputs": bool(check_inputs)}
        try:
            send_msg(ex.child.chan, header, [buf.getvalue()])
            while True:
                reply, blobs = ex.read(call_timeout + 5)
                if reply["op"] == "callback":
                    self._serve_callback(ex, reply, blobs)
                    continue
                if reply["op"] == "result":
                    return reply, blobs
        except TimeoutError:
            if ex.child is not None:
                ex.child.kill(f"it took longer than {call_timeout:g} s")
            why = ex.died("timeout", f"{fn._name} ran")
            return {"outcome": "timeout", "seconds": call_timeout, "killed": why}, []
        except (ChannelClosed, OSError, ValueError) as exc:
            why = ex.died("died", f"{fn._name} ran")
            return {"outcome": "died", "why": why, "detail": str(exc)}, []

    def _serve_callback(self, ex: _Exercise, reply: dict, blobs: list[bytes]) -> None:
        fn = self.callbacks.get(reply["key"])
        try:
            args, kwargs = decode(reply["args"], blobs)
            result = fn(*args, **kwargs)
            data = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
            send_msg(ex.child.chan, {"op": "callback_result"}, [data])
        except Exception as exc:  # noqa: BLE001
            send_msg(ex.child.chan, {"op": "callback_error", "type": type(exc).__name__,
                                     "message": str(exc)[:2000]})

    def call(self, report, fn, args, kwargs, *, substitute=None, check_inputs=False):
        """``Report.call`` for a student's function: same checks and messages as in-process."""
        from course_lib import grading as g

        if report not in self.reports:
            self.reports.append(report)
        if report.elapsed > report.budget:
            raise g.GradingFailure(f"not run: the {report.budget:g} s time budget of this test "
                                   "cell is used up (is your function very slow?)")
        if not isinstance(fn, StudentFunction):
            what = fn._what if isinstance(fn, SandboxObject) else type(fn).__name__
            raise g.GradingFailure(f"{report.exercise} is not a function (got {what})")
        for ref in report.disable:
            code = getattr(ref, "__code__", None)
            if code is not None and fn._info.get("fingerprint") == self._fp(ref):
                report.delegated = f"{ref.__module__}.{ref.__qualname__}"
                raise g.GradingFailure(f"{report.exercise} is the reference solution itself")
        start = time.perf_counter()
        try:
            reply, blobs = self._remote(fn, args, kwargs, substitute, check_inputs,
                                        report.call_timeout)
        except _SandboxGone as gone:
            raise g.GradingFailure(str(gone)) from None
        finally:
            spent = time.perf_counter() - start
            report.elapsed += spent
            self.call_seconds += spent
            if self.current is not None:
                self.current.seconds += spent
        return self._outcome(report.exercise, report, reply, blobs, g)

    def _fp(self, ref) -> str:
        key = id(ref)
        if key not in self.fingerprints:
            self.fingerprints[key] = fingerprint(ref.__code__)
        return self.fingerprints[key]

    def _outcome(self, exercise: str, report, reply: dict, blobs, g):
        outcome = reply.get("outcome")
        if reply.get("stderr") and report is not None:
            note = f"your code wrote to stderr or warned (no points lost): {reply['stderr']}"
            if note not in report.notes:
                report.notes.append(note)
        if outcome == "ok":
            if reply.get("mutated"):
                raise g.GradingFailure(reply["mutated"].replace("__EX__", exercise))
            return decode(reply["value"], blobs)
        if outcome == "notplain":
            raise g.GradingFailure(
                f"{exercise} returned {reply.get('what')}: graded functions must return plain "
                "data (numbers, strings, booleans, None, numpy arrays, or tuples, lists and "
                "dicts of those)")
        if outcome == "timeout":
            limit = report.call_timeout if report is not None else self.cell_timeout
            raise g.GradingFailure(f"{exercise} took longer than {limit:g} s on this case and "
                                   "was stopped: an endless loop?")
        if outcome == "disabled":
            if report is not None:
                report.delegated = reply.get("what")
            raise g.GradingFailure(f"{exercise} calls {reply.get('what')}")
        if outcome == "failure":
            raise g.GradingFailure(reply.get("message", ""))
        if outcome == "notimpl":
            raise g.GradingFailure(f"{exercise} is not implemented yet (it raises "
                                   "NotImplementedError)")
        if outcome == "error":
            raise g.GradingFailure(f"{exercise} raised {reply.get('describe')}")
        if outcome == "died":
            raise g.GradingFailure(f"{exercise} could not finish: {reply.get('why')}")
        raise g.GradingFailure(f"{exercise}: unexpected answer from the sandbox ({outcome})")

    def direct_call(self, fn: StudentFunction, args, kwargs):
        """A test cell called the student's function directly (toy-course style)."""
        try:
            reply, blobs = self._remote(fn, args, kwargs, None, False, self.cell_timeout)
        except _SandboxGone as gone:
            raise RuntimeError(str(gone)) from None
        outcome = reply.get("outcome")
        if outcome == "ok":
            return decode(reply["value"], blobs)
        if outcome == "notplain":
            return SandboxObject(reply.get("what", "object"))
        if outcome == "error":
            cls = getattr(builtins, reply.get("type", ""), None)
            if not (isinstance(cls, type) and issubclass(cls, Exception)):
                cls = RuntimeError
            raise cls(reply.get("message", ""))
        if outcome == "notimpl":
            raise NotImplementedError()
        from course_lib import grading as g

        return self._outcome(fn._name, None, reply, blobs, g)


# --------------------------------------------------------------------------- #
# the test cells, analysed and run in the judge                               #
# --------------------------------------------------------------------------- #
def parse_cell(source: str) -> ast.Module:
    """Parse a cell, turning IPython syntax (magics) into Python first if needed."""
    try:
        return ast.parse(source)
    except SyntaxError:
        from IPython.core.inputtransformer2 import TransformerManager

        return ast.parse(TransformerManager().transform_cell(source))


def bound_names(tree: ast.AST) -> set[str]:
    """Names a cell binds at its top level (assignments, defs, imports, loops, with)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store | ast.Del):
            out.add(node.id)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            out.add(node.name)
        elif isinstance(node, ast.Import | ast.ImportFrom):
            for alias in node.names:
                out.add((alias.asname or alias.name).split(".")[0])
    return out


def loaded_names(tree: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}


def disabled_expressions(tree: ast.AST) -> list[ast.expr]:
    """The elements of ``disable=[...]`` in the cell's ``Report(...)`` calls."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name != "Report":
                continue
            for kw in node.keywords:
                if kw.arg == "disable" and isinstance(kw.value, ast.List | ast.Tuple):
                    out += list(kw.value.elts)
            if len(node.args) >= 3 and isinstance(node.args[2], ast.List | ast.Tuple):
                out += list(node.args[2].elts)
    return out


def _qualname(fn) -> str | None:
    fn = getattr(fn, "__func__", fn)
    module, qual = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not module or not qual or "<" in qual:
        return None
    return f"{module}.{qual}"


def run_trusted_cell(source: str, ns: dict, label: str) -> list[dict]:
    """Execute a master cell in the judge as IPython would: nbformat outputs."""
    out, err = io.StringIO(), io.StringIO()
    outputs: list[dict] = []
    value, error = None, None
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err):
        warnings.simplefilter("always")
        try:
            tree = parse_cell(source)
            last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
            exec(compile(tree, label, "exec"), ns)  # noqa: S102  (master code, trusted)
            if last is not None:
                value = eval(compile(ast.Expression(last.value), label, "eval"), ns)  # noqa: S307
        except BaseException as exc:  # noqa: BLE001
            error = exc
    text = out.getvalue()
    notes = err.getvalue().strip()
    for w in caught:
        notes += f"\n{w.category.__name__}: {w.message}"
    if notes.strip():  # test-side warnings never zero a cell (nbgrader scores stderr as 0)
        text += "\n[test-code warnings, no points lost]\n" + notes.strip() + "\n"
    if text:
        outputs.append({"output_type": "stream", "name": "stdout", "text": text})
    if error is not None:
        ename = type(error).__name__
        evalue = str(error)
        tb = [f"{ename}: {evalue}"] if not isinstance(error, SyntaxError) else \
            traceback.format_exception_only(type(error), error)
        outputs.append({"output_type": "error", "ename": ename, "evalue": evalue,
                        "traceback": tb})
    elif value is not None:
        outputs.append({"output_type": "execute_result", "execution_count": None,
                        "metadata": {}, "data": {"text/plain": repr(value)}})
    return outputs


def judge_entry(chan: socket.socket, payload: dict) -> None:
    """Trusted judge main: run the master's setup and test cells against the sandboxes."""
    header, _ = recv_msg(chan)
    job = header["job"]
    result = judge(job)
    send_msg(chan, {"op": "result", "result": result})


def judge(job: dict) -> dict:
    """Grade one submission (in the trusted judge process). See :func:`judge_entry`."""
    from course_lib import grading as g

    backend = RemoteBackend(job)
    g._REMOTE = backend
    ns: dict = {"__name__": "__main__", "__builtins__": builtins}
    test_cells = job["test_cells"]
    setup_outputs = {}
    for cell in job["setup_cells"]:
        setup_outputs[cell["index"]] = run_trusted_cell(cell["source"], ns,
                                                        f"<setup cell {cell['index']}>")
    trees = {c["index"]: parse_cell_or_none(c["source"]) for c in test_cells}
    bound = set()
    for cell in job["setup_cells"]:
        tree = parse_cell_or_none(cell["source"])
        if tree is not None:
            bound |= bound_names(tree)
    for tree in trees.values():
        if tree is not None:
            bound |= bound_names(tree)
    wanted = set()
    for tree in trees.values():
        if tree is not None:
            wanted |= loaded_names(tree)
    student_names = sorted(wanted - bound - set(dir(builtins)))
    disabled: dict[str, list[str]] = {}
    warnings_out = []
    for cell in test_cells:
        tree = trees[cell["index"]]
        names = disabled.setdefault(cell["exercise"], [])
        for expr in disabled_expressions(tree) if tree is not None else []:
            try:
                obj = eval(compile(ast.Expression(expr), "<disable>", "eval"), ns)  # noqa: S307
            except Exception:  # noqa: BLE001
                warnings_out.append(f"could not resolve {ast.unparse(expr)} in a disable list")
                continue
            q = _qualname(obj)
            if q and q not in names:
                names.append(q)
    last_of = {}
    for cell in test_cells:
        last_of[cell["exercise"]] = cell["index"]
    outputs: dict[int, list[dict]] = {}
    cell_seconds: dict[int, list[float]] = {}
    timing: dict[str, list[float]] = {}
    for cell in test_cells:
        t0 = time.perf_counter()
        ex = backend.use(cell["exercise"], disabled[cell["exercise"]])
        ex.run(cell["index"])
        inserted = backend.resolve(student_names)
        t1 = time.perf_counter()
        ns.update(inserted)
        before = backend.call_seconds
        n_reports = len(backend.reports)
        outputs[cell["index"]] = run_trusted_cell(
            cell["source"], ns, f"<test cell {cell['grade_id']}>")
        budgets = [r.budget for r in backend.reports[n_reports:]] or \
            [r.budget for r in backend.reports[-1:]]
        cell_seconds[cell["index"]] = [round(backend.call_seconds - before, 3),
                                       float(budgets[0]) if budgets else 0.0]
        timing[cell["grade_id"]] = [round(t1 - t0, 3), round(time.perf_counter() - t1, 3)]
        for name, value in inserted.items():
            if ns.get(name) is value:
                del ns[name]
        if last_of[cell["exercise"]] == cell["index"]:
            ex.close()
    for ex in backend.exercises.values():
        ex.close()
    g._REMOTE = None
    return {
        "test_outputs": {str(k): v for k, v in outputs.items()},
        "setup_outputs": {str(k): v for k, v in setup_outputs.items()},
        "student_outputs": {str(k): v for k, v in backend.student_outputs.items()},
        "cell_seconds": {str(k): v for k, v in cell_seconds.items()},
        "exercise_seconds": {e: round(x.seconds, 3) for e, x in backend.exercises.items()},
        "deaths": {e: x.deaths for e, x in backend.exercises.items() if x.deaths},
        "bad_cells": {str(k): v for k, v in backend.bad_cells.items()},
        "events": list(backend.events),
        "extra_output": backend.extra_output,
        "disabled": disabled,
        "warnings": warnings_out,
        "student_names": student_names,
        "timing": timing,
    }


def parse_cell_or_none(source: str):
    try:
        return parse_cell(source)
    except SyntaxError:
        return None


_ = (copy, json)
