"""Is a graded function a near-copy of course_lib? (a flag for a TA, never a verdict)

Students can read course_lib, so nothing can stop them pasting a reference
implementation into their notebook. The kit flags it instead: each graded
function of the submission is compared with every course_lib function, by
the judge, twice:

* **source** (read by the judge from the student's cells, never from the
  sandbox): the function's normal form (:mod:`autograder.judge.normalise`:
  docstrings, dead code and unreachable statements dropped, constants folded,
  local names abstracted, statements in canonical dependency order), together
  with the normal forms of every function of the student's cells it calls
  (transitively: helpers and wrappers, ``f = g`` aliases and ``f = lambda ...``
  included), and also alone (some helpers pasted, the others called from
  course_lib). A course_lib function is compared alone and together with the
  course_lib functions it calls (so pasting a reference with its private
  helpers, or inlining them, is seen);
* **bytecode** (:mod:`autograder.judge.bytecode`): the code object the sandbox
  runs for the graded name and those of the submission's functions it calls,
  described by the sandbox as plain data, in a normal form (statements, not
  lines; dead stores dropped; names abstracted; dependency order), against the
  references' code objects compiled by the judge, alone and with their
  course_lib callees; thin wrappers unwrapped, as on the source side. This
  covers code with no source at all (``marshal.loads``, ``exec`` of a string,
  a ``__code__`` swap); it is skipped when the code is what the cells'
  definition of the name compiles to (the source comparison has seen it).

Scores, each in [0, 1]: ``difflib`` ratio of the two token sequences, and the
weighted multiset overlap (Dice) of their statements; a pair scores the
larger. A pair where either side is shorter than :data:`MIN_TOKENS` tokens is
compared exactly instead (1 if the forms with names numbered by first use are
equal, else 0): short code is alike by nature, identical short code is not.

:func:`near_copies` returns flags such as
``"value_iteration is a near-copy of course_lib.mdp.value_iteration (similarity 0.97)"``.
The threshold and the measured scores of honest and pasted code are in
``docs/grader_security.md``.
"""

from __future__ import annotations

import ast
import difflib
import textwrap
import types
from collections import Counter
from dataclasses import dataclass
from functools import lru_cache

from autograder.judge import bytecode
from autograder.judge.normalise import KNOWN_GLOBALS, Form, lambda_as_function, normal_form

__all__ = [
    "MIN_TOKENS",
    "THRESHOLD",
    "Unit",
    "code_units",
    "near_copies",
    "prepare_index",
    "reference_index",
    "scores",
    "student_units",
]

#: Similarity from which a graded function is flagged (measured: docs/grader_security.md).
THRESHOLD = 0.95
#: Below this many tokens (either side), a pair is compared exactly.
MIN_TOKENS = 40
#: At most this many helpers are followed from one function (each side).
MAX_HELPERS = 12


@dataclass(frozen=True)
class Unit:
    """What is compared: a token sequence, its statement multiset and exact key."""

    tokens: tuple[str, ...]
    statements: Counter
    weights: dict
    exact: tuple[str, ...]
    counts: Counter
    #: never compared exactly (a function without the helpers it calls: short code alike)
    partial: bool = False

    @property
    def size(self) -> int:
        return len(self.tokens)

    @property
    def mass(self) -> int:
        return sum(n * self.weights[k] for k, n in self.statements.items())


def _unit(forms: list[Form], partial: bool = False) -> Unit:
    """The function's form followed by its helpers' forms (in a canonical order)."""
    head, rest = forms[0], sorted(forms[1:], key=lambda f: f.tokens)
    tokens: list[str] = list(head.tokens)
    exact: list[str] = list(head.exact)
    statements: Counter = Counter(head.statements)
    weights = dict(head.weights)
    for f in rest:
        tokens += f.tokens
        exact += f.exact
        statements.update(f.statements)
        weights.update(f.weights)
    return Unit(tuple(tokens), statements, weights, tuple(exact), Counter(tokens), partial)


