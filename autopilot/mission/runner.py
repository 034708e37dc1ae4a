"""The mission runner: the accepted mission, where it persists, the protocol that replaces it,
and the progress of the plan being flown.

It owns the mission store, the MAVLink mission protocol's state machine and the progress of
the plan, and tells its owner (the supervisor) what happened through events that carry no
MAVLink: `ProgressEvent`s (an item reached, missed, the current item, the end) and text
`Event`s. Whether a new mission or a new current item changes what the vehicle flies is the
owner's decision: it registers `on_change`, called after the change is installed.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from autopilot.guidance.envelope import Envelope
from autopilot.guidance.path import PathReference
from autopilot.mission.items import GeodeticOrigin, Mission, mavlink2
from autopilot.mission.plan import MissionPlan
from autopilot.mission.planning import PlanJob, run_job
from autopilot.mission.progress import MissionProgress, ProgressEvent, ProgressKind
from autopilot.mission.protocol import MissionProtocol
from autopilot.mission.store import MissionStore
from autopilot.mission.validation import validate
from autopilot.requests import Event

M = mavlink2
#: called when the mission in force or its current item changed ("mission" or "current");
#: returns None, or a sentence why the vehicle cannot act on it.
ChangeHook = Callable[[str], "str | None"]


class MissionRunner:
    def __init__(self, store: MissionStore | None, envelope: Callable[[], Envelope], origin: GeodeticOrigin,
                 *, system_id: int = 1, component_id: int = 1):
        self.store = store
        self._envelope = envelope
        self.origin = origin
        self.items = Mission()
        self.start_seq = 0
        self.progress: MissionProgress | None = None
        self.on_change: ChangeHook | None = None
        self.protocol = MissionProtocol(self._validate, self.items, on_accept=self._on_accept,
                                        on_set_current=self._on_set_current, system_id=system_id,
                                        component_id=component_id)

    def load(self) -> list[Event]:
        """The stored mission, if any, in force from now on; events saying what was found."""
        if self.store is None:
            return []
        self.items = self.protocol.mission = self.store.load()
        if self.store.load_error:         # restored from the previous copy: WARNING; lost: CRITICAL
            if self.store.loaded.lost:
                return [Event.critical(f"CRITICAL {self.store.load_error}")]
            return [Event.warning(f"WARNING {self.store.load_error} ({len(self.items)} items)")]
        if self.items:
            return [Event(f"mission of {len(self.items)} items loaded from {self.store.path}")]
        return []

    # -- the protocol's hooks ------------------------------------------------------------------
    def _validate(self, items):
        return validate(items, self._envelope(), self.origin)

    def _on_accept(self, mission: Mission) -> str | None:
        if self.store is not None:
            try:
                if mission:
                    self.store.save(mission)
                else:
                    self.store.clear()
            except OSError as exc:
                return f"cannot save the mission to {self.store.path}: {exc.strerror}"
        self.items = mission
        self.start_seq = 0
        if self.on_change is not None:
            self.on_change("mission")
        return None

    def _on_set_current(self, seq: int) -> str | None:
        self.start_seq = seq
        return self.on_change("current") if self.on_change is not None else None

    # -- flying it ------------------------------------------------------------------------------
    def select(self, first: int) -> str | None:
        """MISSION_START's first item; a sentence when it is not in the mission."""
        if self.items and not 0 <= first < len(self.items):
            return f"item {first} is not in the mission of {len(self.items)}"
        self.start_seq = first
        return None

    def job(self, first: int, position, heading: float, t0: float, envelope: Envelope, home,
            speed: float | None) -> PlanJob:
        """What planning the mission in force from item `first`, starting at the vehicle, needs."""
        return PlanJob(self.items, envelope, np.array(position, dtype=float), float(heading), self.origin,
                       None if home is None else np.array(home, dtype=float), float(t0), first, speed)

    def install(self, plan: MissionPlan) -> PathReference:
        """Fly `plan` (of the mission in force): its progress is tracked from now on."""
        self.start_seq = plan.start_seq
        self.progress = MissionProgress(plan)
        self.protocol.current_seq = self.progress.current_seq
        return plan.reference

    def plan(self, position, heading: float, t0: float, envelope: Envelope, home,
             speed: float | None) -> PathReference:
        """The reference flying the mission from `start_seq`, starting at the vehicle (PlanError
        when it cannot), planned here and now and installed."""
        return self.install(run_job(self.job(self.start_seq, position, heading, t0, envelope, home, speed)))

    def flying_from(self, first: int) -> bool:
        """Whether the plan in progress flies the mission from item `first` and is not done."""
        return self.progress is not None and self.progress.plan.start_seq == first and not self.progress.finished

    @property
    def end_action(self) -> str | None:
        """The end action of the plan flown (None before one is planned)."""
        return self.progress.plan.end_action if self.progress is not None else None

    def update(self, t: float, position) -> list[ProgressEvent]:
        """Progress at vehicle time t, the vehicle at NED `position` (only while AUTO flies the plan)."""
        if self.progress is None:
            return []
        events = self.progress.update(t, position)
        for ev in events:
            if ev.kind is ProgressKind.CURRENT:
                self.protocol.current_seq = ev.seq
        return events

    def mission_state(self, active: bool) -> tuple[int, int, int]:
        """(seq, total, MISSION_STATE) for MISSION_CURRENT; `active`: AUTO is flying the plan."""
        total = len(self.items)
        if not total:
            return 0, 0, M.MISSION_STATE_NO_MISSION
        if self.progress is None:
            return self.start_seq, total, M.MISSION_STATE_NOT_STARTED
        if self.progress.finished:
            return self.progress.current_seq, total, M.MISSION_STATE_COMPLETE
        return self.progress.current_seq, total, M.MISSION_STATE_ACTIVE if active else M.MISSION_STATE_PAUSED
