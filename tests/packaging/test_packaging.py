"""The systemd unit and the udev rules, as the package ships them."""

import re
import shutil
import subprocess

import pytest

from runbot_hw.config.shipped_files import SHIPPED

UNIT = SHIPPED / "systemd" / "runbot.service"
RULE = SHIPPED / "udev" / "60-runbot-usbdux.rules"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze missing")
def test_systemd_accepts_the_unit(tmp_path):
    # the installer names the runbot command; point the unit at one that exists here
    unit = tmp_path / "runbot.service"
    unit.write_text(UNIT.read_text().replace("@RUNBOT@", "/bin/true"))
    proc = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "runbot.service" not in proc.stderr, proc.stderr


def test_unit_has_what_the_daemon_relies_on():
    text = UNIT.read_text()
    for line in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "ExecStopPost=",
                 "LogsDirectory=runbot", "RuntimeDirectory=runbot", "LimitRTPRIO=",
                 "LimitMEMLOCK=", "DeviceAllow=char-usb_device rw"):
        assert line in text, line
    assert "PrivateDevices=yes" not in text  # it would hide the USB-DUX


def test_udev_rule_covers_both_usbdux_ids():
    ids = re.findall(r'ATTR\{idProduct\}=="(\w+)"', RULE.read_text())
    assert sorted(ids) == ["0001", "0002"]
    assert 'ATTR{idVendor}=="13d8"' in RULE.read_text() and 'GROUP="runbot"' in RULE.read_text()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze missing")
def test_systemd_rates_the_unit_3_or_better(tmp_path):
    unit = tmp_path / "runbot.service"
    unit.write_text(UNIT.read_text().replace("@RUNBOT@", "/bin/true"))
    proc = subprocess.run(["systemd-analyze", "security", "--offline=true", str(unit)],
                          capture_output=True, text=True, timeout=60)
    found = re.search(r"Overall exposure level for runbot\.service: ([\d.]+)", proc.stdout)
    assert found, proc.stdout[-500:] + proc.stderr
    assert float(found.group(1)) <= 3.0, proc.stdout
    # what the daemon needs is still there
    for allowed in ("SystemCallFilter=@system-service", "LimitRTPRIO=", "LimitMEMLOCK="):
        assert allowed in UNIT.read_text()
    assert "RestrictRealtime=yes" not in UNIT.read_text()  # SCHED_FIFO is the point
    assert "@resources" not in UNIT.read_text().split("SystemCallFilter=~")[1].split("\n")[0]


def test_unit_waits_for_no_network():
    assert "network.target" not in UNIT.read_text()


def test_udev_rules_link_and_tag_the_boards():
    serial = (SHIPPED / "udev" / "60-runbot-serial.rules").read_text()
    rules = [line for line in serial.splitlines() if line and not line.startswith("#")]
    assert rules and all('SYMLINK+="runbot-serial"' in r and 'TAG+="systemd"' in r
                         and 'GROUP="runbot"' in r for r in rules)
    usbdux = [line for line in RULE.read_text().splitlines() if line.startswith("SUBSYSTEM")]
    assert usbdux and all('TAG+="systemd"' in r for r in usbdux)
