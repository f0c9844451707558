"""The files that ship with the package (configs, calibrations, gait profiles, IM weights) and
how a bare name (``calibration: sim``, ``--im paper-table2``) finds one."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from runbot_hw.errors import ConfigError

SHIPPED = Path(str(resources.files("runbot_hw") / "shipped"))
"""Configs, calibrations, gait profiles and IM weights that come with the package."""
DEFAULT_CONFIG = SHIPPED / "config" / "runbot.yaml"
SHIPPED_FOLDERS = {"calibration": "calibration", "im": "calibration/im",
                   "gait_file": "calibration", "config": "config"}
DEFAULT_CALIBRATIONS = {"sim": "sim", "mock": "mock"}
"""The shipped calibration for each kind of robot electronics that has one."""


def shipped_file(key: str, name: str) -> Path:
    """The shipped file a bare name stands for (``calibration: sim`` →
    shipped/calibration/sim.yaml); whether it is one is for :func:`shipped_names`."""
    return SHIPPED / SHIPPED_FOLDERS[key] / f"{name}.yaml"


def is_bare_name(value: str) -> bool:
    """A value with no folder and no suffix names a shipped file."""
    return "/" not in value and "\\" not in value and not value.endswith((".yaml", ".yml")) \
        and value not in ("", ".", "..")


GAIT_FILES = {"gaits"}
"""The shipped gait-profile files, which share the calibration folder."""


def shipped_names(key: str) -> list[str]:
    """The shipped files a bare name of ``key`` can name."""
    names = {p.stem for p in (SHIPPED / SHIPPED_FOLDERS[key]).glob("*.yaml")}
    if key == "calibration":
        names -= GAIT_FILES
    elif key == "gait_file":
        names &= GAIT_FILES
    return sorted(names)


def resolve_file(key: str, value: Path) -> Path:
    """A command-line file option: a bare name of a shipped file, or a path as given. A bare
    name that is neither is refused with the shipped names."""
    text = str(value)
    if is_bare_name(text) and not value.exists():
        if text in shipped_names(key):
            return shipped_file(key, text)
        raise ConfigError(f"{value}: neither a file nor a shipped {key} name; shipped: "
                          f"{', '.join(shipped_names(key))}")
    return value
