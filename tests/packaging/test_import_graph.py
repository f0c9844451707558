"""The layout's rule, read from the code's own imports (module level and inside functions):
each room imports only rooms below it, the boards know nothing of the controller, and no
product module imports the research package."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from project import PROJECT_ROOT

FLOORS = ["firmware_io", "runbot_hw", "runbot_hw.controller", "runbot_hw.config",
          "runbot_hw.recording", "runbot_hw.live", "runbot_hw.daemon", "runbot_hw.offline",
          "runbot_hw.experiment", "runbot_hw.cli", "runbot_hw.launch"]
"""The product's rooms from the bottom up; ``runbot_hw`` alone is its small shared modules;
``launch``, the ``runbot`` command's entry point, stands above the command line it imports."""


def module_name(path: Path) -> str:
    parts = path.relative_to(PROJECT_ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path) -> set[str]:
    """Every module ``path`` imports, and every dotted string naming one of ours (a module
    started with ``-m`` or loaded by name)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and node.value.startswith(("runbot_research", "runbot_hw.", "firmware_io.")) \
                and " " not in node.value:
            names.add(node.value)
    return names


def floor(module: str) -> int | None:
    best = None
    for i, room in enumerate(FLOORS):
        if module == room or module.startswith(room + "."):
            best = i
    return best


PRODUCT = sorted(p for top in ("runbot_hw", "firmware_io")
                 for p in (PROJECT_ROOT / top).rglob("*.py"))


def test_the_product_is_all_there():
    assert len(PRODUCT) > 50


@pytest.mark.parametrize("path", PRODUCT, ids=lambda p: module_name(p))
def test_no_product_module_imports_research_code(path):
    assert [n for n in imported(path) if n.split(".")[0] == "runbot_research"] == []


@pytest.mark.parametrize("path", PRODUCT, ids=lambda p: module_name(p))
def test_each_room_imports_only_rooms_below_it(path):
    here = floor(module_name(path))
    assert here is not None
    upward = sorted(n for n in imported(path)
                    if n.split(".")[0] in ("runbot_hw", "firmware_io")
                    and (there := floor(n)) is not None and there > here
                    and not (here == 1 and n == "runbot_hw"))
    assert upward == [], f"{module_name(path)} reaches up to {upward}"


def test_the_floor_of_a_module_is_its_deepest_room():
    assert floor("runbot_hw.errors") == 1
    assert floor("runbot_hw.daemon.control_loop") == FLOORS.index("runbot_hw.daemon")
    assert floor("firmware_io.sim.board") == 0
    assert floor("numpy") is None
