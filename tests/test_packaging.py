"""The systemd unit and the udev rule."""

import re
import shutil
import subprocess

import pytest

from runbot_hw.config import PROJECT_ROOT

UNIT = PROJECT_ROOT / "packaging" / "systemd" / "runbot.service"
RULE = PROJECT_ROOT / "packaging" / "udev" / "60-runbot-usbdux.rules"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze missing")
def test_systemd_accepts_the_unit(tmp_path):
    # the unit's binaries live under /opt once installed; point them at one that exists here
    unit = tmp_path / "runbot.service"
    unit.write_text(UNIT.read_text().replace("/opt/runbot_hw/.venv/bin/runbot", "/bin/true"))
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
