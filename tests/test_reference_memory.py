"""No real code of a switched-off course_lib function anywhere a sandbox can reach (issue 20, 1).

For every exercise of every assignment, a real sandbox is set up as the judge
sets it up (forked from the sandbox zygote, the exercise's usable set put back,
the master's setup cells run) and then searched for the bytecode (``co_code``)
and the source lines of every course_lib function the exercise switches off:

* from outside, by this (root) process: the sandbox zygote's whole memory once,
  and each sandbox's own pages (those it alone maps: everything it wrote or
  allocated after the fork) through ``/proc/<pid>/pagemap`` and ``/proc/<pid>/mem``;
  the needles never enter the sandbox for this part;
* from inside, by a cell in the sandbox that gets the needles afterwards: every
  object reachable from ``gc`` (code objects, strings, bytes), ``sys.modules``,
  ``linecache``, ``inspect.getsource``/``dis``/``marshal`` of every course_lib
  function, and every file of the course_lib the sandbox imports from.

The allow-list of the search: the exercise's usable set (:func:`reflib.plan`'s
``kept``), and the two functions course_lib runs while it is imported
(:func:`reflib.import_time_functions`, gym registrations: never an exercise's
reference, checked below). Source lines or bytecode that also occur in allowed
code or in the setup cells are not needles (they are not evidence of anything).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import os
import tempfile
import textwrap
import time
from pathlib import Path

import _inside_scan
import pytest
from _memscan import Needles, scan

from autograder.grading import worker
from autograder.judge import calls, reflib, trusted
from autograder.judge.messages import JobCell, JudgeJob
from autograder.notebook import notebooks as nbs
from autograder.notebook.nbview import view
from autograder.paths import REPO_ROOT
from autograder.sandbox import zygote as sandbox

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        sandbox.probe().get("root") != "yes", reason="needs the full sandbox (root, namespaces)"
    ),
]

ASSIGNMENTS = sorted(
    p.name for p in (REPO_ROOT / "solutions").iterdir() if (p / f"{p.name}.py").is_file()
)
MIN_CODE = 48  # bytes of bytecode: shorter code objects are too generic to be evidence
MIN_LINE = 30  # characters of a source line

SCANNER = inspect.getsource(_inside_scan._kit_scan)  # the inside search, run as a cell
PLANT = inspect.getsource(_inside_scan._kit_plant)  # the positive control's needles
REAL = str(reflib.course_lib_source() / "mdp.py")  # the real course_lib: not readable inside


def _codes(co):
    yield co
    for c in co.co_consts:
        if hasattr(c, "co_code"):
            yield from _codes(c)


def _real_functions(q: str) -> list:
    """The function objects of ``q`` in this (trusted) process's real course_lib."""
    parts = q.split(".")
    for i in range(len(parts) - 1, 0, -1):
        try:
            owner = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for part in parts[i:-1]:
                owner = getattr(owner, part)
            raw = (
                vars(owner).get(parts[-1]) if isinstance(owner, type) else getattr(owner, parts[-1])
            )
        except AttributeError:
            return []
        raw = getattr(raw, "__func__", raw)
        raw = getattr(raw, "fget", raw)
        fns = [raw, getattr(raw, "__wrapped__", raw)]
        return [f for f in fns if hasattr(f, "__code__")]
    return []


def _body_lines(source: str) -> list[str]:
    """Stripped source lines of a function's body (its docstring left out)."""
    try:
        node = ast.parse(textwrap.dedent(source)).body[0]
    except (SyntaxError, IndexError):
        return []
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]
    lines = textwrap.dedent(source).splitlines()
    out = []
    for stmt in body:
        for line in lines[stmt.lineno - 1 : stmt.end_lineno]:
            out.append(line.strip())
        out += [ln.strip() for ln in ast.unparse(stmt).splitlines()]  # as a generated copy has it
    return [ln for ln in out if len(ln) >= MIN_LINE and not ln.startswith("#")]


_FILE_CACHE: dict[str, tuple[frozenset[str], frozenset[bytes]]] = {}


def _folder_texts_and_codes(folder: Path) -> tuple[set[str], set[bytes]]:
    """Stripped lines and bytecode of every file of a course_lib copy (files cached by content:
    the copies of two exercises differ in a few modules only)."""
    lines, codes = set(), set()
    for p in folder.rglob("*.py"):
        text = p.read_text(encoding="utf-8")
        if text not in _FILE_CACHE:
            _FILE_CACHE[text] = (
                frozenset(ln.strip() for ln in text.splitlines()),
                frozenset(c.co_code for c in _codes(compile(text, str(p), "exec"))),
            )
        file_lines, file_codes = _FILE_CACHE[text]
        lines |= file_lines
        codes |= file_codes
    return lines, codes


