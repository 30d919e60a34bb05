"""Catalogue QA on the grading path: mutants and variants graded in rounds by ``worker.grade_one``.

Every entry of an assignment's catalogue (:mod:`autograder.qa.mutants`) is a
claim about the grader:

* a **mutant** (a plausible mistake in one solution cell) loses points in
  its own exercise (``Mutant.loses``) and keeps full marks in every other one;
* a **variant** (a correct solution written differently) gets full marks everywhere;
* the **reference** submission gets full marks and the **blank** release 0.

The claims are checked on the path that grades students: the sandboxed,
judged :func:`autograder.grading.worker.grade_one`. To make that affordable, entries of
*different* exercises are graded together, one notebook per **round**
(:func:`plan_rounds`); a round holds at most one entry per solution cell.

Why a round proves each entry's claim
-------------------------------------
The judge grades each exercise in a sandbox process of its own, which runs
the setup cell and the student's cells up to that exercise's test cells and
then answers the judge's calls of the student's functions. Cells can therefore
influence another exercise's grade only through the names they bind at the
top level (or through top-level side effects), and only when those names are
read by the code that runs for that exercise. :func:`plan_rounds` admits two
entries to the same round only if neither can reach the other's exercises by
names, computed statically over the reference *and* the round's code
(:func:`reach`): an entry's changed top-level names (:func:`changed_names`)
must not be read by the test cells of, or by any code reachable from, an
exercise that another entry of the round targets. An entry whose cell does
more than define functions, import and assign constants at the top level
(or that reads names dynamically: ``globals()``, ``eval``, ``sys.modules``
...) is graded alone.

With no name channel, each exercise's score in a round equals its score when
the entry of that exercise (or the reference, if none) is graded alone. What
the sandboxes share besides names is checked on the round's result: no
sandbox ended or hung (those cells would be skipped in later exercises), and
the round stayed well inside the submission's wall-clock limit
(:data:`HEADROOM`). The round's verdict (:func:`judge_round`) then requires
every targeted exercise to lose points (mutants) or keep full marks
(variants), and every exercise no entry targets to keep full marks. If
anything is off, the round is **split**: each entry is graded alone, and that
grading decides its verdict. An entry graded alone is judged exactly as the
per-entry check always was.

Exercises a round leaves out
----------------------------
A round need not grade an exercise that no entry targets when the round
provably cannot change its score (:func:`round_exercises`, the round's
``exercises``; graded with ``SubmissionTask.exercises``, whose other test
cells the judge does not run and the worker scores as not graded). By the
argument above, such an exercise's score can differ from the reference's only
through names, so it is left out when

* no entry's changed names are in its :func:`reach` (over the reference and
  the round's code), and no entry has top-level effects or imports a module
  the reference cell does not (an import runs that module's code);
* the exercises that are graded need nothing of its test cells: the judge runs
  every test cell in one namespace, so a test cell that reads a name before
  its own cell binds it may read what an earlier exercise's test cells bound or
  changed (:func:`judge_needs`, :attr:`Master.needs`); those exercises are
  graded too (a closure), as is every exercise if a test draws from a global
  random state;
* at run time, no entry's cell raised at the top level (which would leave the
  rest of its names unbound, unseen by :func:`changed_names`): else the round
  is split.

Its score is then the reference's, whose full marks the reference check
(:func:`qa_checks`, ``test_reference_gets_full_marks``) establishes on the
same grading path. A round of one entry leaves exercises out in the same way
(:data:`LEAVE_OUT_IN_ONE_ENTRY_ROUNDS`, on); every entry graded alone after a
split still grades every exercise. What this no longer shows by grading is
that the left-out exercises keep full marks in this notebook: it rests on the
static analysis (names, test-cell dependencies) and the reference check. A
test cell that changes a shared object through a trusted function it calls
(not through an assignment, a method call or an argument of its own, which
:func:`judge_needs` counts) would not be seen.

Entry points: :func:`run_qa` (``course-kit qa``, a worker pool or in this
process) and :func:`check_round` (one round in this process; the test suite).
"""

from __future__ import annotations

import ast
import builtins
import os
import re
import symtable
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import nbformat

from autograder.grading.worker import Limits, SubmissionResult, SubmissionTask
from autograder.notebook import notebooks as nbs
from autograder.paths import REPO_ROOT, Layout
from autograder.qa.mutants import Mutant, read_catalogue, solution_code, submission_with
from autograder.qa.mutants import read_master as read_master_source
from autograder.reporting.report import by_exercise

#: A round may take this many times a submission's wall-clock budget (it grades several
#: wrong exercises, each slower than the reference) ...
ROUND_WALL_FACTOR = 3.0
#: ... but must finish within this fraction of it: then no exercise of the round ran
#: short of the budget all its exercises share (else: split).
HEADROOM = 0.6

#: Notes of :func:`autograder.grading.worker.grade_one` that mean the exercises shared a fate
#: (a cell that ended or hung a sandbox is skipped in later exercises): split.
SHARED_FATE_NOTES = ("the sandbox ended", "skipped in later runs")

#: Names whose use means a cell can read or change any name: such code reaches everything.
DYNAMIC_NAMES = frozenset(
    {
        "globals",
        "vars",
        "locals",
        "eval",
        "exec",
        "compile",
        "__import__",
        "get_ipython",
        "__builtins__",
        "builtins",
        "importlib",
        "inspect",
        "__main__",
        "setattr",
        "delattr",
        "gc",
    }
)
#: Attributes of ``sys`` that reach other modules' or frames' names.
DYNAMIC_SYS = frozenset({"modules", "_getframe", "settrace", "setprofile"})
_EVERYTHING = "*"

KINDS = ("reference", "blank", "mutant", "variant", "operator")
#: Kinds that must lose points where they are targeted (``operator``: :mod:`.opmutate`).
LOSING = frozenset({"mutant", "operator"})

