"""`auv-sim run` and `auv-autopilot` as two child processes on loopback: ports, start order,
output capture and shutdown, shared by `auv demo`, the SITL tests and the benchmarks.

Start order. A MAVLink `udpin:` end learns where to send from the first datagram it gets; the
autopilot announces itself with a HEARTBEAT on opening and once a second while its link is
silent, so either order works, but waiting for the listening side first avoids that second:

- layout "autopilot-listens" (the default): MAVLink autopilot `udpin:`, simulator `udpout:`;
  Zenoh: the simulator listens, the autopilot connects (and retries until it can). The
  autopilot starts first and we wait for its "autopilot up" event, then the simulator starts,
  so in real time the vehicle's clock starts when the autopilot is ready.
- layout "sim-listens": MAVLink simulator `udpin:`, autopilot `udpout:` (what an operator
  types by hand). The simulator starts first and we wait for its start banner
  ("auv-sim: vehicle ..."), then the autopilot, whose HEARTBEAT tells the simulator where
  to send.

Each child's stdout and stderr are read by threads into time-stamped line lists, so callers
can wait for a line, parse the autopilot's JSON status lines and show a stderr tail when a
child fails. `stop()` sends SIGINT, waits, then kills; children run in their own session so a
terminal's Ctrl-C reaches only the parent, which then stops them in order.

Hermetic: the autopilot's state directory (saved parameters, stored mission) is
`FlightSpec.state_dir` or, by default, a temporary directory of the Flight, removed by
`close()`; a flight never reads or writes the operator's own state.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO / "config" / "missions" / "paper_circle.toml"
SIM_BANNER = "auv-sim: vehicle"
AUTOPILOT_UP = "autopilot up:"
WARMING_UP = "loading the control kernels"     # autopilot.runtime.app.WARMING_UP, without importing it
LAYOUTS = ("autopilot-listens", "sim-listens")


class ChildFailed(RuntimeError):
    """A child exited or did not become ready; the message ends with its stderr tail."""


def _script(name: str, module: str) -> list[str]:
    """The console script beside this interpreter, or `python -m module` without it."""
    script = Path(sys.executable).with_name(name)
    return [str(script)] if script.exists() else [sys.executable, "-m", module]


SIM_COMMAND = _script("auv-sim", "simulator.cli")
AUTOPILOT_COMMAND = _script("auv-autopilot", "autopilot.runtime.main")


def free_port(transport: str) -> int:
    """A loopback port free now (UDP for MAVLink, TCP for Zenoh)."""
    kind = socket.SOCK_STREAM if transport == "zenoh" else socket.SOCK_DGRAM
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def link_urls(transport: str, port: int, layout: str = "autopilot-listens") -> tuple[str, str]:
    """(simulator --link, autopilot --vehicle-link) for a loopback port."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if transport == "zenoh":
        url = f"tcp/127.0.0.1:{port}"
        return url, url
    if transport != "mavlink":
        raise ValueError(f"transport must be mavlink or zenoh, got {transport!r}")
    if layout == "autopilot-listens":
        return f"udpout:127.0.0.1:{port}", f"udpin:127.0.0.1:{port}"
    return f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"


