"""`auv mode MODE`: MAV_CMD_DO_SET_MODE with our custom mode, confirmed by HEARTBEAT."""

from __future__ import annotations

from auv_tools.commands._vehicle import add_link_options, stderr, with_vehicle
from auv_tools.gcs import MODES

COMMANDS = {"mode": "set the flight mode"}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("mode", help=COMMANDS["mode"],
                              description="Set the vehicle's mode (MAV_CMD_DO_SET_MODE, custom mode "
                                          + ", ".join(f"{k.upper()}={v}" for k, v in MODES.items())
                                          + ") and wait until its HEARTBEAT shows it. Flying modes need the "
                                          "vehicle armed; AUTO needs a valid mission.")
    p.add_argument("mode", choices=tuple(MODES), type=str.lower, metavar="MODE",
                   help="|".join(MODES))
    add_link_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    def action(client):
        client.set_mode(args.mode, timeout=args.timeout)
        stderr.print(f"mode {args.mode.upper()}", markup=False)

    return with_vehicle("mode", args, action)
