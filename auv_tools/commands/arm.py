"""`auv arm` and `auv disarm`: MAV_CMD_COMPONENT_ARM_DISARM, confirmed by the HEARTBEAT armed bit.
A refused arm (pre-arm checks) exits 1 with the MAV_RESULT and the vehicle's reason."""

from __future__ import annotations

from auv_tools.commands._vehicle import add_link_options, stderr, with_vehicle

COMMANDS = {"arm": "arm the vehicle", "disarm": "disarm the vehicle"}


def add_parser(subparsers) -> None:
    for name, arm in (("arm", True), ("disarm", False)):
        p = subparsers.add_parser(name, help=COMMANDS[name],
                                  description=f"{'Arm' if arm else 'Disarm'} the vehicle "
                                              "(MAV_CMD_COMPONENT_ARM_DISARM) and wait until its HEARTBEAT "
                                              f"shows it {name}ed. Exit 1 if refused or not confirmed in time.")
        add_link_options(p)
        p.set_defaults(func=lambda args, arm=arm: run(args, arm))


def run(args, arm: bool) -> int:
    name = "arm" if arm else "disarm"

    def action(client):
        client.arm(arm, timeout=args.timeout)
        stderr.print(f"{name}ed", markup=False)

    return with_vehicle(name, args, action)
