"""The paper's vehicle: eq. (1)–(3) (Leonard's formulation) with a thruster and three torque
actuators, the `paper` dynamics plug-in (simulator.dynamics).

State vector x (13): ξ (NED position of B, m) | q (body→NED, scalar first) | P_h (N·s) | Π_h (N·m·s).
We integrate the momenta of (2) because (3) is written in them: no mass matrix is inverted
inside the right-hand side beyond one precomputed 6×6 inverse, and the energy of the
undamped, unforced vehicle is a first integral of exactly these equations. The right-hand
side is simulator.paper_physics; the RK4 is simulator.integrator, shared by every vehicle.

Current: v_f is held constant over one call of `integrate` (eq. (3) as printed assumes a
constant current; a slowly varying one is sampled at each call).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.frames import ActuatorFrame
from autopilot.geometry import quat_normalize, quat_to_rot
from simulator import integrator, paper_physics
from simulator.paper_physics import N_STATE, rhs as _rhs, rhs_reference as _rhs_reference  # noqa: F401
from simulator.vehicle import VehicleParams

DEFAULT_PHYSICS_HZ = 200.0
"""RK4 steps per simulated second unless --physics-hz says otherwise: 5 ms steps, half the
10 ms that already stays within 1e-7 m of a tight adaptive solver for this slow vehicle."""

_KIND = integrator.PAPER
INPUT_LAYOUTS = (("thrust", "tau_x", "tau_y", "tau_z"),)
"""`auv-sim replay` input columns after t: T (N), Γ (N·m, body FRD)."""


@dataclass(frozen=True)
class Observation:
    """What a navigation system reports: NED position of B, attitude, body V (over ground), body Ω."""

    xi: np.ndarray
    q: np.ndarray
    V: np.ndarray
    Omega: np.ndarray

    @property
    def R(self) -> np.ndarray:
        return quat_to_rot(self.q)

    @property
    def v(self) -> np.ndarray:
        """Inertial velocity over ground v = R V."""
        return self.R @ self.V


class VehicleModel:
    """Eq. (3) for one set of VehicleParams, with the actuators' physical limits: the `paper`
    dynamics plug-in (the interface of simulator.dynamics.Dynamics)."""

    name = "paper"
    n_state = N_STATE
    input_layouts = INPUT_LAYOUTS

    def __init__(self, params: VehicleParams):
        self.params = params
        self._Minv6 = np.linalg.inv(params.generalized_mass)
        self._P = paper_physics.pack(
            self._Minv6,
            float(params.beta_gb),
            params.m * params.g * np.asarray(params.r_G, dtype=float),
            np.asarray(params.K_dl, dtype=float),
            np.asarray(params.K_dq, dtype=float),
            np.asarray(params.K_Omega_l, dtype=float),
            np.asarray(params.K_Omega_q, dtype=float),
        )
        self._limits = (float(params.thrust_max),) + tuple(float(v) for v in params.torque_max)
        self._scale = self._limits
        self._zero = np.zeros(4)

    # -- state conversions -----------------------------------------------------------
    def state_from(self, xi, q, V, Omega, v_f) -> np.ndarray:
        """Momentum state from positions and velocities (V over ground, body frame)."""
        q = quat_normalize(np.asarray(q, dtype=float))
        R = quat_to_rot(q)
        V_h = np.asarray(V, dtype=float) - R.T @ np.asarray(v_f, dtype=float)
        momenta = self.params.generalized_mass @ np.concatenate([V_h, np.asarray(Omega, dtype=float)])
        return np.concatenate([np.asarray(xi, dtype=float), q, momenta])

    def observe(self, x: np.ndarray, v_f) -> Observation:
        V_h, Omega, V, _ = paper_physics.velocities(x, np.asarray(v_f, dtype=float), self._P)
        return Observation(xi=x[0:3].copy(), q=x[3:7].copy(), V=V, Omega=Omega)

    def body_velocity(self, x: np.ndarray, v_f: np.ndarray) -> np.ndarray:
        """[V; Ω] (6,) of state x: `observe` without the dataclass, for the per-step loop."""
        return paper_physics.body_velocity(x, v_f, self._P)

    def kinetic_energy(self, x: np.ndarray, v_f=np.zeros(3)) -> float:
        """½ [V_h; Ω]ᵀ [[M, Dᵀ], [D, J]] [V_h; Ω] (the energy relative to the water)."""
        nu = self._Minv6 @ x[7:13]
        return 0.5 * float(nu @ x[7:13])

    # -- actuators and integration ----------------------------------------------------
    def limit(self, thrust: float, torque) -> np.ndarray:
        """The actuators' physical limit: never more than |T| ≤ T_max, |Γ_i| ≤ Γ_max,i.

        Plain float arithmetic rather than np.clip: this runs once per control period in the
        lockstep loop, where numpy's per-call overhead would dominate."""
        lim = self._limits
        values = (float(thrust), float(torque[0]), float(torque[1]), float(torque[2]))
        u = np.empty(4)
        for i in range(4):
            v = values[i]
            if not math.isfinite(v):
                u[:] = 0.0  # a non-finite command from the bus drives nothing
                return u
            u[i] = lim[i] if v > lim[i] else (-lim[i] if v < -lim[i] else v)
        return u

    def command(self, frame: ActuatorFrame) -> np.ndarray:
        """Normalised setpoint (T/T_max, Γ_i/Γ_max,i) → physical input, through the actuators'
        limit; disarmed = 0."""
        if not frame.armed:
            return self._zero
        tq = frame.torque
        s = self._scale
        return self.limit(frame.thrust * s[0], (tq[0] * s[1], tq[1] * s[2], tq[2] * s[3]))

    def zero_input(self) -> np.ndarray:
        return self._zero

    def derivative(self, x, thrust, torque, v_f) -> np.ndarray:
        return _rhs(x, self.limit(thrust, torque), np.asarray(v_f, dtype=float), self._P)

    def integrate(self, x, thrust, torque, v_f, duration: float, physics_hz: float) -> np.ndarray:
        """Advance x by `duration` seconds with the (limited) input held constant."""
        n = max(1, int(math.ceil(duration * physics_hz - 1e-9)))
        return integrator.integrate(_KIND, np.asarray(x, dtype=float), self.limit(thrust, torque),
                                    np.asarray(v_f, dtype=float), self._P, float(duration), n)

    def advance(self, x: np.ndarray, u: np.ndarray, v_f: np.ndarray, duration: float,
                n_steps: int) -> np.ndarray:
        """The lockstep loop's fast path: `u` already passed through `limit`, x and v_f are
        float64 arrays and the step count is precomputed, so nothing is converted per call."""
        return integrator.integrate(_KIND, x, u, v_f, self._P, duration, n_steps)

    def canonical_inputs(self, layout: int, rows: np.ndarray) -> np.ndarray:
        """Replay rows of input layout `layout` as rows of the first layout (one layout here)."""
        return rows

    def simulate(self, x0, t, thrust_torque, v_f_series, physics_hz: float) -> np.ndarray:
        """(N, 13) states at the times t under zero-order-held, limited inputs (N, 4) and
        currents (N, 3) held over each interval: the whole open-loop replay in one compiled call."""
        U = self.limit_series(thrust_torque)
        return integrator.integrate_series(_KIND, np.asarray(x0, dtype=float), np.asarray(t, dtype=float),
                                           U, np.ascontiguousarray(v_f_series, dtype=float),
                                           float(physics_hz), self._P)

    def limit_series(self, thrust_torque) -> np.ndarray:
        """`limit` applied to each row of an (N, 4) array [T, Γ_1, Γ_2, Γ_3]."""
        U = np.array(thrust_torque, dtype=float).reshape(-1, 4)
        lim = np.array(self._limits)
        U = np.clip(U, -lim, lim)
        U[~np.all(np.isfinite(U), axis=1)] = 0.0
        return U

    def observe_series(self, states: np.ndarray, v_f_series) -> np.ndarray:
        """(N, 6) body [V; Ω] (V over ground) of (N, 13) states, one current per row."""
        return paper_physics.observe_series(np.ascontiguousarray(states, dtype=float),
                                            np.ascontiguousarray(v_f_series, dtype=float), self._P)
