"""``runbot ctl``: one request to a running daemon over its control socket."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import EXIT_BOARD, EXIT_FAULT, EXIT_INPUT, log
from runbot_hw.daemon.command_table import COMMANDS, CommandRefused, from_words
from runbot_hw.errors import ConfigError, LogError


def register(sub: Any) -> None:
    arg = {"number": " VALUE", "rate": " VALUE", "name": " NAME", "text": " TEXT", None: ""}
    listing = "; ".join(f"{c.words}{arg[c.value]}: {c.help}" for c in COMMANDS)
    ctl = sub.add_parser(
        "ctl", help="talk to a running daemon over its control socket",
        description=f"Commands — {listing}. Anyone who can connect may send status and estop; "
        "the others need the daemon's user, root or its config's control_group. Exit status: "
        "0 done, 1 refused in the present state (e.g. start while latched) or not permitted "
        "to this user, 2 a bad request, 3 no daemon answers or it is busy.")
    ctl.add_argument("words", nargs="+", metavar="COMMAND",
                     help="the command and its argument, e.g. status, set w 0.05, reset")
    ctl.add_argument("--socket", type=Path, metavar="PATH",
                     help="control socket of the daemon (default: the service's, "
                     "/run/runbot/control.sock, when it is there, else this user's own, "
                     "/tmp/runbot-UID/control.sock)")
    ctl.add_argument("--json", action="store_true",
                     help="print the reply's result as JSON only (for scripts)")
    ctl.set_defaults(func=ctl_command)


def ctl_command(args: argparse.Namespace) -> int:
    from runbot_hw.control_client import request
    from runbot_hw.daemon.control_socket import SERVICE_SOCKET, find_socket, status_line

    try:
        line = from_words(args.words)
    except CommandRefused as exc:
        raise ConfigError(str(exc)) from None
    path = args.socket or find_socket()
    try:
        reply = request(path, line)
    except PermissionError:
        hint = ("; the service's socket admits the members of the runbot group: `sudo usermod "
                "-aG runbot USER`, then log in again" if path == SERVICE_SOCKET else "")
        raise LogError(f"{path}: not permitted to connect (this user may not enter "
                       f"{path.parent} or write to the socket){hint}") from None
    except OSError as exc:
        raise LogError(f"{path}: no daemon answers on this socket ({exc.strerror or exc})") \
            from None
    except ValueError:
        raise LogError(f"{path}: the daemon's reply is not JSON") from None
    if not isinstance(reply, dict) or "ok" not in reply:
        raise LogError(f"{path}: the daemon's reply is not a control reply: {reply!r:.200}")
    if not reply.get("ok"):
        log.error(str(reply.get("error")))
        # a refused request is bad input; valid but not now (latched) a fault; busy a daemon
        # problem, like no answer at all
        return {"input": EXIT_INPUT, "state": EXIT_FAULT, "permission": EXIT_FAULT}.get(
            reply.get("kind") or "", EXIT_BOARD)
    result = reply["result"]
    if args.json:
        print(json.dumps(result, indent=1, default=str))
    elif line["cmd"] == "status":
        print(status_line(result))
    else:
        print(", ".join(f"{k} {v}" for k, v in result.items()) if isinstance(result, dict)
              else result)
    return 0