#: Whether a round of one entry may leave out exercises too (:func:`round_exercises`). On:
#: the argument is the same as for a round of several entries (its names reach no left-out
#: exercise); the catalogues' long tails are one-entry rounds (M6 has ten), so this cuts
#: the exercise gradings of the seven catalogues from 829 to 540. An entry graded alone
#: after a split is still graded on every exercise, as the per-entry check always was.
LEAVE_OUT_IN_ONE_ENTRY_ROUNDS = True

#: The limits of a student's submission (rounds are graded under the same).
DEFAULT_LIMITS = Limits()


# --------------------------------------------------------------------------- #
# what is checked                                                             #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Check:
    """One claim: ``kind`` is ``"mutant"``, ``"variant"``, ``"reference"`` or ``"blank"``.

    ``entry`` is the catalogue entry (``None`` for the reference and the blank release).
    """

    assignment: str
    kind: str
    entry: Mutant | None = None

    @property
    def name(self) -> str:
        return self.entry.name if self.entry is not None else self.kind

    @property
    def mutant(self) -> Mutant:
        """``entry`` of a mutant or a variant (rounds hold only those)."""
        if self.entry is None:
            raise ValueError(f"the {self.kind} check has no catalogue entry")
        return self.entry

    def targets(self) -> frozenset[str]:
        """Exercises whose score this entry is expected to change (or, for a variant, own)."""
        if self.entry is None:
            return frozenset()
        return frozenset({nbs.exercise_of(self.entry.cell), *self.entry.loses})


@dataclass(frozen=True)
class Round:
    """Entries graded together in one notebook (at most one per solution cell)."""

    assignment: str
    index: int
    checks: tuple[Check, ...]
    #: the exercises the round grades (:func:`round_exercises`); ``None``: every one
    exercises: frozenset[str] | None = None

    @property
    def name(self) -> str:
        return f"{self.assignment}:round{self.index}"


@dataclass(frozen=True)
class Verdict:
    """The outcome of one check.

    Attributes:
        check: what was claimed.
        problems: why the claim does not hold (empty: it holds).
        decided_by: ``"round 3 (7 entries)"``, ``"alone"`` or ``"alone (round 3 split: ...)"``.
        points / maxima: per autograded exercise, of the grading that decided.
        seconds: wall time of that grading.
    """

    check: Check
    problems: tuple[str, ...]
    decided_by: str
    points: dict[str, float] = field(default_factory=dict)
    maxima: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.problems


# --------------------------------------------------------------------------- #
# names: who can reach whom                                                   #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class CellNames:
    """The names of one cell's code.

    Attributes:
        bound: top-level name -> the dumped statements that bind it (``def``,
            ``class``, ``import``, assignment, or a function's ``global``).
        loaded: every name read anywhere in the cell (``"*"``: possibly any name).
        effects: why running the cell at the top level may do more than bind
            names (empty for plain definitions).
    """

    bound: dict[str, tuple[str, ...]]
    loaded: frozenset[str]
    effects: tuple[str, ...]


def _has_call(node: ast.AST) -> bool:
    return any(
        isinstance(n, ast.Call | ast.Await | ast.Yield | ast.YieldFrom | ast.NamedExpr)
        for n in ast.walk(node)
    )


