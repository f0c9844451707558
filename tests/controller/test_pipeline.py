import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_io.mock import MockBoard
from runbot_hw.config.run_config import load_gait
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer


def run_mock(pipeline, ticks, **mock):
    board = MockBoard(lockstep=True, **mock).open()
    records = []
    loop = ControlLoop(board, pipeline, None, LockstepPacer(), max_ticks=ticks,
                       on_tick=lambda i, r: records.append(r))
    result = loop.run()
    return result, records, board


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31), noise=st.floats(0.0, 0.05))
def test_pipeline_is_deterministic_for_a_seed(pipeline, seed, noise):
    _, first, _ = run_mock(pipeline, 300, seed=seed, noise_v=noise)
    _, second, _ = run_mock(pipeline, 300, seed=seed, noise_v=noise)
    assert first == second  # NamedTuples of floats: equal means bit for bit (no NaN here)


def test_replaying_the_samples_reproduces_the_outputs(pipeline):
    _, records, _ = run_mock(pipeline, 400, seed=4, noise_v=0.01)
    state = pipeline.initial_state()
    for rec in records:
        again, state = pipeline.step(rec.raw, state)
        assert again == rec


def test_leg_network_alternates_on_the_mock(pipeline):
    result, records, board = run_mock(pipeline, 5 * 250)
    assert result.fault is None and result.ticks == 1250
    gait = load_gait(SHIPPED / "calibration" / "gaits.yaml", "default")
    theta = gait.aea_deg
    # the order in which the hips cross their AEA threshold going forward
    crossings = []
    for before, after in itertools.pairwise(records):
        for side, j in (("L", 0), ("R", 2)):
            if before.frame.angles_deg[j] < theta <= after.frame.angles_deg[j]:
                crossings.append(side)
    assert len(crossings) >= 10
    assert all(a != b for a, b in itertools.pairwise(crossings)), crossings
    # stance switches too, and the motor volts stay within ±gain
    switches = sum(a.leg.stance != b.leg.stance for a, b in itertools.pairwise(records))
    assert switches >= 10
    for rec in records:
        hip = (rec.leg.motor_v[0], rec.leg.motor_v[2])
        knee = (rec.leg.motor_v[1], rec.leg.motor_v[3])
        assert all(abs(v) <= gait.gain_hip for v in hip)
        assert all(abs(v) <= gait.gain_knee for v in knee)
    assert len(board.commands) == 1250
