"""Options shared by the in-process commands (`auv paper`, `auv compare`, `auv campaign`):
which scenario, vehicle, autopilot configuration and profile files a run uses."""

from __future__ import annotations

from pathlib import Path

from autopilot.config import DEFAULT_AUTOPILOT, Rates
from autopilot.config.profiles import PROFILE_DIR
from simulator.scenario import DEFAULT_SCENARIO
from simulator.vehicle import DEFAULT_VEHICLE


def add_run_files(p) -> None:
    """--scenario, --vehicle, --config, --profile-dir."""
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE",
                   help="scenario TOML (default: config/scenarios/paper.toml)")
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE, metavar="FILE",
                   help="simulated vehicle TOML, the truth (default: config/vehicle.toml)")
    p.add_argument("--config", type=Path, default=DEFAULT_AUTOPILOT, metavar="FILE",
                   help="autopilot TOML the profiles are laid over: estimates, gains, limits, rates "
                        "(default: config/autopilot.toml)")
    p.add_argument("--profile-dir", type=Path, default=PROFILE_DIR, metavar="DIR",
                   help="directory of the profile files (default: config/profiles)")


def add_output_options(p, out_default: Path, figures: str) -> None:
    """--out, --json, --no-figures; `figures` names what --out receives."""
    p.add_argument("--out", type=Path, default=out_default, metavar="DIR",
                   help=f"directory for {figures} (default: {out_default})")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--no-figures", action="store_true", help=f"do not write {figures}")


def run_profiles(profiles: dict, vehicle, scenario, duration: float, err, rates: Rates) -> dict:
    """Fly each loaded profile on `scenario` in process at `rates` (the autopilot
    configuration's [rates]): warn (on `err`, a rich console) about gain conditions (19)/(38) a
    tracking profile breaks at the scenario's speed, run it, and report its wall time.
    Returns {name: RunRecord}."""
    import time

    from autopilot.control.conditions import check_gain_conditions
    from auv_tools.offline.closed_loop import reference_for, run_closed_loop

    for name, prof in profiles.items():
        if prof.kind == "tracking":
            for violation in check_gain_conditions(prof.params, reference_for(scenario).max_speed):
                err.print(f"[yellow]warning[/]: profile {name} ({prof.source}): {violation.message}",
                          highlight=False)
    runs = {}
    for name, prof in profiles.items():
        start = time.perf_counter()
        with err.status(f"running the {name} profile for {duration:g} s"):
            runs[name] = run_closed_loop(prof.controller(), vehicle, scenario, duration=duration,
                                         rates=rates, name=name)
        note = " [red](diverged)[/]" if runs[name].diverged else ""
        err.print(f"{name}: {duration:g} s simulated in {time.perf_counter() - start:.1f} s{note}",
                  highlight=False)
    return runs
