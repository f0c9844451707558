"""Writing output files safely, for every command: an output is never one of the inputs, a
directory or in a folder that does not exist, and it appears whole or not at all."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def same_file(a: Path, b: Path) -> bool:
    """True when ``a`` and ``b`` name one file (also through links)."""
    try:
        return a.resolve() == b.resolve() or (b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def output_problem(path: Path) -> str | None:
    """Why ``path`` cannot take a new file (a directory, a missing folder), or None. Nothing
    is created to make it fit."""
    if path.is_dir():
        return "is a directory; pass a file name"
    if not path.parent.is_dir():
        return f"folder {path.parent} does not exist"
    return None


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A file beside ``path`` to write into; renamed over ``path`` when the block ends
    normally, removed when it raises (so a failure leaves the old file as it was)."""
    partial = path.with_name(f".{path.name}.partial")
    try:
        yield partial
        partial.replace(path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
