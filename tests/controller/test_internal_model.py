import dataclasses

import pytest

from runbot_hw.config.run_config import load_im
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.stages.internal_model import (
    ALL_INPUTS,
    IMState,
    forward,
    internal_model,
    normalise_angle,
)

TABLE2 = load_im(SHIPPED / "calibration" / "im" / "paper-table2.yaml")


def test_table2_file_holds_the_paper_numbers():
    assert TABLE2.inputs == ALL_INPUTS
    assert TABLE2.hidden[0][1] == -4.000 and TABLE2.hidden[0][12] == 1.276
    assert TABLE2.hidden[1][8] == -2.831 and TABLE2.hidden[2][4] == -5.286
    assert TABLE2.output == (0.390, 0.363, 0.347, 0.245)


def test_forward_zero_input_is_the_bias_path():
    # h = tanh(1.276, −3.887, 1.619) = (0.8554, −0.9992, 0.9245)
    # a = 0.390·0.8554 + 0.363·(−0.9992) + 0.347·0.9245 + 0.245 = 0.5367
    assert forward(TABLE2, (0.0,) * 12) == pytest.approx(0.5367, abs=2e-4)


def test_forward_all_ones():
    # row sums incl. bias: −3.765, −0.409, −8.800 → tanh = −0.9989, −0.3876, −1.0000
    # a = −0.3896 − 0.1407 − 0.3470 + 0.245 = −0.6323
    assert forward(TABLE2, (1.0,) * 12) == pytest.approx(-0.6323, abs=2e-4)


def test_forward_single_input():
    # x2 = 1: sums 1.276 − 4.000 = −2.724, −3.887 + 4.235 = 0.348, 1.619 − 2.581 = −0.962
    # tanh = −0.9914, 0.3346, −0.7452; a = −0.3866 + 0.1215 − 0.2586 + 0.245 = −0.2788
    x = tuple(1.0 if i == 1 else 0.0 for i in range(12))
    assert forward(TABLE2, x) == pytest.approx(-0.2788, abs=2e-4)


def test_output_steepness_scales_the_output():
    half = dataclasses.replace(TABLE2, steepness_output=0.5)
    assert forward(half, (0.0,) * 12) == pytest.approx(0.5 * forward(TABLE2, (0.0,) * 12))


def test_prediction_is_used_one_tick_later():
    x = (0.0,) * 12
    a_im, state = internal_model(x, 0.3, IMState(), TABLE2)
    assert a_im == 0.3  # no prediction yet on the first tick
    assert state.prediction == forward(TABLE2, x)
    a_im2, _ = internal_model((1.0,) * 12, 0.9, state, TABLE2)
    assert a_im2 == forward(TABLE2, x)


def test_angle_normalisation():
    assert normalise_angle(54.0, 54.0, 126.0) == -1.0
    assert normalise_angle(90.0, 54.0, 126.0) == 0.0
    assert normalise_angle(200.0, 90.0, 180.0) == 1.0
