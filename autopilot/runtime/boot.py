"""Start-up after a crash: one autopilot per state directory, and why it booted as it did.

The run marker (`running.json` in the state directory, docs/autopilot.md "State directory")
is held with `fcntl.flock` for the whole life of the process, and holds its pid and start
time; a clean stop (SIGINT/SIGTERM, --duration, an exit on a configuration or link error)
empties it. So at start:

- the lock is taken, or another live autopilot has it: `StateDirectoryInUse`, naming the
  directory and the other pid (the kernel drops the lock of a dead process, so a stale pid
  never blocks a start);
- the marker was empty (or absent: a first start): the previous run stopped cleanly;
- it still held a record: that run stopped uncleanly (kill -9, power cut, a crash), and the
  boot report says so.

The boot report is one STATUSTEXT-sized sentence — disarmed in STANDBY (the autopilot never
arms or resumes a mission by itself; only `--arm` arms at start), the mission and parameters
kept — plus one event per damaged state file or skipped saved parameter. The ground service
sends it to each GCS link at its first GCS HEARTBEAT and again on PARAM_REQUEST_LIST, as
ArduPilot re-sends its banner then, so a ground station that connects after the start sees it.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.statefile import Loaded, fsync_directory
from autopilot.requests import Event, Severity


class StateDirectoryInUse(Exception):
    """Another auv-autopilot holds the state directory's lock."""


@dataclass(frozen=True)
class PreviousRun:
    """The record a run that did not stop cleanly left in the marker."""

    pid: int | None = None
    started: str | None = None        # UTC, ISO 8601
    host: str | None = None

    def describe(self) -> str:
        parts = [f"pid {self.pid}" if self.pid is not None else "pid unknown"]
        if self.started:
            parts.append(f"started {self.started}")
        return ", ".join(parts)


def _utc(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def _parse(text: str) -> PreviousRun:
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        return PreviousRun()           # torn by the crash itself: still an unclean stop
    if not isinstance(data, dict):
        return PreviousRun()
    pid = data.get("pid")
    return PreviousRun(pid if isinstance(pid, int) else None,
                       data.get("started") if isinstance(data.get("started"), str) else None,
                       data.get("host") if isinstance(data.get("host"), str) else None)


def _read_all(fd: int) -> str:
    chunks = []
    offset = 0
    while True:
        chunk = os.pread(fd, 4096, offset)
        if not chunk:
            break
        chunks.append(chunk)
        offset += len(chunk)
    return b"".join(chunks).decode("utf-8", "replace")


class RunMarker:
    """The lock and the clean-stop marker of one state directory (see the module docstring)."""

    def __init__(self, path: Path, fd: int, previous: PreviousRun | None, first: bool, lock_problem: str | None):
        self.path = path
        self._fd: int | None = fd
        self.previous = previous          # not None: the previous run did not stop cleanly
        self.first = first                # no marker before: the first start with this state
        self.lock_problem = lock_problem  # the file system refused flock (then not locked)

    @classmethod
    def acquire(cls, path: str | Path) -> "RunMarker":
        """Take the lock and read what the previous run left. StateDirectoryInUse when another
        process holds it; OSError when the marker cannot be created."""
        path = Path(path)
        first = not path.exists()
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        lock_problem = None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                other = _parse(_read_all(fd))
                os.close(fd)
                who = f"pid {other.pid}" if other.pid is not None else "another process"
                raise StateDirectoryInUse(
                    f"the state directory {path.parent} is in use by another auv-autopilot ({who}"
                    f"{', started ' + other.started if other.started else ''}); stop it, or give this "
                    "one its own --state-dir") from None
            lock_problem = f"cannot lock {path} ({exc.strerror or exc}): two autopilots could share it"
        text = _read_all(fd)
        previous = _parse(text) if text.strip() else None
        record = json.dumps({"pid": os.getpid(), "started": _utc(time.time()), "host": socket.gethostname()})
        os.ftruncate(fd, 0)
        os.pwrite(fd, (record + "\n").encode(), 0)
        os.fsync(fd)
        if first:
            fsync_directory(path.parent)
        return cls(path, fd, previous, first, lock_problem)

    def stopped(self, code: int) -> int:
        """A clean stop: empty the marker, release the lock; returns `code` (the exit status)."""
        if self._fd is not None:
            try:
                os.ftruncate(self._fd, 0)
                os.fsync(self._fd)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None
        return code


@dataclass
class BootReport:
    """What the start found, for the boot events and the GCS greeting (app.py composes the
    sentence once the stored mission is loaded)."""

    previous: PreviousRun | None = None        # an unclean previous stop
    saved_parameters: int = 0                  # saved values applied over the configuration
    problems: list[Event] = field(default_factory=list)   # damaged files, skipped values, lock problems

    def summary(self, mission_items: int, *, arm: bool) -> Event:
        """The one boot sentence: why it booted as it did, what it kept."""
        state = "arming at the first state (--arm)" if arm else "disarmed, STANDBY"
        mission = f"mission {mission_items} items" if mission_items else "no mission"
        kept = f"{mission}{' kept' if self.previous is not None and mission_items else ''}, " \
               f"{self.saved_parameters} saved parameters"
        if self.previous is not None:
            return Event.warning(f"Rebooted after an unclean stop ({self.previous.describe()}): {state}; {kept}")
        return Event(f"Booted: {state}; {kept}", Severity.INFO)


def boot_report(marker: RunMarker, saved: Loaded, applied: int, rejected: list[str],
                damaged: list[str] = ()) -> BootReport:
    """The boot report of a start: the marker's verdict on the previous stop, what became of a
    damaged saved-parameters file (its previous copy: WARNING; none left, the configuration's
    values fly: CRITICAL), each saved value the configuration refused (WARNING) and what other
    damaged state files became (`damaged`, WARNING)."""
    problems = []
    if marker.lock_problem:
        problems.append(Event.warning(f"WARNING {marker.lock_problem}"))
    text = saved.problem("saved parameters restored", "flying the configuration's parameters")
    if text:
        problems.append(Event.critical(f"CRITICAL {text}") if saved.lost else Event.warning(f"WARNING {text}"))
    problems += [Event.warning(f"WARNING saved parameter skipped: {reason}") for reason in rejected]
    problems += [Event.warning(f"WARNING {text}") for text in damaged]
    return BootReport(marker.previous, applied, problems)
