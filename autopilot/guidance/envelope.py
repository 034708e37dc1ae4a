"""The envelope every reference must respect: depths, range, turn radius, speeds, climb angle.

Missions are validated against it (autopilot.mission.validation) and the planner builds its
references inside it (autopilot.guidance.planner). SI; depths positive down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

END_ACTIONS = ("loiter", "surface", "rtl")


@dataclass(frozen=True)
class Fence:
    """The vehicle's hard limits as they bound missions and GUIDED targets ([failsafe]
    depth_max, range_max; the failsafes of autopilot.vehicle.limits trip beyond them): no
    point deeper than `depth_max` m, none farther than `range_max` m horizontally from `home`
    (north, east; None before home is known: not checked). A limit of 0 is off."""

    depth_max: float = 0.0
    range_max: float = 0.0
    home: tuple[float, float] | None = None

    def range_of(self, point) -> float | None:
        """Horizontal distance (m) of NED `point` from home; None when home is unknown."""
        if self.home is None:
            return None
        return math.hypot(float(point[0]) - self.home[0], float(point[1]) - self.home[1])


@dataclass(frozen=True)
class Envelope:
    """What missions and the references built from them must respect (SI; depths positive down).

    max_speed is the largest |v_r| (3-D) the controller accepts: at most
    `autopilot.control.conditions.max_admissible_speed(params)` (use `limited_by`). Speeds are
    commanded horizontally (cruise_speed, DO_CHANGE_SPEED) up to max_speed; where the path
    climbs or dives, the reference flies slower horizontally so that |v_r| stays within
    max_speed (autopilot.guidance.planner.PathBuilder). min_speed must stay below what the
    steepest climb leaves (max_speed·cos(max_climb_angle)), so every leg within the climb
    limit can be flown."""

    min_depth_m: float = 0.0
    max_depth_m: float = 50.0
    max_range_m: float = 1000.0           # horizontal distance from the NED origin
    min_turn_radius_m: float = 8.0        # m, also the default loiter radius
    min_speed: float = 0.3                # m/s, c_v: |v_r| never drops below it
    max_speed: float = 1.0                # m/s, sup |v_r|
    cruise_speed: float = 0.8             # m/s, horizontal speed until DO_CHANGE_SPEED (level legs)
    max_climb_angle_deg: float = 15.0     # path angle of depth changes
    acceptance_radius_m: float = 3.0      # default for NAV_WAYPOINT param2 = 0
    transition_length_m: float = 4.0     # m of path over which curvature is blended in/out
    depth_blend_m: float = 5.0            # m of path over which a depth slope is blended in/out
    speed_change_accel: float = 0.05      # m/s², mean |u̇| of a speed change
    end_action: str = "loiter"            # after the last item: loiter | surface | rtl
    max_items: int = 500
    fence: Fence | None = None            # the vehicle's limits around home (the supervisor's; None: none)

    def __post_init__(self):
        problems = []
        if not 0.0 <= self.min_depth_m < self.max_depth_m:
            problems.append("need 0 <= min_depth_m < max_depth_m")
        if not self.max_range_m > 0:
            problems.append("max_range_m must be > 0")
        if not self.min_turn_radius_m > 0:
            problems.append("min_turn_radius_m must be > 0")
        if not 0 < self.min_speed <= self.cruise_speed <= self.max_speed:
            problems.append("need 0 < min_speed <= cruise_speed <= max_speed")
        if not 0 < self.max_climb_angle_deg < 60:
            problems.append("max_climb_angle_deg must be in (0, 60)")
        elif not self.min_speed <= self.climb_speed(self.tan_climb) + 1e-12:
            problems.append(f"need min_speed <= max_speed·cos(max_climb_angle) = "
                            f"{self.climb_speed(self.tan_climb):.3f} m/s (the slowest a climb can be flown)")
        for name in ("acceptance_radius_m", "transition_length_m", "depth_blend_m", "speed_change_accel"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be > 0")
        if self.end_action not in END_ACTIONS:
            problems.append(f"end_action must be one of {END_ACTIONS}")
        if problems:
            raise ValueError("invalid mission envelope: " + "; ".join(problems))

    @property
    def tan_climb(self) -> float:
        return math.tan(math.radians(self.max_climb_angle_deg))

    def climb_speed(self, slope: float) -> float:
        """The largest horizontal speed on a path of depth slope dz/ds: |v_r| = u √(1 + slope²) ≤ max_speed."""
        return self.max_speed / math.sqrt(1.0 + slope * slope)

    @property
    def min_leg_m(self) -> float:
        """Least horizontal distance between consecutive waypoints: outside both turn circles
        of the first point, the second is reachable whatever the heading at the first."""
        return 2.0 * self.min_turn_radius_m + self.transition_length_m

    def depth_run(self, dz: float) -> float:
        """Least horizontal path length over which the planner changes depth by dz."""
        if abs(dz) < 1e-9:
            return 0.0
        run = abs(dz) / self.tan_climb
        return run + min(run, self.depth_blend_m)   # blended ends: slope = dz / (L − b), b ≤ L/2

    @property
    def least_max_speed(self) -> float:
        """The smallest max_speed this envelope can fly with: min_speed on the steepest climb."""
        return self.min_speed * math.sqrt(1.0 + self.tan_climb * self.tan_climb)

    def speed_problem(self, max_admissible_speed: float) -> str | None:
        """A sentence when the gain conditions (38) admit less than least_max_speed: no
        reference this envelope allows meets them."""
        if max_admissible_speed >= self.least_max_speed:
            return None
        return (f"the gains admit sup|v_r| <= {max_admissible_speed:.3g} m/s by (38), below the "
                f"{self.least_max_speed:.3g} m/s that mission.min_speed {self.min_speed:g} m/s needs on a "
                f"{self.max_climb_angle_deg:g}° climb")

    def limited_by(self, max_admissible_speed: float) -> "Envelope":
        """This envelope with max_speed capped by the gain conditions (38), never below
        least_max_speed. Gains that admit less (`speed_problem`) are refused at arming and by
        PARAM_SET while armed; this floor keeps every caller, a failsafe's SURFACE among them,
        with an envelope it can fly."""
        floor = self.least_max_speed
        cap = min(self.max_speed, max_admissible_speed if max_admissible_speed >= floor else floor)
        return replace(self, max_speed=cap, cruise_speed=min(self.cruise_speed, cap))
