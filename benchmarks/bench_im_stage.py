"""What the IM stage costs per tick, for any IM file: building the inputs (with the history a
delayed input needs) and the forward pass, on one logged level walk's leg outputs and angles.

    .venv/bin/python benchmarks/bench_im_stage.py LOG.mcap IM.yaml [IM.yaml ...]

The target of the forward model with memory is <= 20 µs per tick at the daemon's
rate; the paper's 12-3-1 is the baseline, timed in the same run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from runbot_hw.config.run_config import load_im
from runbot_hw.config.shipped_files import shipped_file
from runbot_hw.controller.stages.internal_model import InputBuilder, forward
from runbot_hw.controller.stages.leg_controller import LegOutputs
from runbot_hw.recording.reader import read_log
from runbot_hw.recording.schemas import TICK_TOPIC

JOINTS = ("lhip", "lknee", "rhip", "rknee")


def ticks(log: Path) -> list[tuple[LegOutputs, tuple[float, ...]]]:
    out = []
    for t in read_log(log, {TICK_TOPIC}).topic(TICK_TOPIC):
        leg = t["leg"]

        def quad(key: str, leg: dict[str, Any] = leg) -> tuple[float, float, float, float]:
            a, b, c, d = (float(leg[key][j]) for j in JOINTS)
            return a, b, c, d

        out.append((LegOutputs(quad("u_em"), quad("u_fm"), quad("u_ei"), quad("u_fi"),
                               quad("motor_v"),
                               (bool(leg["stance"]["left"]), bool(leg["stance"]["right"]))),
                    tuple(float(t["sensors"]["angles_deg"][j]) for j in JOINTS)))
    return out


def per_tick_us(im_path: Path, data: list[tuple[LegOutputs, tuple[float, ...]]],
                rounds: int) -> float:
    weights = load_im(im_path)
    build = InputBuilder(weights)
    best = float("inf")
    for _ in range(rounds):
        history: tuple[float, ...] = ()
        t0 = time.perf_counter()
        if build.max_delay:
            for leg, angles in data:
                x, history = build.with_history(leg, angles, history)
                forward(weights, x)
        else:
            for leg, angles in data:
                forward(weights, build(leg, angles))
        best = min(best, (time.perf_counter() - t0) / len(data) * 1e6)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("ims", type=Path, nargs="+")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    data = ticks(args.log)
    shipped = shipped_file("im", "sim-level")
    per_tick_us(shipped, data, 1)  # warm up
    base = per_tick_us(shipped, data, args.rounds)
    print(f"{len(data)} ticks, best of {args.rounds}")
    print(f"shipped 12-3-1: {base:.1f} µs per tick")
    for path in args.ims:
        us = per_tick_us(path, data, args.rounds)
        print(f"{path.name}: {us:.1f} µs per tick ({us / base:.2f}x the 12-3-1)")


if __name__ == "__main__":
    main()
