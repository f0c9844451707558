"""Fixed binary layouts for records of one shape: packed on the thread that makes them, so the
writer process's feed keeps bytes, not objects.

A :class:`Layout` is learned from a first record (nested tuples, named tuples, dataclasses,
lists, dicts with string keys, and leaves that are bools, ints, floats, short strings or None). Its
:meth:`~Layout.pack` turns a record of the same shape into one ``struct`` string in a few
microseconds; :meth:`~Layout.unpack` rebuilds an equal record. Both are generated Python
functions (as ``collections.namedtuple`` and ``dataclasses`` generate theirs), because walking
the shape per record costs several times more.

Why bytes: a record kept alive as objects until a writer takes it costs the thread that made
it the collector's work (docs/benchmarks.md measured 5–15 µs per tick), and turning it into
something a pipe can carry on a feed thread takes the interpreter lock from that thread.

A record that does not fit the layout — a dict with other keys, a tuple of another length or
class, a float where an int was, a non-bool where a bool was, a string too long — packs to
None, and its writer sends it another way; nothing is truncated or changed silently. Two
conversions are exact and documented: an int (or bool) in a float slot, and a numpy number,
come back as a Python float (exact below 2**53), which is how JSON writes them anyway; a dict
comes back with its keys in the layout's order.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable
from typing import Any

STR_BYTES = 31
"""The longest string a layout holds (UTF-8 bytes); longer ones do not fit."""

Spec = tuple[Any, ...]
"""A shape: ``("float",)``, ``("int",)``, ``("bool",)``, ``("str",)``, ``("none",)``,
``("tuple", cls, children)`` (cls: tuple or a named tuple class), ``("list", children)``,
``("dict", keys, children)`` or ``("object", cls, fields, children)`` (a dataclass, rebuilt
from its fields in order). Plain tuples of builtins: pickles by value, classes by name."""


def spec_of(value: Any) -> Spec | None:
    """The shape of ``value``, or None when some part of it has no fixed layout."""
    kind = type(value)
    if kind is bool:
        return ("bool",)
    if value is None:
        return ("none",)
    if isinstance(value, str):
        return ("str",) if len(value.encode()) <= STR_BYTES else None
    if isinstance(value, int):
        return ("int",)
    if isinstance(value, float):
        return ("float",)
    if isinstance(value, tuple | list):
        children = [spec_of(item) for item in value]
        if any(child is None for child in children):
            return None
        if kind is list:
            return ("list", tuple(children))
        if kind is not tuple and not hasattr(kind, "_fields"):
            return None  # a tuple subclass we could not rebuild
        return ("tuple", kind, tuple(children))
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = dataclasses.fields(value)
        if not all(f.init and not f.kw_only for f in fields):
            return None  # rebuilt positionally, from every field
        children = [spec_of(getattr(value, f.name)) for f in fields]
        if any(child is None for child in children):
            return None
        return ("object", kind, tuple(f.name for f in fields), tuple(children))
    if kind is dict:
        if not all(type(key) is str for key in value):
            return None
        children = [spec_of(item) for item in value.values()]
        if any(child is None for child in children):
            return None
        return ("dict", tuple(value), tuple(children))
    return None


class Layout:
    """Packs and unpacks records of one :data:`Spec`, ``size`` bytes each. With a ``tag`` each
    packed record starts with that byte, so records of several layouts can share a stream."""

    def __init__(self, spec: Spec, tag: int | None = None) -> None:
        self.spec = spec
        self.tag = tag
        fmt: list[str] = [] if tag is None else ["B"]
        checks: list[str] = []
        names: dict[str, Any] = {}
        counter = iter(range(1 << 30))

        def flat(node: Spec, expr: str) -> list[str]:
            """Expressions for the leaves under ``expr``; their checks go to ``checks``."""
            kind = node[0]
            if kind == "float":
                fmt.append("d")
                return [expr]
            if kind == "int":
                checks.append(f"type({expr}) is bool")  # struct refuses a float, not a bool
                fmt.append("q")
                return [expr]
            if kind == "bool":
                checks.append(f"type({expr}) is not bool")
                fmt.append("?")
                return [expr]
            if kind == "str":
                var = f"s{next(counter)}"
                checks.append(f"len({var} := {expr}.encode()) > {STR_BYTES}")
                fmt.extend(("B", f"{STR_BYTES}s"))
                return [f"len({var})", var]
            if kind == "none":
                checks.append(f"{expr} is not None")
                return []
            var = f"v{next(counter)}"
            if kind == "dict":
                keys, children = node[1], node[2]
                checks.append(f"type({var} := {expr}) is not dict or len({var}) != {len(keys)}")
                return [leaf for key, child in zip(keys, children, strict=True)
                        for leaf in flat(child, f"{var}[{key!r}]")]
            if kind == "object":
                cls, fields, children = node[1:]
                cname = f"C{next(counter)}"
                names[cname] = cls
                checks.append(f"type({var} := {expr}) is not {cname}")
                return [leaf for name, child in zip(fields, children, strict=True)
                        for leaf in flat(child, f"{var}.{name}")]
            children = node[-1]
            cls = tuple if kind == "tuple" and node[1] is tuple else (
                list if kind == "list" else node[1])
            cname = f"C{next(counter)}"
            names[cname] = cls
            checks.append(f"type({var} := {expr}) is not {cname} or "
                          f"len({var}) != {len(children)}")
            return [leaf for i, child in enumerate(children) for leaf in flat(child, f"{var}[{i}]")]

        leaves = ([] if tag is None else [str(tag)]) + flat(spec, "x")
        self._struct = struct.Struct("<" + "".join(fmt))
        self.size = self._struct.size
        names["_pack"] = self._struct.pack
        # One condition, evaluated left to right: a walrus binds each container before the
        # checks of its items read it.
        lines = ["def pack(x):",
                 "    if (" + "\n            or ".join(f"({check})" for check in checks) + "):",
                 "        return None",
                 f"    return _pack({', '.join(leaves)})"]
        self._pack = _compile("pack", lines, names)

        rebuild_names: dict[str, Any] = {"_unpack": self._struct.unpack_from,
                                         "_new": tuple.__new__, "_str": _str}
        position = iter(range(0 if tag is None else 1, len(fmt)))

        def build(node: Spec) -> str:
            kind = node[0]
            if kind in ("float", "int", "bool"):
                return f"f[{next(position)}]"
            if kind == "str":
                n = next(position)
                next(position)
                return f"_str(f, {n})"
            if kind == "none":
                return "None"
            if kind == "dict":
                return "{" + ", ".join(f"{key!r}: {build(child)}"
                                       for key, child in zip(node[1], node[2], strict=True)) + "}"
            items = [build(child) for child in node[-1]]
            if kind == "object":
                cname = f"C{len(rebuild_names)}"
                rebuild_names[cname] = node[1]
                return f"{cname}({', '.join(items)})"
            if kind == "list":
                return "[" + ", ".join(items) + "]"
            if node[1] is tuple:
                return "(" + "".join(f"{item}, " for item in items) + ")"
            cname = f"C{len(rebuild_names)}"
            rebuild_names[cname] = node[1]
            # A named tuple as its _make does it, without the Python-level __new__.
            return f"_new({cname}, (" + "".join(f"{item}, " for item in items) + "))"

        self._body = build(spec)
        self._fields = len(fmt)
        self._names = rebuild_names
        self._unpack = _compile("unpack", ["def unpack(data, offset):",
                                           "    f = _unpack(data, offset)",
                                           f"    return {self._body}"], rebuild_names)

    def pack(self, value: Any) -> bytes | None:
        """``value`` as ``size`` bytes, or None when it does not have this layout's shape."""
        try:
            packed: bytes | None = self._pack(value)
        except (struct.error, KeyError, IndexError, TypeError, AttributeError,
                UnicodeEncodeError, OverflowError):
            return None
        return packed

    def unpack(self, data: bytes | bytearray | memoryview, offset: int = 0) -> Any:
        """The record packed at ``offset`` of ``data``."""
        return self._unpack(data, offset)

    def view(self, fn: Callable[[Any], Any], sample: bytes) -> Callable[[Any, int], Any] | None:
        """``fn(self.unpack(data, offset))`` as one generated function of the packed bytes, or
        None when ``fn`` cannot be compiled so.

        ``fn`` is traced once on a record whose values are placeholders: it may pick parts of
        the record, copy them into dicts, lists and tuples, and do arithmetic on numbers, but
        anything that reads a value (a comparison, ``if``, a conversion, formatting, a dict
        key) makes it untraceable. What it builds becomes a literal of the packed fields, so
        the record's objects are never made (the writer process's tick message: docs/
        benchmarks.md). The result is checked against ``fn`` on ``sample`` (a packed record)."""
        rebuild = _compile("rebuild", ["def rebuild(f):", f"    return {self._body}"],
                           {**self._names, "_str": _Traced.string})
        placeholders = tuple(_Traced(f"f[{i}]") for i in range(self._fields))
        try:
            source = _literal(fn(rebuild(placeholders)))
        except (_Untraceable, TypeError, AttributeError, KeyError, IndexError, ValueError):
            return None
        view = _compile("view", ["def view(data, offset):", "    f = _unpack(data, offset)",
                                 f"    return {source}"], self._names)
        wanted = fn(self.unpack(sample))
        return view if repr(view(sample, 0)) == repr(wanted) else None