def cell_names(code: str, setup_bindings: frozenset[str] = frozenset()) -> CellNames:
    """Analyse a cell: top-level bindings, names read, top-level effects.

    ``setup_bindings`` are dumped import statements of the setup cell: a cell
    repeating one of them rebinds the name to the same module object, which
    changes nothing, so it is not counted as binding it.
    """
    try:
        tree = ast.parse(code)
    except SyntaxError:  # binds nothing, reads nothing: the cell fails on its own
        return CellNames({}, frozenset(), ())
    bound: dict[str, list[str]] = {}
    effects: list[str] = []

    def bind(name: str, stmt: ast.AST) -> None:
        bound.setdefault(name, []).append(ast.dump(stmt))

    for stmt in tree.body:
        if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            heads = [*stmt.decorator_list]
            if not isinstance(stmt, ast.ClassDef):
                heads += [*stmt.args.defaults, *[d for d in stmt.args.kw_defaults if d]]
            else:
                heads += [*stmt.bases, *[k.value for k in stmt.keywords]]
            if any(_has_call(h) for h in heads):
                effects.append(f"runs code when defining {stmt.name}")
            bind(stmt.name, stmt)
            for node in ast.walk(stmt):
                if isinstance(node, ast.Global):
                    for name in node.names:
                        bind(name, stmt)
        elif isinstance(stmt, ast.Import | ast.ImportFrom):
            for alias in stmt.names:
                one = type(stmt)(**{**stmt.__dict__, "names": [alias]})
                dumped = ast.dump(one)
                if dumped not in setup_bindings:
                    name = alias.asname or alias.name.split(".")[0]
                    if name == "*":
                        effects.append("star import")
                    bound.setdefault(name, []).append(dumped)
        elif isinstance(stmt, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
            names = [n for t in targets for n in ast.walk(t)]
            if not all(
                isinstance(n, ast.Name | ast.Tuple | ast.List | ast.Store | ast.Starred)
                for n in names
            ):
                effects.append(f"assigns to an attribute or item at line {stmt.lineno}")
            if stmt.value is not None and _has_call(stmt.value):
                effects.append(f"calls code at the top level (line {stmt.lineno})")
            for n in names:
                if isinstance(n, ast.Name):
                    bind(n.id, stmt)
        elif isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            continue  # a docstring or a bare constant
        elif isinstance(stmt, ast.Pass):
            continue
        else:
            effects.append(
                f"runs a {type(stmt).__name__} statement at the top level (line {stmt.lineno})"
            )
    loaded = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    if loaded & DYNAMIC_NAMES or any(
        isinstance(n, ast.Attribute)
        and isinstance(n.value, ast.Name)
        and n.value.id == "sys"
        and n.attr in DYNAMIC_SYS
        for n in ast.walk(tree)
    ):
        loaded.add(_EVERYTHING)
    return CellNames({k: tuple(v) for k, v in bound.items()}, frozenset(loaded), tuple(effects))


def changed_names(entry: CellNames, reference: CellNames) -> frozenset[str]:
    """Top-level names the entry binds differently from the reference cell it replaces."""
    names = set(entry.bound) | set(reference.bound)
    return frozenset(n for n in names if entry.bound.get(n) != reference.bound.get(n))


@dataclass(frozen=True)
class Master:
    """What the round planner needs of a master copy (see :func:`read_master`).

    Attributes:
        cells: solution cell grade id -> exercise.
        reference: solution cell grade id -> names of the reference code.
        tests: exercise -> names its test cells read.
        substituted: exercise -> names its test cells substitute in every call
            (:func:`substituted`): no channel while that exercise is graded.
        setup_bindings: dumped import statements of the setup cells.
        exercises: autograded exercises in notebook order.
        needs: exercise -> the exercises whose test cells may leave in the judge's
            namespace something its own test cells read (:func:`judge_needs`).
    """

    cells: dict[str, str]
    reference: dict[str, CellNames]
    tests: dict[str, frozenset[str]]
    substituted: dict[str, frozenset[str]]
    setup_bindings: frozenset[str]
    exercises: tuple[str, ...]
    needs: dict[str, frozenset[str]] = field(default_factory=dict)


def _test_cells(nb) -> list[tuple[int, str, ast.Module]]:
    """``(position, exercise, tree)`` of the master's test cells, in notebook order."""
    out = []
    for pos, cell in enumerate(nb.cells):
        gid = nbs.grade_id(cell)
        if gid and cell.cell_type == "code" and nbs.cell_kind(cell) == "test":
            source = cell.source.replace("### BEGIN HIDDEN TESTS", "").replace(
                "### END HIDDEN TESTS", ""
            )
            try:
                tree = ast.parse(source)
            except SyntaxError:
                tree = ast.parse(f"{_EVERYTHING_NAME}")
            out.append((pos, nbs.exercise_of(gid), tree))
    return out


_EVERYTHING_NAME = "__course_kit_unparsable_test__"


def substituted(trees: list[ast.Module], bound: set[str]) -> frozenset[str]:
    """Names that every call of the student's code in these test cells substitutes.

    ``report.call(fn, ..., substitute={"value_iteration": ...})`` replaces those
    names in the student's namespace during the call (:meth:`course_lib.grading.Report.call`),
    so while this exercise is graded they never reach the student's cells. A
    call without ``substitute=`` (or one that cannot be read statically) or a
    direct call of a student's name substitutes nothing.
    """
    dicts: dict[str, frozenset[str]] = {}
    for tree in trees:
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Assign)
                and isinstance(node.value, ast.Dict)
                and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name)
            ):
                literal = [
                    k.value
                    for k in node.value.keys
                    if isinstance(k, ast.Constant) and isinstance(k.value, str)
                ]
                if len(literal) == len(node.value.keys):
                    dicts[node.targets[0].id] = frozenset(literal)
    common: frozenset[str] | None = None
    for tree in trees:
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            if isinstance(node.func, ast.Name) and node.func.id not in bound:
                return frozenset()  # calls a student's name directly
            if not (isinstance(node.func, ast.Attribute) and node.func.attr == "call"):
                continue
            keys: frozenset[str] = frozenset()
            for kw in node.keywords:
                if kw.arg == "substitute":
                    if isinstance(kw.value, ast.Name):
                        keys = dicts.get(kw.value.id, frozenset())
                    elif isinstance(kw.value, ast.Dict):
                        constants = [k for k in kw.value.keys if isinstance(k, ast.Constant)]
                        if len(constants) == len(kw.value.keys):  # no ``**mapping`` in it
                            # (a key that is not a string names nothing)
                            keys = frozenset(k.value for k in constants if isinstance(k.value, str))
            common = keys if common is None else common & keys
    return common or frozenset()


# --------------------------------------------------------------------------- #
# the judge's namespace: test cells of one exercise read by another's         #
# --------------------------------------------------------------------------- #
#: ``numpy.random`` / ``random`` attributes that make a generator of their own (no global state).
RNG_CONSTRUCTORS = frozenset(
    {
        "default_rng",
        "Generator",
        "RandomState",
        "SeedSequence",
        "BitGenerator",
        "PCG64",
        "PCG64DXSM",
        "MT19937",
        "Philox",
        "SFC64",
        "Random",
    }
)


def _symbols(stmt: ast.stmt, keep) -> set[str] | None:
    """Names of the symbols ``keep(symbol, top_level)`` selects in a statement's scopes (its
    own and every nested one); ``None`` if it does not compile on its own."""
    try:
        table = symtable.symtable(ast.unparse(stmt), "<test>", "exec")
    except SyntaxError:
        return None
    out: set[str] = set()

    def walk(t: symtable.SymbolTable, top: bool) -> None:
        out.update(sym.get_name() for sym in t.get_symbols() if keep(sym, top))
        for child in t.get_children():
            walk(child, False)

    walk(table, True)
    return out


def _global_reads(stmt: ast.stmt) -> set[str]:
    """Global names a top-level statement may read (in any nested scope too)."""
    out = _symbols(stmt, lambda sym, top: sym.is_referenced() and (top or sym.is_global()))
    if out is None:
        return {_EVERYTHING}
    if out & DYNAMIC_NAMES:
        out.add(_EVERYTHING)
    return out


def _definitely_bound(stmt: ast.stmt) -> set[str]:
    """Names a top-level statement binds whenever it completes (not in a branch or loop)."""
    if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
        return {stmt.name}
    if isinstance(stmt, ast.Import | ast.ImportFrom):
        return {a.asname or a.name.split(".")[0] for a in stmt.names if a.name != "*"}
    if isinstance(stmt, ast.Assign):
        targets = stmt.targets
    elif isinstance(stmt, ast.AnnAssign | ast.AugAssign) and stmt.value is not None:
        targets = [stmt.target]
    else:
        return set()
    names: set[str] = set()
    todo = list(targets)
    while todo:
        t = todo.pop()
        if isinstance(t, ast.Name):
            names.add(t.id)
        elif isinstance(t, ast.Tuple | ast.List):
            todo += t.elts
        elif isinstance(t, ast.Starred):
            todo.append(t.value)
    return names


