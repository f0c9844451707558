"""Hostile suite, the lab's tools: physics files, identify's outputs and logs, FANN files,
`service install` under a hostile root, board URLs, numbers typed by hand, calibrate's
output. One line and the documented status, or the right result; nothing written where it
must not be."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import ClassVar

import pytest
from hostile import one_error_line, run_cli

from runbot_hw.errors import LogError
from runbot_hw.experiment.identify import _floor, _rate


@pytest.mark.parametrize(("content", "words"), [
    (None, "is a FIFO (named pipe), not a physics file"),
    ("a: " + "[" * 10000 + "]" * 10000 + "\n", "nested too deeply"),
    ("hip_gear_nm: 1" + "0" * 400 + "\n", "not a number in range"),
    ("hip_gear_nm: 1" + "0" * 5000 + "\n", "not a YAML physics file"),
])
def test_a_hostile_physics_file_is_one_line(tmp_path, capsys, content, words):
    path = tmp_path / "p.yaml"
    if content is None:
        os.mkfifo(path)
    else:
        path.write_text(content)
    code, err = run_cli(capsys, "sim", "--physics", str(path), "--duration", "0.1",
                        "--no-log")
    assert code == 2 and words in one_error_line(err) and "p.yaml" in one_error_line(err)


@pytest.mark.parametrize(("board", "words"), [
    ({"scheme": "sim", "lean_from_m": "abc"}, "lean_from_m"),
    ({"scheme": "sim", "lean_deg": 999}, "lean_deg"),
    ({"scheme": "sim", "noise": float("nan")}, "noise"),
    ({"scheme": "sim", "irregularity": 1e308}, "irregularity"),
    ({"scheme": "sim", "noise": 10**400}, "noise"),
    ({"scheme": "sim", "track": "ramp 1.2.3°"}, "track"),
    ({"scheme": "sim", "track": "9"}, "track"),
])
def test_a_logs_floor_the_simulator_would_not_take_names_the_log(board, words):
    with pytest.raises(LogError, match=words) as raised:
        _floor({"board": board}, "robot.mcap")
    assert str(raised.value).startswith("robot.mcap: ")


def test_a_logs_rate_must_agree_with_its_ticks():
    class Tick:
        def __init__(self, n: int) -> None:
            self.t_ns = n * 4_000_000

    ticks = [Tick(n) for n in range(100)]
    assert _rate({"config": {"rate_hz": 250}}, ticks, "a.mcap") == 250.0
    assert _rate({}, ticks, "a.mcap") == pytest.approx(250.0)
    with pytest.raises(LogError, match="rate_hz says 1 Hz"):
        _rate({"config": {"rate_hz": 1}}, ticks, "a.mcap")


def test_identify_refuses_outputs_that_collide_or_are_no_png(simulated_walk, tmp_path, capsys):
    base = ["sim", "identify", str(simulated_walk), "--iterations", "1", "--seeds", "1"]
    for extra, words in ((["-o", "{d}/s.yaml", "--report", "{d}/s.yaml"], "overwrite"),
                         (["-o", "{d}/p.png", "--plot", "{d}/p.png"], "overwrite"),
                         (["-o", "{d}/x.yaml", "--plot", "{d}/x.txt"], "ending in .png"),
                         (["-o", "{d}/x.yaml", "--plot", "{d}/plot"], "ending in .png")):
        code, err = run_cli(capsys, *base, *(e.format(d=tmp_path) for e in extra))
        assert code == 2 and words in one_error_line(err), extra
    assert list(tmp_path.iterdir()) == []  # refused before the fit: nothing left behind


def test_plots_want_png_names(simulated_walk, tmp_path, capsys):
    for argv in (["sim", "--duration", "0.2", "--no-log", "--plot", str(tmp_path / "x.txt")],
                 ["replay", str(simulated_walk), "--plot", str(tmp_path / "r.pdf")]):
        code, err = run_cli(capsys, *argv)
        assert code == 2 and "ending in .png" in one_error_line(err), argv


def test_fann_files_a_fifo_a_link_and_mixed_steepnesses(tmp_path, capsys):
    from runbot_hw.cli import main

    os.mkfifo(tmp_path / "f.net")
    code, err = run_cli(capsys, "im", "import", str(tmp_path / "f.net"), "-o",
                        str(tmp_path / "f.yaml"))
    assert code == 2 and "FIFO" in one_error_line(err)
    victim = tmp_path / "victim"
    victim.write_text("keep me")
    (tmp_path / "link.net").symlink_to(victim)
    assert main(["im", "export", "paper-table2", "-o", str(tmp_path / "link.net")]) == 0
    assert victim.read_text() == "keep me" and not (tmp_path / "link.net").is_symlink()
    text = (tmp_path / "link.net").read_text()
    hidden = re.search(r"\((\d+), 5, 1\.0+e\+00\)", text)  # a hidden neuron, steepness 1
    assert hidden is not None
    mixed = text.replace(hidden.group(), f"({hidden.group(1)}, 5, 7.0e+00)", 1)
    (tmp_path / "mixed.net").write_text(mixed)
    code, err = run_cli(capsys, "im", "import", str(tmp_path / "mixed.net"), "-o",
                        str(tmp_path / "m.yaml"))
    assert code == 2 and "steepnesses differ" in one_error_line(err)


def test_service_install_under_a_hostile_root_changes_nothing(tmp_path, capsys):
    outside = tmp_path / "outside"
    outside.mkdir()
    cases = {"link out": lambda r: (r / "etc").symlink_to(outside),
             "bad passwd": lambda r: ((r / "etc").mkdir(),
                                      (r / "etc" / "passwd").write_text("runbot:x:abc:d::/:\n")),
             "fifo passwd": lambda r: ((r / "etc").mkdir(), os.mkfifo(r / "etc" / "passwd")),
             "folder for the unit": lambda r: (r / "etc/systemd/system/runbot.service").mkdir(
                 parents=True),
             "file for the logs": lambda r: ((r / "var/log").mkdir(parents=True),
                                             (r / "var/log/runbot").write_text(""))}
    for name, make in cases.items():
        root = tmp_path / name.replace(" ", "-")
        root.mkdir()
        make(root)
        for dry in (["--dry-run"], []):
            code, err = run_cli(capsys, "service", "install", "--root", str(root), *dry)
            assert code == 2, (name, dry, err)
    assert list(outside.iterdir()) == []


@pytest.mark.parametrize("url", ["mock://[", "sim://[::1", "serial://[x"])
def test_a_bracket_in_a_board_url_is_bad_input(url, capsys):
    for argv in (["doctor", "--board", url], ["run", "--board", url, "--duration", "0.1",
                                              "--no-socket"]):
        code, err = run_cli(capsys, *argv)
        assert code == 2 and "board URL" in one_error_line(err)


@pytest.mark.parametrize("text", ["0_3", "1_0", "٣", "0x1", "1e", "."])
def test_numbers_typed_by_hand_are_plain_decimals(text, capsys):
    code, err = run_cli(capsys, "sim", "--w", text, "--no-log")
    assert code == 2 and "expected a number" in one_error_line(err)


def test_calibrate_never_writes_over_its_config_and_check_writes_nothing(tmp_path, capsys):
    from runbot_hw.config.shipped_files import SHIPPED

    config = tmp_path / "cfg.yaml"
    config.write_bytes((SHIPPED / "config" / "runbot.yaml").read_bytes())
    before = config.read_bytes()
    code, err = run_cli(capsys, "calibrate", "--auto", "--board", "sim://?jig=1", "--config",
                        str(config), "-o", str(config))
    assert code == 2 and "would overwrite the input" in one_error_line(err)
    assert config.read_bytes() == before
    code, err = run_cli(capsys, "calibrate", "--auto", "--board", "sim://?jig=1", "--check",
                        "sim", "-o", str(tmp_path / "x.yaml"))
    assert code == 2 and "drop -o" in one_error_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg.yaml"]


def test_protocol_commands_quote_the_board_url():
    from runbot_hw.experiment.identify import protocol_text

    text = protocol_text("sim://?robot=3&seed=1")
    assert "--board 'sim://?robot=3&seed=1'" in text and "--board sim://?robot=3&" not in text


def test_identify_writes_a_loadable_file_for_a_log_with_an_odd_name(tmp_path):
    from firmware_io.sim.physics import load_physics
    from runbot_hw.experiment.identify import write_physics

    class Result:
        parameters: ClassVar = {"hip_gear_nm": {"determined": True}}
        cost_robot0, cost_fitted = 10.0, 1.0

        class physics:
            @staticmethod
            def as_dict() -> dict[str, float]:
                from firmware_io.sim.physics import ROBOT0

                return ROBOT0.as_dict()

    out = tmp_path / "esc.yaml"
    write_physics(Result(), out, [Path("a\x1bb\udcff.mcap")])  # type: ignore[arg-type]
    assert load_physics(str(out)).as_dict() == Result.physics.as_dict()