def _generic() -> tuple[set[str], set[bytes]]:
    """Docstring and constant lines, and bytecode, of everything *outside* course_lib that this
    process has loaded (numpy, scipy, IPython ...; the sandbox has them too): a course_lib line
    or code object equal to one of them is no evidence (``[f(x) for x in xs]`` compiles to the
    same bytes everywhere; ``with np.errstate(divide='ignore'):`` is in numpy's docstrings)."""
    import gc
    import types

    for a in ASSIGNMENTS:  # what the zygotes import: the setup cells' libraries
        for name in worker._importable(worker._load_assignment(REPO_ROOT, a).preload):
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001, S112
                continue
    for name in sandbox.BASE_PRELOAD:
        importlib.import_module(name)
    lines: set[str] = set()
    codes: set[bytes] = set()
    seen: set[int] = set()
    texts: list[str] = []

    def add_text(t) -> None:
        if isinstance(t, str):
            texts.append(t)
            for ln in t.splitlines():
                ln = ln.strip()
                lines.add(ln)
                lines.add(ln.removeprefix(">>> ").removeprefix("... ").strip())

    def add_code(co) -> None:
        if id(co) in seen:
            return
        seen.add(id(co))
        if "course_lib" in co.co_filename or "course-kit-reflib" in co.co_filename:
            return
        codes.add(co.co_code)
        for c in co.co_consts:
            if isinstance(c, types.CodeType):
                add_code(c)
            else:
                add_text(c)

    for obj in gc.get_objects():
        if isinstance(obj, types.FunctionType):
            add_code(obj.__code__)
            if "course_lib" not in obj.__code__.co_filename:
                add_text(obj.__doc__)
        elif isinstance(obj, type | types.ModuleType):
            where = getattr(obj, "__module__", None) or getattr(obj, "__name__", "")
            if not str(where).startswith("course_lib"):
                add_text(getattr(obj, "__doc__", None))
    return lines, codes, "\n".join(texts)


class _Catalogue:
    """The needles of every stubbable course_lib function, built once in the trusted process."""

    def __init__(self):
        self.generic_lines, self.generic_codes, self.generic_text = _generic()
        self.cat = reflib.catalogue()
        self.code: dict[str, set[bytes]] = {}
        self.text: dict[str, set[str]] = {}
        for q in reflib.stubbed_everywhere():
            self.code[q] = {
                co.co_code
                for fn in _real_functions(q)
                for co in _codes(fn.__code__)
                if len(co.co_code) >= MIN_CODE
            }
            self.text[q] = set(_body_lines(self.cat[q].source))
        stub = reflib.stub_build() / "course_lib"
        self.stub_lines, self.stub_codes = _folder_texts_and_codes(stub)
        self.stub_text = "\n".join(p.read_text(encoding="utf-8") for p in stub.rglob("*.py"))

    def evidence(self, hits) -> list:
        """Hits of source lines that are not also in a library's docstring, constant or source
        file, or in the stub build (a substring there: ``>>> with np.errstate(divide='ignore'):``,
        ``except (TypeError, ValueError):``, torch's ``label_smoothing=label_smoothing,``)."""
        out = []
        for h in hits:
            if h.label.startswith("source"):
                line = h.needle.decode()
                if line in self.generic_text or line in self.stub_text or line in self.sources():
                    continue
            out.append(h)
        return out

    def sources(self) -> str:
        """The source files of every module outside course_lib loaded here (read once)."""
        if getattr(self, "_sources", None) is None:
            import sys

            texts = []
            for name, mod in list(sys.modules.items()):
                path = getattr(mod, "__file__", None) or ""
                if name.startswith("course_lib") or not path.endswith(".py"):
                    continue
                try:
                    texts.append(Path(path).read_text(encoding="utf-8", errors="replace"))
                except OSError:
                    continue
            self._sources = "\n".join(texts)
        return self._sources

    def needles(self, disabled, allowed_lines: set[str], allowed_codes: set[bytes]):
        skip = set(reflib.import_time_functions())
        known_codes = allowed_codes | self.stub_codes | self.generic_codes
        known_lines = allowed_lines | self.stub_lines | self.generic_lines
        out: dict[bytes, str] = {}
        for q in disabled:
            if q in skip:
                continue
            for c in self.code.get(q, ()):
                if c not in known_codes:
                    out[c] = f"bytecode of {q}"
            for line in self.text.get(q, ()):
                if line not in known_lines:
                    out[line.encode()] = f"source of {q}: {line[:60]}"
        return out


@pytest.fixture(scope="module")
def catalogue():
    return _Catalogue()


@pytest.fixture(scope="module")
def zyg():
    worker.warm_up(REPO_ROOT)
    z = sandbox.zygote()
    assert z.sandbox_proc is not None, z.stub_warning
    return z


