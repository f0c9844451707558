"""The user documentation keeps up with the code: the command reference is what the parsers
print, every relative link resolves, the README stays short and leads with the two
commands."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from project import PROJECT_ROOT

from runbot_hw.cli.reference import reference

DOCS = PROJECT_ROOT / "docs"
PAGES = sorted([PROJECT_ROOT / "README.md", PROJECT_ROOT / "CHANGELOG.md", *DOCS.glob("*.md")])


def test_the_command_reference_is_what_the_parsers_print():
    """Written by the documented command in a fresh interpreter, as a person would."""
    fresh = subprocess.run([sys.executable, "-m", "runbot_hw.cli.reference"], cwd=PROJECT_ROOT,
                           capture_output=True, text=True, timeout=120, check=True).stdout
    committed = (DOCS / "cli.md").read_text(encoding="utf-8")
    assert committed == fresh, (
        "docs/cli.md is stale: python -m runbot_hw.cli.reference > docs/cli.md")


def test_the_reference_has_every_command():
    text = reference()
    for command in ("run", "ctl", "sim", "calibrate", "log info", "log recover", "replay",
                    "train-im", "experiment exp1", "experiment exp2"):
        assert f"\n## runbot {command}\n" in text, command


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    text = page.read_text(encoding="utf-8")
    broken = []
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if re.match(r"[a-z]+:", target):  # http:, mailto:
            continue
        if not (page.parent / target).exists():
            broken.append(target)
    assert broken == []


def test_the_readme_is_short_and_starts_with_the_two_commands():
    lines = (PROJECT_ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 150
    assert lines[:5] == ["# runbot_hw", "", "```", "make run", "make test"]


def test_ci_runs_exactly_the_readmes_test_command():
    ci = (PROJECT_ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert [line for line in ci if line and not line.startswith(("#", "set ", "cd "))] \
        == ["make test"]
