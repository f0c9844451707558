import pytest

from runbot_hw.controller.stages.body_controller import (
    BodyState,
    body_controller,
    n_of_angle,
    ubc_angle_deg,
)


def test_eq2_integrates_the_weighted_error():
    # Ñ = 0.05·(0.8 − 0.3) + 1.0 = 1.025
    assert body_controller(0.8, 0.3, 0.05, BodyState(1.0)).n_ubc == pytest.approx(1.025)
    # negative error moves the UBC back: 0.1·(0.2 − 0.7) + 2.0 = 1.95
    assert body_controller(0.2, 0.7, 0.1, BodyState(2.0)).n_ubc == pytest.approx(1.95)


def test_eq2_clamps_at_four():
    # 0.5·(1 − 0) + 3.9 = 4.4 → 4
    assert body_controller(1.0, 0.0, 0.5, BodyState(3.9)).n_ubc == 4.0


def test_eq2_clamps_at_zero():
    # 0.5·(0 − 1) + 0.3 = −0.2 → 0
    assert body_controller(0.0, 1.0, 0.5, BodyState(0.3)).n_ubc == 0.0


def test_w_zero_holds_the_position():
    assert body_controller(0.9, 0.1, 0.0, BodyState(1.0)).n_ubc == 1.0


def test_ubc_map_is_linear_over_the_paper_range():
    assert ubc_angle_deg(0.0, 19.0, 157.4) == pytest.approx(19.0)
    assert ubc_angle_deg(4.0, 19.0, 157.4) == pytest.approx(157.4)
    # (157.4 − 19)/4 = 34.6° per unit; N = 1 → 53.6° (the paper rounds its zero to 54.5°)
    assert ubc_angle_deg(1.0, 19.0, 157.4) == pytest.approx(53.6)


def test_the_angle_map_and_its_inverse_agree():
    for n in (0.0, 1.0, 1.9, 4.0):
        assert n_of_angle(ubc_angle_deg(n, 19.0, 157.4), 19.0, 157.4) == pytest.approx(n)
    assert n_of_angle(19.0, 19.0, 157.4) == 0.0 and n_of_angle(157.4, 19.0, 157.4) == 4.0
