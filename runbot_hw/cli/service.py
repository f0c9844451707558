"""``runbot service install``: the systemd service, from the files the package ships.

It writes the unit (its ``ExecStart=`` naming the ``runbot`` command of the environment that
runs this), the udev rules, the ``runbot`` system user and group (a sysusers.d file, then
systemd-sysusers, or useradd where there is no systemd-sysusers), ``/etc/runbot/runbot.yaml``
from the shipped default (never over an existing one) and the log folder. ``--dry-run``
prints each action and touches nothing; ``--root DIR`` installs under DIR as if it were ``/``
(an image being built, a test).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pwd
import shlex
import shutil
import subprocess
import sysconfig
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runbot_hw.cli.common import EXIT_FAULT, log
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.errors import ConfigError, RunbotError
from runbot_hw.input_files import open_input
from runbot_hw.terminal import printable

UNIT = "/etc/systemd/system/runbot.service"
RULES = "/etc/udev/rules.d"
SYSUSERS = "/etc/sysusers.d/runbot.conf"
CONFIG = "/etc/runbot/runbot.yaml"
LOG_DIR = "/var/log/runbot"
USER = "runbot"
HIDDEN = (("/home/", "ProtectHome=yes"), ("/root/", "ProtectHome=yes"),
          ("/run/user/", "ProtectHome=yes"), ("/tmp/", "PrivateTmp=yes"),
          ("/var/tmp/", "PrivateTmp=yes"))
"""Folders the unit's sandbox hides from the service, and the setting that hides each."""
NEXT = f"""next, as root:
  systemctl daemon-reload && systemctl enable --now runbot.service
  udevadm control --reload && udevadm trigger
  edit {CONFIG}: board, calibration; `control_group: runbot` lets that group drive
  usermod -aG {USER} USER   # lets USER reach the control socket and the boards"""


def register(sub: Any) -> None:
    service = sub.add_parser(
        "service", help="install the systemd service from this package",
        description="Install runbot.service and what it needs, from the files shipped in the "
        "package (docs/service.md).")
    verbs = service.add_subparsers(dest="verb", required=True, metavar="VERB")
    install = verbs.add_parser(
        "install", help="write the unit, udev rules, runbot user, config and log folder",
        description=f"Write {UNIT} (ExecStart= this environment's runbot), the udev rules in "
        f"{RULES}, {SYSUSERS} and the runbot user and group, {CONFIG} from the shipped "
        f"default unless it exists, and {LOG_DIR}. A unit or rule that differs is replaced, "
        "the old one kept beside it as .old. Run as root. Exit status: 0 done, 1 refused "
        "(not root, or the runbot command where the unit cannot see it), 3 a step failed.")
    install.add_argument("--dry-run", action="store_true",
                         help="print every action, change nothing")
    install.add_argument("--root", type=Path, default=Path("/"), metavar="DIR",
                         help="install under DIR as if it were / (an image, a test); the "
                         "unit still names this environment's runbot")
    install.set_defaults(func=install_command)


@dataclass(frozen=True)
class Step:
    text: str
    """What it does, as ``would <text>`` in a dry run."""
    run: Callable[[], str]
    """Does it; says what it did."""


def install_command(args: argparse.Namespace) -> int:
    root: Path = args.root
    if not root.is_dir():
        raise ConfigError(f"--root {root}: no such folder")
    runbot = installed_runbot()
    hidden = hidden_from_unit(runbot)
    real = root.resolve() == Path("/")
    if hidden and real and not args.dry_run:
        log.error(hidden)
        return EXIT_FAULT
    if hidden:
        log.warning(hidden)
    if real and not args.dry_run and os.geteuid() != 0:
        log.error("runbot service install writes to /etc and adds a system user: run it as "
                  "root (sudo), or with --dry-run to see what it would do")
        return EXIT_FAULT
    steps = plan(root, runbot)
    if args.dry_run:
        print("dry run: nothing is changed; runbot service install would")
    for step in steps:
        print(f"  {step.text}" if args.dry_run else step.run())
    print(NEXT)
    return 0


