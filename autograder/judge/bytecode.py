"""The bytecode a sandbox runs, as plain data for the near-copy flag (no source needed).

A function built from ``marshal.loads`` (or ``exec`` of a string, or a
``__code__`` swap) has no source in the student's cells. The sandbox
describes the code object of each graded function with :func:`summary`: a list
of instruction strings (``"LOAD_GLOBAL np"``, ``"LOAD_FAST x"``,
``"LOAD_CONST 0.5"``, ``"|"`` at each new source line, ``">"`` at a jump
target, ``"{"``/``"}"`` around nested code objects), followed by the same for
each function of the submission it calls (``"@ name"`` before each: a global
name of the function's module that is a plain function with the same globals,
followed transitively, at most :data:`MAX_HELPERS`). It is plain JSON data:
the judge never unmarshals anything from the sandbox.

The judge turns it into :class:`~autograder.judge.normalise.Form` objects
with :func:`segments` (one per function) in a normal form that layout,
renaming, reordering of independent statements and inserted dead code do not
change:

* **statements, not lines**: the instructions are cut after each instruction
  that ends a statement at the top level (a store, ``POP_TOP``, a return, a
  raise, a jump); source lines are ignored, so a statement written over
  several lines is one statement, as written on one;
* **dead code dropped**: statements that only store locals never loaded
  (repeated until nothing changes) and statements of constants only;
* **names**: locals are ``N``, globals the author named ``G`` (builtins and
  module aliases stay; ``module.helper`` of such a module is ``G`` too); jump
  directions and targets are dropped;
* **canonical order**: between barriers (a jump target, a statement that
  jumps, returns or raises), statements are put in dependency order (locals
  read and written, before abstraction; a subscript or attribute store and a
  method call write the locals they load), the smallest token string first
  among the ready ones, as the source path does.

The references' code objects are compiled by the judge from course_lib's
source (same interpreter). Since the sandbox computes the summary, the
student's code could forge it; the flag is for a TA, like the rest of
:mod:`autograder.judge.similarity`.
"""

from __future__ import annotations

import dis
import types
from collections import Counter
from dataclasses import dataclass, replace
from functools import partial

from autograder.judge.normalise import Form

__all__ = ["MAX_HELPERS", "MAX_ITEMS", "Segment", "form", "segments", "summary"]

#: At most this many instruction strings per function (the rest is cut).
MAX_ITEMS = 20_000
#: At most this many helpers (functions of the submission it calls) are described.
MAX_HELPERS = 12

_SKIP = {"CACHE", "NOP", "RESUME", "EXTENDED_ARG", "PRECALL", "COPY_FREE_VARS", "MAKE_CELL"}
_NAMED = {
    "LOAD_GLOBAL",
    "LOAD_NAME",
    "LOAD_ATTR",
    "LOAD_METHOD",
    "STORE_ATTR",
    "IMPORT_NAME",
    "IMPORT_FROM",
    "LOAD_DEREF",
    "STORE_DEREF",
    "LOAD_CLOSURE",
    "LOAD_FAST",
    "LOAD_FAST_CHECK",
    "LOAD_FAST_AND_CLEAR",
    "STORE_FAST",
    "DELETE_FAST",
    "STORE_GLOBAL",
    "STORE_NAME",
    "KW_NAMES",
    "BINARY_OP",
    "COMPARE_OP",
    "CALL",
}


def _const(v) -> str:
    if isinstance(v, bool) or v is None:
        return repr(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, int):
        return repr(v) if abs(v) < 10**12 else "int"
    if isinstance(v, tuple) and len(v) <= 8 and all(isinstance(x, str) for x in v):
        return "(" + ",".join(x[:40] for x in v) + ")"  # keyword names of a call
    return "S" if isinstance(v, str | bytes) else type(v).__name__