def _target_names(target: ast.expr) -> set[str]:
    return {n.id for n in ast.walk(target) if isinstance(n, ast.Name)}


def _outside_reads(stmts: list[ast.stmt], bound: set[str]) -> set[str]:
    """Globals these statements may read before they bind them (``bound``: bound before them).

    Flow-sensitive where the order is certain: a statement's unconditional
    bindings (:func:`_definitely_bound`) count for the statements after it, a
    loop's or a ``with``'s target inside its body, an ``except ... as e`` in its
    handler; bindings in a branch, loop or ``try`` body count only inside it.
    """
    bound = set(bound)
    out: set[str] = set()

    def expr_reads(e: ast.expr | None) -> set[str]:
        return set() if e is None else _global_reads(ast.Expr(e)) - bound

    for st in stmts:
        if isinstance(st, ast.For | ast.AsyncFor):
            out |= expr_reads(st.iter)
            out |= _outside_reads(st.body, bound | _target_names(st.target))
            out |= _outside_reads(st.orelse, bound)
        elif isinstance(st, ast.While | ast.If):
            out |= expr_reads(st.test)
            out |= _outside_reads(st.body, bound) | _outside_reads(st.orelse, bound)
        elif isinstance(st, ast.With | ast.AsyncWith):
            inner = set(bound)
            for item in st.items:
                out |= expr_reads(item.context_expr)
                if item.optional_vars is not None:
                    inner |= _target_names(item.optional_vars)
            out |= _outside_reads(st.body, inner)
        elif isinstance(st, ast.Try | ast.TryStar):
            out |= _outside_reads(st.body, bound) | _outside_reads(st.finalbody, bound)
            out |= _outside_reads(st.orelse, bound)
            for h in st.handlers:
                out |= expr_reads(h.type)
                out |= _outside_reads(h.body, bound | ({h.name} if h.name else set()))
        else:
            out |= _global_reads(st) - bound
            bound |= _definitely_bound(st)
    return out


_BUILTINS = frozenset(dir(builtins))


def _written(stmt: ast.stmt, modules: frozenset[str]) -> set[str]:
    """Names whose value a top-level statement may bind or change in the judge's namespace.

    Its top-level bindings (in branches and loops too), the globals its functions
    assign, the objects it assigns into (``x.a = ...``, ``x[i] = ...``), calls a
    method of, or passes to a call (which may change them in place); modules
    count only when assigned into.
    """
    out = _symbols(
        stmt,
        lambda sym, top: (
            (top and (sym.is_assigned() or sym.is_imported()))
            or (sym.is_declared_global() and sym.is_assigned())
        ),
    )
    if out is None:
        return {_EVERYTHING}
    for node in ast.walk(stmt):
        if isinstance(node, ast.Attribute | ast.Subscript) and not isinstance(node.ctx, ast.Load):
            base = node.value
            while isinstance(base, ast.Attribute | ast.Subscript):
                base = base.value
            if isinstance(base, ast.Name):
                out.add(base.id)
        elif isinstance(node, ast.Call):
            used = [*node.args, *(k.value for k in node.keywords)]
            if isinstance(node.func, ast.Attribute):
                used.append(node.func.value)
            for u in used:
                u = u.value if isinstance(u, ast.Starred) else u
                if isinstance(u, ast.Name) and u.id not in modules and u.id not in _BUILTINS:
                    out.add(u.id)
    return out