def _compile(name: str, lines: list[str], names: dict[str, Any]) -> Callable[..., Any]:
    namespace: dict[str, Any] = {}
    exec("\n".join(lines), dict(names), namespace)  # the source is built from a Spec, not read
    function: Callable[..., Any] = namespace[name]
    return function


def _str(f: tuple[Any, ...], n: int) -> str:
    """A packed string: its length at ``f[n]``, its padded bytes at ``f[n + 1]``."""
    text: str = f[n + 1][:f[n]].decode()
    return text


class _Untraceable(Exception):
    """The traced function read a value, or built something a literal cannot say."""


class _Traced:
    """A packed field while :meth:`Layout.view` traces a function: arithmetic makes an
    expression of fields; whatever would read the value raises."""

    __slots__ = ("expr",)

    def __init__(self, expr: str) -> None:
        self.expr = expr

    @classmethod
    def string(cls, f: tuple[Any, ...], n: int) -> _Traced:
        return cls(f"_str(f, {n})")

    def __neg__(self) -> _Traced:
        return _Traced(f"(-{self.expr})")

    def _refuse(self, *args: Any) -> Any:
        raise _Untraceable(self.expr)

    __bool__ = __eq__ = __ne__ = __lt__ = __le__ = __gt__ = __ge__ = __hash__ = _refuse
    __float__ = __int__ = __index__ = __format__ = __str__ = __len__ = __iter__ = _refuse
    __contains__ = __getitem__ = __abs__ = __round__ = _refuse


