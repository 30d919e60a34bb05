"""Every message between grader processes: typed, framed, checked (untrusted bytes in).

Two layers:

* **framing** (:func:`send_msg`, :func:`recv_msg`):
  ``[u32 header length][header JSON][u32 n blobs]([u64 length][bytes])*``, a JSON
  header and binary blobs; sizes are checked before anything is read;
* **messages** (:func:`send`, :func:`receive`; :func:`pack`, :func:`unpack` for
  a datagram or a line on a pipe): a protocol message is a frozen
  dataclass; :func:`dump` turns it into plain JSON data and :func:`load` reads it
  back into its class, checking the shape against the type hints on the way
  (integer keys come back as integers, tuples as tuples; a missing, unknown or
  mistyped field is a :class:`MessageError` that says where). The header of a
  message is ``{"op": <class name>, "body": <dump>}``; the receiver names the
  classes it expects, so neither side reads a dict by string keys.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import socket
import struct
import types
import typing
from collections.abc import Sequence
from typing import Any, TypeVar, overload

__all__ = [
    "MAX_MESSAGE",
    "ChannelClosed",
    "MessageError",
    "dump",
    "load",
    "pack",
    "receive",
    "recv_msg",
    "send",
    "send_msg",
    "unpack",
]

M = TypeVar("M")
N = TypeVar("N")

# --------------------------------------------------------------------------- #
# framing: [u32 header length][header JSON][u32 n blobs]([u64 length][bytes])*  #
# --------------------------------------------------------------------------- #
MAX_MESSAGE = 512 * 2**20


class ChannelClosed(EOFError):
    """The other end went away (the process died or closed the socket)."""


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        chunk = sock.recv(min(n - got, 1 << 20))
        if not chunk:
            raise ChannelClosed("connection closed")
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def send_msg(sock: socket.socket, header: dict, blobs: Sequence[bytes] = ()) -> None:
    """Send one framed message (a JSON header and binary blobs)."""
    head = json.dumps(header, separators=(",", ":")).encode()
    parts = [struct.pack("<I", len(head)), head, struct.pack("<I", len(blobs))]
    for blob in blobs:
        parts += [struct.pack("<Q", len(blob)), blob]
    sock.sendall(b"".join(parts))


def recv_msg(sock: socket.socket, max_bytes: int = MAX_MESSAGE) -> tuple[dict, list[bytes]]:
    """Receive one framed message; refuses headers or blobs over ``max_bytes`` in total."""
    (n,) = struct.unpack("<I", _recv_exact(sock, 4))
    if n > max_bytes:
        raise ValueError(f"message header of {n} bytes refused")
    header = json.loads(_recv_exact(sock, n))
    if not isinstance(header, dict):
        raise ValueError("message header is not an object")
    (k,) = struct.unpack("<I", _recv_exact(sock, 4))
    if k > 100_000:
        raise ValueError(f"{k} blobs refused")
    blobs, total = [], n
    for _ in range(k):
        (size,) = struct.unpack("<Q", _recv_exact(sock, 8))
        total += size
        if total > max_bytes:
            raise ValueError(f"message over {max_bytes} bytes refused")
        blobs.append(_recv_exact(sock, size))
    return header, blobs


# --------------------------------------------------------------------------- #
# messages: frozen dataclasses in the header, by class name                   #
# --------------------------------------------------------------------------- #
def send(sock: socket.socket, message, blobs: Sequence[bytes] = ()) -> None:
    """Send one protocol message (a frozen dataclass) and its binary blobs."""
    send_msg(sock, _envelope(message), blobs)


@overload
def receive(sock: socket.socket, k1: type[M], /) -> tuple[M, list[bytes]]: ...
@overload
def receive(sock: socket.socket, k1: type[M], k2: type[N], /) -> tuple[M | N, list[bytes]]: ...
@overload
def receive(
    sock: socket.socket, /, *kinds: type, max_bytes: int = ...
) -> tuple[Any, list[bytes]]: ...
def receive(sock: socket.socket, /, *kinds: type, max_bytes: int = MAX_MESSAGE):
    """Receive one message of one of the classes ``kinds``, read back and checked.

    Raises:
        MessageError: (a ``ValueError``) another kind of message, or a malformed one.
        ChannelClosed: the other end went away.
    """
    header, blobs = recv_msg(sock, max_bytes)
    return _opened(header, kinds), blobs


def pack(message) -> bytes:
    """One protocol message as a line of JSON (for a datagram or a pipe: no blobs)."""
    return json.dumps(_envelope(message), separators=(",", ":")).encode()


@overload
def unpack(data: bytes, k1: type[M], /) -> M: ...
@overload
def unpack(data: bytes, k1: type[M], k2: type[N], /) -> M | N: ...
@overload
def unpack(data: bytes, /, *kinds: type) -> Any: ...
def unpack(data: bytes, /, *kinds: type):
    """Inverse of :func:`pack`: a message of one of the classes ``kinds``, checked.

    Raises:
        MessageError: not JSON, another kind of message, or a malformed one.
    """
    try:
        header = json.loads(data)
    except ValueError as exc:
        raise MessageError(f"not a message ({exc})") from None
    return _opened(header, kinds)


def _envelope(message) -> dict:
    return {"op": type(message).__name__, "body": dump(message)}


def _opened(header, kinds: tuple[type, ...]):
    by_op = {k.__name__: k for k in kinds}
    op = header.get("op") if isinstance(header, dict) else None
    cls = by_op.get(op) if isinstance(op, str) else None
    if cls is None:
        raise MessageError(f"expected {' or '.join(by_op)}, got {str(op)[:40]!r}")
    return load(cls, header.get("body"))


class MessageError(ValueError):
    """A message that does not have the shape of its class; ``str()`` says where."""


# --------------------------------------------------------------------------- #
# the codec: dataclass <-> JSON data, checked against the type hints            #
# --------------------------------------------------------------------------- #
def dump(message) -> dict:
    """``message`` (a frozen dataclass) as JSON data (dict keys become strings)."""
    return _dump(message)


def _dump(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _dump(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _dump(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_dump(v) for v in value]
    return value


def load(cls: type, data) -> Any:
    """``data`` (from :func:`dump`, through JSON) read back as a ``cls``.

    Raises:
        MessageError: a field is missing, unknown or of the wrong type.
    """
    return _load(cls, data, cls.__name__)


@functools.cache
def _fields(cls: type) -> tuple[dict[str, Any], frozenset[str]]:
    """A message class's resolved type hints and field names (classes do not change: cached;
    resolving the hints was a tenth of a grading's CPU, once per message)."""
    return typing.get_type_hints(cls), frozenset(f.name for f in dataclasses.fields(cls))


