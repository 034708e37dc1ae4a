"""`auv demo`: the simulator and the autopilot as two processes on loopback, flying the paper's
scenario, with live progress, then the log, figures and metrics (auv_tools/sitl_pair.py starts
and stops the processes)."""

from __future__ import annotations

import argparse
import json
import queue
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.argtypes import positive_float, speed_factor
from auv_tools.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE

COMMANDS = {"demo": "fly a vehicle's scenario with auv-sim and auv-autopilot as two processes"}

if TYPE_CHECKING:
    from autopilot.mission.items import Mission

DEFAULT_OUT = Path("out") / "demo"
STALL_S = 30.0          # s wall without the vehicle's time advancing: the flight is stuck

HELP = """\
Start `auv-sim run` and `auv-autopilot` on free loopback ports for the vehicle of --vehicle
(paper, the default, or remus100: everything else follows from it), fly its mission (the
paper's circle; REMUS's 50 m circle at 1.5 m/s) from its scenario (the initial error, ocean
current and actuator limits), show live progress (time, |ξ̃|,
T, Γ, loop rate, failsafe) from the autopilot's status lines, stop both at the end or on
Ctrl-C, then write into --out: run.auvlog (the autopilot's tick log, docs/logs.md), the
figures of `auv paper`, metrics.json, and each process's output (sim.log, autopilot.log).
The autopilot's state directory (saved parameters, stored mission) is --out/state, emptied at
the start of each demo, or --state-dir: a demo never reads the operator's saved parameters.

Pacing: lockstep by default, at --speed 1 (simulated time paced to the wall clock, watchable;
deterministic all the same), --speed 4 (4x) or --speed max (as fast as both processes go).
--realtime runs both on the wall clock without lockstep, as a real vehicle would.
Exit status 0 success, 1 a process failed or the flight was interrupted, 2 bad arguments."""


