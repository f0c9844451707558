"""The command-line reference, docs/cli.md, written from the parsers themselves so that it
cannot drift from them: ``python -m runbot_hw.cli.reference > docs/cli.md`` (a test checks
that the committed page is what this writes)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator

WIDTH = 100
"""The help's line width, fixed so that the page does not depend on the terminal."""


def subcommands(parser: argparse.ArgumentParser) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """(name, parser) of every command below ``parser``, depth first, in the order defined."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield name, sub
                for deeper, subsub in subcommands(sub):
                    yield f"{name} {deeper}", subsub


def reference() -> str:
    """docs/cli.md's text."""
    os.environ["COLUMNS"] = str(WIDTH)  # argparse sizes its help from this
    from runbot_hw.cli import parser
    from runbot_hw.cli.experiment import PLUGINS

    top = parser()
    lines = ["# The `runbot` command", "",
             "Every command and option, as `--help` prints them (this page is written from the",
             "parsers by `python -m runbot_hw.cli.reference > docs/cli.md`). Exit status of",
             "every command: 0 done, 1 a fault, 2 bad input, 3 a board or log error.", "",
             "```", top.format_help().rstrip(), "```", ""]
    for name, sub in subcommands(top):
        origin = PLUGINS.get(name.removeprefix("experiment "))
        lines += [f"## runbot {name}", ""]
        if origin and name.startswith("experiment "):
            lines += [f"From the research package (`{origin}`), when it is installed.", ""]
        lines += ["```", sub.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.stdout.write(reference())
