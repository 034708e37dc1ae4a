"""`auv-sim`: open-loop replay of an input CSV, or the SITL vehicle process.

Exit codes: 0 success (also after SIGINT/SIGTERM), 1 bad replay input, 2 bad arguments or
configuration, or a link that cannot be opened (e.g. port taken).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from autopilot.argtypes import positive_float, speed_factor
from autopilot.links.faults import FAULTS_HELP, fault_spec
from autopilot.links.vehicle_bus import add_poll_window_argument, poll_window_from
from autopilot.config_io import ConfigError

EXIT_INPUT = 1
EXIT_USAGE = 2

REPLAY_HELP = """\
Integrate the vehicle's dynamics from the scenario's initial state under the inputs of
INPUTS.csv, zero-order hold: row i is applied on [t_i, t_i+1). The last row is held for one more
interval of the same length as the one before it (or until --until), and that end time is the
extra final output row, so N input rows give N + 1 output rows. The actuators' physical limits
(and REMUS's actuator lags) apply.
input columns, --vehicle paper   : t,thrust,tau_x,tau_y,tau_z   (s, N, N·m body FRD)
               --vehicle remus100: t,n_rpm,rudder,elevator,aileron   (s, rpm, rad: the four-fin
                 mixer's virtual surfaces, docs/sim-link.md), or
                 t,n_rpm,delta_top,delta_bottom,delta_port,delta_starboard   (rad, per fin)
               t strictly increasing
output columns: t,x,y,z,qw,qx,qy,qz,u,v,w,p,q,r   (NED m, body→NED quaternion scalar first,
                                                   body velocity over ground m/s, body rates rad/s)
Bad input exits with status 1 and a message naming the line and column; no output file is
written then."""

RUN_HELP = """\
Play the vehicle for an autopilot over the vehicle bus (docs/sim-link.md): publish the state
(ODOMETRY on MAVLink) every period, take actuator setpoints (HIL_ACTUATOR_CONTROLS).
--lockstep: advance one period only when the setpoint answering the last state arrives
(the unanswered state is re-sent every 100 ms). Without it: run on the wall clock, hold the
last setpoint, zero the actuators after --actuator-timeout without one."""


def build_parser() -> argparse.ArgumentParser:
    from autopilot.vehicle_file import DEFAULT_VEHICLE_NAME
    from simulator.model import DEFAULT_PHYSICS_HZ

    parser = argparse.ArgumentParser(prog="auv-sim", description="Simulator of the paper's AUV (eq. 3, Table I) "
                                     "and of finned vehicles (REMUS 100): --vehicle NAME|FILE.")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("--vehicle", default=DEFAULT_VEHICLE_NAME, metavar="NAME|FILE",
                       help=f"vehicle: a name of config/vehicles/ (paper, remus100) or a vehicle file "
                            f"(default {DEFAULT_VEHICLE_NAME})")
        p.add_argument("--scenario", type=Path, default=None,
                       help="scenario TOML (default: the vehicle's, config/scenarios/paper.toml for paper)")
        p.add_argument("--physics-hz", type=positive_float, default=DEFAULT_PHYSICS_HZ,
                       help=f"RK4 steps per simulated second (default {DEFAULT_PHYSICS_HZ:g})")

    rp = sub.add_parser("replay", help="open-loop replay of an input CSV",
                        description=REPLAY_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    rp.add_argument("inputs", type=Path, metavar="INPUTS.csv")
    rp.add_argument("-o", "--output", type=Path, required=True, metavar="STATES.csv")
    rp.add_argument("--until", type=float, default=None, metavar="T",
                    help="final time in s (default: the last input time plus the last input interval)")
    common(rp)

    run = sub.add_parser("run", help="SITL vehicle process", description=RUN_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("--link", required=True, metavar="URL",
                     help="mavlink: pymavlink connection string (udpin:HOST:PORT, udpout:, tcp:, tcpin:, "
                          "serial device); zenoh: endpoint such as tcp/127.0.0.1:7447")
    run.add_argument("--transport", choices=("mavlink", "zenoh"), default="mavlink")
    run.add_argument("--faults", type=fault_spec, default=None, metavar="SPEC", help=FAULTS_HELP)
    run.add_argument("--zenoh-config", type=Path, metavar="FILE",
                     help="zenoh: Zenoh's own configuration file (JSON5) for authentication (user/password, TLS) "
                          "under our session; see docs/zenoh-link.md, \"Authentication\"")
    run.add_argument("--lockstep", action="store_true", help="advance only when the answer to the last state arrives")
    run.add_argument("--busy-poll", action="store_true",
                     help="wait for setpoints by polling the link in a spin instead of sleeping: the fastest "
                          "lockstep, at the cost of one core kept busy (with auv-autopilot --busy-poll)")
    add_poll_window_argument(run)
    run.add_argument("--speed", type=speed_factor, default=None, metavar="FACTOR|max",
                     help="simulated seconds per wall second (default: max with --lockstep, 1 otherwise)")
    run.add_argument("--rate", type=positive_float, default=100.0, metavar="HZ",
                     help="state publication = control period (default 100 Hz)")
    run.add_argument("--resend", type=positive_float, default=0.1, metavar="S",
                     help="lockstep: re-send an unanswered state after this many wall seconds (default 0.1)")
    run.add_argument("--actuator-timeout", type=positive_float, default=0.5, metavar="S",
                     help="real time: zero the actuators after this many wall seconds without a setpoint (default 0.5)")
    run.add_argument("--duration", type=positive_float, default=None, metavar="S",
                     help="stop after this many simulated seconds (default: run until SIGINT/SIGTERM)")
    run.add_argument("--vehicle-id", type=int, default=1, metavar="N", help="MAVLink system id 1..255 (default 1)")
    run.add_argument("--status", type=positive_float, default=None, metavar="S",
                     help="print a status line to stderr every S wall seconds")
    common(run)
    return parser


def _load(args):
    from autopilot.vehicle_file import read_vehicle_file
    from simulator.dynamics import load_model
    from simulator.scenario import load_scenario

    spec = read_vehicle_file(args.vehicle)
    return load_model(spec.file), load_scenario(args.scenario or spec.scenario)


def cmd_replay(args) -> int:
    from simulator.replay import ReplayInputError, read_inputs, replay, write_states

    model, scenario = _load(args)
    try:
        t, rows, layout = read_inputs(args.inputs, model.input_layouts)
        table = replay(model, scenario, t, model.canonical_inputs(layout, rows), physics_hz=args.physics_hz,
                       until=args.until)
    except ReplayInputError as exc:
        print(f"auv-sim replay: {exc}", file=sys.stderr)
        return EXIT_INPUT
    try:
        write_states(table, args.output)
    except OSError as exc:
        print(f"auv-sim replay: cannot write {args.output} ({exc.strerror})", file=sys.stderr)
        return EXIT_INPUT
    print(f"auv-sim replay: {len(t)} input rows, {table.shape[0]} states "
          f"t={table[0, 0]:g}..{table[-1, 0]:g} s -> {args.output}")
    return 0


def cmd_run(args) -> int:
    from simulator.sitl import Sitl, SitlConfig

    if not 1 <= args.vehicle_id <= 255:
        print(f"auv-sim run: --vehicle-id must be in 1..255, got {args.vehicle_id}", file=sys.stderr)
        return EXIT_USAGE
    try:
        window = poll_window_from(args.lockstep, args.busy_poll, args.poll_window_us)
    except ValueError as exc:
        print(f"auv-sim run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    speed = args.speed if args.speed is not None or args.lockstep else 1.0
    try:
        config = SitlConfig(rate_hz=args.rate, lockstep=args.lockstep, speed=speed,
                            physics_hz=args.physics_hz, actuator_timeout=args.actuator_timeout,
                            resend_interval=args.resend,
                            duration=args.duration, status_interval=args.status)
    except ValueError as exc:
        print(f"auv-sim run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    model, scenario = _load(args)
    transport = _open(args, window)
    if transport is None:
        return EXIT_USAGE

    stopping = []

    def on_signal(signum, _frame):
        stopping.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    sitl = Sitl(model, scenario, transport, config)
    mode = ("lockstep" if config.lockstep else "real time") + (", busy-polled" if args.busy_poll else "")
    if window:
        mode += f", poll window {window * 1e6:g} us"
    pace = "max" if config.speed is None else f"x{config.speed:g}"
    print(f"auv-sim: vehicle {args.vehicle_id} ({model.name}) on {args.transport} {args.link}, {mode}, speed {pace}, "
          f"{config.rate_hz:g} Hz state, physics {config.physics_hz:g} Hz, epoch {sitl.epoch}, "
          f"scenario {scenario.name}" + (f", faults {args.faults}" if args.faults else ""), flush=True)
    try:
        stats = sitl.run(lambda: bool(stopping))
    finally:
        transport.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    why = f"signal {signal.Signals(stopping[0]).name}" if stopping else "duration reached"
    ratio = stats.sim_time / stats.wall_time if stats.wall_time > 0 else 0.0
    print(f"auv-sim: stopped ({why}) at t={stats.sim_time:.3f} s after {stats.steps} steps, "
          f"{stats.wall_time:.2f} s wall (x{ratio:.1f}); resends={stats.resends} stale={stats.stale} "
          f"future={stats.future} timeouts={stats.timeouts} overruns={stats.overruns} link={stats.extra}",
          flush=True)
    return 0


def _open(args, poll_window: float):
    from autopilot.links.factory import open_transport

    try:
        return open_transport(args.transport, args.link, "vehicle", vehicle_id=args.vehicle_id, faults=args.faults,
                              zenoh_config=args.zenoh_config, busy_poll=args.busy_poll,
                              poll_window=poll_window)
    except ImportError as exc:
        print(f"auv-sim run: the {args.transport} transport is not available ({exc})", file=sys.stderr)
    except OSError as exc:
        print(f"auv-sim run: cannot open {args.link}: {exc.strerror or exc}", file=sys.stderr)
    except ValueError as exc:                   # a configuration that cannot be used, named
        print(f"auv-sim run: {exc}", file=sys.stderr)
    except Exception as exc:  # noqa: BLE001 - a transport's own error types (e.g. zenoh's) end here
        print(f"auv-sim run: cannot open {args.link}: {exc}", file=sys.stderr)
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "replay":
            return cmd_replay(args)
        return cmd_run(args)
    except ConfigError as exc:
        print(f"auv-sim {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