def _arithmetic(symbol: str, reflected: bool = False) -> Callable[[_Traced, Any], _Traced]:
    def op(self: _Traced, other: Any) -> _Traced:
        right = other.expr if isinstance(other, _Traced) else _literal(other)
        left, right = (right, self.expr) if reflected else (self.expr, right)
        return _Traced(f"({left} {symbol} {right})")
    return op


for _symbol, _name in (("+", "add"), ("-", "sub"), ("*", "mul"), ("/", "truediv")):
    setattr(_Traced, f"__{_name}__", _arithmetic(_symbol))
    setattr(_Traced, f"__r{_name}__", _arithmetic(_symbol, reflected=True))


def _literal(value: Any) -> str:
    """Python source that builds ``value`` from the fields ``f`` it was traced from."""
    if isinstance(value, _Traced):
        return value.expr
    kind = type(value)
    if kind is dict:
        if not all(type(key) is str for key in value):
            raise _Untraceable("a key that is not a string")
        return "{" + ", ".join(f"{key!r}: {_literal(item)}" for key, item in value.items()) + "}"
    if kind is list:
        return "[" + ", ".join(_literal(item) for item in value) + "]"
    if kind is tuple:
        return "(" + "".join(f"{_literal(item)}, " for item in value) + ")"
    if value is None or kind in (bool, int, str) or (kind is float and math.isfinite(value)):
        return repr(value)
    raise _Untraceable(f"a {kind.__name__} in the result")
