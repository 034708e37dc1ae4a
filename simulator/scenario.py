"""Scenario files (config/scenarios/*.toml): initial state, ocean current and duration.

The current is `kind = "constant"` (`velocity`, m/s NED) or `kind = "step"`: `velocity` until
`step_time` (s of simulated time), `step_velocity` from then on — a disturbance that arrives
after the controller has converged (docs/sim-link.md, "Scenarios")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autopilot.config_io import Table
from autopilot.geometry import euler_to_quat, quat_to_rot

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "config" / "scenarios"
DEFAULT_SCENARIO = SCENARIO_DIR / "paper.toml"


@dataclass(frozen=True)
class Current:
    """Ocean current v_f in NED (m/s). `kind = "constant"` today; `velocity_at` is the seam
    for slowly varying currents (a campaign may subclass it)."""

    velocity: np.ndarray

    def velocity_at(self, t: float) -> np.ndarray:
        return self.velocity


@dataclass(frozen=True)
class StepCurrent(Current):
    """`velocity` until `step_time` (s), `step_velocity` (m/s NED) from then on."""

    step_time: float = 0.0
    step_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def velocity_at(self, t: float) -> np.ndarray:
        return self.step_velocity if t >= self.step_time else self.velocity


@dataclass(frozen=True)
class ReferenceSpec:
    kind: str = "circle"
    radius: float = 20.0
    speed: float = 1.0
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)   # m, NED point of the circle at t = 0


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float
    xi0: np.ndarray          # m, NED
    v0: np.ndarray           # m/s, NED over ground
    q0: np.ndarray           # body→NED, scalar first
    Omega0: np.ndarray       # rad/s, body
    current: Current
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    source: str = ""

    @property
    def V0(self) -> np.ndarray:
        """Initial body velocity over ground, V(0) = R(0)ᵀ v(0) (the model's state uses V)."""
        return quat_to_rot(self.q0).T @ self.v0

    def initial_state(self, model) -> np.ndarray:
        """The model's state vector at t = 0 (the current at t = 0 fixes the momenta)."""
        return model.state_from(self.xi0, self.q0, self.V0, self.Omega0, self.current.velocity_at(0.0))


def load_scenario(file: str | Path = DEFAULT_SCENARIO) -> Scenario:
    root = Table.load(file)
    init = root.table("initial")
    cur = root.table("current")
    ref = root.table("reference", required=False)
    roll, pitch, yaw = (math.radians(a) for a in init.vector("euler_deg"))
    kind = cur.string("kind", "constant", choices=("constant", "step"))
    if kind == "step":
        current = StepCurrent(cur.vector("velocity"), step_time=cur.number("step_time", nonneg=True),
                              step_velocity=cur.vector("step_velocity"))
    else:
        current = Current(cur.vector("velocity"))
    scenario = Scenario(
        name=root.string("name", Path(file).stem),
        duration=root.number("duration", positive=True),
        xi0=init.vector("position"),
        v0=init.vector("velocity"),
        q0=euler_to_quat(roll, pitch, yaw),
        Omega0=init.vector("rates"),
        current=current,
        reference=ReferenceSpec(
            kind=ref.string("kind", "circle", choices=("circle",)),
            radius=ref.number("radius", 20.0, positive=True),
            speed=ref.number("speed", 1.0, positive=True),
            start=tuple(float(v) for v in ref.vector("start", default=[0.0, 0.0, 0.0])),
        ),
        source=str(file),
    )
    for t in (init, cur, ref, root):
        t.finish()
    return scenario
