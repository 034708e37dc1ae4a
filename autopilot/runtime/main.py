"""`auv-autopilot`: the autopilot process (docs/autopilot.md)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from autopilot.config import PROFILES, ConfigError, load_autopilot_config
from autopilot.config.profiles import PROFILE_PARAM, profiles_for
from autopilot.config.state_dir import legacy_files, start_report, state_files
from autopilot.links.factory import KINDS
from autopilot.links.faults import FAULTS_HELP, fault_spec
from autopilot.links.gcs.link import DEFAULT_GCS_URL
from autopilot.links.gcs.signing import SigningError, SigningSetup, TimestampStore, load_key
from autopilot.links.gcs.params import PROFILE_SPEC, ParamTable, load_saved_parameters
from autopilot.links.vehicle_bus import add_poll_window_argument, poll_window_from
from autopilot.mission.trajectory_file import load_trajectory_mission
from autopilot.runtime import realtime
from autopilot.runtime.app import AppOptions, AutopilotApp
from autopilot.runtime.boot import RunMarker, StateDirectoryInUse, boot_report
from autopilot.vehicle_file import DEFAULT_VEHICLE_NAME, read_vehicle_file


log = logging.getLogger("auv.autopilot")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="auv-autopilot",
        description="Fly the paper's trajectory-tracking controller against a vehicle (or auv-sim) "
                    "on a MAVLink or Zenoh vehicle bus. Status lines (JSON) go to stdout, events to stderr.")
    ap.add_argument("--vehicle-link", required=True, metavar="URL",
                    help="vehicle bus: a pymavlink connection string (udpin:HOST:PORT, udpout:HOST:PORT, "
                         "tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyUSB0,115200) or, with --transport zenoh, "
                         "a Zenoh endpoint such as tcp/127.0.0.1:7447 (the vehicle listens, we connect)")
    ap.add_argument("--transport", choices=KINDS, default="mavlink", help="vehicle bus transport (default mavlink)")
    ap.add_argument("--faults", type=fault_spec, default=None, metavar="SPEC", help=FAULTS_HELP)
    ap.add_argument("--zenoh-config", type=Path, metavar="FILE",
                    help="with --transport zenoh: Zenoh's own configuration file (JSON5) for authentication "
                         "(user/password, TLS); see docs/zenoh-link.md, \"Authentication\"")
    ap.add_argument("--lockstep", action="store_true",
                    help="tick once per state frame on the vehicle's clock (with auv-sim run --lockstep)")
    ap.add_argument("--busy-poll", action="store_true",
                    help="with --lockstep: poll the vehicle link in a spin instead of sleeping until a frame comes: "
                         "the fastest lockstep, at the cost of one core kept busy (with auv-sim run --busy-poll)")
    add_poll_window_argument(ap)
    ap.add_argument("--vehicle", default=DEFAULT_VEHICLE_NAME, metavar="NAME|FILE",
                    help="the vehicle flown: a name of config/vehicles/ (paper, remus100) or a vehicle file; "
                         "its [vehicle] table names the autopilot configuration and the profiles "
                         f"(default {DEFAULT_VEHICLE_NAME})")
    ap.add_argument("--config", type=Path, default=None,
                    help="autopilot TOML (default: the vehicle's; config/autopilot.toml for paper)")
    ap.add_argument("--profile", choices=PROFILES, metavar="NAME",
                    help=f"controller profile to fly ({', '.join(PROFILES)}; default: a CTL_PROFILE saved in "
                         "the state directory, else [controller] profile of --config)")
    ap.add_argument("--mission", type=Path, help="trajectory mission TOML, e.g. config/missions/paper_circle.toml")
    ap.add_argument("--arm", action="store_true", help="arm at start-up and fly the mission")
    ap.add_argument("--log", type=Path, metavar="FILE", help="write the per-tick log (docs/logs.md) to FILE")
    ap.add_argument("--duration", type=float, metavar="S",
                    help="exit after S seconds (of vehicle time in lockstep, wall time otherwise)")
    ap.add_argument("--vehicle-id", type=int, default=1, help="MAVLink system id / Zenoh key prefix auv/<id> (default 1)")
    ap.add_argument("--status-interval", type=float, default=1.0, metavar="S",
                    help="seconds of wall time between JSON status lines on stdout (0: none; default 1)")
    r = ap.add_argument_group("real time ([realtime] of the configuration, docs/config.md; ignored in lockstep)")
    r.add_argument("--cpu", type=int, metavar="N", help="pin the process to CPU N (realtime.cpu; -1: not pinned)")
    r.add_argument("--rt-priority", type=int, metavar="N",
                   help="SCHED_FIFO priority 1..99 (realtime.priority; 0: time-sharing). Refused by the kernel: "
                        "a warning, and the time-sharing policy")
    g = ap.add_argument_group("ground station (docs/gcs.md)")
    g.add_argument("--gcs", action="append", metavar="URL",
                   help="GCS link, a pymavlink connection string; repeatable (default udpout:127.0.0.1:14550, "
                        "where QGroundControl and MAVProxy listen)")
    g.add_argument("--gcs-trusted", action="append", metavar="URL", default=[],
                   help="a GCS link that also takes unsigned frames and SETUP_SIGNING (a cable or USB serial link "
                        "only you can reach); repeatable")
    g.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="sign the GCS links (MAVLink 2): FILE holds the 32-byte key as 64 hex digits, or a passphrase "
                        "hashed with SHA-256 as MAVProxy's `signing key` does; it must be readable by its owner only. "
                        "Unsigned messages are then refused except RADIO_STATUS (default: signing.key in the state "
                        "directory if a SETUP_SIGNING stored one, else no signing; docs/gcs.md, \"Signing\")")
    g.add_argument("--sysid", type=int, metavar="N", help="MAVLink system id toward the GCS (default: --vehicle-id)")
    g.add_argument("--compid", type=int, default=1, metavar="N",
                   help="MAVLink component id (default 1, MAV_COMP_ID_AUTOPILOT1: MAVSDK needs it)")
    g.add_argument("--tlog", type=Path, metavar="FILE", help="record all GCS traffic to FILE (.tlog, mavlogdump.py reads it)")
    g.add_argument("--state-dir", type=Path, metavar="DIR",
                   help="where saved parameters (params.json) and the stored mission (mission.json) live "
                        "(default: $XDG_STATE_HOME/auv-autopilot/vehicle-<sysid>, ~/.local/state/... when unset)")
    g.add_argument("--params", type=Path, metavar="FILE",
                   help="where PARAM_SET values persist (default: params.json in the state directory)")
    g.add_argument("--mission-store", type=Path, metavar="FILE",
                   help="where a mission accepted over MAVLink persists (default: mission.json in the state directory)")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, stream=sys.stderr,
                        format="auv-autopilot: %(message)s")
    for name, value, lo, hi in (("--sysid", args.sysid, 1, 255), ("--compid", args.compid, 1, 255)):
        if value is not None and not lo <= value <= hi:
            print(f"auv-autopilot: {name} must be in {lo}..{hi}, got {value}", file=sys.stderr)
            return 2
    if args.duration is not None and not args.duration > 0:
        print("auv-autopilot: --duration must be positive", file=sys.stderr)
        return 2
    if args.busy_poll and not args.lockstep:
        print("auv-autopilot: --busy-poll goes with --lockstep (in real time the loops' deadlines need the "
              "event loop, which a spin would hold for up to 1 ms at a time)", file=sys.stderr)
        return 2
    try:
        poll_window = poll_window_from(args.lockstep, args.busy_poll, args.poll_window_us)
    except ValueError as exc:
        print(f"auv-autopilot: {exc}", file=sys.stderr)
        return 2
    sysid = args.sysid if args.sysid is not None else args.vehicle_id
    try:
        vehicle = read_vehicle_file(args.vehicle)
    except ConfigError as exc:
        print(f"auv-autopilot: configuration error: {exc}", file=sys.stderr)
        return 2
    files = state_files(sysid, args.state_dir, args.params, args.mission_store, vehicle=vehicle.name)
    if files.uses_directory:
        try:
            files.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"auv-autopilot: cannot create the state directory {files.directory}: "
                  f"{exc.strerror or exc} (choose another with --state-dir)", file=sys.stderr)
            return 2
    try:        # one autopilot per state directory; an unclean previous stop is reported (boot.py)
        marker = RunMarker.acquire(files.marker)
    except StateDirectoryInUse as exc:
        print(f"auv-autopilot: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"auv-autopilot: cannot create the run marker {files.marker}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    try:
        config_file = args.config or vehicle.autopilot
        base = load_autopilot_config(config_file)
        # every profile read and checked now, never on the event loop
        profiles = profiles_for(config_file, vehicle.profiles)
        saved = load_saved_parameters(files.params)    # a damaged file: its previous copy, else defaults
        overrides = dict(saved.value or {})
        if realtime_flags(args):         # checked by their declarations, like the file's values
            base = base.with_values(realtime_flags(args))
        if args.profile is not None:     # the command line wins over a saved CTL_PROFILE
            base = base.with_values({PROFILE_PARAM: args.profile})
            overrides.pop(PROFILE_SPEC.name, None)
        params = ParamTable(base)
        applied, rejected = params.apply_saved(overrides, str(saved.source or files.params))
        config = params.config
        if config.actuators is not None and config.actuators.problems:   # saved SERVOn_* values
            raise ConfigError(f"{saved.source or files.params}: the output channel map with the saved "
                              f"parameters {config.actuators.problems[0]}")
        mission = load_trajectory_mission(args.mission) if args.mission else None
    except ConfigError as exc:
        print(f"auv-autopilot: configuration error: {exc}", file=sys.stderr)
        return marker.stopped(2)
    for line in start_report(files, applied, legacy_files(config_file)):
        log.warning(line) if line.startswith("WARNING") else log.info(line)
    if not args.lockstep:
        try:
            lines = realtime.apply(config.realtime)
        except realtime.RealTimeError as exc:
            print(f"auv-autopilot: configuration error: realtime.cpu: {exc}", file=sys.stderr)
            return marker.stopped(2)
        for line in lines:
            log.warning(line) if line.startswith("WARNING") else log.info(f"real time: {line}")
    try:
        signing, timestamp_problem = signing_setup(args, files)
    except SigningError as exc:
        print(f"auv-autopilot: signing: {exc}", file=sys.stderr)
        return marker.stopped(2)
    if args.zenoh_config is not None:
        if args.transport != "zenoh":
            print("auv-autopilot: --zenoh-config goes with --transport zenoh", file=sys.stderr)
            return marker.stopped(2)
        from autopilot.links.zenoh_link import ZenohConfigError, load_zenoh_config
        try:
            load_zenoh_config(args.zenoh_config)      # checked now: never a half-started process
        except ZenohConfigError as exc:
            print(f"auv-autopilot: {exc}", file=sys.stderr)
            return marker.stopped(2)
    options = AppOptions(vehicle_link=args.vehicle_link, transport=args.transport, faults=args.faults,
                         zenoh_config=args.zenoh_config,
                         lockstep=args.lockstep, busy_poll=args.busy_poll,
                         poll_window=poll_window,
                         vehicle_id=args.vehicle_id, arm=args.arm, log_path=args.log,
                         status_interval=args.status_interval, duration=args.duration,
                         gcs_urls=(args.gcs or ([] if args.gcs_trusted else [DEFAULT_GCS_URL])) + args.gcs_trusted,
                         signing=signing, sysid=args.sysid, compid=args.compid,
                         tlog_path=args.tlog, params_path=files.params, mission_store=files.mission)
    options.boot = boot_report(marker, saved, len(applied), rejected,
                               [timestamp_problem] if timestamp_problem else [])
    app = AutopilotApp(config, mission, options, params, controller_for=profiles.controller_for)
    try:
        return marker.stopped(asyncio.run(app.run()))     # an exception escaping here: an unclean stop
    except OSError as exc:
        print(f"auv-autopilot: cannot open a link (vehicle {args.vehicle_link}, GCS "
              f"{', '.join(options.gcs_urls)}): {exc}", file=sys.stderr)
        return marker.stopped(2)
    except KeyboardInterrupt:
        return marker.stopped(0)


def realtime_flags(args) -> dict[str, int]:
    """The [realtime] values --cpu and --rt-priority lay over the configuration file."""
    return {key: value for key, value in (("realtime.cpu", args.cpu), ("realtime.priority", args.rt_priority))
            if value is not None}


def signing_setup(args, files) -> tuple[SigningSetup, str | None]:
    """The signing key (--signing-key FILE, else the one a SETUP_SIGNING saved in the state
    directory, else none), where a new one persists, the timestamp file and where this boot's
    timestamps start; and what was wrong with a damaged timestamp file (None: nothing).
    SigningError names the file when a key cannot be used."""
    saved = files.signing_key
    key = None
    if args.signing_key is not None:
        key = load_key(args.signing_key)
        if saved.exists() and load_key(saved) != key:
            log.warning(f"WARNING signing key from {args.signing_key}; the one SETUP_SIGNING stored in {saved} "
                        "is not used")
        log.info(f"signing on: key from {args.signing_key}")
    elif saved.exists():
        key = load_key(saved)
        log.info(f"signing on: key from {saved} (set by SETUP_SIGNING)")
    store = TimestampStore(files.signing_timestamp)
    boot_timestamp, problem = store.boot()
    return SigningSetup(key=key, key_path=saved, timestamps=store, boot_timestamp=boot_timestamp,
                        trusted=frozenset(args.gcs_trusted)), problem


if __name__ == "__main__":
    raise SystemExit(main())