def _global_rng(tree: ast.Module) -> bool:
    """Whether test code draws from a global random state (``np.random.rand``, ``random``)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr not in RNG_CONSTRUCTORS:
            v = node.value
            if (isinstance(v, ast.Attribute) and v.attr == "random") or (
                isinstance(v, ast.Name) and v.id == "random"
            ):
                return True
        if isinstance(node, ast.ImportFrom) and node.module in ("random", "numpy.random"):
            if any(a.name not in RNG_CONSTRUCTORS for a in node.names):
                return True
    return False


def judge_needs(
    cells: list[tuple[int, str, ast.Module]],
    modules: frozenset[str] = frozenset(),
    setup_bindings: frozenset[str] = frozenset(),
    stateful_setup: bool = False,
) -> dict[str, frozenset[str]]:
    """Exercise -> the exercises whose test cells its own test cells may depend on.

    The judge runs every test cell in one namespace, in notebook order. A test
    cell of ``Y`` may read a value left by a test cell of an earlier exercise
    ``X``: a name it reads before its own cell binds it (:func:`_outside_reads`;
    only bindings earlier in the *same* cell count, as a cell that fails leaves
    the rest unbound), which ``X``'s cells may bind or change (:func:`_written`).
    A cell drawing from a global random state needs every earlier exercise.

    Args:
        cells: ``(position, exercise, tree)`` of the test cells.
        modules: names the setup cells import (calling them, or passing them to a
            call, does not change them).
        setup_bindings: dumped import statements of the setup cells (a test cell
            repeating one rebinds the name to the same object: no change).
        stateful_setup: a setup cell defines a function that assigns a global (a test
            calling it changes what later tests read): every exercise needs every
            earlier one.
    """
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    reads: dict[str, set[str]] = {}
    writes: dict[str, set[str]] = {}
    rng: set[str] = set()
    for pos, ex, tree in cells:
        first.setdefault(ex, pos)
        last[ex] = pos
        reads.setdefault(ex, set()).update(_outside_reads(tree.body, set()))
        for stmt in tree.body:
            if isinstance(stmt, ast.Import | ast.ImportFrom) and all(
                ast.dump(type(stmt)(**{**stmt.__dict__, "names": [a]})) in setup_bindings
                for a in stmt.names
            ):
                continue
            writes.setdefault(ex, set()).update(_written(stmt, modules))
        if _global_rng(tree):
            rng.add(ex)
    needs: dict[str, frozenset[str]] = {}
    for y in first:
        earlier = [x for x in first if x != y and first[x] < last[y]]
        needs[y] = frozenset(
            x
            for x in earlier
            if stateful_setup
            or y in rng
            or _EVERYTHING in reads[y]
            or _EVERYTHING in writes[x]
            or reads[y] & writes[x]
        )
    return needs


def read_master(assignment: str, root: str | Path = REPO_ROOT) -> Master:
    """Parse the master copy of ``assignment`` for :func:`plan_rounds`."""
    nb = read_master_source(Layout(root).master(assignment))
    setup: set[str] = set()
    bound: set[str] = set(dir(builtins))
    modules: set[str] = set()
    stateful = False
    for cell in nb.cells:
        if cell.cell_type == "code" and nbs.cell_kind(cell) == "locked":
            try:
                tree = ast.parse(cell.source)
            except SyntaxError:
                continue
            stateful = stateful or any(isinstance(n, ast.Global) for n in ast.walk(tree))
            bound |= {
                n.id
                for n in ast.walk(tree)
                if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)
            }
            for stmt in tree.body:
                if isinstance(stmt, ast.Import | ast.ImportFrom):
                    setup |= {
                        ast.dump(type(stmt)(**{**stmt.__dict__, "names": [a]})) for a in stmt.names
                    }
                    bound |= {a.asname or a.name.split(".")[0] for a in stmt.names}
                    modules |= {a.asname or a.name.split(".")[0] for a in stmt.names}
    setup_bindings = frozenset(setup)
    test_cells = _test_cells(nb)
    trees: dict[str, list[ast.Module]] = {}
    for _, ex, tree in test_cells:
        trees.setdefault(ex, []).append(tree)
    for tree_list in trees.values():
        for tree in tree_list:
            for node in ast.walk(tree):
                if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                    bound.add(node.id)
                elif isinstance(node, ast.FunctionDef | ast.ClassDef):
                    bound.add(node.name)
    cells, reference = {}, {}
    for cell in nb.cells:
        gid = nbs.grade_id(cell)
        if cell.cell_type == "code" and gid is not None and nbs.cell_kind(cell) == "answer":
            cells[gid] = nbs.exercise_of(gid)
            reference[gid] = cell_names(solution_code(cell.source), setup_bindings)
    tests, subs = {}, {}
    for ex, tree_list in trees.items():
        read = {n.id for t in tree_list for n in ast.walk(t) if isinstance(n, ast.Name)}
        if _EVERYTHING_NAME in read:
            read.add(_EVERYTHING)
        tests[ex] = frozenset(read)
        subs[ex] = substituted(tree_list, bound)
    needs = judge_needs(test_cells, frozenset(modules), setup_bindings, stateful)
    return Master(cells, reference, tests, subs, setup_bindings, tuple(tests), needs)


def reach(master: Master, exercise: str, code: dict[str, CellNames]) -> frozenset[str]:
    """Names that grading ``exercise`` may read: its tests' names, closed over the cells.

    ``code`` maps solution cells to the round's code for them; every cell's
    reference code counts as well, so the result holds for the round and for
    each of its entries graded alone.
    """
    versions = [(gid, names) for gid, names in master.reference.items()]
    versions += list(code.items())
    cut = master.substituted.get(exercise, frozenset())
    wanted = set(master.tests.get(exercise, ()))
    for gid, names in versions:
        if master.cells.get(gid) == exercise:
            wanted |= names.loaded
    wanted -= cut
    changed = True
    while changed and _EVERYTHING not in wanted:
        changed = False
        for _, names in versions:
            if (set(names.bound) & wanted) and not (names.loaded - cut) <= wanted:
                wanted |= names.loaded - cut
                changed = True
    return frozenset(wanted)


def _conflict(master: Master, members: list[Check], code: dict[str, CellNames]) -> str | None:
    """Why these checks cannot share a round (``None``: they can)."""
    changed = {}
    for c in members:
        names = code[c.mutant.cell]
        if names.effects:
            return f"{c.name}: {names.effects[0]}"
        changed[c.name] = changed_names(names, master.reference[c.mutant.cell])
    reaches = {ex: reach(master, ex, code) for c in members for ex in c.targets()}
    for a in members:
        for b in members:
            if a is b:
                continue
            for ex in b.targets():
                hit = changed[a.name] & reaches[ex]
                if hit or (changed[a.name] and _EVERYTHING in reaches[ex]):
                    return f"{a.name} changes {sorted(hit) or 'names'} read when grading {ex}"
    return None


def _imports(names: CellNames) -> set[str]:
    return {
        d for ds in names.bound.values() for d in ds if d.startswith(("Import(", "ImportFrom("))
    }


def round_exercises(
    master: Master,
    members: Iterable[Check],
    code: dict[str, CellNames],
    one_entry: bool | None = None,
) -> frozenset[str] | None:
    """The exercises a round must grade; ``None``: every one (see the module docstring).

    An exercise no entry targets is left out when it is provably unaffected by
    the round: no entry's changed names (:func:`changed_names`) are in its
    :func:`reach`, and the test cells of the exercises graded need nothing of its
    test cells in the judge's namespace (:attr:`Master.needs`). A round of one
    entry grades every exercise (it is judged as that entry alone, as the
    per-entry check always was) unless ``one_entry`` (default:
    :data:`LEAVE_OUT_IN_ONE_ENTRY_ROUNDS`), and so does a round with an entry
    whose cell has top-level effects or imports what the reference cell does
    not (an import runs a module's code).
    """
    members = list(members)
    if one_entry is None:
        one_entry = LEAVE_OUT_IN_ONE_ENTRY_ROUNDS
    if len(members) < (1 if one_entry else 2):
        return None
    changed: set[str] = set()
    for c in members:
        names, ref = code[c.mutant.cell], master.reference[c.mutant.cell]
        if names.effects or _imports(names) - _imports(ref):
            return None
        changed |= changed_names(names, ref)
    graded = {ex for c in members for ex in c.targets()}
    for ex in master.exercises:
        if ex not in graded:
            seen = reach(master, ex, code)
            if changed & seen or (changed and _EVERYTHING in seen):
                graded.add(ex)
    todo = list(graded)
    while todo:
        for x in master.needs.get(todo.pop(), frozenset()) - graded:
            graded.add(x)
            todo.append(x)
    if set(master.exercises) <= graded:
        return None
    return frozenset(graded)


def plan_rounds(
    assignment: str,
    root: str | Path = REPO_ROOT,
    kinds: Iterable[str] = ("mutant", "variant"),
    entries: list[Check] | None = None,
) -> list[Round]:
    """Group the catalogue's mutants and variants into rounds (first fit, catalogue order).

    A check joins the first round where its cell is free, its targeted
    exercises are disjoint from the others', and no name channel connects it
    with them (:func:`_conflict`); otherwise it opens a new round. The
    reference and the blank release are not in rounds (see :func:`qa_checks`).
    """
    master = read_master(assignment, root)
    if entries is None:
        cat = read_catalogue(assignment, root)
        entries = [Check(assignment, "mutant", m) for m in cat.mutants if "mutant" in kinds]
        entries += [Check(assignment, "variant", v) for v in cat.variants if "variant" in kinds]
    rounds: list[list[Check]] = []
    codes: list[dict[str, CellNames]] = []
    for check in entries:
        names = cell_names(check.mutant.code, master.setup_bindings)
        if check.mutant.cell not in master.reference:
            raise KeyError(f"{check.name}: no solution cell '{check.mutant.cell}' in the master")
        placed = False
        for members, code in zip(rounds, codes, strict=True):
            if check.mutant.cell in code or any(check.targets() & m.targets() for m in members):
                continue
            trial = {**code, check.mutant.cell: names}
            if _conflict(master, [*members, check], trial) is None:
                members.append(check)
                code[check.mutant.cell] = names
                placed = True
                break
        if not placed:
            rounds.append([check])
            codes.append({check.mutant.cell: names})
    return [
        Round(assignment, i, tuple(r), round_exercises(master, r, code))
        for i, (r, code) in enumerate(zip(rounds, codes, strict=True))
    ]


# --------------------------------------------------------------------------- #
# verdicts                                                                    #
# --------------------------------------------------------------------------- #
def _scores(result: SubmissionResult) -> tuple[dict[str, float], dict[str, float]]:
    got, top = by_exercise(result.cells, autograded_only=True)  # written answers wait for a TA
    return {e: float(v or 0.0) for e, v in got.items()}, top


def _why(result: SubmissionResult, exercise: str) -> str:
    """The first failure line the student would read about ``exercise`` (for problems)."""
    for gid, lines in (result.messages or {}).items():
        if nbs.exercise_of(gid) == exercise and lines:
            return f" [{gid}: {lines[0][:300]}]"
    return ""


_KNOWN = re.compile(r"\[known mistake: ([^\]]+)\]")


def diagnosis_problems(
    check: Check, result: SubmissionResult, root: Path | None = None
) -> list[str]:
    """A catalogue mutant must be diagnosed as itself (or a listed twin) in its hidden cells.

    Read from the messages the student gets (the ``Diagnosis:`` line of each targeted
    exercise's hidden cell); exercises whose mutants return nothing to compare (multiple
    choice) and mutants that fail no hidden case are not checked.
    """
    if check.kind != "mutant" or check.entry is None or not result.graded:
        return []
    from autograder.qa import fingerprints

    table = fingerprints.load(check.assignment, root or REPO_ROOT)
    if check.entry.name in fingerprints.undiagnosed(check.assignment, root or REPO_ROOT):
        return []
    problems = []
    for ex in check.targets():
        if not table.get(ex, {}).get("reference"):
            continue  # its tests record no outputs (no grading.Report): nothing to diagnose by
        m = table[ex].get("mutants", {}).get(check.entry.name)
        if m is None:
            problems.append(f"{check.name}: no fingerprint in '{ex}' (rebuild the table)")
            continue
        if not fingerprints.comparable(table[ex], check.entry.name):
            continue  # fails no hidden case, or only by raising: the message says what happened
        lines = [
            ln for ln in result.messages.get(f"{ex}__hidden", []) if ln.startswith("Diagnosis:")
        ]
        names = set(_KNOWN.findall(lines[0])) if lines else set()
        if check.entry.name not in names:
            said = lines[0][:300] if lines else "no diagnosis"
            problems.append(f"{check.name} is not diagnosed as itself in {ex}__hidden: {said}")
    return problems


def judge_alone(check: Check, result: SubmissionResult, root: Path | None = None) -> list[str]:
    """Problems of one check graded on its own (empty: the claim holds)."""
    who = f"{check.name}" + (f" ({check.entry.description})" if check.entry else "")
    if not result.graded:
        return [f"{who} failed to grade: {result.reason}"]
    got, top = _scores(result)
    problems = diagnosis_problems(check, result, root)
    if check.kind == "blank":
        earned = {e: got[e] for e in top if got[e] > 0}
        if earned:
            problems.append(f"the blank release earns points: {earned}")
        return problems
    targets = check.targets() if check.kind in LOSING else frozenset()
    for ex in sorted(set(targets) - set(top)):
        problems.append(f"{who}: unknown exercise '{ex}' in loses")
    for ex in top:
        if ex in targets and got[ex] >= top[ex]:
            problems.append(f"{who} keeps full marks in '{ex}'")
        if ex not in targets and got[ex] < top[ex]:
            what = "loses points" if check.kind in LOSING else "is correct but loses points"
            isolated = ": exercises should be isolated" if check.kind in LOSING else ""
            problems.append(
                f"{who} {what} in '{ex}' ({got[ex]:g}/{top[ex]:g}){isolated}" + _why(result, ex)
            )
    return problems


def _subset_unsound(rnd: Round, result: SubmissionResult, top: dict[str, float]) -> str:
    """Why leaving exercises out of this round proved nothing (``""``: it did not fail).

    Every exercise of ``rnd.exercises`` must have been graded, and no entry's
    cell may have raised at the top level (the names after the failing line
    would be unbound, which :func:`changed_names` does not see).
    """
    missing = sorted(e for e in rnd.exercises or () if e not in top)
    if missing:
        return f"exercises of the round not graded: {', '.join(missing)}"
    cells = {c.mutant.cell for c in rnd.checks}
    try:
        nb = nbformat.reads(result.autograded_ipynb, as_version=4)
    except Exception as exc:  # noqa: BLE001  (no notebook: nothing shows the cells ran)
        return f"the autograded notebook cannot be read ({type(exc).__name__})"
    for cell in nb.cells:
        gid = nbs.grade_id(cell)
        if gid in cells and any(o.get("output_type") == "error" for o in cell.get("outputs", [])):
            return f"the cell {gid} raised at the top level (exercises were left out)"
    return ""


def judge_round(
    rnd: Round, result: SubmissionResult, limits: Limits = DEFAULT_LIMITS, root: Path | None = None
) -> tuple[list[Verdict] | None, str]:
    """The round's verdicts if the round is conclusive, else ``(None, why it must be split)``."""
    if rnd.exercises is not None:  # exercises left out: only a clean grading proves anything
        if not result.graded:
            return None, f"the round failed to grade ({result.reason})"
        shared = [n for n in result.notes if any(s in n for s in SHARED_FATE_NOTES)]
        if shared:
            return None, f"exercises shared a fate: {shared[0]}"
        why = _subset_unsound(rnd, result, _scores(result)[1])
        if why:
            return None, why
    left_out = "" if rnd.exercises is None else f", {len(rnd.exercises)} exercises graded"
    if len(rnd.checks) == 1:
        c = rnd.checks[0]
        got, top = _scores(result) if result.graded else ({}, {})
        where = f"round {rnd.index} (1 entry{left_out})" if left_out else "alone"
        verdict = Verdict(c, tuple(judge_alone(c, result, root)), where, got, top, result.seconds)
        return [verdict], ""
    if not result.graded:
        return None, f"the round failed to grade ({result.reason})"
    shared = [n for n in result.notes if any(s in n for s in SHARED_FATE_NOTES)]
    if shared:
        return None, f"exercises shared a fate: {shared[0]}"
    wall = round_limits(limits).wall_seconds
    if result.seconds > HEADROOM * wall:
        return None, (
            f"the round took {result.seconds:.0f} s, more than {HEADROOM:g} of its {wall:g} s limit"
        )
    got, top = _scores(result)
    targeted = {ex: c for c in rnd.checks for ex in c.targets()}
    for ex in top:
        if ex not in targeted and got[ex] < top[ex]:
            return None, f"'{ex}', which no entry targets, lost points ({got[ex]:g}/{top[ex]:g})"
    verdicts = []
    for c in rnd.checks:
        bad = []
        for ex in c.targets():
            if ex not in top:
                bad.append(f"{c.name}: unknown exercise '{ex}' in loses")
            elif c.kind in LOSING and got[ex] >= top[ex]:
                bad.append(f"keeps full marks in '{ex}'")
            elif c.kind == "variant" and got[ex] < top[ex]:
                bad.append(f"loses points in '{ex}' ({got[ex]:g}/{top[ex]:g})")
        if bad:
            return None, f"{c.name} {bad[0]}"
        verdicts.append(
            Verdict(
                c,
                tuple(diagnosis_problems(c, result, root)),
                f"round {rnd.index} ({len(rnd.checks)} entries{left_out})",
                got,
                top,
                result.seconds,
            )
        )
    return verdicts, ""


# --------------------------------------------------------------------------- #
# running                                                                     #
# --------------------------------------------------------------------------- #
def round_limits(limits: Limits = DEFAULT_LIMITS) -> Limits:
    """A round's limits: a student's, with :data:`ROUND_WALL_FACTOR` times the wall-clock budget."""
    return replace(limits, wall_seconds=limits.wall_seconds * ROUND_WALL_FACTOR)


def qa_checks(assignment: str) -> list[Check]:
    """The two checks graded on their own: the reference and the blank release."""
    return [Check(assignment, "reference"), Check(assignment, "blank")]


def _notebook(check_or_round, root: Path):
    from autograder.qa.mutants import blank_submission, reference_submission

    if isinstance(check_or_round, Round):
        return submission_with(
            check_or_round.assignment, [c.mutant for c in check_or_round.checks], root
        )
    c = check_or_round
    if c.kind == "blank":
        return blank_submission(c.assignment, root)
    if c.kind == "reference":
        return reference_submission(c.assignment, root)
    return submission_with(c.assignment, [c.entry], root)


def _task(item, root: Path, folder: Path, n: int, limits: Limits) -> SubmissionTask:
    assignment = item.assignment
    if isinstance(item, Round):
        limits = round_limits(limits)
    name = item.name.replace(":", "_").replace("/", "_")
    path = folder / f"{n:04d}_{name}"[:80] / f"{assignment}.ipynb"
    nbs.write_notebook(_notebook(item, root), path)
    return SubmissionTask(
        assignment=assignment,
        student=f"qa{n:04d}",
        notebook=path,
        problem=None,
        root=root,
        limits=limits,
        feedback=False,  # a verdict reads the scores only
        exercises=item.exercises if isinstance(item, Round) else None,
    )


def _alone(
    check: Check, result: SubmissionResult, why: str = "", root: Path | None = None
) -> Verdict:
    got, top = _scores(result) if result.graded else ({}, {})
    where = f"alone ({why})" if why else "alone"
    return Verdict(check, tuple(judge_alone(check, result, root)), where, got, top, result.seconds)


def _grade_in_process(tasks: list[SubmissionTask]) -> Iterable[tuple[int, SubmissionResult]]:
    from autograder.grading.worker import grade_one

    for i, task in enumerate(tasks):
        yield i, grade_one(task)


def run_qa(
    assignments: list[str],
    root: str | Path = REPO_ROOT,
    *,
    workers: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
    extra: dict[str, list[Check]] | None = None,
    catalogue: bool = True,
    say: Callable[[str], None] | None = None,
) -> list[Verdict]:
    """Grade the QA of ``assignments`` through ``grade_one`` and return one verdict per check.

    Wave 1 grades every round, the reference and the blank release of every
    assignment in one worker pool (``workers`` processes; 1 = in this
    process); wave 2 grades alone each entry of a round that was not
    conclusive. ``extra`` adds checks per assignment (``course-kit qa
    --mutate``); ``catalogue=False`` leaves the catalogue out.

    Raises:
        FileNotFoundError: an assignment has no committed release.
    """
    from autograder.batch.executor import run_tasks

    root = Path(root).resolve()
    workers = max(1, workers or os.cpu_count() or 1)
    items: list = []
    if catalogue:
        from autograder.qa import fingerprints

        for a in assignments:
            old = fingerprints.stale(a, root)
            if old:
                if say:
                    say(f"  {a}: mistake fingerprints of {len(old)} exercise(s) out of date")
                fingerprints.build(a, root, exercises=old, say=say)
                # the release ships the visible part of the table: keep it in sync
                from autograder.course.release import build_release

                build_release(a, root=root)
                if say:
                    say(f"  {a}: release rebuilt with the new visible fingerprints")
    for a in assignments:
        if not Layout(root).release(a).is_file():
            raise FileNotFoundError(
                f"{Layout(root).release(a)} not found: run `course-kit build` first"
            )
        entries = None
        if not catalogue or extra:
            cat = read_catalogue(a, root) if catalogue else None
            entries = [Check(a, "mutant", m) for m in (cat.mutants if cat else ())]
            entries += [Check(a, "variant", v) for v in (cat.variants if cat else ())]
            entries += list((extra or {}).get(a, []))
        items += qa_checks(a) + plan_rounds(a, root, entries=entries)
    verdicts: list[Verdict] = []
    start = time.perf_counter()

    def grade(batch: list) -> Iterable[tuple[int, SubmissionResult]]:
        with tempfile.TemporaryDirectory(prefix="course-kit-qa-") as tmp:
            tasks = [_task(it, root, Path(tmp), n, limits) for n, it in enumerate(batch)]
            runner = _grade_in_process(tasks) if workers == 1 else run_tasks(tasks, workers=workers)
            yield from runner

    n_rounds = sum(isinstance(i, Round) for i in items)
    if say:
        n_checks = sum(len(i.checks) if isinstance(i, Round) else 1 for i in items)
        say(
            f"  {n_checks} checks in {len(items)} gradings ({n_rounds} rounds), {workers} worker(s)"
        )
    split: list[tuple[Check, str]] = []
    for i, result in grade(items):
        item = items[i]
        if isinstance(item, Check):
            verdicts.append(_alone(item, result, root=root))
            continue
        decided, why = judge_round(item, result, limits, root)
        if decided is None:
            split += [(c, f"round {item.index} split: {why}") for c in item.checks]
            if say:
                say(f"  {item.name}: split ({why})")
        else:
            verdicts += decided
            if say:
                bad = sum(not v.ok for v in decided)
                say(
                    f"  {item.name}: {len(decided)} entries, "
                    f"{'all hold' if not bad else f'{bad} NOT OK'} ({result.seconds:.1f} s)"
                )
    if split:
        for i, result in grade([c for c, _ in split]):
            verdicts.append(_alone(split[i][0], result, split[i][1], root))
    if say:
        say(f"  {len(verdicts)} checks in {time.perf_counter() - start:.0f} s")
    order = {
        id(c): n
        for n, c in enumerate(
            c for it in items for c in (it.checks if isinstance(it, Round) else (it,))
        )
    }
    return sorted(verdicts, key=lambda v: order.get(id(v.check), 0))


def check_round(rnd: Round, root: str | Path, limits: Limits = DEFAULT_LIMITS) -> list[Verdict]:
    """Grade one round in this process (split if inconclusive) and return its verdicts."""
    from autograder.grading.worker import grade_one

    root = Path(root).resolve()
    with tempfile.TemporaryDirectory(prefix="course-kit-qa-") as tmp:
        result = grade_one(_task(rnd, root, Path(tmp), 0, limits))
        decided, why = judge_round(rnd, result, limits, root)
        if decided is not None:
            return decided
        out = []
        for n, c in enumerate(rnd.checks, start=1):
            alone = grade_one(_task(c, root, Path(tmp), n, limits))
            out.append(_alone(c, alone, f"round {rnd.index} split: {why}", root))
        return out


def check_alone(check: Check, root: str | Path, limits: Limits = DEFAULT_LIMITS) -> Verdict:
    """Grade one check on its own in this process (the reference, the blank release...)."""
    from autograder.grading.worker import grade_one

    with tempfile.TemporaryDirectory(prefix="course-kit-qa-") as tmp:
        return _alone(check, grade_one(_task(check, Path(root).resolve(), Path(tmp), 0, limits)))


def format_verdicts(verdicts: list[Verdict]) -> str:
    """A fixed-width table: check, kind, verdict, where it was decided, first problem."""
    rows = [("check", "kind", "verdict", "decided by", "problem")]
    for v in verdicts:
        what = "holds" if v.ok else "NOT OK"
        rows.append(
            (
                f"{v.check.assignment}:{v.check.name}",
                v.check.kind,
                what,
                v.decided_by,
                v.problems[0] if v.problems else "",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(r[i].ljust(widths[i]) for i in range(4)) + "  " + r[4] for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths) + "  " + "-" * 7)
    return "\n".join(line.rstrip() for line in lines)
