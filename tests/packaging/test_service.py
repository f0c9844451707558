"""``runbot service install``, and the installed unit's own command line run as the unit
would run it: the control socket for ``ctl``, the live view for a Foxglove client."""

from __future__ import annotations

import shlex
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from hostile import one_error_line, run_cli
from processes import NOBODY, address_family_filter, as_user
from service_unit import UNIT, ctl_json, foxglove_hello, start_unit, unit_settings

from runbot_hw.cli import service
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.control_socket import SERVICE_SOCKET
from runbot_hw.recording.reader import read_log

RUNBOT = Path(sysconfig.get_path("scripts")) / "runbot"
"""This environment's runbot: what the installed unit must name."""
INSTALLED = [UNIT, "etc/udev/rules.d/60-runbot-cpu-latency.rules",
             "etc/udev/rules.d/60-runbot-serial.rules", "etc/udev/rules.d/60-runbot-usbdux.rules",
             "etc/sysusers.d/runbot.conf", "etc/runbot/runbot.yaml"]


def tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.fixture
def root(tmp_path: Path) -> Path:
    folder = tmp_path / "root"
    folder.mkdir()
    return folder


def test_dry_run_output_names_each_file_the_user_and_the_next_steps(capsys, root):
    from runbot_hw.cli import main

    assert main(["service", "install", "--dry-run", "--root", str(root)]) == 0
    out = capsys.readouterr().out
    assert tree(root) == []  # nothing made
    assert out.startswith("dry run: nothing is changed")
    for path in INSTALLED:
        assert f"write {root / path}" in out, path
    assert f"ExecStart={RUNBOT} run --config /etc/runbot/runbot.yaml" in out
    assert "(the user and group runbot)" in out
    assert any(tool in out for tool in ("systemd-sysusers", "useradd"))
    assert f"make {root}/var/log/runbot (mode 0750, owner runbot)" in out
    assert "systemctl daemon-reload && systemctl enable --now runbot.service" in out


def test_install_writes_the_unit_rules_user_config_and_log_folder(capsys, root):
    code, err = run_cli(capsys, "service", "install", "--root", str(root))
    assert code == 0, err
    unit = (root / UNIT).read_text()
    assert "@RUNBOT@" not in unit
    exec_start = shlex.split(unit_settings(unit)["ExecStart"][0])
    assert exec_start[0] == str(RUNBOT) and Path(exec_start[0]).is_file()
    assert unit_settings(unit)["ExecStopPost"] == [f"{RUNBOT} safe-off --config "
                                                   "/etc/runbot/runbot.yaml"]
    for rule in (SHIPPED / "udev").glob("*.rules"):
        assert (root / "etc/udev/rules.d" / rule.name).read_bytes() == rule.read_bytes()
    assert (root / "etc/runbot/runbot.yaml").read_bytes() == \
        (SHIPPED / "config" / "runbot.yaml").read_bytes()
    users = [line.split(":") for line in (root / "etc/passwd").read_text().splitlines()]
    (runbot,) = [u for u in users if u[0] == "runbot"]
    assert runbot[6] == "/usr/sbin/nologin"
    logs = (root / "var/log/runbot").stat()
    assert logs.st_mode & 0o7777 == 0o750 and logs.st_uid == int(runbot[2])
    for path in INSTALLED:
        assert (root / path).stat().st_mode & 0o7777 == 0o644, path


def test_a_second_install_keeps_the_config_and_the_old_unit(capsys, root):
    assert run_cli(capsys, "service", "install", "--root", str(root))[0] == 0
    config, unit = root / "etc/runbot/runbot.yaml", root / UNIT
    config.write_text("board: mock://  # edited by the lab\n")
    unit.write_text(unit.read_text() + "# edited\n")
    assert run_cli(capsys, "service", "install", "--root", str(root))[0] == 0
    assert config.read_text() == "board: mock://  # edited by the lab\n"
    assert unit.read_text() == (SHIPPED / "systemd/runbot.service").read_text().replace(
        "@RUNBOT@", str(RUNBOT))
    assert unit.with_name("runbot.service.old").read_text().endswith("# edited\n")


def test_a_config_planted_as_a_link_is_never_written_through(capsys, root, tmp_path):
    target = tmp_path / "precious"
    target.write_text("keep me")
    (root / "etc/runbot").mkdir(parents=True)
    (root / "etc/runbot/runbot.yaml").symlink_to(target)
    assert run_cli(capsys, "service", "install", "--root", str(root))[0] == 0
    assert target.read_text() == "keep me"


