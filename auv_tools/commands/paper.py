"""`auv paper`: Section IV of the paper in one process, figures and a metrics table.

The controller library runs against the simulator's Table I vehicle (no sockets), for any
controller profile (paper, tuned, simple, baseline; autopilot.config.profiles) or all of
them, so anyone can check the paper's claims (Figs. 2–8) against this implementation in
seconds. `proposed` (the paper profile) and `both` (paper and simple) are the older names.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table as RichTable

from autopilot.argtypes import positive_float
from autopilot.config import load_autopilot_config
from autopilot.config.profiles import PROFILE_NAMES
from auv_tools.cli import EXIT_FAILED, EXIT_OK
from auv_tools.commands._run import (add_loop_option, add_output_options, add_run_files, resolve_run_files,
                                     run_profiles)
from simulator.scenario import load_scenario
from simulator.vehicle import load_vehicle

COMMANDS = {"paper": "reproduce the paper's Section IV offline (Figs. 2–8)"}

ALIASES = {"proposed": ("paper",), "both": ("paper", "simple"), "all": PROFILE_NAMES}
CONTROLLERS = {**{name: (name,) for name in PROFILE_NAMES}, **ALIASES}
"""--controller value → the profiles it runs (results and figures keyed by profile name)."""
DEFAULT_OUT = Path("out") / "paper"

# Row labels of the table (units included); a metric not listed is shown under its own key.
ROW_LABELS = {
    "duration_s": "duration [s]",
    "diverged": "diverged",
    "err_norm_at": "|ξ̃| at {} s [m]",
    "settle_time_0p5": "settle time |ξ̃| < 0.5 m [s]",
    "settle_time_0p1": "settle time |ξ̃| < 0.1 m [s]",
    "max_roll_deg": "max |roll| [deg]",
    "max_roll_deg_after_10s": "max |roll| after 10 s [deg]",
    "thrust_saturated_s": "thrust saturated [s]",
    "torque_saturated_s": "torque {} saturated [s]",
    "euler_total_variation_10s_deg": "Euler total variation, first 10 s [deg]",
    "rms_err_last_50s": "RMS |ξ̃|, last 50 s [m]",
    "max_err_last_50s": "max |ξ̃|, last 50 s [m]",
    "iae": "∫|ξ̃| dt [m·s]",
    "effort": "∫|T||V| dt [J]",
}
VECTOR_AXES = ("x", "y", "z")

HELP = """\
Run the paper's Section IV scenario (Table I vehicle, ocean current, 75° initial yaw, actuator
limits) in-process for one controller profile (paper, tuned, simple, baseline) or all of them,
write PNG figures like Figs. 2–8 and a first-10-s attitude comparison into --out, and print the
metrics. `proposed` is the paper profile, `both` is paper and simple (the default).
With --json, stdout carries exactly one JSON object {profile: metrics}; progress goes to
stderr. Exit status 1 if a run diverged, 2 on bad arguments or configuration."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("paper", help=COMMANDS["paper"],
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", choices=tuple(CONTROLLERS), default="both",
                   help="profile(s) to run: paper, tuned, simple, baseline, all; proposed = paper, "
                        "both = paper and simple (default: both)")
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="simulated seconds (default: the scenario's, 200 s for the paper)")
    add_output_options(p, DEFAULT_OUT, "the PNG figures")
    add_run_files(p)
    add_loop_option(p)
    p.set_defaults(func=run)


def _cell(value, path: tuple = ()) -> str:
    if value is None:   # a time beyond the run has no value; a settle time that never came does
        return "–" if path[:1] == ("err_norm_at",) else "never"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def metric_rows(metrics: dict) -> list[tuple[str, str]]:
    """(label, key path) of every table row: dicts and vectors expand into one row per entry."""
    rows = []
    for key, value in metrics.items():
        if key == "name":
            continue
        label = ROW_LABELS.get(key, key)
        if isinstance(value, dict):
            rows += [(label.format(sub) if "{}" in label else f"{label} [{sub}]", (key, sub)) for sub in value]
        elif isinstance(value, (list, tuple)):
            names = VECTOR_AXES if len(value) == 3 else [str(i) for i in range(len(value))]
            rows += [(label.format(n) if "{}" in label else f"{label} [{n}]", (key, i))
                     for i, n in enumerate(names)]
        else:
            rows.append((label.replace(" {}", ""), (key,)))
    return rows


def _lookup(metrics: dict, path: tuple):
    value = metrics
    for part in path:
        value = value[part]
    return value


def metrics_table(results: dict[str, dict]) -> RichTable:
    """One column per controller, one row per metric (|ξ̃| at each time on its own row)."""
    table = RichTable(title="Section IV metrics")
    table.add_column("metric")
    for name in results:
        table.add_column(escape(name), justify="right")
    first = next(iter(results.values()))
    for label, path in metric_rows(first):
        table.add_row(escape(label), *(_cell(_lookup(m, path), path) for m in results.values()))
    return table


def run(args: argparse.Namespace) -> int:
    # The controller, simulator and matplotlib load here, not at import: `auv --help` and the
    # other subcommands stay fast and do not depend on them.
    from autopilot.config.profiles import load_profile
    from auv_tools.offline.figures import write_paper_figures
    from auv_tools.offline.metrics import compute_metrics, json_safe

    err = Console(stderr=True)
    resolve_run_files(args)
    config = load_autopilot_config(args.config)
    vehicle = load_vehicle(args.vehicle)
    scenario = load_scenario(args.scenario)
    duration = scenario.duration if args.duration is None else args.duration
    profiles = {name: load_profile(name, args.config, args.profile_dir) for name in CONTROLLERS[args.controller]}
    runs = run_profiles(profiles, vehicle, scenario, duration, err, config.rates,
                        per_tick=args.per_tick)

    if not args.no_figures:
        try:
            with err.status(f"writing figures to {args.out}"):
                files = write_paper_figures(runs, args.out)
        except OSError as exc:
            err.print(f"auv paper: cannot write figures to {args.out}: {exc.strerror or exc}", highlight=False)
            return EXIT_FAILED
        err.print(f"{len(files)} figures in {args.out}", highlight=False)

    results = {name: json_safe(compute_metrics(r)) for name, r in runs.items()}
    if args.json:
        sys.stdout.write(json.dumps(results, allow_nan=False) + "\n")
    else:
        Console().print(metrics_table(results))
    return EXIT_FAILED if any(r.diverged for r in runs.values()) else EXIT_OK
