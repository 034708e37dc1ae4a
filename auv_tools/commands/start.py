"""`auv start`: MAV_CMD_MISSION_START (arming first with --arm); with --wait, follow the
mission to its end, one line per MISSION_ITEM_REACHED on stdout."""

from __future__ import annotations

import time

from auv_tools.cli import EXIT_OK
from autopilot.argtypes import positive_float
from auv_tools.commands._vehicle import add_link_options, stderr, with_vehicle
from auv_tools.gcs import MODES

COMMANDS = {"start": "start the mission (MISSION_START)"}

MISSION_STATE_COMPLETE = 5           # MISSION_CURRENT.mission_state (MAVLink MISSION_STATE)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("start", help=COMMANDS["start"],
                              description="Start the uploaded mission with MAV_CMD_MISSION_START. The vehicle "
                                          "must be armed and in AUTO (use --arm, --auto, or `auv arm` and "
                                          "`auv mode auto`). With --wait, print 'reached item N ...' for every "
                                          "MISSION_ITEM_REACHED until the mission is complete or the vehicle "
                                          "leaves AUTO.")
    p.add_argument("--arm", action="store_true", help="arm first")
    p.add_argument("--auto", action="store_true", help="switch to AUTO first (after --arm)")
    p.add_argument("--wait", action="store_true", help="follow the mission until it ends")
    p.add_argument("--wait-timeout", type=positive_float, default=600.0, metavar="S",
                   help="wall-clock seconds --wait may take (default 600)")
    add_link_options(p)
    p.set_defaults(func=run)


def _follow(client, limit: float) -> int:
    """Print every item reached; done when MISSION_CURRENT says complete or the mode leaves AUTO."""
    t0 = time.monotonic()
    tel = client.telemetry
    printed = 0
    seen_auto = tel.mode() == "auto"
    while True:
        msg = client.poll(0.5)
        while printed < len(tel.reached):
            seq = tel.reached[printed]
            printed += 1
            pos = tel.latest.get("LOCAL_POSITION_NED")
            where = f" at N {pos.x:.2f} E {pos.y:.2f} depth {pos.z:.2f}" if pos is not None else ""
            print(f"reached item {seq}{where} (+{time.monotonic() - t0:.1f} s)", flush=True)
        if msg is not None and msg.get_type() == "MISSION_CURRENT" \
                and getattr(msg, "mission_state", 0) == MISSION_STATE_COMPLETE:
            stderr.print("mission complete", markup=False)
            return EXIT_OK
        if msg is not None and msg.get_type() == "HEARTBEAT" and msg.custom_mode == MODES["auto"]:
            seen_auto = True
        elif msg is not None and msg.get_type() == "HEARTBEAT" and seen_auto:
            client.listen(0.2)                   # a trailing MISSION_ITEM_REACHED may follow
            while printed < len(tel.reached):
                print(f"reached item {tel.reached[printed]}", flush=True)
                printed += 1
            mode = tel.mode()
            stderr.print(f"the vehicle left AUTO (now {mode.upper() if mode else '?'})", markup=False)
            for _t, _sev, text in list(tel.statustext)[-3:]:
                stderr.print(f"  vehicle: {text}", markup=False)
            return EXIT_OK
        if time.monotonic() - t0 > limit:
            from auv_tools.gcs.client import GcsTimeout

            raise GcsTimeout(f"mission not complete within {limit:g} s (items reached: {tel.reached})")


def run(args) -> int:
    def action(client):
        if args.arm:
            client.arm(True, timeout=args.timeout)
            stderr.print("armed", markup=False)
        if args.auto:
            client.set_mode("auto", timeout=args.timeout)
            stderr.print("mode AUTO", markup=False)
        client.mission_start(timeout=args.timeout)
        stderr.print("mission started", markup=False)
        return _follow(client, args.wait_timeout) if args.wait else EXIT_OK

    return with_vehicle("start", args, action)
