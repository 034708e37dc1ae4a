"""REMUS 100: Fossen's published torpedo AUV with a propeller and four independent fins, the
`remus100` dynamics plug-in (simulator.dynamics).

Sources: T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed.,
Wiley 2021, §8.4.2, and its companion code (PythonVehicleSimulator, vehicles/remus100.py and the
four-fin vehicles/torpedo.py, lib/gnc.py, lib/actuator.py); B. Allen, W. S. Vorus, T. Prestero,
"Propulsion system performance enhancements on REMUS AUVs", OCEANS 2000. Every figure is in
config/vehicles/remus100.toml with its unit and source; the derived quantities (spheroid mass
and inertia, Lamb's added mass, the damping's natural frequencies) are computed here, once.

Fins, numbered as on the bus and in the input columns (docs/sim-link.md): 0 top rudder,
1 bottom rudder, 2 port stern plane, 3 starboard stern plane; all at x = −L/2, radial offset c.
A positive fin angle gives a negative lift along the fin's axis (−y for rudders, −z for stern
planes), the published signs: δ_r > 0 (both rudders) gives N > 0, a turn to starboard;
δ_s > 0 (both stern planes) gives M < 0, nose down. The four-fin mixer of `auv-sim replay`:

    δ_top = δ_r − δ_a    δ_bottom = δ_r + δ_a    δ_port = δ_s + δ_a    δ_starboard = δ_s − δ_a

(δ_a > 0: a positive roll moment K). With δ_a = 0 the four fins are exactly remus100.py's
lumped rudder and stern plane (areas 2 S_fin, no roll from the radial offset).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from autopilot.config_io import Table
from autopilot.frames import ActuatorFrame
from autopilot.geometry import quat_normalize, quat_to_rot
from simulator import integrator, remus_physics
from simulator.remus_physics import OFFSET, P_SIZE

FINS = ("top", "bottom", "port", "starboard")
ACTUATORS = ("propeller", "fin_top", "fin_bottom", "fin_port", "fin_starboard")
"""Input order of u: n (rpm), then the fins (rad)."""
_FIN_KIND = (0.0, 0.0, 1.0, 1.0)              # rudder, rudder, stern plane, stern plane
_KIND = integrator.REMUS100
INPUT_LAYOUTS = (
    ("n_rpm", "delta_top", "delta_bottom", "delta_port", "delta_starboard"),
    ("n_rpm", "rudder", "elevator", "aileron"),
)
"""`auv-sim replay` columns after t: per fin (canonical) or the mixer's virtual surfaces."""

# Hoerner's 2-D cross-flow drag coefficient against B/2T, digitised (Fossen's gnc.Hoerner,
# from S. F. Hoerner, Fluid-Dynamic Drag, 1965).
_HOERNER_B2T = (0.0109, 0.1766, 0.3530, 0.4519, 0.4728, 0.4929, 0.4933, 0.5585, 0.6464, 0.8336,
                0.9880, 1.3081, 1.6392, 1.8600, 2.3129, 2.6000, 3.0088, 3.4508, 3.7379, 4.0031)
_HOERNER_CD = (1.9661, 1.9657, 1.8976, 1.7872, 1.5837, 1.2786, 1.2108, 1.0836, 0.9986, 0.8796,
               0.8284, 0.7599, 0.6914, 0.6571, 0.6307, 0.5962, 0.5868, 0.5859, 0.5599, 0.5593)


def hoerner(B: float, T: float) -> float:
    """Hoerner's 2-D cross-flow coefficient of a section of beam B and draft T."""
    return float(np.interp(B / (2.0 * T), _HOERNER_B2T, _HOERNER_CD))


def lamb_k_factors(a: float, b: float) -> tuple[float, float, float]:
    """Lamb's k-factors (k1 surge, k2 sway/heave, k′ pitch/yaw) of a prolate spheroid with
    semi-axes a > b (Fossen 2021, §8.4.2; Lamb 1932)."""
    e = math.sqrt(1.0 - (b / a) ** 2)
    log = math.log((1.0 + e) / (1.0 - e))
    alpha_0 = 2.0 * (1.0 - e ** 2) / e ** 3 * (0.5 * log - e)
    beta_0 = 1.0 / e ** 2 - (1.0 - e ** 2) / (2.0 * e ** 3) * log
    k1 = alpha_0 / (2.0 - alpha_0)
    k2 = beta_0 / (2.0 - beta_0)
    k_prime = e ** 4 * (beta_0 - alpha_0) / ((2.0 - e ** 2) * (2.0 * e ** 2 - (2.0 - e ** 2) * (beta_0 - alpha_0)))
    return k1, k2, k_prime


