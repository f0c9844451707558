"""Why the simulated a_AS is near-binary: the accelerometer's signal on a level walk, taken
apart at every physics step: what makes it near-binary, measured.

    .venv/bin/python -m runbot_research.studies.accel_anatomy [--seed 1] [--seconds 20] \
        [--accel-bw-hz F]

Prints the trunk's pitch, the specific force along the sensor axis, a least-squares split of
it into gravity (g·sin pitch) and the hip's forward acceleration, its spectrum by band, and
what eq. (3) makes of it through the shipped calibration (the share of ticks where a_AS is
graded, 0.1–0.9). Results in docs/experiments.md.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from firmware_io.samples import RawCommand
from firmware_io.sim.board import SimBoard
from runbot_hw.config.run_config import load_config
from runbot_hw.daemon.assembly import build_pipeline
from runbot_hw.daemon.control_loop import ControlLoop, LockstepPacer

BANDS_HZ = ((0, 2), (2, 5), (5, 10), (10, 20), (20, 50), (50, 100), (100, 500))


class Recording(SimBoard):
    """The sim board, also keeping the sensor, pitch and hip acceleration of every physics
    step: each tick's write is split into its physics steps (at w = 0 the UBC's target does
    not move, so stepping its slew per physics step changes nothing)."""

    rows: list[tuple[float, float, float]]

    def _write(self, command: RawCommand) -> None:
        d, substeps = self.data, self._substeps
        assert d is not None
        self._substeps = 1
        try:
            for _ in range(substeps):
                super()._write(command)
                self._tick -= 1
                self.rows.append((float(d.sensordata[self._accel_adr]),
                                  float(d.qpos[self._qadr["pitch"]]),
                                  float(d.qacc[self._vadr["rootx"]])))
        finally:
            self._substeps = substeps
        self._tick += 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--accel-bw-hz", type=float, default=None)
    args = parser.parse_args()
    config = load_config()
    pipeline = build_pipeline(config).with_w(0.0)
    board = Recording(seed=args.seed, accel_bw_hz=args.accel_bw_hz, rate_hz=config.rate_hz)
    board.rows = []
    a_as: list[float] = []
    board.open()
    loop = ControlLoop(board, pipeline, None, LockstepPacer(),
                       max_ticks=round(args.seconds * config.rate_hz),
                       on_tick=lambda i, r: a_as.append(r.a_as))
    loop.run()
    print(board.outcome().summary())
    skip = 3 * 1000  # the start-up transient
    acc, pitch, xdd = (np.array(c)[skip:] for c in zip(*board.rows))
    gravity = 9.81 * np.sin(pitch)
    fit = np.c_[gravity, xdd, np.ones_like(acc)]
    coef, *_ = np.linalg.lstsq(fit, acc, rcond=None)
    print(f"trunk pitch: mean {math.degrees(pitch.mean()):+.1f}°, std "
          f"{math.degrees(pitch.std()):.1f}°, {math.degrees(pitch.min()):+.1f}° to "
          f"{math.degrees(pitch.max()):+.1f}° (negative: leaning back)")
    print(f"specific force along the sensor: mean {acc.mean():+.2f} m/s², std {acc.std():.2f}")
    print(f"  = {coef[0]:+.2f}·g·sin(pitch) [std {gravity.std():.2f}] {coef[1]:+.2f}·ẍ_hip "
          f"[std {xdd.std():.2f}] {coef[2]:+.2f}; residual std "
          f"{(acc - fit @ coef).std():.2f} m/s²")
    power = np.abs(np.fft.rfft(acc - acc.mean())) ** 2
    freq = np.fft.rfftfreq(len(acc), 1e-3)
    print("power by band: " + ", ".join(
        f"{lo}–{hi} Hz {power[(freq >= lo) & (freq < hi)].sum() / power.sum():.0%}"
        for lo, hi in BANDS_HZ))
    y = np.array(a_as[skip // 4:])
    print(f"a_AS through the shipped calibration: mean {y.mean():.2f}, graded (0.1–0.9) "
          f"{((y > 0.1) & (y < 0.9)).mean():.0%}, above 0.9 {(y >= 0.9).mean():.0%}")
    board.close()


if __name__ == "__main__":
    main()
