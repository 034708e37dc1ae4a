"""The true vehicle's parameters, loaded from a vehicle file (config/vehicles/NAME.toml).

`load_vehicle(NAME|FILE)` reads the truth of whichever dynamics plug-in the file's
`[vehicle] dynamics` names: VehicleParams (Table I, the paper's vehicle, below) or
simulator.remus100.Remus100Params. A file without `[vehicle]` is a Table I file.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from autopilot.config_io import Table
from autopilot.geometry import skew
from autopilot.vehicle_file import DEFAULT_VEHICLE_FILE, dynamics_of, vehicle_path

DEFAULT_VEHICLE = DEFAULT_VEHICLE_FILE
"""config/vehicles/paper.toml: Table I."""


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of eq. (2)–(3) with the units of Table I (SI)."""

    g: float                 # m/s²
    water_density: float     # kg/m³
    m: float                 # kg
    F_b: float               # N, buoyancy
    r_G: np.ndarray          # m, BG in body frame
    J0: np.ndarray           # kg·m²
    M_a: np.ndarray          # kg
    J_a: np.ndarray          # kg·m²
    K_dl: np.ndarray         # kg/s, diagonal entries
    K_dq: np.ndarray         # kg/m, diagonal entries
    K_Omega_l: np.ndarray    # kg·m²/s, diagonal entries
    K_Omega_q: np.ndarray    # kg·m², diagonal entries
    thrust_max: float        # N
    torque_max: np.ndarray   # N·m

    @property
    def beta_gb(self) -> float:
        """β_gb = m g − F_b, the net weight (eq. 3)."""
        return self.m * self.g - self.F_b

    @property
    def M(self) -> np.ndarray:
        """M = m I + M_a (2)."""
        return self.m * np.eye(3) + self.M_a

    @property
    def J(self) -> np.ndarray:
        """J = J_0 + J_a (2)."""
        return self.J0 + self.J_a

    @property
    def D(self) -> np.ndarray:
        """D = m r_G× (2)."""
        return self.m * skew(self.r_G)

    @property
    def generalized_mass(self) -> np.ndarray:
        """[[M, Dᵀ], [D, J]]: [P_h; Π_h] = this @ [V_h; Ω] (2)."""
        return np.block([[self.M, self.D.T], [self.D, self.J]])

    def with_(self, **changes) -> "VehicleParams":
        return replace(self, **changes)


def load_vehicle(file: str | Path = DEFAULT_VEHICLE):
    """The truth of vehicle `file` (a name of config/vehicles/ or a path), for its dynamics
    plug-in: VehicleParams for "paper", Remus100Params for "remus100". Errors name the file,
    line and key."""
    root = Table.load(vehicle_path(file))
    kind = dynamics_of(root)
    if kind == "remus100":
        from simulator.remus100 import read_remus100

        return read_remus100(root)
    return read_table_i(root)


def read_table_i(root: Table) -> VehicleParams:
    """VehicleParams from the tables of a Table I vehicle file."""
    env = root.table("environment")
    body = root.table("body")
    added = root.table("added_mass")
    damp = root.table("damping")
    act = root.table("actuators")
    g = env.number("g", positive=True)
    m = body.number("mass", positive=True)
    params = VehicleParams(
        g=g,
        water_density=env.number("water_density", positive=True),
        m=m,
        F_b=body.number("buoyancy_ratio", positive=True) * m * g,
        r_G=body.vector("r_G"),
        J0=body.matrix3("J0", symmetric=True, positive_definite=True),
        M_a=added.matrix3("M_a", symmetric=True, positive_definite=True),
        J_a=added.matrix3("J_a", symmetric=True, positive_definite=True),
        K_dl=damp.vector("K_dl", nonneg=True),
        K_dq=damp.vector("K_dq", nonneg=True),
        K_Omega_l=damp.vector("K_Omega_l", nonneg=True),
        K_Omega_q=damp.vector("K_Omega_q", nonneg=True),
        thrust_max=act.number("thrust_max", positive=True),
        torque_max=act.vector("torque_max", positive=True),
    )
    for t in (env, body, added, damp, act, root):
        t.finish()
    with np.errstate(over="ignore", invalid="ignore"):      # values each finite whose products overflow
        for derived, table, key in (("F_b", body, "buoyancy_ratio"), ("beta_gb", env, "g"), ("M", added, "M_a"),
                                    ("J", added, "J_a"), ("D", body, "r_G")):
            if not np.all(np.isfinite(getattr(params, derived))):
                raise table.error(key, f"with the other values gives a non-finite {derived} (too large)")
    return params
