"""``mock://``: an in-process board for tests and for seeing the leg network work without physics.

It has a crude kinematic leg per side: each joint angle integrates its motor voltage between
the joint's limits, and a foot touches down when its leg is in front and extended (the other
foot then lifts off). Any channel can be replaced by a scripted signal, every command written
is kept, and faults can be injected at a given tick::

    mock://?seed=1&noise=0.002&lockstep=1&fault=nan:accel@200,disconnect@400

Fault kinds: ``disconnect`` (read and write, safe-off included, raise from that tick on),
``timeout`` (that one read raises), ``stale`` (reads repeat the last sample from then on),
``nan`` (the channel reads NaN), ``stuck`` (the channel keeps the value it had). Several faults
go into one ``fault=`` list; each takes effect at its tick.
"""

from __future__ import annotations

import math
import random
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from firmware_io.board import Board, check_options, flag, option
from firmware_io.errors import BoardConfigError, BoardDisconnectedError, BoardTimeoutError
from firmware_io.robot import JOINT_RANGE_DEG
from firmware_io.samples import ANALOG_CHANNELS, JOINTS, RawCommand, RawSample

FAULT_KINDS = ("disconnect", "timeout", "stale", "nan", "stuck")

# The mock's hidden sensor model; calibration/mock.yaml is its inverse.
POT_DEG_PER_V = 45.0
FOOT_CONTACT_V = 0.2
FOOT_LIFTED_V = 4.0
ACCEL_ZERO_V = 0.5
ACCEL_V_PER_MS2 = 0.05

DEG_PER_S_PER_V = {"lhip": 100.0, "rhip": 100.0, "lknee": 150.0, "rknee": 150.0}
TOUCHDOWN_HIP_DEG = 99.0
TOUCHDOWN_KNEE_DEG = 172.0
LEG_LENGTH_M = 0.23

Signal = Callable[[float], float] | Sequence[float]


@dataclass(frozen=True)
class MockFault:
    """A fault of ``kind`` starting at read number ``at_tick`` (0-based) on ``channel``."""

    kind: str
    at_tick: int
    channel: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise BoardConfigError(
                f"unknown mock fault {self.kind!r}; known: {', '.join(FAULT_KINDS)}"
            )
        if self.kind in ("nan", "stuck") and self.channel not in ANALOG_CHANNELS:
            raise BoardConfigError(
                f"mock fault {self.kind!r} needs a channel, one of {', '.join(ANALOG_CHANNELS)};"
                f" got {self.channel!r}"
            )
        if self.at_tick < 0:
            raise BoardConfigError(f"mock fault tick must be >= 0, got {self.at_tick}")


def parse_faults(text: str) -> list[MockFault]:
    """Parse ``kind[:channel]@tick`` items separated by commas."""
    faults = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        head, sep, tick = item.partition("@")
        if not sep:
            raise BoardConfigError(f"mock fault {item!r} needs '@tick', e.g. nan:accel@100")
        kind, _, channel = head.partition(":")
        try:
            at_tick = int(tick)
        except ValueError:
            raise BoardConfigError(
                f"mock fault {item!r}: tick {tick!r} is not an integer"
            ) from None
        faults.append(MockFault(kind, at_tick, channel or None))
    return faults