def _bag(a: Unit, b: Unit) -> float:
    common = sum(min(n, b.statements.get(k, 0)) * a.weights[k] for k, n in a.statements.items())
    total = a.mass + b.mass
    return 2.0 * common / total if total else 0.0


def _bound(a: Unit, b: Unit) -> float:
    """An upper bound of both scores from the token counts alone."""
    common = sum((a.counts & b.counts).values())
    return 2.0 * common / (a.size + b.size) if a.size + b.size else 0.0


def scores(a: Unit, b: Unit, floor: float = 0.0) -> float:
    """Similarity of two units (0 if provably below ``floor``)."""
    if min(a.size, b.size) < MIN_TOKENS:
        return 1.0 if a.exact == b.exact and not (a.partial or b.partial) else 0.0
    if 2.0 * min(a.size, b.size) / (a.size + b.size) < floor or _bound(a, b) < floor:
        return 0.0
    s = _bag(a, b)
    if s >= max(floor, 0.999):
        return s
    r = difflib.SequenceMatcher(None, a.tokens, b.tokens, autojunk=False)
    if r.quick_ratio() < max(floor, s):
        return s
    return max(s, r.ratio())


# --------------------------------------------------------------------------- #
# the references                                                              #
# --------------------------------------------------------------------------- #
def _dedent(source: str) -> str:
    lines = source.splitlines(keepends=True)
    while lines and lines[0].lstrip().startswith("@"):  # decorators are not the body
        lines = lines[1:]
    return textwrap.dedent("".join(lines))


def _parse_ref(source: str):
    try:
        node = ast.parse(_dedent(source)).body[0]
    except (SyntaxError, IndexError, ValueError):
        return None
    return node if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) else None


def _ref_code(node) -> types.CodeType | None:
    try:
        module = compile(ast.Module(body=[node], type_ignores=[]), "<reference>", "exec")
    except (SyntaxError, ValueError, TypeError):
        return None
    for c in module.co_consts:
        if isinstance(c, types.CodeType):
            return c
    return None


@dataclass(frozen=True)
class _Ref:
    qualname: str
    units: tuple[Unit, ...]  # alone, then with its course_lib callees
    codes: tuple[Unit, ...]  # bytecode: alone, then with its course_lib callees


def _callees(q: str, cat: dict) -> list[str]:
    out: list[str] = []
    todo = list(cat[q].uses)
    while todo and len(out) < MAX_HELPERS:
        u = todo.pop(0)
        c = cat.get(u)
        if c is None or u == q or u in out or c.kind not in ("function", "method"):
            continue
        out.append(u)
        todo += list(c.uses)
    return out


@lru_cache(maxsize=2)
def _index(stamp: int) -> tuple[_Ref, ...]:
    from autograder.judge import reflib

    cat = reflib.catalogue()
    forms: dict[str, Form] = {}
    codes: dict[str, Form] = {}
    for q, c in cat.items():
        node = _parse_ref(c.source)
        if node is None:
            continue
        try:
            forms[q] = normal_form(node)
        except (RecursionError, ValueError, TypeError):
            continue
        code = _ref_code(node)
        f = bytecode.form(bytecode.summary(code), KNOWN_GLOBALS) if code else None
        if f is not None:
            codes[q] = f
    out = []
    for q, f in forms.items():
        callees = _callees(q, cat)
        units = [_unit([f])]
        helpers = [forms[u] for u in callees if u in forms]
        if helpers:
            units.append(_unit([f, *helpers]))
        code_units: list[Unit] = []
        if q in codes:
            code_units.append(_unit([codes[q]]))
            code_helpers = [codes[u] for u in callees if u in codes]
            if code_helpers:
                code_units.append(_unit([codes[q], *code_helpers]))
        out.append(_Ref(q, tuple(units), tuple(code_units)))
    return tuple(out)


def reference_index() -> tuple[_Ref, ...]:
    """Every course_lib function's units (source, with callees) and bytecode unit."""
    from autograder.judge import reflib

    return _index(id(reflib.catalogue()))


