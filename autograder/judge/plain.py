"""Plain data between the sandbox and the judge: a JSON tree plus ``.npy`` blobs, never pickle.

What the sandbox sends (return values, copies of arguments, student values) is
read here without unpickling anything and without running a method of a
student's object in the judge. A numeric array (bool, int, uint, float,
complex; no fields) travels as its raw bytes with its dtype string and shape in
the tree, checked on the way in (:func:`_raw_array`); any other array as an
``.npy`` blob read with ``np.load(allow_pickle=False)``. The raw form is the
hot path: a grading sends thousands of small arrays, and parsing an ``.npy``
header (``ast.literal_eval``) cost more than the data.
"""

from __future__ import annotations

import io
import sys

import numpy as np

__all__ = ["MAX_PLAIN_BYTES", "NotPlain", "SandboxObject", "decode", "encode", "type_name"]

# --------------------------------------------------------------------------- #
# plain data: JSON tree + .npy blobs (never pickle from the sandbox)          #
# --------------------------------------------------------------------------- #
MAX_PLAIN_BYTES = 256 * 2**20
_MAX_DEPTH = 32
_MAX_ITEMS = 1_000_000


class NotPlain(Exception):
    """A value that is not plain data; ``str()`` says what it was."""


def type_name(t: type) -> str:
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
        return blob(buf.getvalue())

    def blob(data: bytes) -> int:
        counter[1] += len(data)
        if counter[1] > MAX_PLAIN_BYTES:
            raise NotPlain(f"more than {MAX_PLAIN_BYTES // 2**20} MB of data")
        blobs.append(data)
        return len(blobs) - 1

    def array(tag: str, arr: np.ndarray) -> dict:
        """``arr`` under ``tag``: raw bytes, dtype and shape if numeric, else an ``.npy`` blob."""
        dt = arr.dtype
        if dt.kind in _RAW_KINDS and dt.fields is None and dt.subdtype is None:
            raw = np.ascontiguousarray(arr).tobytes()
            return {"t": tag, "b": blob(raw), "dtype": dt.str, "shape": list(arr.shape)}
        return {"t": tag, "b": npy(arr)}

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
            pairs = [
                [walk(k, depth + 1, f"{where} key"), walk(x, depth + 1, f"{where}[{k!r}]")]
                for k, x in dict.items(v)
            ]
            return {"t": "dict", "items": pairs}
        if t is np.ndarray:
            if v.dtype.hasobject:
                return _fail(where, "a numpy array of Python objects (dtype object)")
            return array("ndarray", v)
        if isinstance(v, np.generic) and t.__module__ == "numpy" and t is not np.object_:
            return array("npscalar", np.asarray(v))
        if t in sparse:
            fmt, kind = sparse[t]
            if fmt == "coo":
                parts = [v.data, v.row, v.col]
            else:
                parts = [v.data, v.indices, v.indptr]
            if any(type(p) is not np.ndarray or p.dtype.hasobject for p in parts):
                return _fail(where, f"a malformed {type_name(t)}")
            return {
                "t": "sparse",
                "fmt": fmt,
                "kind": kind,
                "shape": [int(s) for s in v.shape],
                "b": [npy(p) for p in parts],
            }
        torch = sys.modules.get("torch")
        if torch is not None and t is getattr(torch, "Tensor", None):
            arr = v.detach().cpu().numpy()
            if type(arr) is not np.ndarray or arr.dtype.hasobject:
                return _fail(where, "a tensor that does not convert to a numpy array")
            return array("tensor", arr)
        return _fail(where, f"an object of type {type_name(t)}")

    def _fail(where, what):
        raise NotPlain(what + (f" (at {where})" if where else ""))

    return walk(value, 0, ""), blobs


#: dtype kinds sent as raw bytes: bool, signed and unsigned int, float, complex.
_RAW_KINDS = frozenset("biufc")


def _raw_array(data: bytes, dtype, shape) -> np.ndarray:
    """A writable array from raw bytes; the dtype string and shape are checked, never trusted."""
    if type(dtype) is not str or len(dtype) > 8:
        raise ValueError("malformed array dtype")
    dt = np.dtype(dtype)
    if dt.kind not in _RAW_KINDS or dt.fields is not None or dt.subdtype is not None:
        raise ValueError(f"array dtype {dtype!r} refused")
    if type(shape) is not list or len(shape) > _MAX_DEPTH:
        raise ValueError("malformed array shape")
    if not all(type(n) is int and n >= 0 for n in shape):
        raise ValueError("malformed array shape")
    count = 1
    for n in shape:
        count *= n
    if count * dt.itemsize != len(data):
        raise ValueError(f"array of {len(data)} bytes does not fit shape {shape} of {dtype}")
    return np.frombuffer(data, dtype=dt, count=count).reshape(shape).copy()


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

    def array(node):
        if "dtype" in node:
            return _raw_array(blobs[node["b"]], node["dtype"], node.get("shape"))
        return load(node["b"])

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
            return array(node)
        if t == "npscalar":
            return array(node)[()]
        if t == "sparse":
            import scipy.sparse as sp

            data, a, b = (load(i) for i in node["b"])
            cls = getattr(sp, f"{node['fmt']}_{node['kind']}")
            if node["fmt"] == "coo":
                return cls((data, (a, b)), shape=tuple(node["shape"]))
            return cls((data, a, b), shape=tuple(node["shape"]))
        if t == "tensor":
            arr = array(node)
            try:
                import torch

                return torch.from_numpy(arr)
            except ImportError:
                return arr
        if t == "object":
            return SandboxObject(node.get("what", "object"))
        raise ValueError(f"unknown plain-data tag {t!r}")

    return walk(tree)
