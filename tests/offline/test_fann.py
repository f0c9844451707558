"""FANN .net import and export, checked against the real FANN library where installed."""

import shutil
import subprocess
from pathlib import Path

import pytest
from project import PROJECT_ROOT

from runbot_hw.cli import EXIT_INPUT, main
from runbot_hw.config.run_config import load_im
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.stages.internal_model import forward
from runbot_hw.errors import ConfigError
from runbot_hw.offline.fann_files import from_fann, to_fann

TABLE2 = SHIPPED / "calibration" / "im" / "paper-table2.yaml"


def test_table2_numbering_is_fanns():
    text = to_fann(load_im(TABLE2))
    lines = dict(line.split("=", 1) for line in text.splitlines()[1:])
    assert text.startswith("FANN_FLO_2.1\nnum_layers=3\n")
    assert lines["layer_sizes"].split() == ["13", "4", "2"]
    conns = lines["connections (connected_to_neuron, weight)"].split(") ")
    # paper neuron 14 ← 2 is −4.000: FANN neuron 13's connection from neuron 1
    assert conns[1].startswith("(1, -4.0000000")
    # paper 18 ← 17 (hidden bias) is 0.245: the last connection, from neuron 16
    source, weight = conns[-2].strip("( ").split(", ")
    assert source == "16" and float(weight) == 0.245


def test_round_trip_keeps_every_weight():
    original = load_im(TABLE2)
    again = from_fann(to_fann(original), "mem", original.name)
    assert again.hidden == original.hidden and again.output == original.output
    x = tuple(0.1 * i for i in range(12))
    assert forward(again, x) == forward(original, x)


def test_fann_steepness_is_kept():
    original = load_im(TABLE2)
    from dataclasses import replace

    half = replace(original, steepness_hidden=0.5, steepness_output=0.5)
    assert from_fann(to_fann(half), "mem", "x").steepness_hidden == 0.5


def test_cli_export_import(tmp_path, capsys):
    net, back = tmp_path / "t2.net", tmp_path / "t2.yaml"
    assert main(["im", "export", str(TABLE2), "-o", str(net)]) == 0
    assert main(["im", "import", str(net), "--out", str(back)]) == 0
    assert load_im(back).hidden == load_im(TABLE2).hidden


def test_bad_fann_files(tmp_path, capsys):
    text = to_fann(load_im(TABLE2))
    with pytest.raises(ConfigError, match=r"not a FANN 2\.x"):
        from_fann("FANN_FLO_1.1\n" + text, "a.net", "x")
    with pytest.raises(ConfigError, match="FANN_SIGMOID_SYMMETRIC"):
        from_fann(text.replace("(13, 5,", "(13, 3,", 1), "b.net", "x")
    with pytest.raises(ConfigError, match="layer_sizes"):
        from_fann(text.replace("layer_sizes=13 4 2", "layer_sizes=9 4 2"), "c.net", "x")
    bad = tmp_path / "missing.net"
    assert main(["im", "import", str(bad), "--out", str(tmp_path / "x.yaml")]) == EXIT_INPUT
    assert "not found" in capsys.readouterr().err


HEADER = Path("/usr/include/floatfann.h")
X = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, -0.5, 0.5, 0.25, -0.25]


@pytest.fixture(scope="module")
def fann_check(tmp_path_factory):
    if not HEADER.exists() or shutil.which("gcc") is None:
        pytest.skip("the FANN library (Debian libfann-dev) and gcc are not installed")
    exe = tmp_path_factory.mktemp("fann") / "fann_check"
    src = PROJECT_ROOT / "tests" / "data" / "fann_check.c"
    subprocess.run(["gcc", str(src), "-o", str(exe), "-lfann", "-lm"], check=True)
    return exe


def _run(exe, mode, path):
    out = subprocess.run([str(exe), mode, str(path), *map(str, X)], capture_output=True,
                         text=True, timeout=30, check=True)
    return float(out.stdout)


def test_real_fann_loads_our_export(fann_check, tmp_path):
    weights = load_im(TABLE2)
    net = tmp_path / "t2.net"
    net.write_text(to_fann(weights))
    assert _run(fann_check, "run", net) == pytest.approx(forward(weights, tuple(X)), abs=1e-6)


def test_we_load_what_real_fann_saves(fann_check, tmp_path):
    net = tmp_path / "fann.net"
    expected = _run(fann_check, "save", net)
    weights = from_fann(net.read_text(), str(net), "fann")
    # FANN computes in single precision
    assert forward(weights, tuple(X)) == pytest.approx(expected, abs=1e-5)


def test_export_takes_a_shipped_im_by_its_bare_name(tmp_path, capsys):
    out = tmp_path / "table2.net"
    assert main(["im", "export", "paper-table2", "-o", str(out)]) == 0
    shipped = load_im(SHIPPED / "calibration" / "im" / "paper-table2.yaml")
    assert from_fann(out.read_text(), str(out), "x").hidden == shipped.hidden
    assert main(["im", "export", "no-such-im", "-o", str(out)]) == 2
    assert "shipped: paper-table2" in capsys.readouterr().err
