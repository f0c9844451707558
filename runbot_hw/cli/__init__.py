"""The ``runbot`` command: one module per command, the only package that prints.

    common.py       exit statuses, argument types, the settings group, output checks, logging
    run.py          run (the daemon), safe-off
    doctor.py       doctor: what is ready for a board, and the fix for what is not
    jog.py          jog: one joint or the UBC by hand, with a dead-man
    ctl.py          ctl: one request to a running daemon
    service.py      service install: the systemd unit, udev rules, user, config, log folder
    sim.py          sim: one trial on the simulated RunBot
    calibrate.py    calibrate
    log.py          log info | cat | export | merge | recover
    im.py           im export | import (FANN files)
    train_im.py     train-im
    replay.py       replay
    experiment.py   experiment walks | fig4 | exp1 | exp2 | report

Each module's ``register(subparsers)`` adds its parser and sets ``func``. Exit status: 0 done,
1 a fault (the run ended on one, a check failed, a request refused in the present state),
2 bad input, 3 a board or log error; every error is one line naming what is wrong.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import threading
from collections.abc import Sequence

from firmware_io.errors import BoardConfigError, BoardError
from runbot_hw import __version__
from runbot_hw.cli import (
    calibrate,
    ctl,
    doctor,
    experiment,
    im,
    jog,
    replay,
    run,
    service,
    sim,
    train_im,
)
from runbot_hw.cli import log as log_command
from runbot_hw.cli.common import (
    EXIT_BOARD,
    EXIT_FAULT,
    EXIT_INPUT,
    EXIT_OK,
    log,
    setup_logging,
)
from runbot_hw.errors import ConfigError, LogError, RunbotError
from runbot_hw.offline.calibrate import CalibrationRefused
from runbot_hw.terminal import printable

__all__ = ["EXIT_BOARD", "EXIT_FAULT", "EXIT_INPUT", "EXIT_OK", "main", "parser"]

MODULES = (run, ctl, service, sim, calibrate, jog, doctor, log_command, im, train_im, replay,
           experiment)


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(
        prog="runbot",
        description="Controller for RunBot, a reflexive neural biped with an efference-copy "
        "body controller (Schröder-Schetelig et al. 2010). Exit status: 0 done, 1 a fault, "
        "2 bad input, 3 a board or log error.")
    top.add_argument("--version", action="version", version=f"runbot_hw {__version__}")
    top.add_argument("-v", "--verbose", action="count", default=0,
                     help="more messages on stderr (debug)")
    top.add_argument("-q", "--quiet", action="count", default=0,
                     help="fewer messages: -q warnings and errors, -qq errors only")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in MODULES:
        module.register(sub)
    return top


class Stopped(KeyboardInterrupt):
    """A terminating signal turned into an exception, so that every ``with board`` and
    ``finally`` on the way out runs (safe-off, a finished log) as for Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum: int, _frame: object) -> None:
    raise Stopped(signum)


def _stop_on_signals() -> None:
    """For the commands other than ``run`` (whose daemon handles signals itself)."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        return
    for name in ("SIGTERM", "SIGHUP", "SIGQUIT"):
        signal.signal(getattr(signal, name), _raise_stopped)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit status. Errors become one line on stderr (control
    characters escaped: a message may quote a file); output cut short by a closed pipe
    (``| head``) ends quietly with status 0, as Unix tools do."""
    from runbot_hw.provenance import set_command

    set_command(["runbot", *(sys.argv[1:] if argv is None else argv)])
    for stream in (sys.stdout, sys.stderr):  # a name the terminal's encoding cannot show
        if isinstance(stream, io.TextIOWrapper):
            stream.reconfigure(errors="backslashreplace")
    try:
        code = _run(argv)
        if sys.stdout is not None:
            sys.stdout.flush()
        return code
    except BrokenPipeError:
        if not _stdout_gone():
            log.error(f"broken pipe: {printable(sys.exc_info()[1])}")
            return EXIT_BOARD
        _quiet_stdout()
        return EXIT_OK
    except KeyboardInterrupt:  # before a command started (its own handlers catch it later)
        return 130


def _run(argv: Sequence[str] | None) -> int:
    args = parser().parse_args(argv)
    setup_logging(args.verbose - args.quiet)
    if args.command != "run":
        _stop_on_signals()
    try:
        return int(args.func(args))
    except (ConfigError, BoardConfigError) as exc:
        log.error(printable(exc))
        return EXIT_INPUT
    except CalibrationRefused as exc:
        log.error(f"calibration refused: {printable(exc)}")
        return EXIT_FAULT
    except (BoardError, LogError, RunbotError) as exc:
        log.error(printable(exc))
        return EXIT_BOARD
    except BrokenPipeError:
        raise
    except OSError as exc:  # an output that cannot be written, a device gone mid-run
        where = f"{exc.filename}: " if exc.filename else ""
        log.error(printable(f"{where}{exc.strerror or exc}"))
        return EXIT_BOARD
    except Stopped as exc:
        log.warning(f"stopped by signal {exc.signum}")
        return 128 + exc.signum
    except KeyboardInterrupt:
        return 130


def _stdout_gone() -> bool:
    """True when stdout is a pipe whose reader has closed it (and not, say, a socket of
    ours that broke)."""
    import select

    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return True  # no file behind it: the stream itself raised
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(events & select.POLLERR for _, events in poller.poll(0))


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush finds no broken pipe
    (else it prints an error on the way out)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (AttributeError, OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
