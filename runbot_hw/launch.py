"""The ``runbot`` command's entry point: imports the command line (numpy, MuJoCo and the rest
take a moment) where a Ctrl-C meanwhile ends the program quietly with status 130, as it does
once a command runs, instead of with a traceback of the import."""

from __future__ import annotations

import sys


def main() -> int:
    try:
        from runbot_hw.cli import main as run
    except KeyboardInterrupt:
        return 130
    return run()


if __name__ == "__main__":
    sys.exit(main())
