"""`auv compare`: several controller profiles on one scenario, side by side.

Every profile runs in-process against the same simulated vehicle and scenario; the table has
the metrics of `auv paper --json` (IAE = ∫|ξ̃|dt and effort = ∫|T||V|dt included) and the
figure overlays |ξ̃|(t) of all profiles on a log scale.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from rich.console import Console

from autopilot.config.profiles import PROFILE_NAMES
from autopilot.argtypes import positive_float
from auv_tools.cli import EXIT_FAILED, EXIT_OK
from auv_tools.commands._run import (add_loop_option, add_output_options, add_run_files, resolve_run_files,
                                     run_profiles)

COMMANDS = {"compare": "run controller profiles side by side on one scenario"}

DEFAULT_PROFILES = ("paper", "tuned", "baseline")
DEFAULT_OUT = Path("out") / "compare"

HELP = """\
Run several controller profiles (paper, tuned, simple, baseline) on one scenario in-process
and print their metrics side by side; write an overlay of |ξ̃|(t) (log scale) into --out.
With --json, stdout carries exactly one JSON object {profile: metrics}. Exit status 1 if a
run diverged, 2 on bad arguments or configuration."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("compare", help=COMMANDS["compare"],
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--profile", action="append", choices=PROFILE_NAMES + ("all",), metavar="NAME",
                   help=f"profile to run, repeatable ({', '.join(PROFILE_NAMES)}, all; "
                        f"default: {' '.join(DEFAULT_PROFILES)})")
    p.add_argument("--duration", type=positive_float, metavar="S", help="simulated seconds (default: the scenario's)")
    add_output_options(p, DEFAULT_OUT, "the overlay figure")
    add_run_files(p)
    add_loop_option(p)
    p.set_defaults(func=run)


def selected_profiles(chosen: list[str] | None) -> list[str]:
    """The profiles to run, in the order given, `all` expanded, duplicates dropped."""
    names: list[str] = []
    for name in chosen or DEFAULT_PROFILES:
        names += list(PROFILE_NAMES) if name == "all" else [name]
    return list(dict.fromkeys(names))


def write_overlay(runs: dict, out: Path) -> Path:
    """|ξ̃|(t) of every run on one log-scale axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(9, 4))
    for name, run in runs.items():
        ax.semilogy(run.t, np.maximum(run.err, 1e-6), label=name)
    ax.axhline(0.1, color="k", lw=0.6, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|ξ̃| [m]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    file = out / "compare_error.png"
    fig.savefig(file, dpi=110)
    plt.close(fig)
    return file


def run(args: argparse.Namespace) -> int:
    from autopilot.config import load_autopilot_config
    from autopilot.config.profiles import load_profile
    from auv_tools.commands.paper import metrics_table
    from auv_tools.offline.metrics import compute_metrics, json_safe
    from simulator.scenario import load_scenario
    from simulator.vehicle import load_vehicle

    err = Console(stderr=True)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        err.print(f"auv compare: --duration must be a positive number of seconds, got {args.duration}")
        return 2
    resolve_run_files(args)
    config = load_autopilot_config(args.config)
    vehicle, scenario = load_vehicle(args.vehicle), load_scenario(args.scenario)
    profiles = {name: load_profile(name, args.config, args.profile_dir) for name in selected_profiles(args.profile)}
    duration = scenario.duration if args.duration is None else args.duration
    runs = run_profiles(profiles, vehicle, scenario, duration, err, config.rates,
                        per_tick=args.per_tick)
    if not args.no_figures:
        try:
            file = write_overlay(runs, args.out)
        except OSError as exc:
            err.print(f"auv compare: cannot write the figure to {args.out}: {exc.strerror or exc}", highlight=False)
            return EXIT_FAILED
        err.print(f"figure: {file}", highlight=False)
    results = {name: json_safe(compute_metrics(r)) for name, r in runs.items()}
    if args.json:
        sys.stdout.write(json.dumps(results, allow_nan=False) + "\n")
    else:
        table = metrics_table(results)
        table.title = f"{scenario.name}: profiles side by side"
        Console().print(table)
    return EXIT_FAILED if any(r.diverged for r in runs.values()) else EXIT_OK