def test_import_time_functions_are_no_reference():
    names = reflib.import_time_functions()
    assert len(names) <= 4, names
    exercises = set()
    for a in ASSIGNMENTS:
        master = nbs.read_source(REPO_ROOT / "solutions" / a / f"{a}.py")
        exercises |= set(worker._allow_lists(master) or {})
    for q in names:
        assert q.rsplit(".", 1)[-1].startswith("_"), q
        assert q.rsplit(".", 1)[-1].lstrip("_") not in exercises, q


def test_the_sandbox_zygote_holds_no_reference_code(zyg, catalogue):
    """The memory every sandbox starts from: not one switched-off function's code or source."""
    needles = Needles(catalogue.needles(reflib.stub_build_disabled(), set(), set()))
    assert len(needles) > 1000
    hits, read = scan(zyg.sandbox_proc.pid, needles)
    hits = catalogue.evidence(hits)
    assert read > 50 * 2**20
    assert hits == [], hits[:10]
    # the positive control: the trusted zygote (real course_lib, the judge's side) holds them
    real, _ = scan(zyg.proc.pid, needles)
    assert len({h.label.split(":")[0] for h in real}) > 100


def _cells(assignment: str) -> list[JobCell]:
    master = nbs.read_source(REPO_ROOT / "solutions" / assignment / f"{assignment}.py")
    cells = []
    for c in view(master).code():
        if c.kind == "locked":
            cells.append(JobCell(c.index, c.source, "setup", 1))
    last = max(c.index for c in cells) + 1
    cells.append(JobCell(last, SCANNER, "student", 1))
    return cells


def _job(zyg, cells: list[JobCell], scratch) -> JudgeJob:
    return JudgeJob(
        setup_cells=(),
        student_cells=tuple(cells),
        test_cells=(),
        limits=sandbox.Limits(),
        zygote=zyg.path,
        files=None,
        scratch=str(scratch),
        cell_timeout=60,
    )


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_no_reference_code_in_any_sandbox(zyg, catalogue, assignment, tmp_path):
    master = nbs.read_source(REPO_ROOT / "solutions" / assignment / f"{assignment}.py")
    allow = worker._allow_lists(master)
    cells = _cells(assignment)
    setup_lines = {ln.strip() for c in cells for ln in c.source.splitlines()}
    job = _job(zyg, cells, tmp_path)
    plans = {e: reflib.plan(e, a) for e, a in allow.items()}
    backend = trusted.RemoteBackend(job, plans)
    report = {}
    for exercise, plan in plans.items():
        copy = reflib.filtered_course_lib(plan.disabled) / "course_lib"
        lines, codes = _folder_texts_and_codes(copy)
        found = catalogue.needles(plan.disabled, lines | setup_lines, codes)
        needles = Needles(found)
        ex = backend.use(exercise)
        assert ex.run(cells[-1].index + 1), ex.deaths
        (python,) = calls._children(ex.child.pid) or [ex.child.pid]
        started = time.perf_counter()
        outside, read = scan(python, needles, exclusive=True)
        outside = catalogue.evidence(outside)
        outside_s = time.perf_counter() - started
        scan_fn = backend.resolve(["_kit_scan"])["_kit_scan"]
        code_hex = sorted(n.hex() for n, label in found.items() if label.startswith("bytecode"))
        text = sorted(n.decode() for n, label in found.items() if label.startswith("source"))
        started = time.perf_counter()
        inside = backend.direct_call(scan_fn, (code_hex, text, REAL), {})
        inside_s = time.perf_counter() - started
        ex.close()
        report[exercise] = {
            "needles": len(found),
            "read_mb": round(read / 2**20, 1),
            "seconds": {"outside": round(outside_s, 2), "inside": round(inside_s, 2)},  # a record
            "outside": [h.label for h in outside][:5],
            "inside": inside[:5],
        }
        assert len(found) > 50, (exercise, len(found))
    out = Path(tempfile.gettempdir()) / f"reference-memory-{assignment}.json"
    out.write_text(json.dumps(report, indent=1))
    bad = {e: r for e, r in report.items() if r["outside"] or r["inside"]}
    assert not bad, json.dumps(bad, indent=1)