class Child:
    """One child process with its output captured line by line, each line time-stamped
    (time.monotonic) on arrival."""

    def __init__(self, name: str, argv: list[str], *, env: dict | None = None, cwd: Path | None = None):
        self.name, self.argv = name, argv
        self.started = time.monotonic()
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     bufsize=1, cwd=cwd, env=env, start_new_session=True)
        self.lines: dict[str, list[tuple[float, str]]] = {"stdout": [], "stderr": []}
        self._cond = threading.Condition()
        self._listeners: list[Callable[[str, float, str], None]] = []
        self._threads = [threading.Thread(target=self._read, args=(stream, getattr(self.proc, stream)),
                                          daemon=True) for stream in ("stdout", "stderr")]
        for th in self._threads:
            th.start()

    def _read(self, stream: str, pipe) -> None:
        for line in pipe:
            now = time.monotonic()
            line = line.rstrip("\n")
            with self._cond:
                self.lines[stream].append((now, line))
                listeners = list(self._listeners)
                self._cond.notify_all()
            for listener in listeners:
                listener(stream, now, line)
        with self._cond:
            self._cond.notify_all()

    def on_line(self, listener: Callable[[str, float, str], None]) -> None:
        """Call `listener(stream, time, line)` for every line from now on (reader threads)."""
        with self._cond:
            self._listeners.append(listener)

    def wait_line(self, predicate: Callable[[str, str], bool], timeout: float,
                  since: int | dict | None = None) -> tuple[float, str] | None:
        """The first (time, line) for which predicate(stream, line) holds, waiting at most
        `timeout` s; None on timeout or when the process has exited without it. `since`: a
        `mark()` taken earlier, so only lines after it count."""
        deadline = time.monotonic() + timeout
        start = since or {"stdout": 0, "stderr": 0}
        with self._cond:
            while True:
                for stream in ("stdout", "stderr"):
                    for when, line in self.lines[stream][start[stream]:]:
                        if predicate(stream, line):
                            return when, line
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                if self.proc.poll() is not None and not any(th.is_alive() for th in self._threads):
                    return None
                self._cond.wait(min(remaining, 0.1))

    def mark(self) -> dict[str, int]:
        with self._cond:
            return {s: len(v) for s, v in self.lines.items()}

    def text(self, stream: str) -> str:
        with self._cond:
            return "\n".join(line for _, line in self.lines[stream])

    def tail(self, n: int = 15) -> str:
        """The last n lines of stderr (and of stdout when stderr is empty)."""
        with self._cond:
            lines = [line for _, line in self.lines["stderr"]] or [line for _, line in self.lines["stdout"]]
        return "\n".join(lines[-n:]) if lines else "(no output)"

    def status_lines(self) -> list[tuple[float, dict]]:
        """(arrival time, object) of every JSON object line on stdout (the autopilot's status)."""
        out = []
        with self._cond:
            lines = list(self.lines["stdout"])
        for when, line in lines:
            if line.startswith("{"):
                try:
                    out.append((when, json.loads(line)))
                except json.JSONDecodeError:
                    continue
        return out

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int | None:
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
        for th in self._threads:
            th.join(2.0)
        return rc

    def stop(self, timeout: float = 5.0) -> int:
        """SIGINT, wait up to `timeout` s, then SIGKILL; the exit code (negative = signal)."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
            if self.wait(timeout) is None:
                self.kill()
        for th in self._threads:
            th.join(2.0)
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()

    def failure(self, what: str) -> ChildFailed:
        rc = self.proc.poll()
        state = f"exited with status {rc}" if rc is not None else "still running"
        return ChildFailed(f"{self.name} {what} ({state}); its last output:\n{self.tail()}")


@dataclass
class FlightSpec:
    """What to fly: the options of both processes. `speed` None = as fast as possible
    (lockstep only); `duration` in simulated seconds."""

    transport: str = "mavlink"
    lockstep: bool = True
    speed: float | None = None
    duration: float | None = 200.0
    log: Path | None = None
    mission: Path | None = DEFAULT_MISSION
    scenario: Path | None = None
    vehicle: Path | None = None
    config: Path | None = None
    status_interval: float = 0.5
    layout: str = "autopilot-listens"
    port: int | None = None
    arm: bool = True
    sim_args: list[str] = field(default_factory=list)
    autopilot_args: list[str] = field(default_factory=list)
    state_dir: Path | None = None      # the autopilot's --state-dir (None: a temporary one per Flight)


def sim_argv(spec: FlightSpec, url: str) -> list[str]:
    argv = [*SIM_COMMAND, "run", "--link", url, "--transport", spec.transport]
    if spec.lockstep:
        argv.append("--lockstep")
    argv += ["--speed", "max" if spec.speed is None else f"{spec.speed:g}"]
    if spec.duration is not None and spec.lockstep:
        argv += ["--duration", f"{spec.duration:g}"]
    if spec.scenario is not None:
        argv += ["--scenario", str(spec.scenario)]
    if spec.vehicle is not None:
        argv += ["--vehicle", str(spec.vehicle)]
    return argv + list(spec.sim_args)


def autopilot_argv(spec: FlightSpec, url: str, state_dir: Path | None = None) -> list[str]:
    argv = [*AUTOPILOT_COMMAND, "--vehicle-link", url, "--transport", spec.transport,
            "--status-interval", f"{spec.status_interval:g}"]
    state_dir = spec.state_dir or state_dir
    if state_dir is not None:
        argv += ["--state-dir", str(state_dir)]
    if spec.lockstep:
        argv.append("--lockstep")
        if spec.duration is not None:      # vehicle time: ends with the simulator's last frame
            argv += ["--duration", f"{spec.duration:g}"]
    if spec.arm:
        argv.append("--arm")
    if spec.mission is not None:
        argv += ["--mission", str(spec.mission)]
    if spec.vehicle is not None:
        argv += ["--vehicle", str(spec.vehicle)]
    if spec.config is not None:
        argv += ["--config", str(spec.config)]
    if spec.log is not None:
        argv += ["--log", str(spec.log)]
    return argv + list(spec.autopilot_args)


class Flight:
    """Both processes of one flight. `start()` raises ChildFailed (with the stderr tail) if
    either does not come up within `ready_timeout` s; `close()` stops whatever still runs.

    Lockstep: both get --duration (vehicle time) and end by themselves at the same frame.
    Real time: neither gets one; `finish()` waits for the autopilot's status line with
    t >= duration, then stops the autopilot first (so its log ends with flown rows, not a
    stale-state failsafe) and the simulator after it."""

    def __init__(self, spec: FlightSpec, ready_timeout: float = 60.0, compile_timeout: float = 900.0):
        """`ready_timeout`: s for each process to come up; the autopilot's kernels, once it says
        it is loading them, get `compile_timeout` more (a cold numba cache: minutes)."""
        self.spec = spec
        self.port = spec.port or free_port(spec.transport)
        self.sim_url, self.autopilot_url = link_urls(spec.transport, self.port, spec.layout)
        self.ready_timeout = ready_timeout
        self.compile_timeout = compile_timeout
        self.sim: Child | None = None
        self.autopilot: Child | None = None
        self.sims: list[Child] = []          # every simulator started (restarts included)
        self._state_tmp: tempfile.TemporaryDirectory | None = None

    @property
    def state_dir(self) -> Path:
        """The autopilot's state directory: the spec's, else this flight's temporary one."""
        if self.spec.state_dir is not None:
            return self.spec.state_dir
        if self._state_tmp is None:
            self._state_tmp = tempfile.TemporaryDirectory(prefix="auv-state-")
        return Path(self._state_tmp.name)

    # -- starting --------------------------------------------------------------------------
    def start_autopilot(self) -> Child:
        self.autopilot = Child("auv-autopilot", autopilot_argv(self.spec, self.autopilot_url, self.state_dir))
        seen = self.autopilot.wait_line(lambda s, line: AUTOPILOT_UP in line or WARMING_UP in line,
                                        self.ready_timeout)
        if seen is not None and AUTOPILOT_UP not in seen[1]:
            seen = self.autopilot.wait_line(lambda s, line: AUTOPILOT_UP in line, self.compile_timeout)
        if seen is None:
            raise self.autopilot.failure(f"did not report '{AUTOPILOT_UP}' within {self.ready_timeout:g} s "
                                         f"(or {self.compile_timeout:g} s more while loading its kernels)")
        return self.autopilot

    def start_sim(self) -> Child:
        self.sim = Child("auv-sim", sim_argv(self.spec, self.sim_url))
        self.sims.append(self.sim)
        if self.sim.wait_line(lambda s, line: line.startswith(SIM_BANNER), self.ready_timeout) is None:
            raise self.sim.failure(f"did not print its start banner within {self.ready_timeout:g} s")
        return self.sim

    def start(self) -> "Flight":
        try:
            if self.spec.layout == "sim-listens":
                self.start_sim()
                self.start_autopilot()
            else:
                self.start_autopilot()
                self.start_sim()
        except BaseException:
            self.close()
            raise
        return self

    # -- running ---------------------------------------------------------------------------
    def reached_end(self, status: dict) -> bool:
        """Whether an autopilot status line shows the flight's duration reached."""
        t = status.get("t")
        return self.spec.duration is not None and t is not None and t >= self.spec.duration - 1e-6

    def _status_reached_end(self, stream: str, line: str) -> bool:
        if stream != "stdout" or not line.startswith("{"):
            return False
        try:
            return self.reached_end(json.loads(line))
        except json.JSONDecodeError:
            return False

    def finish(self, timeout: float) -> tuple[int, int]:
        """Wait for the flight to end (at most `timeout` s); (sim rc, autopilot rc). Raises
        ChildFailed when one fails or the flight does not end in time."""
        deadline = time.monotonic() + timeout
        if not self.spec.lockstep and self.spec.duration is not None:
            if self.autopilot.wait_line(self._status_reached_end, timeout) is not None:
                self.autopilot.stop()
                self.sim.stop()
        while True:
            sim_rc, ap_rc = self.sim.proc.poll(), self.autopilot.proc.poll()
            if ap_rc is not None and ap_rc != 0:
                raise self.autopilot.failure("failed")
            if sim_rc is not None and sim_rc != 0:
                raise self.sim.failure("failed")
            if sim_rc is not None and ap_rc is not None:
                self.sim.wait(2.0)
                self.autopilot.wait(2.0)
                return sim_rc, ap_rc
            if time.monotonic() > deadline:
                raise ChildFailed(f"the flight did not end within {timeout:g} s; auv-sim:\n{self.sim.tail(5)}\n"
                                  f"auv-autopilot:\n{self.autopilot.tail(5)}")
            time.sleep(0.05)

    def close(self) -> None:
        """Stop the simulator(s) first (the autopilot then sees the link go), then the autopilot;
        then remove the temporary state directory, if any."""
        for child in [*self.sims, self.autopilot]:
            if child is not None:
                child.stop()
        if self._state_tmp is not None:
            self._state_tmp.cleanup()
            self._state_tmp = None

    def __enter__(self) -> "Flight":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def fly(spec: FlightSpec, timeout: float = 600.0) -> Flight:
    """Start, fly to the end and stop one flight; the Flight keeps both children's output."""
    flight = Flight(spec)
    with flight:
        flight.finish(timeout)
    return flight

