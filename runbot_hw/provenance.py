"""Provenance: what made a log or an experiment's output, in one record.

Every log carries it as the MCAP metadata record ``provenance`` (flattened like every record:
``package.version``, ``files.calibration.sha256``, ...), and every experiment output (JSON,
CSV, PNG) carries the same fields. The record holds the package's version and, when the code
runs from a git checkout, its commit; the versions of the dependencies a result depends on;
the exact command line; the host; the SHA-256 of each file the run read (config, calibration,
gait, IM); the seeds; and the run's own identity, ``run_id`` (random, the same in every part
of a rotated log) with the times it was made, ``created_utc`` and ``created_ns``: two runs of
the same command with the same seeds differ in these three and nowhere else.
"""

from __future__ import annotations

import hashlib
import io
import os
import platform
import shlex
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any, cast

from runbot_hw import __version__

DEPENDENCIES = ("numpy", "mujoco", "mcap", "pyyaml", "orjson", "foxglove-sdk", "pyusb",
                "pyserial")
"""The installed packages whose versions a run's numbers can depend on."""
VARYING = ("run_id", "created_utc", "created_ns")
"""The fields that differ between two otherwise identical runs."""
_command: list[str] | None = None


def set_command(argv: Sequence[str]) -> None:
    """The command line this process runs (``runbot ...``), for every record made after."""
    global _command
    _command = list(argv)


@cache
def git_commit() -> str | None:
    """The commit of the checkout this package runs from (``+dirty`` when it has changes),
    None for an installed package, ``unknown: …`` for a checkout git cannot read (git
    missing, a damaged repository). The checkout is trusted whoever owns it (``sudo runbot``
    in a user's checkout): its commit is only read."""
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None
    git = ["git", "-c", f"safe.directory={root}", "-C", str(root)]
    try:
        head = subprocess.run([*git, "rev-parse", "HEAD"], text=True,
                              capture_output=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run([*git, "status", "--porcelain", "--untracked-files=no"],
                               text=True, capture_output=True, timeout=5,
                               check=True).stdout.strip()
    except subprocess.CalledProcessError as exc:
        lines = (exc.stderr or "").strip().splitlines()
        return f"unknown: {lines[0][:120] if lines else 'git failed'}"
    except (OSError, subprocess.SubprocessError) as exc:
        return f"unknown: {type(exc).__name__}"
    return head + ("+dirty" if dirty else "")


def dependency_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in DEPENDENCIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def file_digest(path: Path) -> dict[str, Any]:
    """Path and SHA-256 of a file the run read, read in blocks (a log may be gigabytes);
    None where it cannot be read or is no regular file (a FIFO would wait for a writer, a
    device never end: :func:`~runbot_hw.input_files.open_input` refuses both)."""
    from runbot_hw.errors import ConfigError
    from runbot_hw.input_files import open_input

    digest: str | None = None
    try:
        with open_input(path, "file") as f:  # a BufferedReader, which file_digest reads raw
            digest = hashlib.file_digest(cast(io.BufferedReader, f), "sha256").hexdigest()
    except (OSError, ConfigError):
        pass
    return {"path": str(path), "sha256": digest}


def provenance(files: Mapping[str, Path] | None = None, seeds: Mapping[str, Any] | None = None,
               argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The provenance record of a run that read ``files`` (by role: config, calibration, ...)
    and drew from ``seeds``; ``argv`` is the command line (default: this process's)."""
    argv = list(argv if argv is not None else _command if _command is not None else sys.argv)
    now = time.time_ns()
    return {
        "package": {"name": "runbot_hw", "version": __version__, "git_commit": git_commit()},
        "dependencies": dependency_versions(),
        "python": platform.python_version(),
        "command": shlex.join(argv),
        "cwd": os.getcwd(),
        "host": {"name": socket.gethostname(), "platform": platform.platform()},
        "files": {role: file_digest(path) for role, path in (files or {}).items()},
        "seeds": dict(seeds or {}),
        "run_id": uuid.uuid4().hex,
        "created_utc": datetime.fromtimestamp(now / 1e9, UTC).isoformat(),
        "created_ns": now,
    }


_outputs: dict[str, Any] | None = None


def begin_outputs(files: Mapping[str, Path] | None = None,
                  seeds: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Make the one record every output of this command carries (an experiment's JSON, CSV
    and PNG alike): the files it read and the seeds it drew from."""
    global _outputs
    _outputs = provenance(files, seeds)
    return _outputs


def output_record() -> dict[str, Any]:
    """The record of this command's outputs (:func:`begin_outputs`; made bare when a library
    caller did not begin)."""
    return _outputs if _outputs is not None else begin_outputs()


def without_varying(record: Mapping[str, Any]) -> dict[str, Any]:
    """The record without its run id and times: what two identical runs share."""
    return {k: v for k, v in record.items() if k not in VARYING}


def png_metadata(record: Mapping[str, Any] | None = None) -> dict[str, str]:
    """The record as PNG text chunks (``matplotlib``'s ``savefig(metadata=...)``): the
    software, and the whole record as JSON under ``Provenance``."""
    import json

    record = output_record() if record is None else record
    return {"Software": f"runbot_hw {__version__}", "Provenance": json.dumps(record)}


def csv_header(record: Mapping[str, Any] | None = None) -> str:
    """The record as one comment line for the top of a CSV file (pandas: ``comment="#"``)."""
    import json

    record = output_record() if record is None else record
    return f"# provenance: {json.dumps(record)}\n"
