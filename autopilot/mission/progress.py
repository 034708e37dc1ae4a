"""Mission progress: which item is current (MISSION_CURRENT) and when each is reached
(MISSION_ITEM_REACHED), from the plan and the vehicle's measured position.

Items are reached strictly in order. A position item is reached when the vehicle comes
within its acceptance radius of the item's point (for a loiter, the point where its turns
end) *and* the reference is at least halfway there from the previous item: the second
condition keeps a loiter's exit point, which the vehicle passes every lap, from counting on
the first lap. An item the vehicle has not reached `miss_after` s after the reference passed
it is reported missed and skipped, so one bad item does not stall the rest. DO items
(DO_CHANGE_SPEED) are done when the item before them is.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np

from autopilot.mission.plan import MissionPlan
from autopilot.mission.items import mavlink2


class ProgressKind(enum.Enum):
    CURRENT = "current"      # the current item changed → MISSION_CURRENT
    REACHED = "reached"      # → MISSION_ITEM_REACHED(seq)
    MISSED = "missed"        # → STATUSTEXT (the item was skipped)
    COMPLETE = "complete"    # every item done; the plan's end action continues


class ProgressEvent(NamedTuple):
    kind: ProgressKind
    seq: int


class MissionProgress:
    def __init__(self, plan: MissionPlan, miss_after: float = 120.0):
        self.plan = plan
        self.miss_after = float(miss_after)
        self._i = 0
        self.reached: list[int] = []
        self.missed: list[int] = []

    @property
    def finished(self) -> bool:
        return self._i >= len(self.plan.items)

    @property
    def current_seq(self) -> int:
        items = self.plan.items
        if not items:
            return self.plan.start_seq
        return items[min(self._i, len(items) - 1)].seq

    @property
    def mission_state(self) -> int:
        return mavlink2.MISSION_STATE_COMPLETE if self.finished else mavlink2.MISSION_STATE_ACTIVE

    def update(self, t: float, position) -> list[ProgressEvent]:
        """Events at vehicle time t with the vehicle at NED `position`."""
        events: list[ProgressEvent] = []
        items = self.plan.items
        tp = t - self.plan.reference.t0
        pos = np.asarray(position, dtype=float)
        while self._i < len(items):
            item = items[self._i]
            if item.point is None:
                done = True
                kind = None
            else:
                t_prev = items[self._i - 1].t if self._i > 0 else 0.0
                near = float(np.linalg.norm(pos - item.point)) <= item.acceptance_radius
                if near and tp >= 0.5 * (t_prev + item.t):
                    done, kind = True, ProgressKind.REACHED
                elif tp > item.t + self.miss_after:
                    done, kind = True, ProgressKind.MISSED
                else:
                    done = False
            if not done:
                break
            if kind is ProgressKind.REACHED:
                self.reached.append(item.seq)
                events.append(ProgressEvent(kind, item.seq))
            elif kind is ProgressKind.MISSED:
                self.missed.append(item.seq)
                events.append(ProgressEvent(kind, item.seq))
            self._i += 1
            if self._i < len(items):
                events.append(ProgressEvent(ProgressKind.CURRENT, items[self._i].seq))
            else:
                events.append(ProgressEvent(ProgressKind.COMPLETE, item.seq))
        return events
