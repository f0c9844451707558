"""FANN 2.x ``.net`` files (FANN_FLO_2.1), so a network trained with FANN (as the paper's was)
loads here and ours loads in FANN.

FANN numbers neurons across layers, each layer ending in a bias neuron (the output layer's is
unused), exactly as the paper's Table 2 does from 1: inputs 0–11, input bias 12, hidden 13–15,
hidden bias 16, output 17. Connections are listed per receiving neuron, in neuron order, as
(source neuron, weight). Activation 5 is FANN_SIGMOID_SYMMETRIC, tanh(s·x); 0 is FANN_LINEAR,
s·x. FANN files carry no input names: they are taken to be in ``inputs`` order (default: the
8 efference copies, then the 4 angles, as calibration/im/*.yaml).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from runbot_hw.controller.stages.internal_model import ALL_INPUTS, IMWeights
from runbot_hw.errors import ConfigError
from runbot_hw.input_files import open_input
from runbot_hw.yaml_files import MAX_BYTES

VERSION = "FANN_FLO_2.1"
LINEAR, SIGMOID_SYMMETRIC = 0, 5

# FANN's defaults for the training parameters a file must carry (the loader reads them all).
_PARAMETERS = [
    ("learning_rate", "0.700000"), ("connection_rate", "1.000000"), ("network_type", "0"),
    ("learning_momentum", "0.000000"), ("training_algorithm", "2"),
    ("train_error_function", "1"), ("train_stop_function", "0"),
    ("cascade_output_change_fraction", "0.010000"), ("quickprop_decay", "-0.000100"),
    ("quickprop_mu", "1.750000"), ("rprop_increase_factor", "1.200000"),
    ("rprop_decrease_factor", "0.500000"), ("rprop_delta_min", "0.000000"),
    ("rprop_delta_max", "50.000000"), ("rprop_delta_zero", "0.100000"),
    ("cascade_output_stagnation_epochs", "12"),
    ("cascade_candidate_change_fraction", "0.010000"),
    ("cascade_candidate_stagnation_epochs", "12"), ("cascade_max_out_epochs", "150"),
    ("cascade_min_out_epochs", "50"), ("cascade_max_cand_epochs", "150"),
    ("cascade_min_cand_epochs", "50"), ("cascade_num_candidate_groups", "2"),
    ("bit_fail_limit", "3.49999994039535522461e-01"),
    ("cascade_candidate_limit", "1.00000000000000000000e+03"),
    ("cascade_weight_multiplier", "4.00000005960464477539e-01"),
    ("cascade_activation_functions_count", "10"),
    ("cascade_activation_functions", "3 5 7 8 10 11 14 15 16 17 "),
    ("cascade_activation_steepnesses_count", "4"),
    ("cascade_activation_steepnesses", "2.50000000000000000000e-01 5.00000000000000000000e-01 "
     "7.50000000000000000000e-01 1.00000000000000000000e+00 "),
]


def _f(x: float) -> str:
    return f"{x:.20e}"


def to_fann(w: IMWeights) -> str:
    """The network as FANN_FLO_2.1 text."""
    n_in, n_hid = len(w.inputs), len(w.hidden)
    lines = [VERSION, "num_layers=3"]
    lines += [f"{k}={v}" for k, v in _PARAMETERS]
    lines.append(f"layer_sizes={n_in + 1} {n_hid + 1} 2 ")
    lines.append("scale_included=0")
    sh, so = w.steepness_hidden, w.steepness_output
    neurons = [f"(0, {LINEAR}, {_f(0.0)}) "] * (n_in + 1)
    neurons += [f"({n_in + 1}, {SIGMOID_SYMMETRIC}, {_f(sh)}) "] * n_hid
    neurons.append(f"(0, {SIGMOID_SYMMETRIC}, {_f(sh)}) ")
    neurons.append(f"({n_hid + 1}, {LINEAR}, {_f(so)}) ")
    neurons.append(f"(0, {LINEAR}, {_f(so)}) ")
    lines.append("neurons (num_inputs, activation_function, activation_steepness)="
                 + "".join(neurons))
    conns = []
    for row in w.hidden:
        conns += [f"({j}, {_f(v)}) " for j, v in enumerate(row)]
    first_hidden = n_in + 1
    conns += [f"({first_hidden + k}, {_f(v)}) " for k, v in enumerate(w.output)]
    lines.append("connections (connected_to_neuron, weight)=" + "".join(conns))
    return "\n".join(lines) + "\n"


_PAIR = re.compile(r"\(\s*([-+0-9.eE]+)\s*,\s*([-+0-9.eE]+)\s*(?:,\s*([-+0-9.eE]+)\s*)?\)")


def from_fann(text: str, source: str, name: str,
              inputs: tuple[str, ...] = ALL_INPUTS) -> IMWeights:
    """Parse a FANN 2.x file of a fully connected 3-layer network with a tanh hidden layer
    and a linear output; :class:`ConfigError` naming the file and the problem otherwise."""
    try:
        weights = _from_fann(text, source, name, inputs)
    except (ValueError, IndexError, OverflowError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{source}: malformed FANN file: {exc}") from None
    numbers = [*(v for row in weights.hidden for v in row), *weights.output]
    bad = next((v for v in numbers if not math.isfinite(v)), None)
    if bad is not None:
        raise ConfigError(f"{source}: FANN file has a non-finite weight ({bad!r})")
    for what, value in (("hidden", weights.steepness_hidden),
                        ("output", weights.steepness_output)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{source}: the {what} layer's activation steepness must be a "
                              f"positive number, got {value!r}")
    problems = weights.shape_problems()
    if problems:
        raise ConfigError(f"{source}: FANN network of the wrong shape: {'; '.join(problems)}")
    return weights


def _from_fann(text: str, source: str, name: str, inputs: tuple[str, ...]) -> IMWeights:
    lines = text.splitlines()
    if not lines or lines[0].strip() not in ("FANN_FLO_2.0", "FANN_FLO_2.1"):
        raise ConfigError(f"{source}: not a FANN 2.x floating-point network "
                          f"(first line {lines[0] if lines else ''!r})")
    fields = dict(line.split("=", 1) for line in lines[1:] if "=" in line)

    def need(key: str) -> str:
        if key not in fields:
            raise ConfigError(f"{source}: FANN file lacks '{key}'")
        return fields[key]

    if need("num_layers").strip() != "3":
        raise ConfigError(f"{source}: expected 3 layers (input, hidden, output), "
                          f"got num_layers={fields['num_layers'].strip()}")
    if need("network_type").strip() != "0":
        raise ConfigError(f"{source}: only layered networks (network_type=0) are supported")
    sizes = [int(v) for v in need("layer_sizes").split()]
    if len(sizes) != 3 or min(sizes) < 2:
        raise ConfigError(f"{source}: layer_sizes {sizes} is not three layers of at least one "
                          "neuron each (plus its bias neuron)")
    n_in, n_hid, n_out = sizes[0] - 1, sizes[1] - 1, sizes[2] - 1
    if n_out != 1 or n_in != len(inputs):
        raise ConfigError(f"{source}: layer_sizes {sizes} is not {len(inputs)}-h-1 "
                          f"(each layer counts its bias neuron)")
    neurons = [(int(a), int(b), float(c)) for a, b, c in
               _PAIR.findall(need("neurons (num_inputs, activation_function, "
                                  "activation_steepness)"))]
    conns = [(int(a), float(b)) for a, b, _ in
             _PAIR.findall(need("connections (connected_to_neuron, weight)"))]
    if len(neurons) != sum(sizes):
        raise ConfigError(f"{source}: {len(neurons)} neurons listed, layer_sizes {sizes} "
                          f"need {sum(sizes)}")
    hidden_neurons = neurons[n_in + 1:n_in + 1 + n_hid]
    out_neuron = neurons[n_in + 2 + n_hid]
    if any(fn != SIGMOID_SYMMETRIC for _, fn, _ in hidden_neurons):
        raise ConfigError(f"{source}: hidden neurons must be FANN_SIGMOID_SYMMETRIC (5), got "
                          f"{sorted({fn for _, fn, _ in hidden_neurons})}")
    if out_neuron[1] != LINEAR:
        raise ConfigError(f"{source}: the output neuron must be FANN_LINEAR (0), "
                          f"got {out_neuron[1]}")
    if len(conns) != n_hid * (n_in + 1) + n_hid + 1:
        raise ConfigError(f"{source}: {len(conns)} connections, expected a fully connected "
                          f"{n_in}-{n_hid}-1 network ({n_hid * (n_in + 1) + n_hid + 1})")
    hidden = []
    for k in range(n_hid):
        row = conns[k * (n_in + 1):(k + 1) * (n_in + 1)]
        if [src for src, _ in row] != list(range(n_in + 1)):
            raise ConfigError(f"{source}: hidden neuron {k} is not connected to every input")
        hidden.append(tuple(wt for _, wt in row))
    out = conns[n_hid * (n_in + 1):]
    if [src for src, _ in out] != list(range(n_in + 1, n_in + 2 + n_hid)):
        raise ConfigError(f"{source}: the output is not connected to every hidden neuron")
    if len(steep := sorted({s for _, _, s in hidden_neurons})) > 1:
        raise ConfigError(f"{source}: the hidden neurons' steepnesses differ ({steep}); the "
                          "IM has one steepness for its hidden layer")
    return IMWeights(
        name=name, inputs=inputs, hidden=tuple(hidden), output=tuple(wt for _, wt in out),
        steepness_hidden=hidden_neurons[0][2], steepness_output=out_neuron[2],
    )


def load_fann(path: Path, name: str | None = None) -> IMWeights:
    try:
        if path.is_dir():
            raise ConfigError(f"{path}: is a directory, not a FANN file")
        with open_input(path, "FANN file") as f:  # a FIFO is refused, not waited on
            data = f.read(MAX_BYTES + 1)
        if len(data) > MAX_BYTES:
            raise ConfigError(f"{path}: more than {MAX_BYTES} bytes: not a FANN network of "
                              "this size")
        text = data.decode("ascii")
    except FileNotFoundError:
        raise ConfigError(f"{path}: FANN file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read FANN file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a FANN file (byte {exc.start} is not ASCII)") from None
    return from_fann(text, str(path), name or path.stem)
