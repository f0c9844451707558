"""The paper's tracks (Table 1, Fig. 7) as geometry, and the MJCF scenes built from them.

Positions along a track (``s``) are metres along the walking surface from the start. Part I is
level (2.14 m), then parts II, III, IV of 0.80, 0.80, 1.34 m at the track's angles; sections
A–F (0.355 m each) cover parts III and IV, G is the end. A level landing follows the end, and
level floor beyond it.

Ground irregularity: each part is laid in tiles at its nominal angle, and every tile's corner
is raised or lowered by a small seeded random height, so the tiles' slopes differ from the
nominal one while the floor's height stays within a few millimetres of the track's (a floor,
unlike a random walk of slopes, does not wander; the boom's robot circles the same 6 m of it).

    python -m firmware_io.sim.tracks     # rewrite the nominal scene_*.xml files
"""

from __future__ import annotations

import functools
import math
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PART_LENGTHS_M = (2.14, 0.80, 0.80, 1.34)
SECTION_LENGTH_M = 0.355
SECTIONS = "ABCDEF"
TABLE1_DEG: dict[str, tuple[float, float, float]] = {
    "1": (0.6, 1.9, 3.7),
    "2": (0.8, 2.6, 4.7),
    "3": (0.9, 2.6, 4.7),
    "4": (0.9, 2.6, 2.6),
    "5": (0.9, 1.3, 1.3),
}
LEVEL_LENGTH_M = 60.0
RUN_UP_M = 1.0
"""Level floor behind the start, so a backward fall at the start lands on something."""
LANDING_M = 2.0
BEYOND_M = 100.0
"""Level floor past the landing, one tile: a run that goes on after the end (the daemon, for
minutes) keeps walking instead of stepping off the world."""
TILE_M = 0.25
FLOOR_CLASS_ATTRS = (
    'contype="2" conaffinity="1" condim="3" friction="1" solref="0.005 1" '
    'solimp="0.9 0.95 0.001"'
)


@dataclass(frozen=True)
class Track:
    """A sequence of (part name, length m, angle deg) from the start."""

    name: str
    parts: tuple[tuple[str, float, float], ...]

    @functools.cached_property
    def end_m(self) -> float:
        return sum(length for _, length, _ in self.parts)

    @functools.cached_property
    def sloped(self) -> bool:
        return len(self.parts) > 1

    @functools.cached_property
    def slope_start_m(self) -> float:
        """Where part III (section A) begins."""
        return sum(length for _, length, _ in self.parts[:2])

    def part_at(self, s: float) -> tuple[str, float]:
        """(part name, nominal angle) at position s."""
        start = 0.0
        for name, length, angle in self.parts:
            if s < start + length:
                return name, angle
            start += length
        return "G", 0.0

    def section_at(self, s: float) -> str:
        """The paper's section: I or II before part III, A–F over parts III–IV, G past the end."""
        if s >= self.end_m:
            return "G"
        if not self.sloped:
            return "I"
        if s < self.slope_start_m:
            return self.part_at(s)[0]
        return SECTIONS[min(5, int((s - self.slope_start_m) / SECTION_LENGTH_M))]


RAMP = "ramp"
RAMP_SLOPE_DEG = (0.0, 30.0)
"""The slopes a ramp may have."""


def track(name: str | int, slope_deg: float | None = None) -> Track:
    """Track "1".."5" of Table 1, "level", or "ramp": part I level, then parts II–IV (the same
    lengths, so the same sections A–F) at one constant ``slope_deg``."""
    key = str(name)
    if key == RAMP:
        lo, hi = RAMP_SLOPE_DEG
        if slope_deg is None or not (isinstance(slope_deg, int | float)
                                     and lo <= slope_deg <= hi):
            raise ValueError(f"a ramp needs a slope in {lo:g}–{hi:g}°, got {slope_deg!r}")
        angles = (0.0, float(slope_deg), float(slope_deg), float(slope_deg))
        return Track(f"ramp {slope_deg:g}°", tuple(zip(("I", "II", "III", "IV"),
                                                        PART_LENGTHS_M, angles)))
    if slope_deg is not None:
        raise ValueError(f"only a ramp takes a slope; track {name!r} has its own")
    if key == "level":
        return Track("level", (("I", LEVEL_LENGTH_M, 0.0),))
    if key not in TABLE1_DEG:
        raise ValueError(f"unknown track {name!r}; tracks: 1, 2, 3, 4, 5, level, ramp")
    a2, a3, a4 = TABLE1_DEG[key]
    names = ("I", "II", "III", "IV")
    angles = (0.0, a2, a3, a4)
    return Track(key, tuple(zip(names, PART_LENGTHS_M, angles)))


TRACK_NAMES = ("1", "2", "3", "4", "5", "level")
"""The tracks with a committed scene file; a ramp's scene is built for its slope."""


