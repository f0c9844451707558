"""Helpers of the hostile suite: run a CLI command and check it ended as the README says."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from runbot_hw.cli import main

EXITS = {0, 1, 2, 3}


def run_cli(capsys: Any, *argv: str) -> tuple[int, str]:
    """``runbot ARGV`` in this process: the exit status and stderr. Any exception escaping
    ``main`` (a traceback for a user) fails the test here; argparse's usage errors are
    SystemExit(2), as documented."""
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    err = capsys.readouterr().err
    assert code in EXITS, (code, err)
    assert "Traceback" not in err, err
    return code, err


def one_error_line(err: str) -> str:
    """The error a failed command printed: one line naming what is wrong."""
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if "error" in line]
    assert errors, err
    return errors[-1]


def all_finite(value: Any, where: str = "value") -> None:
    """Every number reachable from ``value`` (dataclasses, tuples, dicts) is finite."""
    if isinstance(value, bool):
        return
    if isinstance(value, float):
        assert math.isfinite(value), where
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            all_finite(getattr(value, f.name), f"{where}.{f.name}")
    elif isinstance(value, dict):
        for k, v in value.items():
            all_finite(v, f"{where}[{k!r}]")
    elif isinstance(value, tuple | list):
        for i, v in enumerate(value):
            all_finite(v, f"{where}[{i}]")