def _code_of(obj) -> types.CodeType | None:
    try:
        code = obj if isinstance(obj, types.CodeType) else getattr(obj, "__code__", None)
    except Exception:  # noqa: BLE001  (a property of the student's that raises)
        return None
    return code if isinstance(code, types.CodeType) else None


def _describe(code: types.CodeType, depth: int, out: list[str], names: list[str]) -> None:
    """Append the instruction strings of ``code`` to ``out``; global names loaded to ``names``."""
    try:
        for ins in dis.get_instructions(code):
            if len(out) >= MAX_ITEMS:
                break
            if ins.starts_line is not None:
                out.append("|")
            if ins.is_jump_target:
                out.append(">")
            name = ins.opname
            if name in _SKIP:
                continue
            if name == "LOAD_CONST":
                if isinstance(ins.argval, types.CodeType) and depth < 3:
                    out.append("{")
                    _describe(ins.argval, depth + 1, out, names)
                    out.append("}")
                else:
                    out.append(f"LOAD_CONST {_const(ins.argval)}")
            elif name in _NAMED:
                arg = ins.argval if name != "KW_NAMES" else _const(ins.argval)
                out.append(f"{name} {str(arg)[:80]}")
                if name in ("LOAD_GLOBAL", "LOAD_NAME") and isinstance(ins.argval, str):
                    names.append(ins.argval)
            else:
                out.append(name)
    except Exception:  # noqa: BLE001  (odd code objects: what was read so far)
        pass


def summary(obj) -> list[str] | None:
    """The instruction strings of ``obj``'s code and of the submission's functions it calls.

    ``obj`` is a function or a code object (a code object has no globals, so no helpers).
    Helpers are the global names the code loads whose value in the function's globals is a
    plain function sharing those globals (defined by the same submission): ``"@ name"``
    and their instructions follow the function's own.
    """
    code = _code_of(obj)
    if code is None:
        return None
    out: list[str] = []
    names: list[str] = []
    _describe(code, 0, out, names)
    try:
        g = obj.__globals__ if isinstance(obj, types.FunctionType) else None
    except Exception:  # noqa: BLE001
        g = None
    if not isinstance(g, dict):
        return out[:MAX_ITEMS]
    seen = {id(obj)}
    done = 0
    while names and done < MAX_HELPERS and len(out) < MAX_ITEMS:
        name = names.pop(0)
        try:
            value = dict.get(g, name)
        except Exception:  # noqa: BLE001
            continue
        if not isinstance(value, types.FunctionType) or id(value) in seen:
            continue
        if value.__globals__ is not g:  # course_lib's or a library's function: not the author's
            continue
        seen.add(id(value))
        done += 1
        out.append(f"@ {name[:80]}")
        _describe(value.__code__, 0, out, names)
    return out[:MAX_ITEMS]


# --------------------------------------------------------------------------- #
# the judge's side: normal forms                                              #
# --------------------------------------------------------------------------- #
_FAST = ("LOAD_FAST", "LOAD_FAST_CHECK", "LOAD_FAST_AND_CLEAR", "LOAD_DEREF", "LOAD_CLOSURE")
_STORES = ("STORE_FAST", "STORE_DEREF", "DELETE_FAST")
_MUTATE = ("STORE_SUBSCR", "STORE_ATTR", "DELETE_SUBSCR", "DELETE_ATTR")
_LEAVE = (
    "RETURN_VALUE",
    "RETURN_CONST",
    "RAISE_VARARGS",
    "RERAISE",
    "POP_EXCEPT",
    "FOR_ITER",
    "YIELD_VALUE",
    "PUSH_EXC_INFO",
    "SEND",
    "STORE_GLOBAL",
)
_ENDS = {
    "STORE_FAST",
    "STORE_DEREF",
    "STORE_NAME",
    "STORE_GLOBAL",
    "STORE_ATTR",
    "STORE_SUBSCR",
    "DELETE_FAST",
    "DELETE_SUBSCR",
    "DELETE_ATTR",
    "DELETE_NAME",
    "DELETE_GLOBAL",
    "DELETE_DEREF",
    "POP_TOP",
    "IMPORT_STAR",
    *_LEAVE,
}


