"""Trajectory missions from TOML (config/missions/*.toml): a reference and its time origin."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.config_io import Table
from autopilot.control.reference import CircleReference, Reference


@dataclass(frozen=True)
class TrajectoryMission:
    name: str
    reference: Reference
    time_origin: float | None     # s on the vehicle clock; None = when armed
    source: str


def load_trajectory_mission(file: str | Path) -> TrajectoryMission:
    root = Table.load(file)
    m = root.table("mission")
    m.string("kind", choices=("circle",))  # the only trajectory kind so far; missions add more
    radius, speed = m.number("radius", positive=True), m.number("speed", positive=True)
    origin = m.vector("start", default=[0.0, 0.0, 0.0])
    # |ξ_r − start| ≤ 2r, and v_r, v̇_r, v̈_r are r ω, r ω², r ω³ (ω = v / r) as the kernel computes
    # them (reference._circle, in float64: ω³ may overflow where v ω² would not); the heading's
    # rotation adds two components, so 3× each must still be a float
    with np.errstate(over="ignore"):
        r = np.float64(radius)
        w = np.float64(speed) / r
        terms = (r, r * w, r * w * w, r * w ** 3)
        finite = all(math.isfinite(3.0 * float(x)) for x in terms) and \
            math.isfinite(float(np.max(np.abs(origin))) + 3.0 * radius)
    if not finite:
        raise m.error("radius", f"= {radius:g} m at {speed:g} m/s from start {[float(x) for x in origin]}: the "
                                "circle's extent, speed, acceleration or jerk is beyond the float range")
    reference = CircleReference(
        radius=radius, speed=speed, origin=origin,
        turn=-1 if m.string("turn", "port", choices=("port", "starboard")) == "port" else 1,
        heading=math.radians(m.number("heading_deg", 0.0)))
    origin = m.string("time_origin", "vehicle", choices=("vehicle", "arm"))
    mission = TrajectoryMission(name=m.string("name", Path(file).stem), reference=reference,
                                time_origin=0.0 if origin == "vehicle" else None, source=str(file))
    m.finish()
    root.finish()
    return mission
