"""Bad input gets a clear error naming the file and key, a non-zero exit, never a traceback."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from runbot_hw.cli import EXIT_INPUT, main
from runbot_hw.config.run_config import load_config, load_im
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.calibration import load_calibration
from runbot_hw.errors import ConfigError

CAL = SHIPPED / "calibration" / "mock.yaml"
IM = SHIPPED / "calibration" / "im" / "paper-table2.yaml"


def write_config(tmp_path: Path, **changes) -> Path:
    data = {
        "rate_hz": 250, "board": "mock://", "calibration": str(CAL), "im": str(IM),
        "gait_file": str(SHIPPED / "calibration" / "gaits.yaml"), "gait": "default",
        "w": 0.05, "log_dir": str(tmp_path / "logs"),
    }
    data.update(changes)
    data = {k: v for k, v in data.items() if v is not None}
    path = tmp_path / "runbot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_cli(capsys, *argv):
    code = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def test_bundled_config_loads():
    config = load_config()
    assert config.board.startswith("sim://") and config.rate_hz == 250
    assert config.calibration.is_file() and config.im.is_file()


def test_missing_config_file(capsys, tmp_path):
    code, err = run_cli(capsys, "run", "--config", str(tmp_path / "nope.yaml"))
    assert code == EXIT_INPUT and "nope.yaml" in err and "not found" in err


def test_malformed_yaml_names_the_line(capsys, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("rate_hz: 250\nboard: [mock://\n")
    code, err = run_cli(capsys, "run", "--config", str(path))
    assert code == EXIT_INPUT and "bad.yaml" in err and "malformed YAML" in err and "line" in err


def test_wrong_type_names_key_and_expectation(capsys, tmp_path):
    code, err = run_cli(capsys, "run", "--config", str(write_config(tmp_path, rate_hz="fast")))
    assert code == EXIT_INPUT and "'rate_hz'" in err and "expected a number" in err


def test_unknown_key(capsys, tmp_path):
    code, err = run_cli(capsys, "run", "--config", str(write_config(tmp_path, speed=3)))
    assert code == EXIT_INPUT and "unknown key 'speed'" in err


def test_missing_key(tmp_path):
    with pytest.raises(ConfigError, match="'im' is missing"):
        load_config(write_config(tmp_path, im=None))


def test_rate_out_of_range(tmp_path):
    with pytest.raises(ConfigError, match="rate must be in"):
        load_config(write_config(tmp_path, rate_hz=5000))


def test_unknown_board_scheme_lists_known(capsys, tmp_path):
    code, err = run_cli(capsys, "run", "--config", str(write_config(tmp_path)),
                        "--board", "warp://drive")
    assert code == EXIT_INPUT and "warp" in err and "mock" in err and "sim" in err


def test_im_of_the_wrong_shape(capsys, tmp_path):
    data = yaml.safe_load(IM.read_text())
    data["hidden"][1] = data["hidden"][1][:-2]
    bad = tmp_path / "im.yaml"
    bad.write_text(yaml.safe_dump(data))
    code, err = run_cli(capsys, "run", "--config", str(write_config(tmp_path, im=str(bad))))
    assert code == EXIT_INPUT and "im.yaml" in err and "hidden[1]" in err and "wrong shape" in err


def test_im_unknown_input_name(tmp_path):
    data = yaml.safe_load(IM.read_text())
    data["inputs"][0] = "em_tail"
    bad = tmp_path / "im.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="em_tail"):
        load_im(bad)


def test_calibration_errors_name_the_key(tmp_path):
    data = yaml.safe_load(CAL.read_text())
    data["motors"]["rknee"]["sign"] = 2
    bad = tmp_path / "cal.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"cal.yaml: key 'motors.rknee.sign'.*1 or -1"):
        load_calibration(bad)
    data = yaml.safe_load(CAL.read_text())
    data["joints"]["lhip"]["gain"] = 3
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"unknown key 'joints.lhip.gain'"):
        load_calibration(bad)


def test_unknown_gait_lists_profiles(capsys, tmp_path):
    code, err = run_cli(capsys, "run", "--config", str(write_config(tmp_path)), "--gait", "moon")
    assert code == EXIT_INPUT and "moon" in err and "default" in err


def test_console_script_prints_no_traceback(tmp_path):
    exe = shutil.which("runbot") or ""
    cmd = [exe] if exe else [sys.executable, "-m", "runbot_hw.cli"]
    proc = subprocess.run(
        [*cmd, "run", "--config", str(tmp_path / "missing.yaml")],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == EXIT_INPUT
    assert "Traceback" not in proc.stderr and "missing.yaml" in proc.stderr


def test_the_ubc_start_is_a_config_key_checked_by_name(capsys, tmp_path):
    config = load_config(write_config(tmp_path, ubc_start_deg=80))
    assert config.ubc_start_deg == 80.0 and load_config().ubc_start_deg is None
    for bad, why in (("front", "expected a number"), (200, "expected a number in [0, 180]")):
        code, err = run_cli(capsys, "run", "--config",
                            str(write_config(tmp_path, ubc_start_deg=bad)), "--duration", "0.1")
        assert code == EXIT_INPUT and "ubc_start_deg" in err and why in err, err
    # within 0–180° but past the mock robot's UBC end: named with the robot's range
    code, err = run_cli(capsys, "run", "--config", str(write_config(tmp_path, ubc_start_deg=170)),
                        "--duration", "0.1", "--no-socket")
    assert code == EXIT_INPUT and "ubc_start_deg 170 (the config's, or --ubc-start-deg)" in err
    assert "is outside the UBC's 19–157.4°" in err, err