def _skew(r) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def rigid_body_mass(m: float, inertia_cg, r_bg) -> np.ndarray:
    """M_RB at CO = H(r_bg)ᵀ diag(m, m, m, I_x, I_y, I_z) H(r_bg) (Fossen's Hmtrx)."""
    H = np.eye(6)
    H[0:3, 3:6] = _skew(r_bg).T
    return H.T @ np.diag([m, m, m, *inertia_cg]) @ H


@dataclass(frozen=True)
class Remus100Params:
    """The truth of a REMUS 100 (SI units; derived quantities already computed)."""

    g: float                    # m/s²
    rho: float                  # kg/m³
    length: float               # m, L
    diameter: float             # m
    m: float                    # kg, 4/3 π ρ a b² (spheroid)
    inertia: np.ndarray         # kg·m², I_x, I_y, I_z about the CG
    r_bg: np.ndarray            # m, CG w.r.t. CO
    r_bb: np.ndarray            # m, CB w.r.t. CO
    buoyancy_ratio: float       # B / W
    added_mass: np.ndarray      # (6,) diagonal of M_A: m k1, m k2, m k2, r44 I_x, k′ I_y, k′ I_z
    CD_0: float                 # parasitic drag on S = 0.7 L diam
    S: float                    # m², hull reference area
    oswald: float               # Oswald efficiency of the hull's lift/drag
    cross_flow_cd: float        # Hoerner's 2-D coefficient
    cross_flow_strips: int
    T_surge: float              # s, linear damping time constants and damping ratios
    T_sway: float
    T_heave: float
    zeta_roll: float
    zeta_pitch: float
    T_yaw: float
    speed_fade: float           # 1/(m/s): surge and sway linear damping × exp(−fade U_r)
    fin_area: np.ndarray        # (4,) m²
    fin_lift_slope: np.ndarray  # (4,) 1/rad
    fin_position: np.ndarray    # (4, 3) m, centre of pressure, body
    fin_max: float              # rad, |δ|
    fin_time_constant: float    # s
    prop_diameter: float        # m
    thrust_deduction: float
    advance_ratio: float        # V_a / U
    KT_0: float
    KQ_0: float
    KT_max: float
    KQ_max: float
    J_max: float
    rpm_min: float
    rpm_max: float
    prop_time_constant: float   # s
    roll_torque_factor: float
    wiring: tuple[int, ...] = (0, 1, 2, 3, 4)  # bus channel (0-based) of each of ACTUATORS
    reversed: tuple[bool, ...] = (False,) * 5  # the servo of that actuator turns against its channel
    source: str = field(default="", compare=False)

    @property
    def W(self) -> float:
        return self.m * self.g

    @property
    def B(self) -> float:
        return self.buoyancy_ratio * self.W

    @property
    def M_RB(self) -> np.ndarray:
        return rigid_body_mass(self.m, self.inertia, self.r_bg)

    @property
    def M_A(self) -> np.ndarray:
        return np.diag(self.added_mass)

    @property
    def M(self) -> np.ndarray:
        return self.M_RB + self.M_A

    def with_(self, **changes) -> "Remus100Params":
        return replace(self, **changes)

    def perturbed(self, rng: np.random.Generator, e: float) -> "Remus100Params":
        """Model error for a campaign: mass (weight and buoyancy together), inertia, added mass,
        hull drag and cross-flow coefficients, the damping's time constants and ratios, each
        fin's lift slope and the propeller's K_T, K_Q each scaled by an independent factor in
        [1 − e, 1 + e]."""
        def f(size=None):
            return rng.uniform(1.0 - e, 1.0 + e, size=size)
        return self.with_(
            m=self.m * f(), inertia=self.inertia * f(3), added_mass=self.added_mass * f(6),
            CD_0=self.CD_0 * f(), cross_flow_cd=self.cross_flow_cd * f(),
            T_surge=self.T_surge * f(), T_sway=self.T_sway * f(), T_heave=self.T_heave * f(),
            zeta_roll=self.zeta_roll * f(), zeta_pitch=self.zeta_pitch * f(), T_yaw=self.T_yaw * f(),
            fin_lift_slope=self.fin_lift_slope * f(4),
            KT_0=self.KT_0 * f(), KT_max=self.KT_max * f(), KQ_0=self.KQ_0 * f(), KQ_max=self.KQ_max * f())

    def packed(self) -> np.ndarray:
        """The kernel's parameter array P (simulator.remus_physics.PARAMS)."""
        M = self.M
        zg_zb = self.r_bg[2] - self.r_bb[2]
        w_roll = math.sqrt(self.W * zg_zb / M[3, 3])         # restoring natural frequencies
        w_pitch = math.sqrt(self.W * zg_zb / M[4, 4])
        D = np.array([M[0, 0] / self.T_surge, M[1, 1] / self.T_sway, M[2, 2] / self.T_heave,
                      M[3, 3] * 2.0 * self.zeta_roll * w_roll, M[4, 4] * 2.0 * self.zeta_pitch * w_pitch,
                      M[5, 5] / self.T_yaw])
        P = np.zeros(P_SIZE)
        values = {
            "M": M.ravel(), "MINV": np.linalg.inv(M).ravel(), "MRB": self.M_RB.ravel(), "MA": self.M_A.ravel(),
            "D": D, "FADE": self.speed_fade, "RHO": self.rho, "W": self.W, "B": self.B,
            "RBG": self.r_bg, "RBB": self.r_bb, "L": self.length, "DIAM": self.diameter, "S": self.S,
            "CD0": self.CD_0, "OSWALD": self.oswald, "CDCF": self.cross_flow_cd, "STRIPS": self.cross_flow_strips,
            "FIN_AREA": self.fin_area, "FIN_CL": self.fin_lift_slope, "FIN_POS": np.asarray(self.fin_position).ravel(),
            "FIN_KIND": _FIN_KIND, "FIN_TAU": self.fin_time_constant, "PROP_D": self.prop_diameter,
            "PROP_T": self.thrust_deduction, "PROP_WAKE": self.advance_ratio, "KT0": self.KT_0, "KQ0": self.KQ_0,
            "KTMAX": self.KT_max, "KQMAX": self.KQ_max, "JMAX": self.J_max, "PROP_TAU": self.prop_time_constant,
            "KQ_FACTOR": self.roll_torque_factor,
        }
        for name, size in remus_physics.PARAMS:
            o = OFFSET[name]
            P[o:o + size] = np.ravel(values[name])
        return P