def test_install_as_another_user_than_root_is_refused():
    from runbot_hw.cli import main

    assert as_user(NOBODY, NOBODY, [], lambda: main(["-qq", "service", "install"])) == 1


def test_a_runbot_the_unit_cannot_see_is_refused(capsys, monkeypatch, root):
    monkeypatch.setattr(service, "installed_runbot", lambda: Path("/home/lab/venv/bin/runbot"))
    code, err = run_cli(capsys, "service", "install")
    assert code == 1 and "ProtectHome=yes" in one_error_line(err) and "/home" in err
    code, err = run_cli(capsys, "service", "install", "--dry-run", "--root", str(root))
    assert code == 0 and "warning" in err and "ProtectHome=yes" in err


def test_a_missing_root_is_named(capsys, tmp_path):
    code, err = run_cli(capsys, "service", "install", "--root", str(tmp_path / "none"))
    assert code == 2 and f"--root {tmp_path / 'none'}: no such folder" in one_error_line(err)


@pytest.mark.parametrize(("path", "word"), [
    ("/opt/runbot/bin/runbot", "/opt/runbot/bin/runbot"),
    ("/opt/run bot/bin/runbot", '"/opt/run bot/bin/runbot"'),
    ("/opt/100%/bin/runbot", "/opt/100%%/bin/runbot"),
    ("/opt/$HOME/runbot", "/opt/$$HOME/runbot")])
def test_the_exec_path_is_quoted_for_systemd(path, word):
    assert service.systemd_quote(path) == word


def test_the_unit_and_the_tools_agree_on_the_socket_and_the_address_families():
    settings = unit_settings((SHIPPED / "systemd/runbot.service").read_text())
    assert settings["RuntimeDirectory"] == [SERVICE_SOCKET.parent.name]
    assert settings["RuntimeDirectoryMode"] == ["0750"]  # what socket_access accepts
    families = settings["RestrictAddressFamilies"][0].split()
    assert {"AF_UNIX", "AF_INET", "AF_INET6"} <= set(families)
    assert settings["IPAddressDeny"] == ["any"] and settings["IPAddressAllow"] == ["localhost"]
    assert settings["KillMode"] == ["mixed"]


@pytest.mark.slow
def test_the_installed_units_command_serves_ctl_and_a_foxglove_client(capsys, root,
                                                                      tmp_path):
    assert run_cli(capsys, "service", "install", "--root", str(root))[0] == 0
    run = start_unit(root, tmp_path, ["--live", "127.0.0.1:0"])
    try:
        run.wait_ready()  # READY=1 sent, as Type=notify waits for
        assert run.socket.stat().st_mode & 0o777 == 0o660
        status = ctl_json(RUNBOT, run.socket, "status")
        assert status["state"] == "running" and status["board"]["scheme"] == "sim"
        live = status["live"]
        assert isinstance(live, dict) and live["running"]
        subprotocol, (info, advertise) = foxglove_hello(live["address"])
        assert subprotocol == "foxglove.sdk.v1"
        assert info["op"] == "serverInfo" and advertise["op"] == "advertise"
        assert "/runbot/tick" in {c["topic"] for c in advertise["channels"]}
        code, out, err = run.stop()
    finally:
        run.kill()
    assert code == 0, err
    (path,) = run.log_dir.glob("run-*.mcap")
    assert read_log(path).complete and str(path) in out


@pytest.mark.slow
def test_the_old_units_address_families_kept_the_live_view_out(capsys, root, tmp_path):
    """Without AF_INET the live view cannot bind its port: what RestrictAddressFamilies=
    AF_UNIX AF_NETLINK did (the seccomp filter of the test is what systemd installs)."""
    assert run_cli(capsys, "service", "install", "--root", str(root))[0] == 0
    run = start_unit(root, tmp_path, ["--live", "127.0.0.1:0"], ["AF_UNIX", "AF_NETLINK"])
    try:
        with pytest.raises(AssertionError, match="Address family not supported"):
            run.wait_ready()
    finally:
        run.kill()
    assert run.proc.returncode == 2


def test_the_test_confinement_bites():
    """The seccomp filter used above refuses a family it was not given."""
    confine = address_family_filter(["AF_UNIX"])
    if confine is None:
        pytest.skip("the seccomp filter is built for x86-64 Linux only")
    done = subprocess.run([sys.executable, "-c", "import socket; socket.socket(socket.AF_UNIX);"
                           "socket.socket(socket.AF_INET)"], preexec_fn=confine,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "Address family not supported" in done.stderr
