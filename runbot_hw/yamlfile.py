"""Reading YAML files into checked values, with errors that name the file, the key and the
expectation. Every file format of the project (config, calibration, gaits, IM weights) goes
through :class:`Fields`."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from runbot_hw.errors import ConfigError

T = TypeVar("T")
_REQUIRED: Any = object()


def load_yaml(path: Path, what: str) -> Mapping[str, Any]:
    """Load a YAML mapping from ``path``; ``what`` names the kind of file in errors."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} file: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{path}: malformed YAML in {what} file: {where}{problem}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"{path}: {what} file must be a YAML mapping of keys, got {type(data).__name__}"
        )
    return data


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
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)  # type: ignore[return-value]
        if kind in (int, float) and isinstance(value, bool):
            raise self.error(key, f"expected {_type_name(kind)}, got {value!r}")
        if not isinstance(value, kind):
            raise self.error(key, f"expected {_type_name(kind)}, got {value!r}")
        return value

    def number(self, key: str, default: Any = _REQUIRED, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False) -> float:
        value = self.get(key, float, default)
        if positive and not value > 0:
            raise self.error(key, f"expected a positive number, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"expected a number in [{lo}, {hi}], got {value!r}")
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