@dataclass(frozen=True)
class Ground:
    """The laid surface: tile vertices in x (horizontal), z and s (along the surface).

    Look-ups are plain-Python bisections: they run several times per control tick, where a
    scalar ``np.interp`` costs more than the search.
    """

    x: tuple[float, ...]
    z: tuple[float, ...]
    s: tuple[float, ...]
    angles_deg: tuple[float, ...]
    """Slope of each tile, len(x) − 1."""

    def _tile(self, x: float) -> int:
        i = bisect_right(self.x, x) - 1
        return 0 if i < 0 else len(self.angles_deg) - 1 if i >= len(self.angles_deg) else i

    def height(self, x: float) -> float:
        i = self._tile(x)
        x0, x1 = self.x[i], self.x[i + 1]
        f = min(1.0, max(0.0, (x - x0) / (x1 - x0)))
        return self.z[i] + f * (self.z[i + 1] - self.z[i])

    def position(self, x: float) -> float:
        """Distance along the surface from the start for a horizontal coordinate."""
        if x <= self.x[0]:
            return self.s[0] + x - self.x[0]
        if x >= self.x[-1]:
            return self.s[-1] + x - self.x[-1]
        i = self._tile(x)
        x0, x1 = self.x[i], self.x[i + 1]
        return self.s[i] + (x - x0) / (x1 - x0) * (self.s[i + 1] - self.s[i])

    def slope_deg(self, x: float) -> float:
        return self.angles_deg[self._tile(x)]


def lay_ground(t: Track, roughness_m: float = 0.0, seed: int = 0) -> Ground:
    """Tiles over every part (plus run-up and landing); every corner after the first is moved
    up or down by N(0, ``roughness_m``) from the nominal profile, each tile's slope follows."""
    rng = np.random.default_rng(seed)
    pieces = [("run-up", RUN_UP_M, 0.0), *t.parts]
    if t.sloped:
        pieces += [("landing", LANDING_M, 0.0), ("beyond", BEYOND_M, 0.0)]
    xs, zs = [-RUN_UP_M], [0.0]
    for name, length, angle in pieces:
        n = 1 if name == "beyond" else max(1, round(length / TILE_M))
        a = math.radians(angle)
        for _ in range(n):
            xs.append(xs[-1] + length / n * math.cos(a))
            zs.append(zs[-1] + length / n * math.sin(a))
    offsets = rng.normal(0.0, roughness_m, len(xs)) if roughness_m else np.zeros(len(xs))
    offsets[0] = 0.0
    zs = [z + float(dz) for z, dz in zip(zs, offsets, strict=True)]
    ss, angles = [-RUN_UP_M], []
    for i in range(len(xs) - 1):
        dx, dz = xs[i + 1] - xs[i], zs[i + 1] - zs[i]
        ss.append(ss[-1] + math.hypot(dx, dz))
        angles.append(math.degrees(math.atan2(dz, dx)))
    return Ground(tuple(xs), tuple(zs), tuple(ss), tuple(angles))


def ground_mjcf(ground: Ground, thickness: float = 0.05) -> str:
    """MJCF geoms for the ground: one box per tile, top face on the surface."""
    lines = []
    for i, angle in enumerate(ground.angles_deg):
        x0, z0, x1, z1 = ground.x[i], ground.z[i], ground.x[i + 1], ground.z[i + 1]
        length = math.hypot(x1 - x0, z1 - z0)
        a = math.radians(angle)
        # box centre: the tile's midpoint, half a thickness below along the surface normal
        cx = (x0 + x1) / 2 + math.sin(a) * thickness / 2
        cz = (z0 + z1) / 2 - math.cos(a) * thickness / 2
        lines.append(
            f'    <geom name="tile{i}" class="floor" type="box" pos="{cx:.6f} 0 {cz:.6f}" '
            f'size="{length / 2 + 0.001:.6f} 0.3 {thickness / 2}" euler="0 {-a:.8f} 0"/>'
        )
    return "\n".join(lines)


def scene_mjcf(t: Track, roughness_m: float = 0.0, seed: int = 0) -> str:
    """A scene: RunBot (included from runbot.xml), light, and the laid track."""
    ground = lay_ground(t, roughness_m, seed)
    angles = ", ".join(f"{angle:g}°" for _, _, angle in t.parts)
    title = ("level floor" if not t.sloped else f"a {t.name} (angles {angles})"
             if t.name.startswith(RAMP) else f"track #{t.name} of Table 1, angles {angles}")
    return f"""<!-- RunBot on {title}; written by firmware_io/sim/tracks.py -->
<mujoco model="runbot track {t.name}">
  <include file="runbot.xml"/>

  <visual>
    <global azimuth="90" elevation="-10"/>
  </visual>

  <default>
    <default class="floor">
      <geom {FLOOR_CLASS_ATTRS} rgba="0.55 0.5 0.45 1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1" directional="true"/>
{ground_mjcf(ground)}
  </worldbody>
</mujoco>
"""


def scene_path(name: str) -> Path:
    return HERE / ("scene_level.xml" if name == "level" else f"scene_track{name}.xml")


def write_scenes() -> list[Path]:
    """Write the nominal (no irregularity) scene of every track."""
    paths = []
    for name in TRACK_NAMES:
        path = scene_path(name)
        path.write_text(scene_mjcf(track(name)), encoding="utf-8")
        paths.append(path)
    return paths


if __name__ == "__main__":
    for p in write_scenes():
        print(p)
