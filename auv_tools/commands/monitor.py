"""`auv monitor`: a live terminal view of the vehicle (mode, armed, position and depth, the
tracking error — |ξ̃|, cross-track and depth error — thrust T and torques Γ with saturation,
mission progress, link health, STATUSTEXT). `--once` listens for a moment and prints one
snapshot (`--json` for scripts)."""

from __future__ import annotations

import json
import math
import time

from rich.console import Console, Group
from rich.live import Live
from rich.markup import escape
from rich.table import Table

from auv_tools.cli import EXIT_OK
from autopilot.argtypes import positive_float
from auv_tools.commands._vehicle import add_link_options, with_vehicle

COMMANDS = {"monitor": "live view of the vehicle's state"}

#: NAMED_VALUE_FLOAT names the autopilot sends for the tracking error |ξ̃| (m), first found wins.
TRACKING_ERROR_NAMES = ("xi_err", "trk_err", "err_norm")
ACTUATOR_LABELS = ("T", "Γx", "Γy", "Γz")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("monitor", help=COMMANDS["monitor"], description=__doc__)
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--json", action="store_true", help="with --once: one JSON object on stdout")
    p.add_argument("--listen", type=positive_float, default=2.0, metavar="S",
                   help="with --once: seconds of telemetry to gather first (default 2)")
    p.add_argument("--refresh", type=positive_float, default=4.0, metavar="HZ", help="redraw rate (default 4)")
    add_link_options(p)
    p.set_defaults(func=run)


def _fmt(value, spec: str = ".2f", unit: str = "") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value:{spec}}{unit}"


def tracking_error(snap: dict) -> float | None:
    return next((snap["named"][n] for n in TRACKING_ERROR_NAMES if n in snap["named"]), None)


def render(snap: dict) -> Group:
    """The view: one table of the state, then the last STATUSTEXT lines."""
    t = Table(show_header=False, box=None, padding=(0, 2))
    t.add_column(style="bold")
    t.add_column()
    armed = {True: "[red]ARMED[/]", False: "[green]disarmed[/]", None: "—"}[snap["armed"]]
    t.add_row("mode", f"{(snap['mode'] or '—').upper()}  {armed}  ({escape(snap['system_status'] or '—')})")
    age = snap["heartbeat_age_s"]
    link = "[red]LOST[/]" if age is None or age > 3.0 else "ok"
    t.add_row("link", f"{link}, heartbeat {_fmt(age, '.1f', ' s')} ago, {snap['heartbeats']} heartbeats")
    pos = snap["position_ned"]
    t.add_row("position NED", "—" if pos is None else f"N {pos[0]:.2f}  E {pos[1]:.2f} m")
    t.add_row("depth", _fmt(snap["depth_m"], ".2f", " m"))
    if snap["velocity_ned"] is not None:
        t.add_row("speed", _fmt(math.hypot(*snap["velocity_ned"]), ".2f", " m/s"))
    if snap["attitude_deg"] is not None:
        r, p, y = snap["attitude_deg"]
        t.add_row("roll pitch yaw", f"{r:.1f}  {p:.1f}  {y:.1f} °")
    t.add_row("|ξ̃|", _fmt(tracking_error(snap), ".3f", " m"))
    if snap["cross_track_m"] is not None:
        t.add_row("cross-track, depth error", f"{_fmt(snap['cross_track_m'], '+.3f', ' m')}  "
                                              f"{_fmt(snap['depth_error_m'], '+.3f', ' m')}")
    if snap["actuators"] is not None:
        cells = []
        flags = snap["saturated"]
        if "sat" in snap["named"] and math.isfinite(snap["named"]["sat"]):   # the autopilot's own flags
            bits = int(snap["named"]["sat"])
            flags = [bool(bits >> i & 1) for i in range(len(ACTUATOR_LABELS))]
        for label, value, sat in zip(ACTUATOR_LABELS, snap["actuators"], flags):
            text = f"{label} {value * 100:+.0f}%"
            cells.append(f"[red]{text} SAT[/]" if sat else text)
        t.add_row("actuators", "  ".join(cells))
    else:
        t.add_row("actuators", "—")
    progress = "—"
    if snap["mission_current"] is not None:
        total = snap["mission_count"]
        progress = f"item {snap['mission_current']}" + (f" of {total}" if total else "")
    if snap["reached"]:
        progress += f", reached {snap['reached'][-1]}"
    t.add_row("mission", progress)
    others = {k: v for k, v in snap["named"].items() if k not in (*TRACKING_ERROR_NAMES, "sat")}
    if others:
        t.add_row("values", "  ".join(f"{escape(k)} {v:.4g}" for k, v in sorted(others.items())))
    parts = [t]
    lines = [escape(text) for text in snap["statustext"][-5:]]
    if lines:
        parts += ["", "[bold]messages[/]", *lines]
    return Group(*parts)


def _finite(value):
    """NaN/inf → None, so the snapshot is valid JSON."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run(args) -> int:
    def action(client):
        if args.once:
            client.listen(args.listen)
            snap = client.telemetry.snapshot()
            if args.json:
                print(json.dumps(_finite(snap), allow_nan=False))
            else:
                Console().print(render(snap))
            return EXIT_OK
        period = 1.0 / args.refresh
        with Live(render(client.telemetry.snapshot()), refresh_per_second=args.refresh, screen=False) as live:
            while True:
                end = time.monotonic() + period
                while (remaining := end - time.monotonic()) > 0:
                    client.poll(remaining)
                live.update(render(client.telemetry.snapshot()))

    return with_vehicle("monitor", args, action)