def prepare_index() -> None:
    """Build :func:`reference_index` and the flat lists :func:`best_match` walks (the trusted
    zygote calls this once, so that no judge forked from it builds them)."""
    index = reference_index()
    for code in (False, True):
        _flat(index, code)


# --------------------------------------------------------------------------- #
# the student's side                                                          #
# --------------------------------------------------------------------------- #
def _parse_cell(source: str):
    try:
        return ast.parse(source)
    except SyntaxError:
        try:
            from IPython.core.inputtransformer2 import TransformerManager

            return ast.parse(TransformerManager().transform_cell(source))
        except Exception:  # noqa: BLE001
            return None


def _definitions(sources: list[str]) -> dict[str, ast.FunctionDef | ast.AsyncFunctionDef]:
    """The last top-level definition of each function name in the student's cells."""
    defs: dict[str, ast.FunctionDef | ast.AsyncFunctionDef] = {}
    aliases: dict[str, str] = {}
    for source in sources:
        tree = _parse_cell(source)
        if tree is None:
            continue
        for node in tree.body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                defs[node.name] = node
                aliases.pop(node.name, None)
            elif isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None:
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                for t in targets:
                    if not isinstance(t, ast.Name):
                        continue
                    if isinstance(node.value, ast.Name):
                        aliases[t.id] = node.value.id
                    elif isinstance(node.value, ast.Lambda):
                        defs[t.id] = lambda_as_function(t.id, node.value)
                        aliases.pop(t.id, None)
    for _ in range(5):
        for name, target in aliases.items():
            if target in defs:
                defs[name] = defs[target]
    return defs


def _called(fn: ast.AST, defs: dict) -> list[str]:
    out = []
    for n in ast.walk(fn):
        if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load) and n.id in defs:
            out.append(n.id)
    return list(dict.fromkeys(out))


def _thin_wrapper(fn, defs: dict) -> str | None:
    """The function ``fn`` forwards to, if it is a wrapper of at most three statements."""
    from autograder.judge.normalise import clean

    try:
        body = clean(fn).body
    except (RecursionError, ValueError, TypeError):
        return None
    if not body or len(body) > 3 or any(not isinstance(s, ast.Assign | ast.Return) for s in body):
        return None
    calls = [
        n.func.id
        for s in body
        for n in ast.walk(s)
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in defs
    ]
    if len(calls) == 1 and defs[calls[0]] is not fn:
        return calls[0]
    return None


def student_units(sources: list[str], names: list[str]) -> dict[str, list[Unit]]:
    """The units of each graded function found in the student's cells.

    The first is the function with every function of the cells it calls, then (if it
    calls any) the function alone, never compared exactly (a student may paste some of
    a reference's helpers and call the others from course_lib); a thin wrapper (at most
    three statements forwarding to one function of the cells, such as
    ``r = _pasted(x); return r``) also gets the units of what it wraps.
    """
    defs = _definitions(sources)
    forms: dict[int, Form] = {}

    def form_of(node) -> Form | None:
        if id(node) not in forms:
            try:
                forms[id(node)] = normal_form(node)
            except (RecursionError, ValueError, TypeError):
                return None
        return forms[id(node)]

    def unit_of(fn) -> list[Unit]:
        seen = [fn]
        todo = _called(fn, defs)
        while todo and len(seen) <= MAX_HELPERS:
            h = defs[todo.pop(0)]
            if any(h is s for s in seen):
                continue
            seen.append(h)
            todo += _called(h, defs)
        fs = [form_of(n) for n in seen]
        if fs[0] is None:
            return []
        units = [_unit([f for f in fs if f is not None])]
        if len(seen) > 1:  # also alone: the helpers may be only some of the reference's
            units.append(_unit([fs[0]], partial=True))
        return units

    out: dict[str, list[Unit]] = {}
    for name in names:
        fn = defs.get(name)
        units = []
        for _ in range(5):
            if fn is None:
                break
            units += unit_of(fn)
            inner = _thin_wrapper(fn, defs)
            fn = defs.get(inner) if inner else None
        if units:
            out[name] = units
    return out


_FLAT: dict[tuple[int, bool], tuple[object, tuple[tuple[str, Unit, int], ...]]] = {}