def test_the_scanner_finds_reference_code_where_it_is(zyg, catalogue, tmp_path):
    """Positive control: in a sandbox that *allows* value iteration, its code is found."""
    q = "course_lib.mdp.value_iteration"
    plan = reflib.plan("control", [q])
    others = reflib.plan("other", [])
    found = catalogue.needles([q], set(), set())
    assert found
    job = _job(zyg, _cells("m1_mdp_irl"), tmp_path)
    backend = trusted.RemoteBackend(job, {"control": plan, "other": others})
    for exercise, expect in (("control", True), ("other", False)):
        ex = backend.use(exercise)
        assert ex.run(job.student_cells[-1].index + 1)
        (python,) = calls._children(ex.child.pid) or [ex.child.pid]
        hits, _ = scan(python, Needles(found), exclusive=False)
        hits = catalogue.evidence(hits)
        fn = backend.resolve(["_kit_scan"])["_kit_scan"]
        code_hex = [n.hex() for n, label in found.items() if label.startswith("bytecode")]
        inside = backend.direct_call(fn, (code_hex, [], REAL), {})
        ex.close()
        assert bool(hits) == expect, (exercise, hits[:3])
        assert bool(inside) == expect, (exercise, inside[:3])
    assert inspect.getsource(reflib.restore_in_memory)
    assert os.path.isdir(reflib.stub_build())


PLANTED = textwrap.dedent(
    """
    def planted_function(pairs, scale):
        total = 0
        for weight, value in pairs:
            if weight > scale:
                total += weight * value - scale
            else:
                total -= value // (scale + 1)
        return [total, scale, len(pairs)]


    def planted_code(rows, key):
        out = {}
        while rows:
            row = rows.pop()
            out.setdefault(row[key], []).append(row)
            if len(out) > key:
                break
        return sorted(out.items())[::-1]


    def planted_bytes(a, b, c):
        return {a: [b, c, a * b], b: (c, a, b - c), c: {a, b, c}}


    def planted_bytearray(n):
        with open(n) as fh:
            return [line.split()[::2] for line in fh if not line.startswith("#")]
    """
)
PLANTED_LINE = "planted_total = sum(weight * value for weight, value in pairs)"


def test_the_inside_scan_finds_each_kind_of_needle(zyg, tmp_path):
    """Positive control of the bulk inside search (and of the outside search of a sandbox's
    own pages): one needle of each kind planted in a sandbox, each found where it is."""
    namespace: dict = {}
    exec(compile(PLANTED, "<planted>", "exec"), namespace)
    bytecode = {
        name: namespace[name].__code__.co_code
        for name in ("planted_function", "planted_code", "planted_bytes", "planted_bytearray")
    }
    assert all(len(c) >= MIN_CODE for c in bytecode.values()), bytecode
    assert len(set(bytecode.values())) == 4
    cells = _cells("m1_mdp_irl")
    cells.append(JobCell(cells[-1].index + 1, PLANT, "student", 1))
    job = _job(zyg, cells, tmp_path)
    plans = {e: reflib.plan(e, []) for e in ("clean", "planted")}
    backend = trusted.RemoteBackend(job, plans)
    needles = {c: f"bytecode of {name}" for name, c in bytecode.items()}
    needles[PLANTED_LINE.encode()] = "source: the planted line"
    code_hex = sorted(c.hex() for c in bytecode.values())
    args = (
        PLANTED,
        PLANTED_LINE[::-1],
        bytecode["planted_bytes"].hex(),
        bytecode["planted_bytearray"].hex(),
    )

    # the same sandbox without the plant: none of the needles is anywhere
    ex = backend.use("clean")
    assert ex.run(cells[-1].index + 1), ex.deaths
    (python,) = calls._children(ex.child.pid) or [ex.child.pid]
    assert scan(python, Needles(needles), exclusive=True)[0] == []
    fn = backend.resolve(["_kit_scan"])["_kit_scan"]
    assert backend.direct_call(fn, (code_hex, [PLANTED_LINE], REAL), {}) == []
    ex.close()

    ex = backend.use("planted")
    assert ex.run(cells[-1].index + 1), ex.deaths
    (python,) = calls._children(ex.child.pid) or [ex.child.pid]
    plant = backend.resolve(["_kit_plant"])["_kit_plant"]
    assert backend.direct_call(plant, args, {}) == [
        "bytearray",
        "bytes",
        "code",
        "function",
        "text",
    ]
    outside, _ = scan(python, Needles(needles), exclusive=True)  # before the inside scan
    fn = backend.resolve(["_kit_scan"])["_kit_scan"]
    inside = backend.direct_call(fn, (code_hex, [PLANTED_LINE], REAL), {})
    ex.close()
    assert {h.label for h in outside} == set(needles.values()), outside
    inside = {tuple(h) for h in inside}
    assert ("gc: function", "planted_function") in inside, inside
    assert ("gc: code", "planted_code") in inside, inside
    assert ("gc: str", PLANTED_LINE) in inside, inside
    assert ("gc: bytes", len(bytecode["planted_bytes"])) in inside, inside
    assert ("gc: bytearray", len(bytecode["planted_bytearray"])) in inside, inside
