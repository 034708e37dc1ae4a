"""Flight modes and arming as one explicit state machine (docs/gcs.md, "Modes").

The custom_mode numbers are a contract with the ground tools (HEARTBEAT.custom_mode,
MAV_CMD_DO_SET_MODE param2, `auv mode`): never renumber them.

    STANDBY 0  no thrust (the only mode while disarmed; armed in STANDBY = ready, zero output)
    AUTO    1  fly the mission
    GUIDED  2  follow SET_POSITION_TARGET_LOCAL_NED as the reference
    LOITER  3  circle at the current point (a torpedo cannot hover)
    SURFACE 4  abort: climb to the surface, then loiter there

Rules (the table `ALLOWED` and the guards in `ModeMachine.request`):
- disarmed ⇒ STANDBY; disarming from any mode goes to STANDBY;
- a flying mode (AUTO, GUIDED, LOITER, SURFACE) needs the vehicle armed;
- AUTO needs a valid mission;
- while a failsafe holds the vehicle in SURFACE, the operator may only go to LOITER or STANDBY
  (or disarm); AUTO and GUIDED come back once the cause has cleared;
- end of mission → the configured `EndAction` (loiter, surface or rtl: RTL flies to the
  launch point and loiters there, shown as LOITER).

This module is pure: it decides, the autopilot process applies the decision.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Mode(enum.IntEnum):
    STANDBY = 0
    AUTO = 1
    GUIDED = 2
    LOITER = 3
    SURFACE = 4

    @property
    def flying(self) -> bool:
        return self is not Mode.STANDBY


class EndAction(enum.Enum):
    """What the vehicle does when the last mission item is done."""

    LOITER = "loiter"
    SURFACE = "surface"
    RTL = "rtl"


class FailsafeAction(enum.Enum):
    """What a failsafe (GCS heartbeat lost, a limit) makes the vehicle do."""

    CONTINUE = "continue"   # an event, nothing else: AUVs fly their missions without a link
    LOITER = "loiter"
    SURFACE = "surface"
    RTL = "rtl"             # run home and loiter there, shown as LOITER (the limits' actions)


# From → the modes an operator may request (the same mode is always accepted as a no-op).
ALLOWED: dict[Mode, frozenset[Mode]] = {
    Mode.STANDBY: frozenset({Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.SURFACE}),
    Mode.AUTO: frozenset({Mode.STANDBY, Mode.GUIDED, Mode.LOITER, Mode.SURFACE}),
    Mode.GUIDED: frozenset({Mode.STANDBY, Mode.AUTO, Mode.LOITER, Mode.SURFACE}),
    Mode.LOITER: frozenset({Mode.STANDBY, Mode.AUTO, Mode.GUIDED, Mode.SURFACE}),
    Mode.SURFACE: frozenset({Mode.STANDBY, Mode.AUTO, Mode.GUIDED, Mode.LOITER}),
}
FAILSAFE_EXITS = frozenset({Mode.STANDBY, Mode.LOITER})


@dataclass(frozen=True)
class Decision:
    """The answer to a request: accepted or not, the resulting mode, and why (for STATUSTEXT)."""

    accepted: bool
    mode: Mode
    reason: str = ""


class ModeMachine:
    """Current mode, armed flag and the failsafe latch; every change goes through a method here."""

    def __init__(self) -> None:
        self.mode = Mode.STANDBY
        self.armed = False
        self.failsafe_hold: str | None = None   # why a failsafe holds us in SURFACE/LOITER

    # -- arming ---------------------------------------------------------------------------
    def arm(self, problems: list[str]) -> Decision:
        """Arm into STANDBY if the pre-arm checks found no problem (`problems` lists them)."""
        if self.armed:
            return Decision(True, self.mode, "already armed")
        if problems:
            return Decision(False, self.mode, "; ".join(problems))
        self.armed = True
        self.mode = Mode.STANDBY
        return Decision(True, self.mode)

    def disarm(self) -> Decision:
        self.armed = False
        self.mode = Mode.STANDBY
        self.failsafe_hold = None
        return Decision(True, self.mode)

    # -- operator requests ------------------------------------------------------------------
    def check(self, target: Mode, mission_valid: bool) -> Decision:
        """Whether an operator's mode change (DO_SET_MODE, MISSION_START, RTL) is allowed now;
        nothing changes until `enter` (the caller first builds the mode's reference)."""
        if target is self.mode:
            return Decision(True, self.mode, "already in " + target.name)
        if not self.armed and target.flying:
            return Decision(False, self.mode, f"{target.name} needs the vehicle armed")
        if target not in ALLOWED[self.mode]:
            return Decision(False, self.mode, f"no transition {self.mode.name} -> {target.name}")
        if self.failsafe_hold is not None and target not in FAILSAFE_EXITS:
            return Decision(False, self.mode, f"failsafe active ({self.failsafe_hold}): "
                                              f"only {', '.join(m.name for m in sorted(FAILSAFE_EXITS))}")
        if target is Mode.AUTO and not mission_valid:
            return Decision(False, self.mode, "AUTO needs a valid mission (upload one first)")
        return Decision(True, target)

    def enter(self, decision: Decision) -> None:
        """Apply an accepted `check`."""
        if not decision.accepted:
            raise ValueError(f"cannot enter a refused mode change: {decision.reason}")
        self.mode = decision.mode

    def request(self, target: Mode, mission_valid: bool) -> Decision:
        """`check`, then `enter` when accepted."""
        decision = self.check(target, mission_valid)
        if decision.accepted:
            self.enter(decision)
        return decision

    # -- automatic transitions ---------------------------------------------------------------
    def mission_finished(self, action: EndAction) -> Decision:
        """End of the mission in AUTO: RTL and LOITER show as LOITER, SURFACE as SURFACE."""
        if self.mode is not Mode.AUTO:
            return Decision(False, self.mode, "not in AUTO")
        self.mode = Mode.SURFACE if action is EndAction.SURFACE else Mode.LOITER
        return Decision(True, self.mode, f"mission complete: {action.value}")

    def mission_unflyable(self) -> Decision:
        """AUTO cannot fly the mission in force (a new one that cannot be planned from here): LOITER."""
        if self.mode is not Mode.AUTO:
            return Decision(False, self.mode, "not in AUTO")
        self.mode = Mode.LOITER
        return Decision(True, self.mode, "mission cannot be flown from here")

    def failsafe(self, why: str, action: FailsafeAction, *, hold: bool = True) -> Decision:
        """A failsafe fires: CONTINUE changes nothing; LOITER/SURFACE (RTL shows as LOITER) take
        over a flying mode and, with `hold`, latch until `clear_failsafe` (the limits keep their
        own latch: autopilot.vehicle.limits). A disarmed (STANDBY) vehicle stays where it is."""
        if action is FailsafeAction.CONTINUE or not self.mode.flying:
            return Decision(False, self.mode, why)
        target = Mode.SURFACE if action is FailsafeAction.SURFACE else Mode.LOITER
        if self.mode is Mode.SURFACE and target is Mode.LOITER:
            target = Mode.SURFACE                     # never go back down for a milder failsafe
        if hold:
            self.failsafe_hold = why
        changed = target is not self.mode
        self.mode = target
        return Decision(changed, self.mode, why)

    def clear_failsafe(self) -> None:
        self.failsafe_hold = None
