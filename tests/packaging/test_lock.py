"""The lock file and pyproject agree: every dependency pyproject declares (runtime, every extra,
the build backend) is locked at one exact version inside its range, with hashes, and the
environment the tests run in holds exactly the locked versions."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[2]
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)")


def locked(text: str) -> dict[str, tuple[Version, int]]:
    """Package name -> (pinned version, number of hashes) from a pip-compile lock."""
    pins: dict[str, tuple[Version, int]] = {}
    name = None
    for line in text.splitlines():
        match = PIN.match(line)
        if match:
            name = canonicalize_name(match[1])
            if name in pins:
                raise AssertionError(f"{name} is locked twice")
            pins[name] = (Version(match[2]), 0)
        elif name and line.strip().startswith("--hash=sha256:"):
            version, hashes = pins[name]
            pins[name] = (version, hashes + 1)
        elif line and not line[0].isspace():
            name = None
    return pins


def declared() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    texts = list(project["project"]["dependencies"])
    for extra in project["project"].get("optional-dependencies", {}).values():
        texts += extra
    texts += project["build-system"]["requires"]
    return [Requirement(t) for t in texts]


LOCK = locked((ROOT / "requirements.lock").read_text())
RUN_LOCK = locked((ROOT / "requirements-run.lock").read_text())


def test_the_lock_parser_reads_pins_and_hashes():
    pins = locked("a-b==1.2 \\\n    --hash=sha256:00\\\n    --hash=sha256:11\n    # via x\n"
                  "c==3\n")
    assert pins == {"a-b": (Version("1.2"), 2), "c": (Version("3"), 0)}


@pytest.mark.parametrize("requirement", declared(), ids=str)
def test_every_declared_dependency_is_locked_inside_its_range(requirement):
    if requirement.marker is not None and not requirement.marker.evaluate():
        pytest.skip(f"{requirement}: not for this platform")
    name = canonicalize_name(requirement.name)
    assert name in LOCK, f"{requirement} is not in requirements.lock: run make lock"
    version, _ = LOCK[name]
    assert requirement.specifier.contains(version, prereleases=True), (
        f"requirements.lock has {name}=={version}, outside pyproject's {requirement}")


def test_pyproject_keeps_ranges_not_pins():
    """The wheel is installed into labs' own environments: it must not pin exact versions."""
    pinned = [str(r) for r in declared() if any(s.operator in ("==", "===")
                                                 for s in r.specifier)]
    assert pinned == []


def test_every_locked_package_has_hashes():
    assert LOCK, "requirements.lock holds no pins"
    assert [name for name, (_, hashes) in LOCK.items() if hashes == 0] == []


def test_the_test_environment_holds_exactly_the_locked_versions():
    wrong = {}
    for name, (version, _) in LOCK.items():
        try:
            installed = Version(metadata.version(name))
        except metadata.PackageNotFoundError:
            wrong[name] = "missing"
            continue
        if installed != version:
            wrong[name] = f"{installed} installed, {version} locked"
    assert wrong == {}


def test_the_runtime_lock_is_the_full_locks_versions_for_the_runtime_alone():
    assert RUN_LOCK, "requirements-run.lock holds no pins"
    differ = {name: (version, LOCK.get(name, (None,))[0])
              for name, (version, _) in RUN_LOCK.items()
              if LOCK.get(name, (None,))[0] != version}
    assert differ == {}
    runtime = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    missing = [r for r in map(Requirement, runtime)
               if canonicalize_name(r.name) not in RUN_LOCK]
    assert missing == []
    assert "pytest" not in RUN_LOCK and "mypy" not in RUN_LOCK