def plan(root: Path, runbot: Path) -> list[Step]:
    """Every action of an install under ``root``, in order."""
    unit = (SHIPPED / "systemd" / "runbot.service").read_text()
    unit = unit.replace("@RUNBOT@", systemd_quote(str(runbot)))
    exec_start = next(line for line in unit.splitlines() if line.startswith("ExecStart="))
    steps = [file_step(under(root, UNIT), unit.encode(), f"({exec_start})")]
    for rule in sorted((SHIPPED / "udev").glob("*.rules")):
        steps.append(file_step(under(root, f"{RULES}/{rule.name}"), rule.read_bytes()))
    sysusers = under(root, SYSUSERS)
    steps.append(file_step(sysusers, (SHIPPED / "systemd" / "runbot.sysusers").read_bytes()))
    steps.append(user_step(root, sysusers))
    default = SHIPPED / "config" / "runbot.yaml"
    steps.append(file_step(under(root, CONFIG), default.read_bytes(), f"(from {default})",
                           keep=True))
    steps.append(log_dir_step(root))
    return steps


def under(root: Path, path: str) -> Path:
    """``path`` inside ``root``; a ConfigError when a link on the way leads out of it (an
    image's ``etc -> /etc`` would have the install write to this machine's files)."""
    dest = root / path.lstrip("/")
    inside, reached = root.resolve(), dest.parent.resolve() / dest.name  # a link AT dest is
    # the file step's to judge (kept, or replaced): only the folders on the way are followed
    if not reached.is_relative_to(inside):
        raise ConfigError(f"--root {root}: {path} leads out of the root through a link (to "
                          f"{reached}); nothing was changed")
    return dest


def installed_runbot() -> Path:
    """The ``runbot`` command of the environment running this one."""
    scripts = Path(sysconfig.get_path("scripts"))
    candidate = scripts / "runbot"
    if candidate.is_file() and os.access(candidate, os.X_OK):
        return candidate.absolute()
    found = shutil.which("runbot")
    if found:
        return Path(found).absolute()
    raise RunbotError(f"cannot find this environment's runbot command (not in {scripts}, "
                      "not on PATH): install the package with pip first")


def hidden_from_unit(runbot: Path) -> str | None:
    """Why the unit could not run ``runbot`` from where it is, or None."""
    for folder, setting in HIDDEN:
        if str(runbot).startswith(folder):
            return (f"{runbot} is under {folder.rstrip('/')}, which the unit hides from the "
                    f"service ({setting}), so it would not start: install the package "
                    "elsewhere, e.g. python3 -m venv /opt/runbot")
    return None


def systemd_quote(word: str) -> str:
    """One word of an ``ExecStart=`` line: specifiers and variables escaped, quoted when it
    holds a space, a quote or a backslash."""
    word = word.replace("%", "%%").replace("$", "$$")
    if any(c in word for c in " \t\"'\\"):
        return '"' + word.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return word


def file_step(dest: Path, data: bytes, note: str = "", keep: bool = False) -> Step:
    """Write ``dest`` (mode 0644); with ``keep``, never over a file that exists. A folder in
    its place is refused now, before anything is written."""
    if dest.is_dir() and not dest.is_symlink():
        raise ConfigError(f"{dest}: is a folder, where the install writes a file; nothing "
                          "was changed")
    exists = dest.exists() or dest.is_symlink()
    if keep and exists:
        return Step(f"keep {dest}: it exists", lambda: f"kept {dest}: it exists")
    text = f"write {dest}"
    if exists:
        same = dest.is_file() and not dest.is_symlink() and dest.read_bytes() == data
        text = f"keep {dest}: up to date" if same else \
            f"replace {dest} (the old one kept as {dest.name}.old)"
    return Step(text + (f" {note}" if note else ""), lambda: write_file(dest, data, keep))


