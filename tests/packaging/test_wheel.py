"""The package as a user gets it: the wheel, installed into a fresh venv outside the tree, run
from an empty folder. Slow (it builds and installs; a minute or two with a warm pip cache)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from project import PROJECT_ROOT
from service_unit import ctl_json, foxglove_hello, start_unit

pytestmark = pytest.mark.slow


def run(*argv: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The ``runbot`` command of a fresh venv that has only the wheel and its runtime
    dependencies, at the versions of requirements-run.lock (as a lab installs it)."""
    root = tmp_path_factory.mktemp("wheel")
    dist = root / "dist"
    source = root / "source"  # a clean copy: a build/ left in the tree would go into the wheel
    shutil.copytree(PROJECT_ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "build", "logs", "*.egg-info", "__pycache__", ".*_cache"))
    built = run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                "--quiet", "-w", str(dist), str(source), cwd=root)
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = dist.glob("runbot_hw-*.whl")
    digest = hashlib.sha256(wheel.read_bytes()).hexdigest()
    requirements = root / "requirements.txt"
    requirements.write_text((PROJECT_ROOT / "requirements-run.lock").read_text()
                            + f"runbot_hw @ {wheel.as_uri()} --hash=sha256:{digest}\n")
    env_dir = root / "venv"
    venv.create(env_dir, with_pip=True)
    pip = run(str(env_dir / "bin" / "python"), "-m", "pip", "install", "--quiet",
              "--disable-pip-version-check", "--require-hashes", "-r", str(requirements),
              cwd=root)
    assert pip.returncode == 0, pip.stderr[-2000:]
    return env_dir / "bin" / "runbot"


@pytest.fixture
def empty(tmp_path) -> Path:
    folder = tmp_path / "empty"
    folder.mkdir()
    return folder


def test_the_wheel_carries_the_shipped_files(installed):
    site = next(installed.parent.parent.glob("lib/python*/site-packages"))
    shipped = site / "runbot_hw" / "shipped"
    for name in ("config/runbot.yaml", "config/mock.yaml", "calibration/sim.yaml",
                 "calibration/mock.yaml", "calibration/gaits.yaml",
                 "calibration/im/paper-table2.yaml", "calibration/im/sim-level.yaml",
                 "systemd/runbot.service", "systemd/runbot.sysusers",
                 "udev/60-runbot-usbdux.rules", "udev/60-runbot-serial.rules",
                 "udev/60-runbot-cpu-latency.rules", "foxglove-layout.json"):
        assert (shipped / name).is_file(), name
    assert (site / "firmware_io" / "sim" / "runbot.xml").is_file()


def test_sim_runs_from_an_empty_folder(installed, empty):
    proc = run(str(installed), "sim", "--track", "1", "--w", "0.05", "--duration", "5",
               "--json", cwd=empty)
    assert proc.returncode == 0, proc.stderr
    outcome = json.loads(proc.stdout)
    assert outcome["distance_m"] > 1.0 and Path(outcome["log"]).is_file()
    assert Path(outcome["log"]).parent == empty / "logs"


def test_run_on_the_mock_board_without_a_config(installed, empty):
    proc = run(str(installed), "run", "--board", "mock://", "--duration", "1", "--no-socket",
               cwd=empty)
    assert proc.returncode == 0, proc.stderr
    assert "250 ticks at 250 Hz" in proc.stdout
    assert len(list((empty / "logs").glob("run-*.mcap"))) == 1


def test_calibrate_the_simulated_robot(installed, empty):
    proc = run(str(installed), "calibrate", "--board", "sim://?jig=1", "--auto", "--out",
               "c.yaml", cwd=empty)
    assert proc.returncode == 0, proc.stderr
    assert "board: sim" in (empty / "c.yaml").read_text()


def test_experiment_exp1_one_run(installed, empty):
    proc = run(str(installed), "experiment", "exp1", "--runs", "1", cwd=empty)
    assert proc.returncode == 0, proc.stderr
    assert "track 1 w=0.05" in proc.stdout and (empty / "logs/experiments/exp1.png").is_file()


def test_an_installed_config_with_bare_names_and_relative_paths(installed, empty):
    """What the README's install steps do: copy the shipped config elsewhere and edit it."""
    etc = empty / "etc" / "runbot"
    etc.mkdir(parents=True)
    site = next(installed.parent.parent.glob("lib/python*/site-packages"))
    text = (site / "runbot_hw" / "shipped" / "config" / "runbot.yaml").read_text()
    (etc / "runbot.yaml").write_text(text.replace("board: sim://?track=level", "board: mock://")
                                     .replace("calibration: sim", "calibration: ./robot.yaml"))
    (etc / "robot.yaml").write_text(
        (site / "runbot_hw" / "shipped" / "calibration" / "mock.yaml").read_text())
    proc = run(str(installed), "run", "--config", str(etc / "runbot.yaml"), "--duration",
               "0.5", "--no-socket", "--log-dir", str(empty / "var"), cwd=empty)
    assert proc.returncode == 0, proc.stderr
    assert str(etc / "robot.yaml") in proc.stderr  # run says which calibration it uses


def test_the_product_runs_without_the_research_package(installed, empty):
    python = str(installed.parent / "python")
    probe = run(python, "-c", "import importlib.util, runbot_hw.cli; "
                "print(importlib.util.find_spec('runbot_research'))", cwd=empty)
    assert probe.returncode == 0 and probe.stdout.strip() == "None", probe.stderr
    helped = run(str(installed), "experiment", "--help", cwd=empty)
    assert helped.returncode == 0 and "exp1" in helped.stdout and "fig9" in helped.stdout
    assert "lean-map" not in helped.stdout and "not loaded" not in helped.stderr
    proc = run(str(installed), "experiment", "exp1", "--track", "2", "--w", "0", "--runs", "1",
               "--jobs", "1", "-o", "out", cwd=empty)
    assert proc.returncode == 0, proc.stderr
    assert (empty / "out" / "exp1.csv").is_file()


def test_the_service_from_the_wheel_serves_ctl_and_a_foxglove_client(installed, empty):
    """What a lab does after pip install: service install (a dry run, then under a root
    folder), then the installed unit's own command line as the unit runs it."""
    dry = run(str(installed), "service", "install", "--dry-run", cwd=empty)
    assert dry.returncode == 0, dry.stderr
    assert f"ExecStart={installed} run --config /etc/runbot/runbot.yaml" in dry.stdout
    assert "PrivateTmp=yes" in dry.stderr  # this venv is under /tmp: the unit would not see it
    root = empty / "root"
    root.mkdir()
    done = run(str(installed), "service", "install", "--root", str(root), cwd=empty)
    assert done.returncode == 0, done.stderr
    unit = start_unit(root, empty, ["--live", "127.0.0.1:0"])
    try:
        unit.wait_ready()
        status = ctl_json(installed, unit.socket, "status")
        assert status["state"] == "running" and status["board"]["scheme"] == "sim"
        plain = run(str(installed), "ctl", "status", "--socket", str(unit.socket), cwd=empty)
        assert plain.returncode == 0 and plain.stdout.startswith("running tick ")
        live = status["live"]
        assert isinstance(live, dict)
        subprotocol, (info, advertise) = foxglove_hello(live["address"])
        assert subprotocol == "foxglove.sdk.v1" and info["op"] == "serverInfo"
        assert "/runbot/tick" in {c["topic"] for c in advertise["channels"]}
        code, _out, err = unit.stop()
    finally:
        unit.kill()
    assert code == 0, err