def _jump(op: str) -> bool:
    return op.startswith(("JUMP", "POP_JUMP"))


@dataclass(frozen=True)
class _Stmt:
    items: tuple[str, ...]
    reads: frozenset[str]
    writes: frozenset[str]
    leaves: bool  # jumps, returns or raises
    target: bool  # starts at a jump target

    @property
    def barrier(self) -> bool:
        return self.leaves or self.target


def _statements(items: list[str]) -> list[_Stmt]:
    """One function's items cut into statements (nested code stays in its statement)."""
    out: list[_Stmt] = []
    cur: list[str] = []
    target = False
    depth = 0

    def close() -> None:
        nonlocal cur, target
        if cur:
            top = [x for x in cur if x not in ("{", "}")]
            ops = [x.split(" ", 1)[0] for x in top]
            reads = {x.split(" ", 1)[1] for x in top if x.startswith(_FAST) and " " in x}
            writes = {x.split(" ", 1)[1] for x in top if x.startswith(_STORES) and " " in x}
            if any(op in _MUTATE for op in ops):
                writes |= reads
            for i, op in enumerate(ops[1:], 1):  # x.append(...): may change x
                if op == "LOAD_METHOD" and top[i - 1].startswith(_FAST) and " " in top[i - 1]:
                    writes.add(top[i - 1].split(" ", 1)[1])
            leaves = any(_jump(op) or op in _LEAVE for op in ops)
            out.append(_Stmt(tuple(cur), frozenset(reads), frozenset(writes), leaves, target))
        cur, target = [], False

    for x in items:
        if x == "|":
            continue
        if x == ">":
            if depth == 0:
                close()
                target = True
            continue
        if x == "{":
            depth += 1
        elif x == "}":
            depth = max(0, depth - 1)
        cur.append(x)
        op = x.split(" ", 1)[0]
        if depth == 0 and (op in _ENDS or _jump(op)):
            close()
    close()
    return out


def _drop(stmts: list[_Stmt], dead) -> list[_Stmt]:
    """``stmts`` without those ``dead`` says; a dropped one's jump target moves to the next."""
    out: list[_Stmt] = []
    target = False
    for s in stmts:
        if dead(s):
            target = target or s.target
            continue
        out.append(replace(s, target=True) if target else s)
        target = False
    return out


def _constant(s: _Stmt) -> bool:
    """A docstring, a bare constant."""
    return not s.leaves and {x.split(" ", 1)[0] for x in s.items} <= {"LOAD_CONST", "POP_TOP"}


def _dead_store(s: _Stmt, loaded: frozenset[str]) -> bool:
    """Stores only locals never loaded, and calls nothing, mutates nothing, leaves nothing."""
    ops = [x.split(" ", 1)[0] for x in s.items]
    stores = {x.split(" ", 1)[1] for x in s.items if x.startswith(_STORES[:2]) and " " in x}
    return bool(
        stores
        and not (stores & loaded)
        and not s.leaves
        and not any(op.startswith("CALL") or op in _MUTATE for op in ops)
        and "LOAD_METHOD" not in ops
    )


def _live(stmts: list[_Stmt]) -> list[_Stmt]:
    """Without statements of constants only and dead stores (to a fixed point)."""
    kept = _drop(stmts, _constant)
    for _ in range(10):
        loaded = frozenset(
            x.split(" ", 1)[1] for s in kept for x in s.items if x.startswith(_FAST) and " " in x
        )
        new = _drop(kept, partial(_dead_store, loaded=loaded))
        if len(new) == len(kept):
            break
        kept = new
    return kept