def write_file(dest: Path, data: bytes, keep: bool) -> str:
    """Write ``dest`` atomically (0644, folders 0755); a different old one is kept as
    ``.old``. With ``keep`` the file is created only if no file of that name exists."""
    dest.parent.mkdir(mode=0o755, parents=True, exist_ok=True)
    if keep:
        try:
            fd = os.open(dest, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
        except FileExistsError:
            return f"kept {dest}: it exists"
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        return f"wrote {dest}"
    old = dest.read_bytes() if dest.is_file() and not dest.is_symlink() else None
    if old == data:
        return f"{dest} is up to date"
    if old is not None:
        shutil.copy2(dest, dest.with_name(dest.name + ".old"))
    fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.")
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(data)
            os.fchmod(out.fileno(), 0o644)
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return f"wrote {dest}" + (f" (the old one kept as {dest.name}.old)" if old else "")


def lookup_user(root: Path, name: str) -> tuple[int, int] | None:
    """(uid, gid) of a user in ``root``'s user database, None when it has none."""
    if root.resolve() == Path("/"):
        try:
            entry = pwd.getpwnam(name)
        except KeyError:
            return None
        return entry.pw_uid, entry.pw_gid
    passwd = root / "etc" / "passwd"
    try:
        with open_input(passwd, "user database") as f:
            text = f.read(1 << 24).decode("utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{passwd}: cannot read the user database: {exc}") from None
    for number, line in enumerate(text.splitlines(), 1):
        fields = line.split(":")
        if len(fields) >= 4 and fields[0] == name:
            ids = fields[2], fields[3]
            if not all(i.isdigit() and int(i) < 2**32 - 1 for i in ids):
                raise ConfigError(f"{passwd}: line {number}: the user {name} has uid:gid "
                                  f"{printable(':'.join(ids))[:40]}, not numbers below 2³²-1")
            return int(ids[0]), int(ids[1])
    return None


def user_command(root: Path, sysusers: Path) -> list[str]:
    """How this machine adds the system user: systemd-sysusers, else useradd."""
    rooted = root.resolve() != Path("/")
    found = shutil.which("systemd-sysusers")
    if found:
        return [found, *([f"--root={root}"] if rooted else []), str(sysusers.absolute())]
    found = shutil.which("useradd")
    if found:
        return [found, "--system", "--user-group", "--home-dir", "/", "--no-create-home",
                "--shell", "/usr/sbin/nologin", "--comment", "RunBot controller",
                *(["--root", str(root.absolute())] if rooted else []), USER]
    raise RunbotError("neither systemd-sysusers nor useradd is installed: add the system "
                      f"user {USER} and its group by hand")


def user_step(root: Path, sysusers: Path) -> Step:
    ids = lookup_user(root, USER)
    if ids is not None:
        return Step(f"keep the user {USER}: it exists (uid {ids[0]})",
                    lambda: f"the user {USER} exists (uid {ids[0]})")
    argv = user_command(root, sysusers)

    def run() -> str:
        (root / "etc").mkdir(mode=0o755, parents=True, exist_ok=True)
        done = subprocess.run(argv, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            said = done.stderr.strip().splitlines() or ["no message"]
            raise RunbotError(f"{shlex.join(argv)} failed (exit {done.returncode}): {said[-1]}")
        made = lookup_user(root, USER)
        if made is None:
            raise RunbotError(f"{shlex.join(argv)} did not add the user {USER}")
        return f"added the system user and group {USER} (uid {made[0]})"

    return Step(f"run {shlex.join(argv)} (the user and group {USER})", run)


def log_dir_step(root: Path) -> Step:
    folder = under(root, LOG_DIR)
    if (folder.exists() or folder.is_symlink()) and not folder.is_dir():
        raise ConfigError(f"{folder}: exists and is not a folder, where the logs go; nothing "
                          "was changed")

    def run() -> str:
        ids = lookup_user(root, USER)
        if ids is None:
            raise RunbotError(f"{folder}: the user {USER} does not exist to own it")
        folder.mkdir(mode=0o750, parents=True, exist_ok=True)
        os.chown(folder, *ids, follow_symlinks=False)
        os.chmod(folder, 0o750, follow_symlinks=False)
        return f"made {folder} (mode 0750, owner {USER})"

    return Step(f"make {folder} (mode 0750, owner {USER})", run)
