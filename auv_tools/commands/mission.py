"""`auv mission`: upload, download and clear the vehicle's mission over MAVLink, and build
standard missions (circle, helix, lawnmower) from a few numbers (docs/missions-cli.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from autopilot.argtypes import finite_float, positive_float
from auv_tools.cli import EXIT_OK, EXIT_USAGE
from auv_tools.commands._vehicle import add_link_options, progress_bar, run_guarded, stderr, with_vehicle
from auv_tools.missions import (MissionFileError, describe, file_kind, format_mission, item_differences,
                                read_mission, write_mission)
from auv_tools.missions.generators import Anchor, circle, helix, lawnmower

COMMANDS = {"mission": "upload, download, clear or generate a mission"}

FORMATS = ".plan (QGroundControl JSON), .waypoints (QGC WPL 110) or .toml (docs/missions-cli.md)"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("mission", help=COMMANDS["mission"],
                              description=__doc__)
    sub = p.add_subparsers(dest="mission_command", metavar="ACTION", required=True)

    up = sub.add_parser("upload", help="upload a mission file to the vehicle",
                        description=f"Read FILE ({FORMATS}) and upload it with the MAVLink mission protocol. "
                                    "The vehicle validates the whole mission; a rejection leaves its previous "
                                    "mission in force and is reported with its MAV_MISSION_RESULT (exit 1).")
    up.add_argument("file", type=Path, metavar="FILE")
    up.add_argument("--verify", action="store_true", help="download the mission again and compare it item by item")
    add_link_options(up)
    up.set_defaults(func=run_upload)

    down = sub.add_parser("download", help="download the vehicle's mission into a file",
                          description=f"Download the mission and write it as {FORMATS}, chosen by the suffix "
                                      "of -o; without -o, list the items.")
    down.add_argument("-o", "--output", type=Path, metavar="FILE")
    add_link_options(down)
    down.set_defaults(func=run_download)

    clear = sub.add_parser("clear", help="clear the vehicle's mission (MISSION_CLEAR_ALL)")
    add_link_options(clear)
    clear.set_defaults(func=run_clear)

    circle = sub.add_parser("circle", help="a horizontal circle at constant speed",
                            description="DO_CHANGE_SPEED then NAV_LOITER_TURNS (with --turns) or NAV_LOITER_UNLIM.")
    _common_generator_options(circle)
    circle.add_argument("--radius", type=positive_float, required=True, metavar="R", help="m")
    circle.add_argument("--speed", type=positive_float, required=True, metavar="V", help="m/s")
    circle.add_argument("--turns", type=positive_float, metavar="N", help="number of turns (default: unlimited)")
    circle.add_argument("--clockwise", action="store_true", help="clockwise seen from above (default counter-clockwise)")
    circle.set_defaults(func=run_generator, build=_build_circle)

    helix = sub.add_parser("helix", help="a helix: circles with a depth change per turn",
                           description="DO_CHANGE_SPEED, an entry waypoint at --depth, then one NAV_LOITER_TURNS "
                                       "of N turns ending N · --depth-change deeper (negative: rising). The "
                                       "vehicle spreads the depth change over the turns.")
    _common_generator_options(helix)
    helix.add_argument("--radius", type=positive_float, required=True, metavar="R", help="m")
    helix.add_argument("--speed", type=positive_float, required=True, metavar="V", help="m/s")
    helix.add_argument("--turns", type=int, required=True, metavar="N", help="whole number of turns")
    helix.add_argument("--depth-change", type=finite_float, required=True, metavar="DZ",
                       help="m of depth per turn (positive: deeper)")
    helix.add_argument("--entry", type=positive_float, default=None, metavar="M",
                       help="distance of the entry waypoint from the centre, m (default 2R + 30)")
    helix.add_argument("--clockwise", action="store_true", help="clockwise seen from above")
    helix.set_defaults(func=run_generator, build=_build_helix)

    mow = sub.add_parser("lawnmower", help="a survey of parallel legs (boustrophedon)",
                         description="NAV_WAYPOINTs at the ends of legs of length --height along --heading, "
                                     "stepping --spacing to starboard across --width, starting at the anchor.")
    _common_generator_options(mow)
    mow.add_argument("--width", type=positive_float, required=True, metavar="W", help="m, across the legs")
    mow.add_argument("--height", type=positive_float, required=True, metavar="H", help="m, along each leg")
    mow.add_argument("--spacing", type=positive_float, required=True, metavar="S", help="m between legs")
    mow.add_argument("--heading", type=finite_float, default=0.0, metavar="DEG",
                     help="direction of the first leg, degrees from north (default 0)")
    mow.add_argument("--speed", type=positive_float, metavar="V", help="m/s (default: the vehicle's cruise speed)")
    mow.add_argument("--acceptance-radius", type=positive_float, default=None, metavar="M",
                     help="m (default: the vehicle's)")
    mow.set_defaults(func=run_generator, build=_build_lawnmower)


def _common_generator_options(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument("--center", "--origin", dest="center", type=finite_float, nargs=2, metavar=("N", "E"),
                       help="local NED point (m from the vehicle's origin) of the centre/start (default 0 0)")
    where.add_argument("--lat", type=finite_float, help="latitude of the centre/start, deg (with --lon)")
    p.add_argument("--lon", type=finite_float, help="longitude of the centre/start, deg (with --lat)")
    p.add_argument("--depth", type=finite_float, default=2.0, metavar="D", help="m, positive down (default 2)")
    p.add_argument("-o", "--output", type=Path, metavar="FILE", help=f"write the mission ({FORMATS})")
    p.add_argument("--upload", action="store_true", help="upload it to the vehicle")
    add_link_options(p)


def _anchor(args) -> Anchor:
    if (args.lat is None) != (args.lon is None):
        raise MissionFileError("arguments", None, "give both --lat and --lon, or neither")
    if args.lat is not None:
        return Anchor(lat=args.lat, lon=args.lon)
    north, east = args.center or (0.0, 0.0)
    return Anchor(north, east)


def _build_circle(args):
    return circle(args.radius, args.speed, _anchor(args), args.depth, args.turns, args.clockwise)


def _build_helix(args):
    entry = args.entry if args.entry is not None else 2 * args.radius + 30.0
    if entry <= args.radius:
        raise MissionFileError("arguments", None, f"--entry {entry:g} m must be outside the circle (> --radius)")
    return helix(args.radius, args.speed, args.turns, args.depth_change, _anchor(args), args.depth,
                       args.clockwise, entry=entry)


def _build_lawnmower(args):
    return lawnmower(args.width, args.height, args.spacing, args.heading, _anchor(args), args.depth,
                           args.speed, args.acceptance_radius or 0.0)


def _upload(client, items, verify: bool, timeout: float) -> int:
    with progress_bar(f"uploading {len(items)} items") as update:
        client.mission_upload(items, progress=update, timeout=timeout)
    stderr.print(f"mission of {len(items)} items accepted", markup=False)
    if verify:
        with progress_bar("downloading to verify") as update:
            back = client.mission_download(progress=update, timeout=timeout)
        diffs = item_differences(items, back)
        if diffs:
            stderr.print("auv mission upload: the vehicle holds a different mission: " + "; ".join(diffs[:5]),
                         markup=False)
            return 1
        stderr.print("verified: the downloaded mission is identical", markup=False)
    return EXIT_OK


def run_upload(args) -> int:
    def body():
        items = read_mission(args.file)
        return with_vehicle("mission upload", args, lambda c: _upload(c, items, args.verify, args.timeout))
    return run_guarded("mission upload", body)


def run_download(args) -> int:
    if args.output is not None:
        try:
            file_kind(args.output)
        except MissionFileError as exc:
            stderr.print(f"auv mission download: {exc}", markup=False)
            return EXIT_USAGE

    def action(client):
        with progress_bar("downloading the mission") as update:
            items = client.mission_download(progress=update, timeout=args.timeout)
        home = client.telemetry.latest.get("HOME_POSITION")
        home = (home.latitude / 1e7, home.longitude / 1e7, home.altitude / 1e3) if home is not None else None
        if args.output is None:
            for item in items:
                print(describe(item))
        else:
            write_mission(args.output, items, home)
            stderr.print(f"{len(items)} items written to {args.output}", markup=False)
        return EXIT_OK

    return with_vehicle("mission download", args, action)


def run_clear(args) -> int:
    def action(client):
        client.mission_clear(timeout=args.timeout)
        stderr.print("mission cleared", markup=False)
    return with_vehicle("mission clear", args, action)


def run_generator(args) -> int:
    name = f"mission {args.mission_command}"

    def body():
        if args.output is not None:
            file_kind(args.output)
        items = args.build(args)
        if args.output is not None:
            write_mission(args.output, items)
            stderr.print(f"{len(items)} items written to {args.output}", markup=False)
        if not args.upload and args.output is None:
            sys.stdout.write(format_mission("toml", items, name=args.mission_command))
        if args.upload:
            return with_vehicle(name, args, lambda c: _upload(c, items, False, args.timeout))
        return EXIT_OK

    return run_guarded(name, body)

