"""No function longer than 60 lines in the product, the research package or the benchmarks:
a reader sees one at a time (data tables are module-level constants, not functions)."""

from __future__ import annotations

import ast

import pytest
from project import PROJECT_ROOT

LIMIT = 60
ROOTS = ("runbot_hw", "firmware_io", "research/runbot_research", "benchmarks")


def long_functions(source: str) -> list[tuple[str, int]]:
    """(name, lines) of every function or method over the limit, nested ones included."""
    return [(node.name, node.end_lineno - node.lineno + 1)
            for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            and node.end_lineno is not None and node.end_lineno - node.lineno + 1 > LIMIT]


def test_the_check_counts_a_long_function():
    body = "\n".join(f"    x{i} = {i}" for i in range(LIMIT))
    assert long_functions(f"def short():\n    pass\n\ndef long():\n{body}\n") == \
        [("long", LIMIT + 1)]


@pytest.mark.parametrize("root", ROOTS)
def test_no_function_is_longer_than_60_lines(root):
    found = {f"{path.relative_to(PROJECT_ROOT)}: {name}": n
             for path in sorted((PROJECT_ROOT / root).rglob("*.py"))
             for name, n in long_functions(path.read_text(encoding="utf-8"))}
    assert found == {}