def _flat(index, code: bool) -> tuple[tuple[str, Unit, int], ...]:
    """``(qualname, unit, size)`` of every unit of ``index``, in its order (kept for the
    index object itself: :func:`reference_index` returns the same tuple to every caller)."""
    kept = _FLAT.get((id(index), code))
    if kept is not None and kept[0] is index:
        return kept[1]
    flat = tuple(
        (ref.qualname, r, r.size) for ref in index for r in (ref.codes if code else ref.units)
    )
    if isinstance(index, tuple):  # (a list may change; it is flattened on each call)
        if len(_FLAT) >= 8:
            _FLAT.clear()
        _FLAT[(id(index), code)] = (index, flat)
    return flat


def best_match(unit: Unit, index, threshold: float, code: bool = False):
    """(score, qualname) of the best course_lib match at or above ``threshold``, else (0, None).

    :func:`scores` of each pair in the index's order; the pairs whose lengths alone put them
    below the floor (most of the index) are passed over here, without the call.
    """
    best, best_q = 0.0, None
    a = unit.size
    for q, r, b in _flat(index, code):
        floor = max(threshold, best)
        if min(a, b) >= MIN_TOKENS and 2.0 * min(a, b) / (a + b) < floor:
            continue  # what scores() returns first for such a pair: 0.0, never a better match
        s = scores(unit, r, floor=floor)
        if s > best or (s == best and s > 0 and best_q is None):
            best, best_q = s, q
    return (best, best_q) if best_q is not None and best >= threshold else (0.0, None)


def code_units(items) -> list[Unit]:
    """The units of a graded function's bytecode summary (untrusted data; [] if malformed).

    As on the source side: the function with the submission's functions it calls, then (if
    it calls any) alone, never compared exactly; a thin wrapper (at most three statements,
    one call of a described function) also as what it wraps.
    """
    segs = bytecode.segments(items, KNOWN_GLOBALS)
    if not segs:
        return []
    by_name = {s.name: s for s in segs[1:]}
    units: list[Unit] = []
    head, seen = segs[0], {""}
    for _ in range(5):
        rest = [s.form for s in segs if s.name not in seen]
        units.append(_unit([head.form, *rest]))
        if rest:
            units.append(_unit([head.form], partial=True))
        inner = [n for n in head.calls if n in by_name and n not in seen]
        if head.n_statements > 3 or len(inner) != 1:
            break
        head = by_name[inner[0]]
        seen.add(head.name)
    return units


def _same_as_source(f: Form, node) -> bool:
    """Whether the sandbox's code is what the cells' definition compiles to (already compared)."""
    if node is None:
        return False
    code = _ref_code(node)
    own = bytecode.form(bytecode.summary(code), KNOWN_GLOBALS) if code is not None else None
    return own is not None and own.tokens == f.tokens


def near_copies(
    student_sources: list[str],
    names: list[str],
    threshold: float = THRESHOLD,
    codes: dict[str, object] | None = None,
) -> list[str]:
    """Flags for the graded functions ``names`` that are near-copies of a course_lib function.

    ``codes``: the sandbox's :func:`autograder.judge.bytecode.summary` of each graded name
    (optional; untrusted plain data).
    """
    index = reference_index()
    units = student_units(student_sources, names)
    defs = _definitions(student_sources) if codes else {}
    flags = []
    for name in names:
        best, best_q = (0.0, None)
        for unit in units.get(name, []):
            s, q = best_match(unit, index, max(threshold, best))
            if q is not None and s > best:
                best, best_q = s, q
        if best < 1.0 and codes and name in codes:
            f = bytecode.form(codes[name], KNOWN_GLOBALS)
            if f is not None and not _same_as_source(f, defs.get(name)):
                for unit in code_units(codes[name]):
                    s, q = best_match(unit, index, max(threshold, best), code=True)
                    if q is not None and s > best:
                        best, best_q = s, q
        if best_q is not None:
            flags.append(f"{name} is a near-copy of {best_q} (similarity {best:.2f})")
    return flags