def read_remus100(root: Table) -> Remus100Params:
    """Remus100Params from the tables of a remus100 vehicle file (errors: file, line, key)."""
    env = root.table("environment")
    hull = root.table("hull")
    damp = root.table("damping")
    fins = root.table("fins")
    prop = root.table("propeller")
    wiring = root.table("wiring")
    rho = env.number("water_density", positive=True)
    g = env.number("g", positive=True)
    L = hull.number("length", positive=True)
    diam = hull.number("diameter", positive=True)
    if not diam < L:
        raise hull.error("diameter", f"must be less than the length ({L:g} m): a slender spheroid, got {diam:g}")
    a, b = L / 2.0, diam / 2.0
    m = 4.0 / 3.0 * math.pi * rho * a * b * b                  # spheroid of neutral buoyancy
    Ix, Iy = 0.4 * m * b * b, 0.2 * m * (a * a + b * b)
    k1, k2, k_prime = lamb_k_factors(a, b)
    r44 = hull.number("roll_added_inertia", nonneg=True)
    r_bg = hull.vector("r_bg")
    if not r_bg[2] > hull.vector("r_bb")[2]:
        raise hull.error("r_bg", "must put the CG below the CB (z_g > z_b): the model needs restoring in roll and pitch")
    S = hull.number("reference_area_fraction", positive=True) * L * diam
    Cd = hull.number("drag_coefficient", positive=True)
    radius = fins.number("radius", nonneg=True)
    x_fin = -a + fins.number("x_offset", 0.0)
    fin_pos = np.array([[x_fin, 0.0, -radius], [x_fin, 0.0, radius], [x_fin, -radius, 0.0], [x_fin, radius, 0.0]])
    rpm_min = prop.number("rpm_min")
    rpm_max = prop.number("rpm_max", positive=True)
    if not rpm_min < rpm_max:
        raise prop.error("rpm_min", f"must be below rpm_max ({rpm_max:g}), got {rpm_min:g}")
    channels = []
    for name in ACTUATORS:
        channels.append(wiring.integer(name, min=1, max=16) - 1)
    for i, name in enumerate(ACTUATORS):
        if channels.index(channels[i]) != i:
            raise wiring.error(name, f"takes channel {channels[i] + 1}, already wired to "
                                     f"{ACTUATORS[channels.index(channels[i])]}")
    rev = wiring.raw("reversed", [])
    if not isinstance(rev, list) or any(r not in ACTUATORS for r in rev):
        raise wiring.error("reversed", f"must be a list of actuator names ({', '.join(ACTUATORS)}), got {rev!r}")
    max_deg = fins.number("deflection_max_deg", positive=True, max=45.0)
    params = Remus100Params(
        g=g, rho=rho, length=L, diameter=diam, m=m, inertia=np.array([Ix, Iy, Iy]),
        r_bg=r_bg, r_bb=hull.vector("r_bb"), buoyancy_ratio=hull.number("buoyancy_ratio", positive=True),
        added_mass=np.array([m * k1, m * k2, m * k2, r44 * Ix, k_prime * Iy, k_prime * Iy]),
        CD_0=Cd * math.pi * b * b / S, S=S, oswald=hull.number("oswald_efficiency", positive=True, max=1.0),
        cross_flow_cd=hoerner(diam, diam), cross_flow_strips=damp.integer("cross_flow_strips", min=1, max=1000),
        T_surge=damp.number("T_surge", positive=True), T_sway=damp.number("T_sway", positive=True),
        T_heave=damp.number("T_heave", positive=True), zeta_roll=damp.number("zeta_roll", positive=True),
        zeta_pitch=damp.number("zeta_pitch", positive=True), T_yaw=damp.number("T_yaw", positive=True),
        speed_fade=damp.number("speed_fade", nonneg=True),
        fin_area=np.full(4, fins.number("area", positive=True)),
        fin_lift_slope=fins.vector("lift_slope", 4, positive=True), fin_position=fin_pos,
        fin_max=math.radians(max_deg), fin_time_constant=fins.number("time_constant", positive=True),
        prop_diameter=prop.number("diameter", positive=True),
        thrust_deduction=prop.number("thrust_deduction", min=0.0, max=0.9),
        advance_ratio=prop.number("advance_ratio", positive=True, max=1.0),
        KT_0=prop.number("KT_0", positive=True), KQ_0=prop.number("KQ_0", positive=True),
        KT_max=prop.number("KT_max", nonneg=True), KQ_max=prop.number("KQ_max", nonneg=True),
        J_max=prop.number("J_max", positive=True), rpm_min=rpm_min, rpm_max=rpm_max,
        prop_time_constant=prop.number("time_constant", positive=True),
        roll_torque_factor=prop.number("roll_torque_factor", nonneg=True),
        wiring=tuple(channels), reversed=tuple(name in rev for name in ACTUATORS), source=root.source)
    for t in (env, hull, damp, fins, prop, wiring, root):
        t.finish()
    return params


