"""Reading YAML files into checked values, with errors that name the file, the key and the
expectation. Every file format of the project (config, calibration, gaits, IM weights) goes
through :class:`Fields`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from runbot_hw.errors import ConfigError
from runbot_hw.input_files import open_input
from runbot_hw.output_files import output_problem, replacing

T = TypeVar("T")
_REQUIRED: Any = object()
MAX_BYTES = 1 << 20
"""No file of the project's formats is near this size; a bigger one is not one of them."""
MAX_DEPTH = 16
"""Deepest nesting of mappings and lists any format of the project uses, with room."""


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate and non-string mapping keys (YAML allows both; a
    duplicate silently overriding the first is how a wrong gain reaches a motor)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            if not isinstance(key, str):
                raise ConfigError(f"line {line}: key {key!r} is not a string")
            if key in seen:
                raise ConfigError(f"line {line}: key '{key}' appears twice in one mapping")
            seen.add(key)
        return super().construct_mapping(node, deep)

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        """Compose one node, refusing nesting past MAX_DEPTH before it recurses further (the
        composer recurses once per level: ``[[[[…`` would end in a RecursionError)."""
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_DEPTH:
                line = self.peek_event().start_mark.line + 1
                raise ConfigError(f"line {line}: nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)  # type: ignore[no-any-return]
        finally:
            self._depth -= 1


def _check_depth(node: yaml.Node) -> None:
    """Refuse nesting deeper than MAX_DEPTH; each node is walked once, so aliases that share
    a node many times over (a "billion laughs" file) cost nothing."""
    stack = [(node, 1)]
    seen: set[int] = set()
    while stack:
        node, depth = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if depth > MAX_DEPTH:
            raise ConfigError(f"line {node.start_mark.line + 1}: nested deeper than "
                              f"{MAX_DEPTH} levels")
        if isinstance(node, yaml.MappingNode):
            stack.extend((n, depth + 1) for pair in node.value for n in pair)
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((n, depth + 1) for n in node.value)


def parse_yaml(data: bytes, where: str, what: str) -> Any:
    """Decode and parse YAML text strictly; errors name ``where`` (the file) and the line."""
    if len(data) > MAX_BYTES:
        raise ConfigError(f"{where}: {what} file is {len(data)} bytes, more than any "
                          f"{what} file ({MAX_BYTES} at most)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: {what} file is not UTF-8 text (byte {exc.start}: "
                          f"{exc.reason})") from None
    loader: _StrictLoader | None = None
    try:
        loader = _StrictLoader(text)  # its reader checks the characters at once
        node = loader.get_single_node()
        if node is None:
            return None
        _check_depth(node)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{where}: malformed YAML in {what} file: {at}{problem}") from None
    except ConfigError as exc:
        raise ConfigError(f"{where}: {what} file: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: {what} file is nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: Path, what: str) -> Mapping[str, Any]:
    """Load a YAML mapping from ``path``; ``what`` names the kind of file in errors. Only a
    regular file is read: a FIFO or a device is refused before it is opened."""
    try:
        if path.is_dir():
            raise ConfigError(f"{path}: is a directory, not a {what} file")
        with open_input(path, f"{what} file") as f:
            raw = f.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a {what} file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} file: {exc.strerror}") from None
    data = parse_yaml(raw, str(path), what)
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"{path}: {what} file must be a YAML mapping of keys, got {type(data).__name__}"
        )
    return data


def _bound(value: float | None, none: str) -> str:
    return none if value is None else f"{value:g}"


def _type_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {bool: "true/false", int: "an integer", float: "a number", str: "a string",
             list: "a list", dict: "a mapping"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


class Fields:
    """Typed access to one YAML mapping; tracks which keys were used so leftovers are errors."""

    def __init__(self, data: Mapping[str, Any], file: Path | str, prefix: str = "") -> None:
        self.data = data
        self.file = file
        self.prefix = prefix
        self._used: set[str] = set()

    def where(self, key: str) -> str:
        return f"{self.file}: key '{self.prefix}{key}'"

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.where(key)}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise ConfigError(f"{self.where(key)} is missing")
            return default
        return self.data[key]

    def get(self, key: str, kind: type[T], default: Any = _REQUIRED) -> T:
        """The value of ``key`` as ``kind``; an int is accepted for a float, a bool never is."""
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value  # type: ignore[no-any-return]
        return self.check(key, value, kind)

    def check(self, key: str, value: Any, kind: type[T]) -> T:
        """``value`` as ``kind``; a number must be finite (NaN or infinity never reaches a
        controller stage) and an int is accepted for a float, a bool never is."""
        if kind in (int, float) and isinstance(value, bool):
            raise self.error(key, f"expected {_type_name(kind)}, got {value!r}")
        if kind is float and isinstance(value, int):
            try:
                return float(value)  # type: ignore[return-value]
            except OverflowError:
                raise self.error(key, f"expected a finite number, got {value}") from None
        if not isinstance(value, kind):
            raise self.error(key, f"expected {_type_name(kind)}, got {value!r}")
        if kind is float and not math.isfinite(value):  # type: ignore[arg-type]
            raise self.error(key, f"expected a finite number, got {value!r}")
        return value

    def number(self, key: str, default: Any = _REQUIRED, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False) -> float:
        value = self.get(key, float, default)
        if positive and not value > 0:
            raise self.error(key, f"expected a positive number, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"expected a number in [{_bound(lo, '-inf')}, "
                             f"{_bound(hi, 'inf')}], got {value!r}")
        return value

    def numbers(self, key: str, length: int | None = None) -> tuple[float, ...]:
        values = self.get(key, list)
        if length is not None and len(values) != length:
            raise self.error(key, f"expected a list of {length} numbers, got {len(values)}")
        return tuple(self.check(f"{key}[{i}]", v, float) for i, v in enumerate(values))

    def section(self, key: str, default: Any = _REQUIRED) -> Fields:
        value = self.raw(key, default)
        if not isinstance(value, Mapping):
            raise self.error(key, f"expected a mapping, got {value!r}")
        return Fields(value, self.file, f"{self.prefix}{key}.")

    def path(self, key: str, default: Any = _REQUIRED) -> Path:
        """A file path, relative to the YAML file's directory."""
        value = self.get(key, str, default)
        path = Path(value).expanduser()
        if not path.is_absolute() and isinstance(self.file, Path):
            path = (self.file.parent / path).resolve()
        return path

    def done(self) -> None:
        """Refuse keys that nobody read."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            known = ", ".join(sorted(self._used))
            raise ConfigError(
                f"{self.file}: unknown key '{self.prefix}{unknown[0]}'"
                + (f"; known keys here: {known}" if known else "")
            )


def write_yaml(path: Path, data: Mapping[str, Any], header: str, *,
               backup: bool = False) -> Path | None:
    """Write ``data`` as YAML under a ``# header`` comment, atomically: the text goes to a
    file beside ``path`` that is renamed into place, so a failure leaves the old file whole.
    With ``backup`` an existing file is kept as ``<name>.bak`` (returned)."""
    problem = output_problem(path)
    if problem:
        raise ConfigError(f"{path}: {problem}")
    text = "".join(f"# {line}\n" for line in header.splitlines()) + yaml.safe_dump(
        dict(data), sort_keys=False, width=100, allow_unicode=True)
    saved = None
    try:
        with replacing(path) as partial:
            partial.write_text(text, encoding="utf-8")
            if backup and path.exists():
                saved = path.with_suffix(path.suffix + ".bak")
                path.replace(saved)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write: {exc.strerror}") from None
    return saved
