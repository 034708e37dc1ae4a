"""`auv param list [PATTERN] | get NAME | set NAME VALUE`: the vehicle's parameters (REAL32)
over the MAVLink parameter protocol. A rejected set (out of range, breaking the gain
conditions while armed) exits 1 with the value the vehicle kept and its reason; an accepted
one the vehicle warns about (arming will be refused) prints its WARNING on stderr."""

from __future__ import annotations

import argparse
import fnmatch
import time

from autopilot.argtypes import finite_float
from auv_tools.commands._vehicle import add_link_options, progress_bar, stderr, with_vehicle

COMMANDS = {"param": "list, read or set parameters"}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("param", help=COMMANDS["param"], description=__doc__)
    sub = p.add_subparsers(dest="param_command", metavar="ACTION", required=True)
    ls = sub.add_parser("list", help="list parameters (optionally matching a shell-style PATTERN)")
    ls.add_argument("pattern", nargs="?", default="*", metavar="PATTERN",
                    help="e.g. 'K_*' or '*speed*' (case-insensitive; default all)")
    add_link_options(ls, timeout=10.0)
    ls.set_defaults(func=run_list)
    get = sub.add_parser("get", help="read one parameter")
    get.add_argument("name", type=_param_name, metavar="NAME")
    add_link_options(get)
    get.set_defaults(func=run_get)
    st = sub.add_parser("set", help="set one parameter and confirm the vehicle's echo")
    st.add_argument("name", type=_param_name, metavar="NAME")
    st.add_argument("value", type=finite_float, metavar="VALUE")
    add_link_options(st)
    st.set_defaults(func=run_set)


def _param_name(name: str) -> str:
    if not 0 < len(name) <= 16 or not name.isascii():
        raise argparse.ArgumentTypeError(f"parameter names have 1 to 16 ASCII characters, got {name!r}")
    return name


def run_list(args) -> int:
    def action(client):
        with progress_bar("reading parameters") as update:
            values = client.param_list(progress=update, timeout=args.timeout)
        shown = {k: v for k, v in values.items() if fnmatch.fnmatch(k.lower(), args.pattern.lower())}
        width = max((len(k) for k in shown), default=0)
        for name, value in shown.items():
            print(f"{name:<{width}}  {value:.9g}")
        stderr.print(f"{len(shown)} of {len(values)} parameters", markup=False)
        return 0 if shown or args.pattern == "*" else 1

    return with_vehicle("param list", args, action)


def run_get(args) -> int:
    def action(client):
        print(f"{args.name}  {client.param_get(args.name, timeout=args.timeout):.9g}")

    return with_vehicle("param get", args, action)


def run_set(args) -> int:
    def action(client):
        t0 = time.monotonic()
        value = client.param_set(args.name, args.value, timeout=args.timeout)
        client.listen(0.2)                 # an accepted value's WARNING follows its echo (docs/gcs.md)
        print(f"{args.name}  {value:.9g}")
        for text in client.telemetry.texts_since(t0):
            if text.startswith("WARNING"):
                stderr.print(f"auv param set: {text}", markup=False)

    return with_vehicle("param set", args, action)