def _tokens(items: tuple[str, ...], known: frozenset[str]) -> list[str]:
    toks = []
    after_g = False
    for x in items:
        op, _, arg = x.partition(" ")
        if after_g and op in ("LOAD_ATTR", "LOAD_METHOD"):
            after_g = False  # mdp.bellman_backup: a helper the author chose, like _backup
            continue
        after_g = False
        if op == "LOAD_METHOD":  # the compiler picks either for ``obj.f(...)``
            op, x = "LOAD_ATTR", "LOAD_ATTR " + arg
        if op in _FAST or op in ("STORE_FAST", "STORE_DEREF", "DELETE_FAST"):
            toks.append(op + " N")
        elif op in ("LOAD_GLOBAL", "LOAD_NAME", "STORE_GLOBAL", "STORE_NAME"):
            base = arg.split(" ", 1)[0]
            after_g = base not in known
            toks.append(f"{op} {base if not after_g else 'G'}")
        elif _jump(op):
            toks.append("JUMP" if "IF" not in op else "JUMP_IF" + op.rsplit("IF", 1)[1])
        elif op.startswith(("FOR_ITER", "SEND", "SETUP")):
            toks.append(op)
        else:
            toks.append(x)
    return toks


def _order(stmts: list[_Stmt], keys: list[str]) -> list[int]:
    """Canonical dependency order of ``stmts`` within runs between barriers (indices)."""
    order: list[int] = []
    run: list[int] = []

    def flush() -> None:
        n = len(run)
        preds: list[set[int]] = [set() for _ in range(n)]
        for j in range(n):
            sj = stmts[run[j]]
            for i in range(j):
                si = stmts[run[i]]
                if si.writes & (sj.reads | sj.writes) or si.reads & sj.writes:
                    preds[j].add(i)
        left = set(range(n))
        while left:
            ready = [j for j in left if not (preds[j] & left)]
            j = min(ready, key=lambda k: (keys[run[k]], k))
            order.append(run[j])
            left.discard(j)
        run.clear()

    for i, s in enumerate(stmts):
        if s.barrier:
            flush()
            order.append(i)
        else:
            run.append(i)
    flush()
    return order


@dataclass(frozen=True)
class Segment:
    """One function of a summary: its name (``""`` for the graded one), form, calls."""

    name: str
    form: Form
    calls: frozenset[str]  # global names it loads
    n_statements: int


def _segment_form(items: list[str], known: frozenset[str]) -> tuple[Form, int]:
    stmts = _live(_statements(items))
    keys = [" ".join(_tokens(s.items, known)) for s in stmts]
    tokens: list[str] = []
    statements: Counter = Counter()
    weights: dict = {}
    for i in _order(stmts, keys):
        toks = keys[i].split(" ") if keys[i] else []
        tokens += toks
        statements[keys[i]] += 1
        weights[keys[i]] = len(toks)
    # exact key (short code): the multiset of statements, so that reordered ones compare equal
    return Form(tuple(tokens), statements, weights, tuple(sorted(statements.elements()))), len(
        stmts
    )


def segments(items, known: frozenset[str]) -> list[Segment] | None:
    """The :class:`Segment` of each function in a :func:`summary` (None if malformed)."""
    if not isinstance(items, list) or len(items) > MAX_ITEMS:
        return None
    if not all(isinstance(x, str) and len(x) <= 200 for x in items):
        return None
    parts: list[tuple[str, list[str]]] = [("", [])]
    for x in items:
        if x.startswith("@ "):
            parts.append((x[2:], []))
        else:
            parts[-1][1].append(x)
    out = []
    for name, body in parts[: MAX_HELPERS + 1]:
        form_, n = _segment_form(body, known)
        calls = frozenset(
            x.split(" ", 1)[1] for x in body if x.startswith(("LOAD_GLOBAL ", "LOAD_NAME "))
        )
        out.append(Segment(name, form_, calls, n))
    return out


def form(items, known: frozenset[str]) -> Form | None:
    """The :class:`~autograder.judge.normalise.Form` of a :func:`summary`'s own function."""
    segs = segments(items, known)
    return segs[0].form if segs else None
