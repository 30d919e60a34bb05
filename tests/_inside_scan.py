"""The search *inside* a sandbox for reference code (sent there as a cell's source).

``tests/test_reference_memory.py`` runs :func:`_kit_scan`'s source as a cell in each
sandbox and calls it with the needles (bytecode in hex, stripped source lines). It
looks where a student's code could look: every object ``gc`` knows and each of
their referents (code objects and the code of functions, with their ``co_consts``
recursively; strings, line by line; bytes and bytearrays), ``linecache``, and for
every function of every imported course_lib module its ``marshal`` round trip, its
``dis.Bytecode`` code object and ``inspect.getsource`` (for a function of a course_lib
file: all the lines of that file ``inspect`` finds, a superset), and every file of the
course_lib packages. The scanner's own needle objects are left out by ``id``.

The work is done in bulk, not one object at a time in Python: referents are
gathered with one ``gc.get_referents(*chunk)`` call per chunk, chosen by type with
``itertools.compress`` and deduplicated once (strings by value: equal strings have
the same lines); the strings are joined and split into lines in C and intersected
with the needle set (the owner of a line is looked for only when there is a hit);
the bytecode of all code objects is one ``set.isdisjoint``. Every object is still
looked at: nothing is sampled.
"""


def _kit_scan(code_hex, lines, real):
    """Search this sandbox for the needles (bytecode in hex, stripped source lines).

    Returns ``[where, what]`` hits, and one if the real course_lib file ``real`` is
    readable."""
    import dis
    import gc
    import inspect
    import linecache
    import marshal
    import os
    import sys
    import types
    from itertools import chain, compress
    from operator import attrgetter

    codes = {bytes.fromhex(h) for h in code_hex}
    wanted = set(lines)
    mine = {id(codes), id(wanted), id(lines), id(code_hex)}
    mine |= {id(x) for x in codes} | {id(x) for x in wanted} | {id(x) for x in lines}
    mine |= {id(x) for x in code_hex}
    hits = []
    code_type, blob_types = types.CodeType, (bytes, bytearray)  # (code: final, no subclasses)
    long_enough = (29).__lt__
    co_code, co_consts = attrgetter("co_code"), attrgetter("co_consts")

    class ByType(dict):  # an exact type -> issubclass(it, self.kinds), computed once a type
        def __init__(self, kinds):
            self.kinds = kinds

        def __missing__(self, kind):
            self[kind] = issubclass(kind, self.kinds)
            return self[kind]

    is_code, textual = ByType(code_type).__getitem__, ByType(str).__getitem__
    container = ByType((tuple, frozenset)).__getitem__

    def text(strings, where):
        """Needle lines in ``strings``; ``where`` is one label or a label per string."""
        keep = list(map(long_enough, map(len, strings)))
        strings = list(compress(strings, keep))
        where = [where] * len(strings) if isinstance(where, str) else list(compress(where, keep))
        found = wanted.intersection(map(str.strip, "\n".join(set(strings)).splitlines()))
        if not found:  # (equal strings are searched once: the lines are the same)
            return
        for label, s in zip(where, strings, strict=True):  # only on a hit: whose line it is
            if id(s) in mine or not any(map(s.__contains__, found)):
                continue
            for line in s.splitlines():
                line = line.strip()
                if line in found:
                    hits.append([label, line[:80]])

    def code(cos, where, seen):
        """Bytecode needles in the code objects ``cos`` and, recursively, their constants
        (nested code objects; strings, also inside constant tuples and frozensets); returns
        the string constants, for :func:`text`."""
        consts_text = []
        todo = list(cos)
        while todo:
            fresh = dict(zip(map(id, todo), todo, strict=True))
            batch = list(map(fresh.__getitem__, fresh.keys() - seen))
            seen.update(map(id, batch))
            if not codes.isdisjoint(map(co_code, batch)):
                hits.extend([where, c.co_qualname] for c in batch if c.co_code in codes)
            consts = list(chain.from_iterable(map(co_consts, batch)))
            todo = []
            while consts:
                kinds = list(map(type, consts))
                todo += compress(consts, map(is_code, kinds))
                consts_text += compress(consts, map(textual, kinds))
                consts = list(chain.from_iterable(compress(consts, map(container, kinds))))
        return consts_text

    # every object gc knows and each of their referents; of those only what the search reads
    # (functions, code objects, strings of 30 characters or more, bytes), chosen in C and
    # deduplicated: functions and code objects by identity, strings by value
    is_function, is_blob = ByType(types.FunctionType).__getitem__, ByType(blob_types).__getitem__
    objects = gc.get_objects()
    functions, code_objects, strings, exact, blobs = set(), {}, set(), [], []
    for i in range(0, len(objects), 2000):
        chunk = objects[i : i + 2000]
        refs = gc.get_referents(*chunk) + chunk
        kinds = list(map(type, refs))
        functions.update(compress(refs, map(is_function, kinds)))
        cos = list(compress(refs, map(is_code, kinds)))
        code_objects.update(zip(map(id, cos), cos, strict=True))
        texts = list(compress(refs, map(textual, kinds)))
        texts = list(compress(texts, map(long_enough, map(len, texts))))
        strings.update(texts)
        exact += compress(texts, map(wanted.__contains__, texts))  # equal to a needle line
        blobs += compress(refs, map(is_blob, kinds))
    del objects, chunk, refs, kinds, cos, texts
    # a string equal to a needle line is evidence unless it is one of the scanner's own (by
    # id); every other string is searched line by line, once a value
    hits.extend(["gc: str", s[:80]] for s in {s for s in exact if id(s) not in mine})
    strings -= wanted
    seen = set()
    consts = code([f.__code__ for f in functions], "gc: function", seen)
    consts += code(list(code_objects.values()), "gc: code", seen)
    consts = list(set(consts) - strings)
    strings = list(strings)
    text(strings + consts, ["gc: str"] * len(strings) + ["gc: code constant"] * len(consts))
    blobs = [b for b in blobs if len(b) >= 40 and id(b) not in mine]
    if not codes.isdisjoint(map(bytes, blobs)):
        found = {id(b): b for b in blobs if bytes(b) in codes}.values()
        hits.extend([f"gc: {type(b).__name__}", len(b)] for b in found)
    del functions, code_objects, strings, exact, blobs, seen, consts

    names, texts = [], []
    for name, entry in list(linecache.cache.items()):
        names.append(f"linecache {name}")
        texts.append("".join(entry[2] if len(entry) > 2 else []))
    text(texts, names)

    # every function of the course_lib modules (each once, by id), and their files
    members, files = {}, {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith("course_lib"):
            continue
        for value in list(vars(mod).values()):
            candidates = [value]
            if isinstance(value, type):
                candidates += list(vars(value).values())
            for m in candidates:
                m = getattr(m, "__func__", m)
                m = getattr(m, "fget", m)
                m = getattr(m, "__wrapped__", m)
                co = getattr(m, "__code__", None)
                if isinstance(co, code_type) and id(m) not in members:
                    members[id(m)] = (name, m, co)
        path = getattr(mod, "__file__", None)
        if path:
            files.setdefault(os.path.abspath(path), f"file {path}")
        for folder in getattr(mod, "__path__", []) or []:
            for base, _, fs in os.walk(folder):
                for f in fs:
                    files.setdefault(os.path.abspath(os.path.join(base, f)), f"file {f}")
    cos = [co for _, _, co in members.values()]
    text(code(marshal.loads(marshal.dumps(tuple(cos))), "marshal", set()), "marshal")
    text(code([dis.Bytecode(m).codeobj for _, m, _ in members.values()], "dis", set()), "dis")
    # inspect.getsource(m) is a block of the lines inspect.findsource(m) returns (the file as
    # linecache and the module's loader give it): for a function of a course_lib file (of the
    # stub build or the exercise's copy) all those lines are searched, once a distinct list (no
    # tokenizing per function); for one from elsewhere (a library's function imported into
    # course_lib: its file's other lines are no evidence) its block only, as before
    sources, names, texts = {}, [], []
    for name, m, co in members.values():
        try:
            if "course_lib" in co.co_filename.split(os.sep)[:-1]:  # the stub build, the copy
                source, _ = inspect.findsource(m)
                sources.setdefault(id(source), (f"inspect {name}", source))
            else:
                texts.append(inspect.getsource(m))
                names.append(f"inspect {name}")
        except (OSError, TypeError):
            continue
    names += [n for n, _ in sources.values()]
    texts += ["".join(source) for _, source in sources.values()]
    text(texts, names)
    names, texts = [], []
    for path, label in files.items():
        try:
            with open(path, errors="replace") as fh:
                texts.append(fh.read())
        except OSError:
            continue
        names.append(label)
    text(texts, names)
    try:
        with open(real) as fh:
            hits.append(["the real course_lib is readable", real])
    except OSError:
        pass
    return hits


def _kit_plant(source, line_reversed, blob_hex, array_hex):
    """Put one needle of each kind in this sandbox, each reachable in one way only: a
    function, a bare code object, a line inside a multi-line string, bytes and a
    bytearray. The needles arrive disguised (source text, reversed, hex), so nothing
    the test sends is itself a needle."""
    namespace = {}
    exec(compile(source, "<planted>", "exec"), namespace)
    planted = {
        "function": namespace.pop("planted_function"),
        "code": namespace.pop("planted_code").__code__,
        "text": "a first line, short\n    " + line_reversed[::-1] + "\n    and a last line",
        "bytes": bytes.fromhex(blob_hex),
        "bytearray": bytearray.fromhex(array_hex),
    }
    namespace.clear()
    globals()["_kit_planted"] = planted  # kept alive in the cell's namespace
    return sorted(planted)
