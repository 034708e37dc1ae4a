"""The ground segment inside the process: GCS links (docs/gcs.md).

It opens the GCS links (and the shared .tlog), reads each link when its descriptor is
readable, polls the service at 100 Hz of wall time for heartbeats, GCS-loss detection and the
mission protocol's re-requests, and for the telemetry due on the vehicle's clock. A telemetry
cycle reads one control tick — the state it answered, its reference and command — into a
`Snapshot` stamped with that state's vehicle time (docs/gcs.md, "Time base"). Events (text and
mission progress) reach the ground stations through `publish`.

With signing (docs/gcs.md, "Signing") every link signs with one key; the signing timestamp
follows the wall clock, is saved every SAVE_PERIOD s and at exit, and a SETUP_SIGNING the
service accepted changes the key on every link at once and persists it.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np

from autopilot.config import AutopilotConfig
from autopilot.links.gcs.link import GcsLink, Tlog
from autopilot.links.gcs.params import ParamTable
from autopilot.links.gcs.signing import SAVE_PERIOD, SigningSetup, now_timestamp, write_key
from autopilot.links.gcs.service import GcsService
from autopilot.links.gcs.telemetry import Snapshot
from autopilot.mission.progress import ProgressEvent
from autopilot.requests import Event, Severity
from autopilot.runtime.vehicle_link import VehicleLink
from autopilot.vehicle.modes import Mode
from autopilot.vehicle.supervisor import Supervisor

POLL_PERIOD = 0.01      # s wall between service polls


class GroundSegment:
    def __init__(self, urls: list[str], config: AutopilotConfig, params: ParamTable, supervisor: Supervisor,
                 link: VehicleLink, scheduler, on_params, *, sysid: int, compid: int,
                 params_path: Path | None, tlog_path: Path | None, signing: SigningSetup | None = None):
        self.supervisor, self.link, self.scheduler = supervisor, link, scheduler
        self.signing = signing or SigningSetup()
        self._boot = time.monotonic()
        self._unix_at_zero: float | None = None     # Unix time of vehicle time 0, for the tlog's stamps
        self._last_vehicle_time = 0.0
        self._tlog = Tlog(tlog_path, self._tlog_time) if tlog_path is not None else None
        sg = self.signing
        timestamp = sg.boot_timestamp if sg.boot_timestamp is not None else now_timestamp()
        self.links = [GcsLink(url, sysid, compid, self._tlog, signing_key=sg.key, signing_timestamp=timestamp,
                              link_id=i, trusted=url in sg.trusted) for i, url in enumerate(urls)]
        self.service = GcsService(self.links, config, params, supervisor, self.snapshot, on_params,
                                  sysid=sysid, compid=compid, params_path=params_path,
                                  mission=supervisor.runner.protocol, on_signing=self._set_key)
        self._fds: dict[int, GcsLink] = {}
        self._next_timestamp_save = time.monotonic()        # saved at once: this boot's start

    # -- signing ------------------------------------------------------------------------------------
    def _set_key(self, key: bytes | None, initial_timestamp: int) -> str | None:
        """An accepted SETUP_SIGNING: the key on every link from now on, saved for the next boot
        (None: signing off, the saved key removed). A sentence when it could not be saved (the
        key is in force anyway: the operator who sent it holds it)."""
        timestamp = max([initial_timestamp, now_timestamp()] + [lk.signing_timestamp for lk in self.links])
        for lk in self.links:
            lk.set_signing(key, timestamp)
        path = self.signing.key_path
        if path is None:
            return None
        try:
            if key is None:
                path.unlink(missing_ok=True)
            else:
                write_key(path, key)
        except OSError as exc:
            return f"key in force but not saved to {path}: {exc.strerror or exc}"
        return None

    def signing_timestamp(self) -> int:
        return max(lk.signing_timestamp for lk in self.links) if self.links else now_timestamp()

    def _keep_timestamp(self, now: float, final: bool = False) -> None:
        """Signing timestamps follow the wall clock (pymavlink only counts frames), so a peer that
        restarts does not find ours a minute behind; saved every SAVE_PERIOD s and at exit."""
        wall = now_timestamp()
        for lk in self.links:
            if lk.signing and lk.mav.signing.timestamp < wall:
                lk.mav.signing.timestamp = wall
        store = self.signing.timestamps
        if store is None or not any(lk.signing for lk in self.links):
            return
        if final or now >= self._next_timestamp_save:
            self._next_timestamp_save = now + SAVE_PERIOD
            try:
                store.save(self.signing_timestamp())
            except OSError as exc:
                self.service.statustext(f"WARNING signing timestamp not saved to {store.path}: {exc}",
                                        Severity.WARNING)

    def link_stats(self) -> dict[str, dict]:
        """Per GCS link: frames in and out, bad and garbage, and the signing counters when it signs."""
        out = {}
        for lk in self.links:
            stats = dict(lk.stats)
            if lk.signing:
                stats["signing"] = lk.signing_counts()
            out[lk.url] = stats
        return out

    # -- events out -------------------------------------------------------------------------------
    def publish(self, event: Event | ProgressEvent) -> None:
        if isinstance(event, Event):
            self.service.event(event)
        else:
            self.service.mission_event(event)

    # -- the time base ---------------------------------------------------------------------------------
    def vehicle_time(self) -> float | None:
        """s on the vehicle's clock of the latest control tick (None before the first state)."""
        r = self.supervisor.core.last_result
        return r.state.time_usec * 1e-6 if r is not None and r.state is not None else None

    def _tlog_time(self) -> float:
        """The tlog's clock: Unix time at the first state plus the vehicle time since (wall time
        before it), so a lockstep run at any speed logs in simulated time."""
        t = self.vehicle_time()
        if t is None:
            return time.time()
        if self._unix_at_zero is None or t < self._last_vehicle_time - 1.0:   # first state, new epoch
            self._unix_at_zero = time.time() - t
        self._last_vehicle_time = t
        return self._unix_at_zero + t

    # -- telemetry ----------------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """One control tick as telemetry: the state that tick answered, its reference and command,
        stamped with the state's vehicle time."""
        sup, link = self.supervisor, self.link
        core = sup.core
        r = core.last_result
        f = r.state if r is not None and r.state is not None else link.frame
        mode = sup.mode
        boot_ms = f.time_usec // 1000 if f is not None else int((time.monotonic() - self._boot) * 1e3)
        s = Snapshot(time_boot_ms=boot_ms & 0xFFFFFFFF,
                     custom_mode=int(mode), armed=core.armed, critical=sup.critical, flying=mode.flying,
                     auto=mode is Mode.AUTO, guided=mode is Mode.GUIDED, home_ned=sup.home_ned)
        s.mission_seq, s.mission_total, s.mission_state = sup.mission_state()
        if sup.config.actuators is not None:     # a finned vehicle: its channels, at rest until the first tick
            s.actuators = sup.config.actuators.outputs(None)
        if f is not None:
            s.xi, s.q, s.V, s.Omega, s.time_usec = f.xi, f.q, f.V, f.Omega, f.time_usec
        if r is not None:
            lim = core.limits
            s.actuators = np.concatenate([[r.command.thrust / lim.thrust_max],
                                          np.asarray(r.command.torque) / np.asarray(lim.torque_max)])
            if r.frame.outputs is not None:          # a finned vehicle: its output channels
                s.actuators = np.asarray(r.frame.outputs, dtype=float)
            flags = np.asarray(r.command.flags)
            s.named["sat"] = float(sum(1 << i for i in range(len(flags)) if flags[i] != 0))
            if r.reference is not None:
                s.ref_xi, s.ref_v, s.ref_a = r.reference.xi, r.reference.v, r.reference.a
                if f is not None:
                    s.named["xi_err"] = float(np.linalg.norm(np.asarray(f.xi) - r.reference.xi))
            if r.diag is not None:
                s.named["alpha_r"] = r.diag["alpha_r"]
        s.named["late_p99"] = self.scheduler.lateness_p99() * 1e6
        s.named["overruns"] = float(self.scheduler.overruns())
        c = link.state_input.counters
        s.drop_rate = c.lost / max(1, c.lost + c.accepted)
        s.errors_comm = c.invalid + int(link.stats.get("malformed", 0))
        return s

    # -- links in -----------------------------------------------------------------------------------
    def watch(self) -> None:
        for gcs_link in self.links:
            self._watch(gcs_link)

    def _watch(self, gcs_link: GcsLink) -> None:
        loop = asyncio.get_running_loop()
        for fd, known in list(self._fds.items()):
            if known is gcs_link:
                loop.remove_reader(fd)
                del self._fds[fd]
        fd = gcs_link.fileno()
        if fd is not None:
            self._fds[fd] = gcs_link
            loop.add_reader(fd, self._on_readable, gcs_link)

    def _on_readable(self, gcs_link: GcsLink) -> None:
        now = time.monotonic()
        for msg in gcs_link.receive():
            self.service.handle(gcs_link, msg, now)
        if gcs_link.fileno() not in self._fds:      # tcpin: the listener became the connection
            self._watch(gcs_link)

    async def run(self, stop: asyncio.Event) -> None:
        """Heartbeat, telemetry, GCS loss and protocol timeouts: wall clock, 100 Hz polling."""
        while not stop.is_set():
            now = time.monotonic()
            self.service.poll(now, self.vehicle_time())
            self._keep_timestamp(now)
            if self._tlog is not None:
                self._tlog.flush()
            await asyncio.sleep(POLL_PERIOD)
            await self.scheduler.after_tick(POLL_PERIOD)     # in real time: in the slack after a tick

    def close(self) -> None:
        loop = asyncio.get_running_loop()
        for fd in self._fds:
            loop.remove_reader(fd)
        self._fds.clear()
        self._keep_timestamp(time.monotonic(), final=True)
        for gcs_link in self.links:
            gcs_link.close()
        if self._tlog is not None:
            self._tlog.close()