class MockBoard(Board):
    """Scripted or kinematic signals, recorded commands and injected faults."""

    scheme = "mock"

    def __init__(
        self,
        *,
        seed: int = 0,
        noise_v: float = 0.0,
        lockstep: bool = False,
        kinematic: bool = True,
        signals: Mapping[str, Signal] | None = None,
        faults: Sequence[MockFault] = (),
        start_deg: Mapping[str, float] | None = None,
        keep_commands: int = 100_000,
        **base: Any,
    ) -> None:
        super().__init__(**base)
        self.seed = seed
        self.noise_v = noise_v
        self.clocked = self.simulated_time = lockstep
        self.kinematic = kinematic
        self.signals = dict(signals or {})
        unknown = set(self.signals) - set(ANALOG_CHANNELS)
        if unknown:
            raise BoardConfigError(
                f"mock signals for unknown channels {sorted(unknown)}; "
                f"known: {', '.join(ANALOG_CHANNELS)}"
            )
        self.faults = list(faults)
        self.commands: deque[RawCommand] = deque(maxlen=keep_commands)
        self._start_deg = {"lhip": 100.0, "lknee": 175.0, "rhip": 80.0, "rknee": 175.0}
        self._start_deg.update(start_deg or {})
        self._reset_state()

    @classmethod
    def from_url(
        cls, location: str, options: Mapping[str, str], overrides: Mapping[str, Any]
    ) -> Board:
        allowed = {"seed", "noise", "lockstep", "kinematic", "fault"}
        check_options("mock", location, options, allowed)
        kwargs: dict[str, Any] = {
            "seed": option(options, "seed", int, 0, 0, 2**63 - 1),
            "noise_v": option(options, "noise", float, 0.0, 0.0, 10.0),
            "lockstep": option(options, "lockstep", flag, False),
            "kinematic": option(options, "kinematic", flag, True),
            "faults": parse_faults(options.get("fault", "")),
        }
        kwargs.update(overrides)
        return cls(**kwargs)

    def _reset_state(self) -> None:
        self._rng = random.Random(self.seed)
        self.angles_deg = dict(self._start_deg)
        self.stance = "l"
        self._speed_mps = 0.0
        self._accel_ms2 = 0.0
        self._tick = 0
        self._last: RawSample | None = None
        self._stuck: dict[str, float] = {}
        self._gone = False

    def _open(self) -> None:
        self._reset_state()

    def _close(self) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "seed": self.seed,
            "noise_v": self.noise_v,
            "kinematic": self.kinematic,
            "faults": [f"{f.kind}:{f.channel or ''}@{f.at_tick}" for f in self.faults],
        }

    def _active(self, kind: str) -> list[MockFault]:
        return [f for f in self.faults if f.kind == kind and self._tick >= f.at_tick]

    def _read(self) -> RawSample:
        tick = self._tick
        if self._active("disconnect"):
            self._gone = True
            raise BoardDisconnectedError(f"mock board disconnected at tick {tick}")
        self._tick += 1
        if any(f.at_tick == tick for f in self.faults if f.kind == "timeout"):
            raise BoardTimeoutError(f"mock board read timed out at tick {tick}")
        stale = any(f.at_tick <= tick for f in self.faults if f.kind == "stale")
        if stale and self._last is not None:
            return self._last
        period_s = 1.0 / self.rate_hz
        t_ns = round(tick * period_s * 1e9) if self.clocked else time.monotonic_ns()
        analog = self._analog(tick * period_s)
        for fault in self.faults:
            if fault.at_tick > tick or fault.channel is None:
                continue
            if fault.kind == "nan":
                analog[fault.channel] = math.nan
            elif fault.kind == "stuck":
                analog[fault.channel] = self._stuck.setdefault(fault.channel, analog[fault.channel])
        sample = RawSample(t_ns=t_ns, analog=analog, seq=tick)
        self._last = sample
        return sample

    def _analog(self, t_s: float) -> dict[str, float]:
        analog: dict[str, float] = {}
        for joint in JOINTS:
            analog[joint] = self.angles_deg[joint] / POT_DEG_PER_V
        analog["lfoot"] = FOOT_CONTACT_V if self.stance == "l" else FOOT_LIFTED_V
        analog["rfoot"] = FOOT_CONTACT_V if self.stance == "r" else FOOT_LIFTED_V
        analog["accel"] = ACCEL_ZERO_V + ACCEL_V_PER_MS2 * self._accel_ms2
        if self.noise_v:
            for name in analog:
                analog[name] += self._rng.gauss(0.0, self.noise_v)
        for name, signal in self.signals.items():
            if callable(signal):
                analog[name] = float(signal(t_s))
            else:
                analog[name] = float(signal[min(self._tick - 1, len(signal) - 1)])
        return analog

    def _write(self, command: RawCommand) -> None:
        if self._gone or any(f.kind == "disconnect" and f.at_tick < self._tick
                             for f in self.faults):
            self._gone = True
            raise BoardDisconnectedError(f"mock board disconnected at tick {self._tick}")
        self.commands.append(command)
        if self.kinematic:
            self._move(command, 1.0 / self.rate_hz)

    def _move(self, command: RawCommand, dt: float) -> None:
        stance_hip = f"{self.stance}hip"
        before = self.angles_deg[stance_hip]
        for joint in JOINTS:
            lo, hi = JOINT_RANGE_DEG[joint]
            volts = command.motor_v.get(joint, 0.0)
            angle = self.angles_deg[joint] + DEG_PER_S_PER_V[joint] * volts * dt
            self.angles_deg[joint] = min(hi, max(lo, angle))
        # The body moves forward as the stance hip swings back.
        speed = -math.radians(self.angles_deg[stance_hip] - before) / dt * LEG_LENGTH_M
        self._accel_ms2 = (speed - self._speed_mps) / dt
        self._speed_mps = speed
        swing = "r" if self.stance == "l" else "l"
        if (
            self.angles_deg[f"{swing}hip"] >= TOUCHDOWN_HIP_DEG
            and self.angles_deg[f"{swing}knee"] >= TOUCHDOWN_KNEE_DEG
        ):
            self.stance = swing