class Remus100Model:
    """Fossen's REMUS 100 behind the Dynamics interface (simulator.dynamics)."""

    name = "remus100"
    n_state = remus_physics.N_STATE
    input_layouts = INPUT_LAYOUTS

    def __init__(self, params: Remus100Params):
        self.params = params
        self._P = params.packed()
        p = params
        self._lo = np.array([p.rpm_min, -p.fin_max, -p.fin_max, -p.fin_max, -p.fin_max])
        self._hi = np.array([p.rpm_max, p.fin_max, p.fin_max, p.fin_max, p.fin_max])
        # full scale of a channel: rpm_max for the propeller, fin_max for a fin; sign per servo
        self._scale = np.array([p.rpm_max, p.fin_max, p.fin_max, p.fin_max, p.fin_max]) * \
            np.where(np.array(p.reversed), -1.0, 1.0)
        self._channels = np.array(p.wiring)
        self._zero = np.zeros(remus_physics.N_INPUT)

    # -- state conversions -----------------------------------------------------------
    def state_from(self, xi, q, V, Omega, v_f) -> np.ndarray:
        """ξ, q, ν_r = [V − Rᵀ v_f; Ω], fins at 0, propeller stopped."""
        q = quat_normalize(np.asarray(q, dtype=float))
        R = quat_to_rot(q)
        nu_r = np.concatenate([np.asarray(V, dtype=float) - R.T @ np.asarray(v_f, dtype=float),
                               np.asarray(Omega, dtype=float)])
        return np.concatenate([np.asarray(xi, dtype=float), q, nu_r, np.zeros(5)])

    def body_velocity(self, x: np.ndarray, v_f: np.ndarray) -> np.ndarray:
        return remus_physics.body_velocity(x, v_f, self._P)

    def actuator_state(self, x: np.ndarray) -> np.ndarray:
        """(n rpm, δ_top, δ_bottom, δ_port, δ_starboard rad) of state x."""
        return np.concatenate([x[17:18], x[13:17]])

    # -- actuators --------------------------------------------------------------------
    def limit(self, u) -> np.ndarray:
        """Commands within the actuators' range: rpm_min ≤ n ≤ rpm_max, |δ| ≤ δ_max; a
        non-finite command drives nothing."""
        u = np.asarray(u, dtype=float)
        if not np.all(np.isfinite(u)):
            return self._zero
        return np.minimum(np.maximum(u, self._lo), self._hi)

    def command(self, frame: ActuatorFrame) -> np.ndarray:
        """Bus channels (normalised, −1…1) → [n_c, δ_c]: each actuator reads its channel of
        the vehicle's wiring ([wiring]), full scale rpm_max or δ_max, a reversed servo with the
        opposite sign, then the actuators' limits. Disarmed: propeller stopped, fins centred."""
        if not frame.armed:
            return self._zero
        channels = frame.channels
        return self.limit(np.clip(channels[self._channels], -1.0, 1.0) * self._scale)

    def zero_input(self) -> np.ndarray:
        return self._zero

    def advance(self, x, u, v_f, duration: float, n_steps: int) -> np.ndarray:
        return integrator.integrate(_KIND, x, u, v_f, self._P, duration, n_steps)

    def integrate(self, x, u, v_f, duration: float, physics_hz: float) -> np.ndarray:
        n = max(1, int(math.ceil(duration * physics_hz - 1e-9)))
        return integrator.integrate(_KIND, np.asarray(x, dtype=float), self.limit(u),
                                    np.asarray(v_f, dtype=float), self._P, float(duration), n)

    def derivative(self, x, u, v_f) -> np.ndarray:
        return integrator.derivative(_KIND, np.asarray(x, dtype=float), self.limit(u),
                                     np.asarray(v_f, dtype=float), self._P)

    def forces(self, x, v_f) -> np.ndarray:
        """τ_sum (6,) of state x: what M ν̇_r equals (tests, docs/vehicles.md)."""
        return remus_physics.forces(np.asarray(x, dtype=float), np.asarray(v_f, dtype=float), self._P)[0]

    # -- replay -----------------------------------------------------------------------
    def canonical_inputs(self, layout: int, rows: np.ndarray) -> np.ndarray:
        """Rows (n, δ_r, δ_s, δ_a) of the mixer layout as (n, δ_top, δ_bottom, δ_port, δ_starboard)."""
        rows = np.asarray(rows, dtype=float)
        if layout == 0:
            return rows
        n, r, e, a = rows.T
        return mix(n, r, e, a)

    def simulate(self, x0, t, inputs, v_f_series, physics_hz: float) -> np.ndarray:
        U = np.array([self.limit(row) for row in np.asarray(inputs, dtype=float).reshape(-1, 5)])
        return integrator.integrate_series(_KIND, np.asarray(x0, dtype=float), np.asarray(t, dtype=float), U,
                                           np.ascontiguousarray(v_f_series, dtype=float), float(physics_hz),
                                           self._P)

    def observe_series(self, states, v_f_series) -> np.ndarray:
        return remus_physics.observe_series(np.ascontiguousarray(states, dtype=float),
                                            np.ascontiguousarray(v_f_series, dtype=float), self._P)


def mix(n, rudder, elevator, aileron) -> np.ndarray:
    """The four-fin mixer (module doc): (N, 5) [n, δ_top, δ_bottom, δ_port, δ_starboard]."""
    n, r, e, a = (np.asarray(v, dtype=float) for v in (n, rudder, elevator, aileron))
    return np.column_stack([n, r - a, r + a, e + a, e - a])