def add_parser(subparsers) -> None:
    from auv_tools.commands._run import add_vehicle_option

    p = subparsers.add_parser("demo", help=COMMANDS["demo"],
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--transport", choices=("mavlink", "zenoh"), default="mavlink",
                   help="vehicle bus between the two processes (default mavlink)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--realtime", action="store_true", help="no lockstep: both processes on the wall clock")
    pace.add_argument("--speed", type=speed_factor, default=1.0, metavar="F|max",
                      help="lockstep speed: simulated s per wall s, or max (default 1)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="simulated seconds to fly (default: the scenario's; 200 s for the paper, 400 s for remus100)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                   help=f"directory for the log, figures and metrics (default {DEFAULT_OUT})")
    add_vehicle_option(p)
    p.add_argument("--scenario", type=Path, metavar="FILE",
                   help="simulator scenario TOML (default: the vehicle's, config/scenarios/paper.toml for paper)")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="autopilot TOML (default: the vehicle's, config/autopilot.toml for paper)")
    p.add_argument("--mission", type=Path, default=None, metavar="FILE",
                   help="trajectory mission TOML (default: the vehicle's, config/missions/paper_circle.toml "
                        "for paper)")
    p.add_argument("--plan", type=Path, metavar="FILE",
                   help="instead of --mission: a mission file (.plan, .waypoints or .toml, docs/missions-cli.md) "
                        "that the demo uploads, arms, sets AUTO and starts over the autopilot's GCS link, "
                        "as an operator does with `auv mission upload`, `auv arm`, `auv mode auto`, `auv start`")
    p.add_argument("--state-dir", type=Path, metavar="DIR",
                   help="the autopilot's state directory, kept as it is (default: OUT/state, emptied at start)")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object on stdout")
    p.add_argument("--no-figures", action="store_true", help="write the log and metrics only")
    p.set_defaults(func=run)


class Progress:
    """Live view of the autopilot's status lines: a rich Live panel on a terminal, one plain
    line every few seconds otherwise (logs, CI)."""

    PLAIN_EVERY = 5.0   # s wall between plain lines

    def __init__(self, console, duration: float, title: str):
        from rich.live import Live

        self.console, self.duration, self.title = console, duration, title
        self.last: dict | None = None
        self.events: list[str] = []
        self._plain_at = 0.0
        self._live = Live(self._render(), console=console, refresh_per_second=4,
                          transient=False) if console.is_terminal else None

    def __enter__(self):
        if self._live is not None:
            self._live.__enter__()
        return self

    def __exit__(self, *exc):
        if self._live is not None:
            self._live.update(self._render())
            self._live.__exit__(*exc)

    def _render(self):
        from rich.markup import escape
        from rich.panel import Panel
        from rich.progress_bar import ProgressBar
        from rich.table import Table

        s = self.last or {}
        t = s.get("t") or 0.0
        grid = Table.grid(padding=(0, 2))
        grid.add_column(justify="right", style="bold")
        grid.add_column()
        grid.add_row("time", f"{t:7.2f} / {self.duration:g} s")
        grid.add_row("", ProgressBar(total=self.duration, completed=min(t, self.duration), width=40))
        grid.add_row("|ξ̃|", _fmt(s.get("err"), "{:.4f} m"))
        grid.add_row("T", _fmt(s.get("thrust"), "{:.1f} N"))
        torque = s.get("torque")
        grid.add_row("Γ", "[" + ", ".join(f"{v:.1f}" for v in torque) + "] N·m" if torque else "—")
        grid.add_row("loop", _fmt(s.get("rate_hz"), "{:.0f} ticks/s wall"))
        fs = s.get("failsafe", "—")
        grid.add_row("failsafe", f"[red]{escape(fs)}[/]" if fs not in ("none", "—") else escape(fs))
        frames, link = s.get("frames", {}), s.get("link", {})
        grid.add_row("frames", f"lost {frames.get('lost', 0)}, duplicate {frames.get('duplicate', 0)}, "
                               f"epochs {frames.get('epochs', 0)}; link malformed {link.get('malformed', 0)}, "
                               f"foreign {link.get('foreign', 0)}")
        for event in self.events[-3:]:
            grid.add_row("event", escape(event))
        return Panel(grid, title=escape(self.title))

    def status(self, s: dict) -> None:
        self.last = s
        if self._live is not None:
            self._live.update(self._render())
        elif time.monotonic() - self._plain_at >= self.PLAIN_EVERY:
            self._plain_at = time.monotonic()
            self.console.print(f"t={s.get('t')} s  |ξ̃|={s.get('err')} m  T={s.get('thrust')} N  "
                               f"Γ={s.get('torque')} N·m  rate={s.get('rate_hz')}/s  failsafe={s.get('failsafe')}",
                               highlight=False, markup=False)

    def event(self, text: str) -> None:
        self.events.append(text)
        if self._live is not None:
            self._live.update(self._render())
        else:
            self.console.print(text, highlight=False, markup=False)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _fmt(value, pattern: str) -> str:
    return "—" if value is None else pattern.format(value)


def _write_child_logs(flight, out: Path) -> None:
    for child, name in ((flight.autopilot, "autopilot.log"), *((s, "sim.log") for s in flight.sims[-1:])):
        if child is not None:
            (out / name).write_text(f"$ {' '.join(child.argv)}\n--- stdout\n{child.text('stdout')}\n"
                                    f"--- stderr\n{child.text('stderr')}\n")


def _fly_uploaded_mission(items: Mission, gcs_url: str, err) -> None:
    """Upload, arm, AUTO, start through the GCS link: the path `auv mission upload` etc. take."""
    from auv_tools.gcs.client import GcsClient

    with GcsClient(gcs_url, timeout=10.0) as client:
        with err.status(f"uploading {len(items)} mission items, arming, AUTO, MISSION_START over {gcs_url}"):
            client.wait_heartbeat()
            client.mission_upload(items)
            client.arm(True)
            client.set_mode("auto")
            client.mission_start()
    err.print(f"mission of {len(items)} items uploaded and started over {gcs_url}", highlight=False)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from auv_tools.commands.paper import metrics_table
    from auv_tools.commands.plot import plot_log
    from autopilot.config_io import ConfigError
    from autopilot.vehicle_file import read_vehicle_file
    from auv_tools.sitl_pair import DEFAULT_MISSION, ChildFailed, Flight, FlightSpec

    err = Console(stderr=True)
    try:
        vehicle = read_vehicle_file(args.vehicle)
    except ConfigError as exc:
        err.print(f"auv demo: {exc}", highlight=False, markup=False)
        return EXIT_USAGE
    mission = args.mission or vehicle.mission or DEFAULT_MISSION
    if args.duration is None:
        from simulator.scenario import load_scenario
        try:
            args.duration = load_scenario(args.scenario or vehicle.scenario).duration
        except ConfigError as exc:
            err.print(f"auv demo: {exc}", highlight=False, markup=False)
            return EXIT_USAGE
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        err.print(f"auv demo: cannot create {out}: {exc.strerror or exc}", highlight=False)
        return EXIT_FAILED
    state_dir = args.state_dir
    if state_dir is None:                 # fresh: no saved parameter of an earlier demo applies
        state_dir = out / "state"
        shutil.rmtree(state_dir, ignore_errors=True)
    log_path = out / "run.auvlog"
    plan_items, gcs_port = None, None
    if args.plan is not None:
        from auv_tools.missions import MissionFileError, read_mission
        from auv_tools.sitl_pair import free_port
        try:
            plan_items = read_mission(args.plan)
        except MissionFileError as exc:
            err.print(f"auv demo: {exc}", highlight=False, markup=False)
            return EXIT_USAGE
        gcs_port = free_port("mavlink")
    spec = FlightSpec(transport=args.transport, lockstep=not args.realtime,
                      speed=None if args.realtime else args.speed, duration=args.duration,
                      log=log_path, mission=mission, scenario=args.scenario, vehicle=vehicle.file,
                      config=args.config, status_interval=0.5, state_dir=state_dir)
    if args.realtime:
        spec.speed = 1.0
    if plan_items is not None:
        spec.mission, spec.arm = None, False
        spec.autopilot_args += ["--gcs", f"udpout:127.0.0.1:{gcs_port}"]
    pace = "real time" if args.realtime else ("lockstep, speed max" if args.speed is None
                                               else f"lockstep, speed x{args.speed:g}")
    title = f"auv demo: {vehicle.name}, {args.transport}, {pace}, {args.duration:g} s"

    # SIGTERM stops the demo like Ctrl-C does: children are stopped and what was flown is written.
    previous_term = signal.signal(signal.SIGTERM, _interrupt)
    flight = Flight(spec)
    statuses: queue.Queue = queue.Queue()
    interrupted = failed = False
    try:
        with err.status(f"starting auv-autopilot and auv-sim ({args.transport}, port {flight.port}; the first start "
                        "after an install or an edit compiles the control kernels: minutes)"):
            flight.start()
        for child in (flight.autopilot, flight.sim):
            child.on_line(lambda stream, when, line, c=child: statuses.put((c.name, stream, line)))
        if plan_items is not None:
            from auv_tools.gcs.client import GcsError
            try:
                _fly_uploaded_mission(plan_items, f"udpin:127.0.0.1:{gcs_port}", err)
            except GcsError as exc:
                raise ChildFailed(f"the mission could not be flown: {exc}") from None
        with Progress(err, args.duration, title) as progress:
            last_t, last_change = None, time.monotonic()
            while True:
                try:
                    name, stream, line = statuses.get(timeout=0.2)
                except queue.Empty:
                    name = None
                if name == "auv-autopilot" and stream == "stdout" and line.startswith("{"):
                    try:
                        s = json.loads(line)
                    except json.JSONDecodeError:
                        s = None
                    if s is not None:
                        progress.status(s)
                        if s.get("t") != last_t:
                            last_t, last_change = s.get("t"), time.monotonic()
                        if flight.reached_end(s):
                            break
                elif name is not None and stream == "stderr" and ("FAILSAFE" in line or "WARNING" in line
                                                                  or "restarted" in line or "fresh state" in line):
                    progress.event(line)
                if not flight.autopilot.alive() or not flight.sim.alive():
                    break
                if time.monotonic() - last_change > STALL_S:
                    raise ChildFailed(f"the vehicle's time has not advanced for {STALL_S:g} s of wall time; "
                                      f"auv-autopilot:\n{flight.autopilot.tail(8)}\nauv-sim:\n{flight.sim.tail(4)}")
        flight.finish(timeout=30.0)
    except KeyboardInterrupt:
        interrupted = True
        err.print("auv demo: interrupted; stopping both processes", highlight=False)
    except ChildFailed as exc:
        failed = True
        err.print(f"auv demo: {exc}", highlight=False, markup=False)
    finally:
        flight.close()
        signal.signal(signal.SIGTERM, previous_term)
        _write_child_logs(flight, out)
    if failed and not log_path.exists():
        return EXIT_FAILED

    try:
        metrics, files = plot_log(log_path, None if args.no_figures else out)
    except (ValueError, FileNotFoundError) as exc:
        err.print(f"auv demo: no figures or metrics: {exc}", highlight=False)
        return EXIT_FAILED
    except OSError as exc:
        err.print(f"auv demo: cannot write figures to {out}: {exc.strerror or exc}", highlight=False)
        return EXIT_FAILED
    (out / "metrics.json").write_text(json.dumps({metrics["name"]: metrics}, indent=2, allow_nan=False) + "\n")
    err.print(f"log {log_path}, {len(files)} figures and metrics.json in {out}", highlight=False)
    if args.json:
        sys.stdout.write(json.dumps({metrics["name"]: metrics}, allow_nan=False) + "\n")
    else:
        Console().print(metrics_table({metrics["name"]: metrics}))
    return EXIT_FAILED if (failed or interrupted) else EXIT_OK
