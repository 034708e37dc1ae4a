"""Options shared by the in-process commands (`auv paper`, `auv compare`, `auv campaign`):
which vehicle, scenario, autopilot configuration and profile files a run uses."""

from __future__ import annotations

import argparse
from pathlib import Path

from autopilot.config import Rates
from autopilot.vehicle_file import DEFAULT_VEHICLE_NAME, VehicleFile, read_vehicle_file

VEHICLE_HELP = ("vehicle: a name of config/vehicles/ (paper, remus100) or a vehicle file; it names the "
                "simulator's truth, the autopilot configuration, the profiles and the default scenario "
                f"(default {DEFAULT_VEHICLE_NAME})")


def add_vehicle_option(p) -> None:
    """--vehicle NAME|FILE."""
    p.add_argument("--vehicle", default=DEFAULT_VEHICLE_NAME, metavar="NAME|FILE", help=VEHICLE_HELP)


def add_run_files(p) -> None:
    """--vehicle, --scenario, --config, --profile-dir: the last three default to the vehicle's."""
    add_vehicle_option(p)
    p.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                   help="scenario TOML (default: the vehicle's; config/scenarios/paper.toml for paper)")
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="autopilot TOML the profiles are laid over: estimates, gains, limits, rates "
                        "(default: the vehicle's; config/autopilot.toml for paper)")
    p.add_argument("--profile-dir", type=Path, default=None, metavar="DIR",
                   help="directory of the profile files (default: the vehicle's; config/profiles for paper)")


def resolve_run_files(args: argparse.Namespace) -> VehicleFile:
    """Read the vehicle file of --vehicle and fill --scenario, --config and --profile-dir
    (those not given) from it; args.vehicle becomes the vehicle file's path. ConfigError
    (naming file, line and key) for a bad vehicle file."""
    spec = read_vehicle_file(args.vehicle)
    args.vehicle = spec.file
    for attr, value in (("scenario", spec.scenario), ("config", spec.autopilot), ("profile_dir", spec.profiles)):
        if hasattr(args, attr) and getattr(args, attr) is None:
            setattr(args, attr, value)
    return spec


def add_output_options(p, out_default: Path, figures: str) -> None:
    """--out, --json, --no-figures; `figures` names what --out receives."""
    p.add_argument("--out", type=Path, default=out_default, metavar="DIR",
                   help=f"directory for {figures} (default: {out_default})")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--no-figures", action="store_true", help=f"do not write {figures}")


PER_TICK_HELP = ("fly the vehicle's per-frame code frame by frame (auv_tools/offline/closed_loop.py) even "
                 "where the compiled loop, equal to it and faster, can fly the run")


def add_loop_option(p) -> None:
    """--per-tick: force the per-tick loop (auv_tools/offline/compiled_loop.py falls back to it
    by itself for the runs it cannot fly, and says so)."""
    p.add_argument("--per-tick", action="store_true", help=PER_TICK_HELP)


def loop_note(fallback: str | None) -> str:
    """What the output says about the loop a run used."""
    return "compiled loop" if fallback is None else f"per-tick loop ({fallback})"


def run_profiles(profiles: dict, vehicle, scenario, duration: float, err, rates: Rates,
                 per_tick: bool = False) -> dict:
    """Fly each loaded profile on `scenario` in process at `rates` (the autopilot
    configuration's [rates]): warn (on `err`, a rich console) about gain conditions (19)/(38) a
    tracking profile breaks at the scenario's speed, run it (compiled where it can, unless
    `per_tick`), and report its wall time and loop. Returns {name: RunRecord}."""
    import time

    from autopilot.control.conditions import check_gain_conditions
    from auv_tools.offline.closed_loop import reference_for
    from auv_tools.offline.compiled_loop import fly

    for name, prof in profiles.items():
        if prof.kind == "tracking":
            for violation in check_gain_conditions(prof.params, reference_for(scenario).max_speed):
                err.print(f"[yellow]warning[/]: profile {name} ({prof.source}): {violation.message}",
                          highlight=False)
    runs = {}
    for name, prof in profiles.items():
        start = time.perf_counter()
        with err.status(f"running the {name} profile for {duration:g} s"):
            runs[name], fallback = fly(prof.controller(), vehicle, scenario, duration=duration,
                                       rates=rates, name=name, per_tick=per_tick)
        note = " [red](diverged)[/]" if runs[name].diverged else ""
        err.print(f"{name}: {duration:g} s simulated in {time.perf_counter() - start:.1f} s, "
                  f"{loop_note(fallback)}{note}", highlight=False)
    return runs