def _load(hint, data, where: str):
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return data
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return None
        for arg in (a for a in args if a is not type(None)):
            try:
                return _load(arg, data, where)
            except MessageError:
                continue
        raise MessageError(f"{where}: {type(data).__name__} fits none of {hint}")
    if dataclasses.is_dataclass(hint):
        if not isinstance(data, dict):
            raise MessageError(f"{where}: expected an object, got {type(data).__name__}")
        hints, names = _fields(typing.cast(type, hint))
        unknown = set(data) - names
        if unknown:
            raise MessageError(f"{where}: unknown field(s) {sorted(unknown)}")
        kwargs = {k: _load(hints[k], v, f"{where}.{k}") for k, v in data.items()}
        make: Any = hint
        try:
            return make(**kwargs)
        except TypeError as exc:
            raise MessageError(f"{where}: {exc}") from None
    if origin is dict:
        if not isinstance(data, dict):
            raise MessageError(f"{where}: expected an object, got {type(data).__name__}")
        key_t, val_t = args
        out = {}
        for k, v in data.items():
            try:
                key = int(k) if key_t is int else k
            except ValueError:
                raise MessageError(f"{where}: key {k!r} is not an integer") from None
            out[key] = _load(val_t, v, f"{where}[{k!r}]")
        return out
    if origin is tuple:
        if not isinstance(data, list | tuple):
            raise MessageError(f"{where}: expected a list, got {type(data).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_load(args[0], v, f"{where}[{i}]") for i, v in enumerate(data))
        if len(args) != len(data):
            raise MessageError(f"{where}: expected {len(args)} items, got {len(data)}")
        pairs = enumerate(zip(args, data, strict=True))
        return tuple(_load(a, v, f"{where}[{i}]") for i, (a, v) in pairs)
    if hint is float:
        if isinstance(data, bool) or not isinstance(data, int | float):
            raise MessageError(f"{where}: expected a number, got {type(data).__name__}")
        return float(data)
    if isinstance(hint, type):
        if hint is int and isinstance(data, bool):
            raise MessageError(f"{where}: expected an integer, got a bool")
        if not isinstance(data, hint):
            raise MessageError(f"{where}: expected {hint.__name__}, got {type(data).__name__}")
        return data
    raise MessageError(f"{where}: cannot read a {hint}")  # pragma: no cover
