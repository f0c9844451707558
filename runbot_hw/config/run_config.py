"""The daemon's configuration: one YAML file, CLI flags override it.

A file value is a bare name of a shipped file (``calibration: sim``, ``im: paper-table2``,
``gait_file: gaits``; see :func:`shipped_file`) or a path, relative to the config file's
folder. Without ``--config`` the shipped ``config/runbot.yaml`` is used; without ``log_dir``
logs go to ``./logs`` in the working folder. Errors name the file, the key and what was
expected.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from runbot_hw.config.shipped_files import DEFAULT_CONFIG, is_bare_name, shipped_file, shipped_names
from runbot_hw.controller.stages.body_controller import W_RANGE
from runbot_hw.controller.stages.gait import GaitProfile
from runbot_hw.controller.stages.ico import ONLINE_RANGES, IcoOnline
from runbot_hw.controller.stages.internal_model import (
    DEFAULT_ANGLE_RANGE_DEG,
    LEARNING_METHODS,
    IMLearning,
    IMWeights,
)
from runbot_hw.errors import ConfigError
from runbot_hw.yaml_files import Fields, load_yaml

MAX_RATE_HZ = 1000.0
GROUP_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]{0,31}\$?")
"""A POSIX-portable group name, as useradd and systemd-sysusers accept them."""


@dataclass(frozen=True)
class Config:
    """Everything ``runbot run`` needs, paths resolved."""

    rate_hz: float
    board: str
    calibration: Path
    im: Path
    gait_file: Path
    gait: str
    w: float
    log_dir: Path
    ubc_start_deg: float | None = None
    """The UBC's angle at the start (and after a reset); None: its zero position. With w = 0
    it stays there (the lab's fixed-lean trials)."""
    log_rotate_mb: float = 512.0
    log_rotate_min: float = 60.0
    stall_ticks: int = 25
    """The daemon's tick budget: a tick that starts more than this many periods late is a
    stall, a fault (runbot_hw.daemon.safety.SafetyLimits.stall_ticks)."""
    learn_im: bool = False
    """Online IM learning (the ``im_learning:`` section, ``--learn-im``)."""
    im_rate: float = 0.002
    im_gate_n: float | None = 0.05
    im_method: str = "backprop"
    im_p0: float = 1.0
    im_r: float = 0.02
    im_q: float = 1e-6
    learn_w: bool = False
    """Learning w inside the trial (the ``w_learning:`` section, ``--learn-w``)."""
    w_learning: tuple[tuple[str, float], ...] = ()
    """The ``w_learning:`` section's settings (stages.ico.IcoOnline), checked at load."""
    control_group: str | None = None
    """Members of this group may send every command on the control socket, beside the
    daemon's user and root (runbot_hw.daemon.socket_access); checked when the daemon starts."""
    note: str | None = None
    """What the operator wrote about this run (``--note``), kept in the log's ``run`` record."""
    tags: tuple[tuple[str, str], ...] = ()
    """``--tag KEY=VALUE`` pairs, kept in the log's ``run`` record and listed by ``log list``."""
    source: str = "<defaults>"

    def as_dict(self) -> dict[str, Any]:
        return {f.name: str(getattr(self, f.name)) if isinstance(getattr(self, f.name), Path)
                else getattr(self, f.name) for f in fields(self)}

    def replace(self, **changes: Any) -> Config:
        """A copy with CLI overrides applied; ``None`` values are ignored."""
        changes = {k: v for k, v in changes.items() if v is not None}
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ConfigError(f"unknown config override(s) {sorted(unknown)}")
        new = dataclasses.replace(self, **changes)
        _check_rate(new.rate_hz, "--rate")
        lo, hi = W_RANGE
        if not lo <= new.w <= hi:
            raise ConfigError(f"--w: w must be a finite number in [{lo:g}, {hi:g}], "
                              f"got {new.w!r}")
        return new


def _check_rate(rate: float, where: str) -> None:
    if not 0 < rate <= MAX_RATE_HZ:
        raise ConfigError(f"{where}: rate must be in (0, {MAX_RATE_HZ:g}] Hz, got {rate!r}")


def load_config(path: Path | None = None) -> Config:
    """Load a config file (the bundled default when ``path`` is None)."""
    path = DEFAULT_CONFIG if path is None else path
    f = Fields(load_yaml(path, "config"), path)
    rate = f.number("rate_hz", 250.0)
    _check_rate(rate, f.where("rate_hz"))
    config = Config(
        rate_hz=rate,
        board=f.get("board", str, "mock://"),
        calibration=_file(f, "calibration"),
        im=_file(f, "im"),
        gait_file=_file(f, "gait_file"),
        gait=f.get("gait", str, "default"),
        w=f.number("w", 0.0, lo=W_RANGE[0], hi=W_RANGE[1]),
        ubc_start_deg=f.number("ubc_start_deg", 0.0, lo=0.0, hi=180.0)
        if f.has("ubc_start_deg") else None,
        log_dir=f.path("log_dir") if f.has("log_dir") else Path("logs").absolute(),
        log_rotate_mb=f.number("log_rotate_mb", 512.0, lo=1.0, hi=1e6),
        log_rotate_min=f.number("log_rotate_min", 60.0, lo=0.1, hi=1e6),
        stall_ticks=_stall_ticks(f),
        control_group=_group(f, "control_group") if f.has("control_group") else None,
        **_im_learning(f),
        **_w_learning(f),
        source=str(path),
    )
    f.done()
    return config


def _stall_ticks(f: Fields) -> int:
    ticks = f.get("stall_ticks", int, 25)
    if not 1 <= ticks <= 1_000_000:
        raise f.error("stall_ticks", f"expected an integer in [1, 1000000], got {ticks!r}")
    return ticks


def _group(f: Fields, key: str) -> str:
    """A group name (whether the group exists is for the machine the daemon runs on)."""
    value = f.get(key, str)
    if not GROUP_NAME.fullmatch(value):
        raise f.error(key, f"{value!r} is not a group name (letters, digits, '_', '-', '.', "
                      "at most 32, not starting with a digit)")
    return value


def _im_learning(f: Fields) -> dict[str, Any]:
    """The optional ``im_learning:`` section, as Config fields."""
    if not f.has("im_learning"):
        return {}
    enabled, learning = parse_im_learning(f.section("im_learning"))
    return {"learn_im": enabled, "im_rate": learning.rate, "im_gate_n": learning.gate_n,
            "im_method": learning.method, "im_p0": learning.p0, "im_r": learning.r,
            "im_q": learning.q}


def _w_learning(f: Fields) -> dict[str, Any]:
    """The optional ``w_learning:`` section, as Config fields."""
    if not f.has("w_learning"):
        return {}
    enabled, settings = parse_w_learning(f.section("w_learning"))
    return {"learn_w": enabled, "w_learning": ico_settings_items(settings)}


def ico_settings_items(settings: IcoOnline) -> tuple[tuple[str, float], ...]:
    """The settings a Config keeps of in-trial ICO learning (the tick rate comes from it)."""
    return tuple((k, float(v)) for k, v in settings.as_dict().items() if k != "enabled")


def parse_w_learning(s: Fields) -> tuple[bool, IcoOnline]:
    """In-trial learning of w (a config's ``w_learning:`` or a log's metadata): enabled, mu,
    theta, reflex_tau_s, tau_s, rearm, w_max (stages.ico.IcoOnline)."""
    enabled = s.get("enabled", bool, False)
    d = IcoOnline()
    settings = IcoOnline(**{name: s.number(name, getattr(d, name), lo=lo, hi=hi)
                            for name, (lo, hi) in ONLINE_RANGES.items() if name != "rate_hz"})
    s.done()
    return enabled, settings


def parse_im_learning(s: Fields) -> tuple[bool, IMLearning]:
    """Online IM learning settings (a config's ``im_learning:`` or a log's metadata): enabled
    (bool), method (backprop or ekf), rate (backprop), gate_n (a number, or null: learn on
    every tick), p0, r, q (ekf)."""
    gate = s.raw("gate_n", 0.05)
    enabled = s.get("enabled", bool, False)
    method = s.get("method", str, "backprop")
    if method not in LEARNING_METHODS:
        raise s.error("method", f"expected one of {', '.join(LEARNING_METHODS)}, got {method!r}")
    learning = IMLearning(rate=s.number("rate", 0.002, lo=IMLearning.RATE_RANGE[0],
                                        hi=IMLearning.RATE_RANGE[1]),
                          gate_n=None if gate is None else s.number("gate_n", 0.05, lo=0.0,
                                                                    hi=4.0),
                          method=method, p0=s.number("p0", 1.0, lo=1e-9, hi=1e6),
                          r=s.number("r", 0.02, lo=1e-9, hi=1e6),
                          q=s.number("q", 1e-6, lo=0.0, hi=1.0))
    s.done()
    return enabled, learning


def _file(f: Fields, key: str) -> Path:
    """A file key: a bare name of a shipped file, or a path relative to the config's folder."""
    value = f.get(key, str)
    if not is_bare_name(value):
        return f.path(key)
    if value not in shipped_names(key):
        raise f.error(key, f"no shipped file named {value!r}; shipped: "
                      f"{', '.join(shipped_names(key))} (or give a path, e.g. ./{value}.yaml)")
    return shipped_file(key, value)


def load_gait(path: Path, name: str) -> GaitProfile:
    """One named profile from a gaits file (a mapping of profile name to fields)."""
    data = load_yaml(path, "gait profiles")
    if name not in data:
        raise ConfigError(
            f"{path}: no gait profile '{name}'; profiles here: {', '.join(map(str, data))}"
        )
    return parse_gait(Fields(data, path).section(name).data, path, name)


def load_gaits(path: Path) -> dict[str, GaitProfile]:
    """Every profile of a gaits file, for ``runbot ctl set gait``."""
    return {str(name): load_gait(path, str(name)) for name in load_yaml(path, "gait profiles")}


def parse_gait(data: Mapping[str, Any], path: Path | str, name: str) -> GaitProfile:
    """Validate one gait profile's fields (from a gaits file or a log's metadata)."""
    f = Fields(data, path, f"{name}.")
    kwargs: dict[str, Any] = {"name": name}
    for field in fields(GaitProfile):
        if field.name != "name" and f.has(field.name):
            kwargs[field.name] = f.number(field.name)
    f.done()
    gait = GaitProfile(**kwargs)
    problems = gait.validate()
    if problems:
        raise ConfigError(f"{path}: gait profile '{name}': {'; '.join(problems)}")
    return gait


def load_im(path: Path) -> IMWeights:
    """Internal-model weights (calibration/im/<name>.yaml)."""
    return parse_im(load_yaml(path, "internal-model weights"), path)


def parse_im(data: Mapping[str, Any], path: Path | str) -> IMWeights:
    """Validate internal-model weights (from a file or a log's metadata)."""
    f = Fields(data, path)
    name = f.get("name", str)
    f.raw("source", None)
    f.raw("notes", None)
    f.raw("training", None)
    inputs = tuple(f.check(f"inputs[{i}]", v, str) for i, v in enumerate(f.get("inputs", list)))
    hidden_raw = f.get("hidden", list)
    hidden = tuple(
        tuple(f.check(f"hidden[{k}][{j}]", v, float)
              for j, v in enumerate(f.check(f"hidden[{k}]", row, list)))
        for k, row in enumerate(hidden_raw)
    )
    output = f.numbers("output")
    ranges = f.section("angle_range_deg", {})
    angle_range = []
    for joint, (lo, hi) in DEFAULT_ANGLE_RANGE_DEG.items():
        if ranges.has(joint):
            lo, hi = ranges.numbers(joint, 2)
            if not lo < hi:
                raise ranges.error(joint, f"expected [low, high] with low < high, got {[lo, hi]}")
        angle_range.append((joint, lo, hi))
    ranges.done()
    weights = IMWeights(
        name=name,
        inputs=inputs,
        hidden=hidden,
        output=output,
        steepness_hidden=f.number("steepness_hidden", 1.0, positive=True),
        steepness_output=f.number("steepness_output", 1.0, positive=True),
        angle_range_deg=tuple(angle_range),
    )
    f.done()
    problems = weights.shape_problems()
    if problems:
        raise ConfigError(
            f"{path}: internal-model weights of the wrong shape: {'; '.join(problems)}"
        )
    return weights
