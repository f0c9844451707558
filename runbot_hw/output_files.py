"""Writing output files safely, for every command: an output is never one of the inputs, a
directory or in a folder that does not exist, it appears whole or not at all, and no name
that someone else could have made first (a planted symlink) is ever written through.

Two ways to get there: :func:`replacing` writes inside a private folder (mode 0700, made
beside the output under a fresh name) and renames the finished file over the output, which
replaces a link there rather than following it; :func:`create_new` creates a file only if
its name is free (``O_CREAT|O_EXCL|O_NOFOLLOW``), for the logs a daemon writes.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

NEW_FILE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
"""Create, and only if nothing (a file, a link, a dangling link) has the name yet."""


def same_file(a: Path, b: Path) -> bool:
    """True when ``a`` and ``b`` name one file (also through links; a link loop names none)."""
    try:
        return a.resolve() == b.resolve() or (b.exists() and os.path.samefile(a, b))
    except (OSError, RuntimeError):  # RuntimeError: a symlink loop (Python before 3.13)
        return False


def output_problem(path: Path) -> str | None:
    """Why ``path`` cannot take a new file (a directory, a missing folder), or None. Nothing
    is created to make it fit."""
    if path.is_dir():
        return "is a directory; pass a file name"
    if not path.parent.is_dir():
        return f"folder {path.parent} does not exist"
    return None


def create_new(path: Path) -> BinaryIO:
    """A new file at ``path`` for writing; FileExistsError when anything has that name
    already, a symlink included (it is never followed)."""
    fd = os.open(path, NEW_FILE, 0o666)
    return os.fdopen(fd, "wb")


@contextmanager
def private_folder(beside: Path) -> Iterator[Path]:
    """A new folder only this user can enter (0700), in ``beside``'s folder, removed with
    whatever is left in it when the block ends."""
    # the name's first 200 bytes: any legal name (255 bytes) still makes a legal folder name
    stem = os.fsdecode(os.fsencode(beside.name)[:200])
    folder = Path(tempfile.mkdtemp(prefix=f".{stem}.", suffix=".partial", dir=beside.parent))
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A path to write the output into, in a private folder beside ``path`` (same name, so a
    writer that goes by the suffix, as matplotlib does, still does); renamed over ``path``
    when the block ends normally. When it raises, nothing is left behind and an old file at
    ``path`` is as it was. A link at ``path`` is replaced, never written through."""
    with private_folder(path) as folder:
        partial = folder / path.name
        yield partial
        partial.replace(path)
